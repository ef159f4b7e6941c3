//! What the companion knows of its own vehicle from the autopilot's stream, and the
//! autopilot commands it has in flight (COMMAND_LONG with retries and COMMAND_ACK).

use std::collections::VecDeque;

use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA,
    HOME_POSITION_DATA, MavAutopilot, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult,
    MavType,
};

/// ArduCopter's GUIDED mode number.
pub const COPTER_GUIDED: u32 = 4;
/// ArduCopter's RTL mode number.
pub const COPTER_RTL: u32 = 6;
/// ArduCopter's LAND mode number.
pub const COPTER_LAND: u32 = 9;
/// Relative altitude above which a vehicle counts as airborne when the autopilot
/// does not stream EXTENDED_SYS_STATE, m.
pub const AIRBORNE_REL_ALT_M: f64 = 1.0;
/// Own state older than this is not used for guidance, s (mission clock).
pub const STATE_MAX_AGE_S: f64 = 1.0;

/// The autopilot's last heartbeat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    pub compid: u8,
    pub custom_mode: u32,
    pub armed: bool,
    pub at_s: f64,
}

/// The vehicle as its autopilot reports it.
#[derive(Debug, Clone, Default)]
pub struct VehicleState {
    pub heartbeat: Option<Heartbeat>,
    pub landed: Option<MavLandedState>,
    pub position: Option<(GLOBAL_POSITION_INT_DATA, f64)>,
    pub attitude: Option<(ATTITUDE_DATA, f64)>,
    pub home: Option<HOME_POSITION_DATA>,
}

/// Is this heartbeat an autopilot's (not a GCS, not another companion)?
pub fn is_autopilot_heartbeat(h: &mavlink::dialects::ardupilotmega::HEARTBEAT_DATA) -> bool {
    h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
        && !matches!(
            h.mavtype,
            MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
        )
}

impl VehicleState {
    /// Take in one message from the vehicle's own system; true when it was the first
    /// autopilot heartbeat since the link (re)connected.
    pub fn on_message(&mut self, compid: u8, msg: &MavMessage, now_s: f64) -> bool {
        match msg {
            MavMessage::HEARTBEAT(h) if is_autopilot_heartbeat(h) => {
                let first = self.heartbeat.is_none();
                self.heartbeat = Some(Heartbeat {
                    compid,
                    custom_mode: h.custom_mode,
                    armed: h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    at_s: now_s,
                });
                return first;
            }
            MavMessage::GLOBAL_POSITION_INT(p) => self.position = Some((p.clone(), now_s)),
            MavMessage::ATTITUDE(a) => self.attitude = Some((a.clone(), now_s)),
            MavMessage::EXTENDED_SYS_STATE(e) => self.landed = Some(e.landed_state),
            MavMessage::HOME_POSITION(h) => self.home = Some(h.clone()),
            _ => {}
        }
        false
    }

    /// The link dropped: what we knew may be stale.
    pub fn on_disconnect(&mut self) {
        *self = Self::default();
    }

    pub fn armed(&self) -> bool {
        self.heartbeat.is_some_and(|h| h.armed)
    }

    pub fn custom_mode(&self) -> Option<u32> {
        self.heartbeat.map(|h| h.custom_mode)
    }

    pub fn guided(&self) -> bool {
        self.custom_mode() == Some(COPTER_GUIDED)
    }

    /// In the air: EXTENDED_SYS_STATE says IN_AIR (or taking off / landing), or the
    /// relative altitude is above 1 m when that is not streamed.
    pub fn airborne(&self) -> bool {
        match self.landed {
            Some(MavLandedState::MAV_LANDED_STATE_IN_AIR)
            | Some(MavLandedState::MAV_LANDED_STATE_TAKEOFF)
            | Some(MavLandedState::MAV_LANDED_STATE_LANDING) => true,
            Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND) => false,
            _ => self
                .position
                .as_ref()
                .is_some_and(|(p, _)| f64::from(p.relative_alt) / 1000.0 > AIRBORNE_REL_ALT_M),
        }
    }

    /// Position and attitude fresh enough for guidance at `now_s`.
    pub fn fresh(&self, now_s: f64) -> Option<(&GLOBAL_POSITION_INT_DATA, &ATTITUDE_DATA)> {
        let (p, tp) = self.position.as_ref()?;
        let (a, ta) = self.attitude.as_ref()?;
        (now_s - tp <= STATE_MAX_AGE_S && now_s - ta <= STATE_MAX_AGE_S).then_some((p, a))
    }

    /// A short word for the status line.
    pub fn mode_name(&self) -> String {
        match self.custom_mode() {
            None => "no heartbeat".into(),
            Some(m) => {
                let name = match m {
                    0 => "STABILIZE",
                    2 => "ALT_HOLD",
                    3 => "AUTO",
                    COPTER_GUIDED => "GUIDED",
                    5 => "LOITER",
                    COPTER_RTL => "RTL",
                    COPTER_LAND => "LAND",
                    16 => "POSHOLD",
                    17 => "BRAKE",
                    _ => return format!("mode {m}"),
                };
                name.into()
            }
        }
    }
}

