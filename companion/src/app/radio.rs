//! Radio policy: which incoming frames change state (and so need a valid signature
//! when the radio is keyed), routing between the radio and the autopilot, and the
//! rate-limited warning about refused frames.

use std::collections::HashMap;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

use crate::link::SignatureCheck;

/// What kind of frame this is, for the signing policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameClass {
    /// Changes state somewhere (parameters, commands, modes, setpoints, missions,
    /// RC overrides): needs a valid signature on a keyed radio.
    Command,
    /// Everything else (ATCC, heartbeats, positions, parameter reads).
    Telemetry,
}

/// Class of a message.
pub fn classify(msg: &MavMessage) -> FrameClass {
    let name = msg.message_name();
    let command = name.starts_with("SET_")
        || name.starts_with("COMMAND_")
        || name.starts_with("PARAM_SET")
        || name.starts_with("PARAM_EXT_SET")
        || matches!(
            name,
            "MISSION_COUNT"
                | "MISSION_ITEM"
                | "MISSION_ITEM_INT"
                | "MISSION_CLEAR_ALL"
                | "MISSION_SET_CURRENT"
                | "MISSION_WRITE_PARTIAL_LIST"
                | "RC_CHANNELS_OVERRIDE"
                | "MANUAL_CONTROL"
                | "FENCE_POINT"
                | "RALLY_POINT"
                | "LOG_ERASE"
                | "FILE_TRANSFER_PROTOCOL"
        );
    // COMMAND_ACK only answers a command; it changes nothing.
    if command && name != "COMMAND_ACK" {
        FrameClass::Command
    } else {
        FrameClass::Telemetry
    }
}

/// The signing policy of a keyed (or unkeyed) radio.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SigningPolicy {
    /// A key is configured.
    pub keyed: bool,
    /// With a key, unsigned telemetry is still taken.
    pub accept_unsigned_telemetry: bool,
}

/// Why a radio frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Refusal {
    UnsignedCommand,
    InvalidSignature,
    UnsignedTelemetry,
}

impl Refusal {
    pub fn describe(self) -> &'static str {
        match self {
            Refusal::UnsignedCommand => "unsigned command",
            Refusal::InvalidSignature => "wrongly signed frame",
            Refusal::UnsignedTelemetry => "unsigned telemetry",
        }
    }
}

impl SigningPolicy {
    /// None when the frame is taken, else why not.
    pub fn check(&self, msg: &MavMessage, sig: SignatureCheck) -> Option<Refusal> {
        if !self.keyed {
            return None;
        }
        match (sig, classify(msg)) {
            (SignatureCheck::Valid, _) => None,
            (SignatureCheck::Invalid, _) => Some(Refusal::InvalidSignature),
            (SignatureCheck::Unsigned, FrameClass::Command) => Some(Refusal::UnsignedCommand),
            (SignatureCheck::Unsigned, FrameClass::Telemetry) => {
                (!self.accept_unsigned_telemetry).then_some(Refusal::UnsignedTelemetry)
            }
        }
    }
}

/// Counts refused frames and says when to warn: once per sender per 10 s.
#[derive(Debug, Default, Clone)]
pub struct RefusalLog {
    last_warn_s: HashMap<(u8, u8), f64>,
    /// Refused frames by kind.
    pub unsigned_commands: u64,
    pub invalid_signatures: u64,
    pub unsigned_telemetry: u64,
}

/// Warning interval per sender, s.
pub const REFUSAL_WARN_INTERVAL_S: f64 = 10.0;

impl RefusalLog {
    /// Count one refusal from (sysid, compid); true when a warning is due.
    pub fn record(&mut self, sender: (u8, u8), why: Refusal, now_s: f64) -> bool {
        match why {
            Refusal::UnsignedCommand => self.unsigned_commands += 1,
            Refusal::InvalidSignature => self.invalid_signatures += 1,
            Refusal::UnsignedTelemetry => self.unsigned_telemetry += 1,
        }
        match self.last_warn_s.get(&sender) {
            Some(&t) if now_s - t < REFUSAL_WARN_INTERVAL_S && now_s >= t => false,
            _ => {
                self.last_warn_s.insert(sender, now_s);
                true
            }
        }
    }

    pub fn total(&self) -> u64 {
        self.unsigned_commands + self.invalid_signatures + self.unsigned_telemetry
    }
}

