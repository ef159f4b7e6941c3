//! Radio policy: which incoming frames change state (and so need a valid signature
//! when the radio is keyed), routing between the radio and the autopilot, and the
//! rate-limited warning about refused frames.

use std::collections::HashMap;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

use rf_model::IfcId;

use crate::link::SignatureCheck;

/// What kind of frame this is, for the signing policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameClass {
    /// Anything not on [`UNSIGNED_TELEMETRY`]: commands, parameter and mission
    /// traffic, modes, setpoints, RC, signing setup, device writes, stream
    /// requests, tunes, mounts, … Needs a valid signature on a keyed radio and is
    /// never forwarded unsigned.
    Command,
    /// On [`UNSIGNED_TELEMETRY`]: taken unsigned with `--accept-unsigned-telemetry`.
    Telemetry,
}

/// The only messages a keyed radio takes unsigned (with
/// `--accept-unsigned-telemetry`): what the companion reads from other vehicles
/// on the radio (FOLLOW_TARGET, the ATCC; HEARTBEAT, who is on the radio) and the
/// position telemetry vehicles forward there for ground stations, and the
/// followers' positions from their leaders (LOCAL_POSITION_NED_COV, see
/// `atcc::LeaderRelative`). None of them carries a target, so none is ever
/// forwarded to the autopilot.
pub const UNSIGNED_TELEMETRY: [&str; 6] = [
    "HEARTBEAT",
    "FOLLOW_TARGET",
    "LOCAL_POSITION_NED_COV",
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "SYSTEM_TIME",
];

/// Class of a message: an allow-list, so a message this code has never heard of
/// needs a signature.
pub fn classify(msg: &MavMessage) -> FrameClass {
    if UNSIGNED_TELEMETRY.contains(&msg.message_name()) {
        FrameClass::Telemetry
    } else {
        FrameClass::Command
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
            // Anything not on UNSIGNED_TELEMETRY.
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

/// Binds the leader's code to one system id: FOLL_SYSID when it is set, else the
/// first system heard claiming the code (for the session). An ATCC claiming the
/// leader's code from any other system is a spoof: refused and counted.
#[derive(Debug, Default, Clone)]
pub struct LeaderBinding {
    bound: Option<(IfcId, u8)>,
    /// ATCCs refused for claiming the leader's code from another system.
    pub spoofs: u64,
}

impl LeaderBinding {
    /// An ATCC of code `ifc` from `sysid`, the leader's code being `leader` and
    /// FOLL_SYSID `configured`: `Ok(true)` it is the leader's, `Ok(false)` it is
    /// another code's, `Err(s)` a claim of the leader's code from the wrong system
    /// (`s` the leader's).
    pub fn check(
        &mut self,
        ifc: IfcId,
        sysid: u8,
        leader: Option<IfcId>,
        configured: Option<u8>,
    ) -> Result<bool, u8> {
        if Some(ifc) != leader {
            return Ok(false);
        }
        let owner = match (configured, self.bound) {
            (Some(s), _) => s,
            (None, Some((code, s))) if code == ifc => s,
            (None, _) => {
                self.bound = Some((ifc, sysid));
                sysid
            }
        };
        if owner == sysid {
            Ok(true)
        } else {
            self.spoofs += 1;
            Err(owner)
        }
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
            classify(&MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA::default())),
            FrameClass::Telemetry
        );
        // Requests and answers are not telemetry the companion needs.
        assert_eq!(
            classify(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA::default())),
            FrameClass::Command
        );
        assert_eq!(
            classify(&MavMessage::PARAM_REQUEST_LIST(
                PARAM_REQUEST_LIST_DATA::default()
            )),
            FrameClass::Command
        );
    }

    #[test]
    // REQUEST_DATA_STREAM, PLAY_TUNE and SET_MODE are deprecated, but MAVProxy and
    // QGroundControl still send them, so they must be refused unsigned.
    #[allow(deprecated)]
    fn state_changing_messages_are_refused_unsigned_even_with_accept_unsigned_telemetry() {
        use mavlink::dialects::ardupilotmega::*;
        let lax = SigningPolicy {
            keyed: true,
            accept_unsigned_telemetry: true,
        };
        let refused = [
            MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA::default()),
            MavMessage::DEVICE_OP_WRITE(DEVICE_OP_WRITE_DATA::default()),
            MavMessage::PARAM_MAP_RC(PARAM_MAP_RC_DATA::default()),
            MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA::default()),
            MavMessage::PLAY_TUNE(PLAY_TUNE_DATA::default()),
            MavMessage::MOUNT_CONTROL(MOUNT_CONTROL_DATA::default()),
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA::default()),
            MavMessage::COMMAND_INT(COMMAND_INT_DATA::default()),
            MavMessage::SET_MODE(SET_MODE_DATA::default()),
            MavMessage::PARAM_SET(PARAM_SET_DATA::default()),
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA::default()),
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA::default()),
            MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA::default()),
            MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA::default()),
        ];
        let mut log = RefusalLog::default();
        for (i, m) in refused.iter().enumerate() {
            let why = lax.check(m, SignatureCheck::Unsigned);
            assert_eq!(why, Some(Refusal::UnsignedCommand), "{}", m.message_name());
            log.record((9, 1), why.expect("refused"), i as f64);
            // Signed, each is taken.
            assert_eq!(lax.check(m, SignatureCheck::Valid), None);
        }
        assert_eq!(log.unsigned_commands, refused.len() as u64);
        for m in [
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            MavMessage::FOLLOW_TARGET(FOLLOW_TARGET_DATA::default()),
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::default()),
        ] {
            assert_eq!(lax.check(&m, SignatureCheck::Unsigned), None);
            // Nothing on the allow-list is addressed to anyone: never forwarded.
            assert!(!radio_to_autopilot(&m, 2, 191));
        }
    }

    #[test]
    fn the_leaders_code_is_bound_to_its_system_and_a_spoof_is_counted() {
        let leader = Some(IfcId::SWARM_LEADER);
        let other = IfcId::new(2, 2).expect("valid");
        // FOLL_SYSID 1: the leader's code from system 9 is refused.
        let mut b = LeaderBinding::default();
        assert_eq!(b.check(IfcId::SWARM_LEADER, 1, leader, Some(1)), Ok(true));
        assert_eq!(b.check(IfcId::SWARM_LEADER, 9, leader, Some(1)), Err(1));
        assert_eq!(b.check(other, 9, leader, Some(1)), Ok(false));
        assert_eq!(b.spoofs, 1);
        // No FOLL_SYSID: the first system heard owns the code.
        let mut b = LeaderBinding::default();
        assert_eq!(b.check(IfcId::SWARM_LEADER, 3, leader, None), Ok(true));
        assert_eq!(b.check(IfcId::SWARM_LEADER, 9, leader, None), Err(3));
        assert_eq!(b.check(IfcId::SWARM_LEADER, 3, leader, None), Ok(true));
        assert_eq!(b.spoofs, 1);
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