/// What became of a command.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandOutcome {
    /// COMMAND_ACK arrived with this result.
    Acked {
        what: String,
        command: MavCmd,
        result: MavResult,
    },
    /// No ACK after every retry.
    TimedOut { what: String, command: MavCmd },
}

#[derive(Debug, Clone)]
struct Pending {
    what: String,
    cmd: COMMAND_LONG_DATA,
    attempts: u32,
    next_s: f64,
}

/// Autopilot commands with retries on the mission clock: one in flight per MAVLink
/// command id (COMMAND_ACK carries only the id), the others queued behind it.
#[derive(Debug, Clone)]
pub struct Commands {
    retries: u32,
    timeout_s: f64,
    in_flight: Vec<Pending>,
    queued: VecDeque<Pending>,
}

impl Default for Commands {
    /// 3 retries, 1 s apart.
    fn default() -> Self {
        Self::new(3, 1.0)
    }
}

impl Commands {
    pub fn new(retries: u32, timeout_s: f64) -> Self {
        Self {
            retries,
            timeout_s,
            in_flight: Vec::new(),
            queued: VecDeque::new(),
        }
    }

    /// Queue `cmd` (described by `what` in logs). A queued or in-flight command
    /// with the same id and first parameter is replaced (the newer wins).
    pub fn submit(&mut self, what: impl Into<String>, cmd: COMMAND_LONG_DATA) {
        let same = |p: &Pending| p.cmd.command == cmd.command && p.cmd.param1 == cmd.param1;
        self.queued.retain(|p| !same(p));
        self.in_flight.retain(|p| !same(p));
        self.queued.push_back(Pending {
            what: what.into(),
            cmd,
            attempts: 0,
            next_s: f64::NEG_INFINITY,
        });
    }

    /// Forget everything (the link reconnected; the caller re-submits what it needs).
    pub fn clear(&mut self) {
        self.in_flight.clear();
        self.queued.clear();
    }

    /// Commands waiting or in flight.
    pub fn len(&self) -> usize {
        self.in_flight.len() + self.queued.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A COMMAND_ACK from the autopilot.
    pub fn on_ack(&mut self, ack: &COMMAND_ACK_DATA) -> Option<CommandOutcome> {
        // IN_PROGRESS is not the end of it: keep waiting (and stop re-sending).
        let i = self
            .in_flight
            .iter()
            .position(|p| p.cmd.command == ack.command)?;
        if ack.result == MavResult::MAV_RESULT_IN_PROGRESS {
            self.in_flight[i].next_s = f64::INFINITY;
            return None;
        }
        let p = self.in_flight.remove(i);
        Some(CommandOutcome::Acked {
            what: p.what,
            command: ack.command,
            result: ack.result,
        })
    }

    /// What to send at `now_s` (first sends and retries) and what timed out.
    pub fn poll(&mut self, now_s: f64) -> (Vec<MavMessage>, Vec<CommandOutcome>) {
        let mut send = Vec::new();
        let mut failed = Vec::new();
        // Start queued commands whose id is free.
        let mut i = 0;
        while i < self.queued.len() {
            let busy = self
                .in_flight
                .iter()
                .any(|p| p.cmd.command == self.queued[i].cmd.command);
            if busy {
                i += 1;
            } else if let Some(p) = self.queued.remove(i) {
                self.in_flight.push(p);
            }
        }
        let (retries, timeout) = (self.retries, self.timeout_s);
        self.in_flight.retain_mut(|p| {
            if now_s < p.next_s {
                return true;
            }
            if p.attempts > retries {
                failed.push(CommandOutcome::TimedOut {
                    what: p.what.clone(),
                    command: p.cmd.command,
                });
                return false;
            }
            // MAVLink: the confirmation field counts retransmissions.
            let mut cmd = p.cmd.clone();
            cmd.confirmation = p.attempts.min(255) as u8;
            send.push(MavMessage::COMMAND_LONG(cmd));
            p.attempts += 1;
            p.next_s = now_s + timeout;
            true
        });
        (send, failed)
    }
}

/// COMMAND_LONG for (target system, autopilot component).
pub fn command_long(
    target_system: u8,
    target_component: u8,
    command: MavCmd,
    p: [f32; 7],
) -> COMMAND_LONG_DATA {
    COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system,
        target_component,
        confirmation: 0,
    }
}