/// Radio → autopilot: a frame addressed to our system but not to the companion
/// (component 191) goes to the autopilot unchanged. Broadcasts (target 0) do not:
/// they would flood TELEM2 with the whole swarm's traffic.
pub fn radio_to_autopilot(msg: &MavMessage, own_sysid: u8, own_compid: u8) -> bool {
    matches!(msg.target_system_id(), Some(s) if s == own_sysid)
        && msg.target_component_id() != Some(own_compid)
}

/// Whether a frame addressed to us over the radio is for the companion itself
/// (component 191, or every component).
pub fn for_companion(msg: &MavMessage, own_sysid: u8, own_compid: u8) -> bool {
    matches!(msg.target_system_id(), Some(s) if s == own_sysid || s == 0)
        && matches!(msg.target_component_id(), Some(c) if c == own_compid || c == 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_ACK_DATA, FOLLOW_TARGET_DATA, HEARTBEAT_DATA, PARAM_REQUEST_LIST_DATA,
        PARAM_SET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
    };

    fn param_set(target_component: u8) -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            target_system: 2,
            target_component,
            ..Default::default()
        })
    }

    #[test]
    fn commands_and_telemetry_are_told_apart() {
        assert_eq!(classify(&param_set(191)), FrameClass::Command);
        assert_eq!(
            classify(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                SET_POSITION_TARGET_LOCAL_NED_DATA::default()
            )),
            FrameClass::Command
        );
        assert_eq!(
            classify(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA::default())),
            FrameClass::Telemetry
        );
        assert_eq!(
            classify(&MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA::default())),
            FrameClass::Telemetry
        );
        assert_eq!(
            classify(&MavMessage::PARAM_REQUEST_LIST(
                PARAM_REQUEST_LIST_DATA::default()
            )),
            FrameClass::Telemetry
        );
    }

    #[test]
    fn a_keyed_radio_refuses_unsigned_and_badly_signed_commands() {
        let p = SigningPolicy {
            keyed: true,
            accept_unsigned_telemetry: false,
        };
        let cmd = param_set(191);
        assert_eq!(p.check(&cmd, SignatureCheck::Valid), None);
        assert_eq!(
            p.check(&cmd, SignatureCheck::Unsigned),
            Some(Refusal::UnsignedCommand)
        );
        assert_eq!(
            p.check(&cmd, SignatureCheck::Invalid),
            Some(Refusal::InvalidSignature)
        );
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert_eq!(
            p.check(&hb, SignatureCheck::Unsigned),
            Some(Refusal::UnsignedTelemetry)
        );
        let lax = SigningPolicy {
            accept_unsigned_telemetry: true,
            ..p
        };
        assert_eq!(lax.check(&hb, SignatureCheck::Unsigned), None);
        assert_eq!(
            lax.check(&cmd, SignatureCheck::Unsigned),
            Some(Refusal::UnsignedCommand)
        );
        let open = SigningPolicy {
            keyed: false,
            accept_unsigned_telemetry: false,
        };
        assert_eq!(open.check(&cmd, SignatureCheck::Unsigned), None);
    }

    #[test]
    fn refusals_warn_once_per_sender_per_ten_seconds() {
        let mut log = RefusalLog::default();
        assert!(log.record((255, 190), Refusal::UnsignedCommand, 0.0));
        assert!(!log.record((255, 190), Refusal::UnsignedCommand, 5.0));
        assert!(
            log.record((3, 191), Refusal::UnsignedCommand, 5.0),
            "another sender"
        );
        assert!(log.record((255, 190), Refusal::InvalidSignature, 10.5));
        assert_eq!(
            (log.unsigned_commands, log.invalid_signatures, log.total()),
            (3, 1, 4)
        );
    }

    #[test]
    fn routing_by_target() {
        // To the autopilot of system 2: forwarded; to its companion: not.
        assert!(radio_to_autopilot(&param_set(1), 2, 191));
        assert!(!radio_to_autopilot(&param_set(191), 2, 191));
        assert!(for_companion(&param_set(191), 2, 191));
        assert!(for_companion(&param_set(0), 2, 191));
        assert!(!for_companion(&param_set(1), 2, 191));
        // Untargeted messages are neither.
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert!(!radio_to_autopilot(&hb, 2, 191) && !for_companion(&hb, 2, 191));
    }
}