/// MAV_CMD_SET_MESSAGE_INTERVAL for message `id` at `rate_hz`.
pub fn set_message_interval(
    target_system: u8,
    target_component: u8,
    id: u32,
    rate_hz: f64,
) -> COMMAND_LONG_DATA {
    let interval_us = (1.0e6 / rate_hz).round() as f32;
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// MAV_CMD_REQUEST_MESSAGE for message `id` (sent once; ArduPilot answers only when
/// it has the message, e.g. GPS_GLOBAL_ORIGIN once its EKF has an origin).
pub fn request_message(target_system: u8, target_component: u8, id: u32) -> COMMAND_LONG_DATA {
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// MAV_CMD_DO_SET_MODE to an ArduCopter mode number (SET_MODE's ACK cannot be
/// decoded by the mavlink crate, so the command form is used).
pub fn set_mode(target_system: u8, target_component: u8, custom_mode: u32) -> COMMAND_LONG_DATA {
    command_long(
        target_system,
        target_component,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [
            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
            custom_mode as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(command: MavCmd, result: MavResult) -> COMMAND_ACK_DATA {
        COMMAND_ACK_DATA { command, result }
    }

    #[test]
    fn a_command_is_sent_then_retried_three_times_a_second_apart_then_given_up() {
        let mut c = Commands::default();
        c.submit("RTL", set_mode(1, 1, COPTER_RTL));
        let mut sent_at = Vec::new();
        let mut failed = Vec::new();
        for i in 0..100 {
            let t = i as f64 * 0.1;
            let (s, f) = c.poll(t);
            for m in s {
                let MavMessage::COMMAND_LONG(cmd) = m else {
                    panic!("{m:?}")
                };
                assert_eq!(cmd.command, MavCmd::MAV_CMD_DO_SET_MODE);
                assert_eq!(cmd.param2, 6.0);
                assert_eq!(usize::from(cmd.confirmation), sent_at.len());
                sent_at.push(t);
            }
            failed.extend(f);
        }
        assert_eq!(sent_at.len(), 4, "{sent_at:?}");
        assert!((sent_at[3] - 3.0).abs() < 0.15, "{sent_at:?}");
        assert!(matches!(&failed[..], [CommandOutcome::TimedOut { what, .. }] if what == "RTL"));
        assert!(c.is_empty());
    }

    #[test]
    fn an_ack_ends_the_command_and_lets_the_next_of_the_same_id_go() {
        let mut c = Commands::default();
        c.submit("GPI", set_message_interval(1, 1, 33, 50.0));
        c.submit("ATT", set_message_interval(1, 1, 30, 50.0));
        let (s, _) = c.poll(0.0);
        assert_eq!(s.len(), 1, "one SET_MESSAGE_INTERVAL in flight at a time");
        let MavMessage::COMMAND_LONG(first) = &s[0] else {
            panic!()
        };
        assert_eq!((first.param1, first.param2), (33.0, 20000.0));
        // An ACK for another command does nothing.
        assert!(
            c.on_ack(&ack(
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_ACCEPTED
            ))
            .is_none()
        );
        let out = c.on_ack(&ack(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            MavResult::MAV_RESULT_ACCEPTED,
        ));
        assert!(
            matches!(out, Some(CommandOutcome::Acked { ref what, result: MavResult::MAV_RESULT_ACCEPTED, .. }) if what == "GPI")
        );
        let (s, _) = c.poll(0.1);
        let MavMessage::COMMAND_LONG(second) = &s[0] else {
            panic!()
        };
        assert_eq!(second.param1, 30.0);
    }

    #[test]
    fn airborne_from_landed_state_or_relative_altitude() {
        let mut v = VehicleState::default();
        assert!(!v.airborne());
        let p = GLOBAL_POSITION_INT_DATA {
            relative_alt: 5000,
            ..Default::default()
        };
        v.on_message(1, &MavMessage::GLOBAL_POSITION_INT(p), 0.0);
        assert!(v.airborne(), "5 m up, no EXTENDED_SYS_STATE");
        v.landed = Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        assert!(!v.airborne(), "the autopilot's landed state wins");
    }
}
