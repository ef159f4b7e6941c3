//! Takeoff: when the companion may take the vehicle over, and its own takeoff.
//!
//! One rule (companion/README.md, "Takeoff"): a setpoint never goes out while a
//! takeoff is in progress, nor below FOLL_TKOFF_ALT above home. A takeoff is in
//! progress while EXTENDED_SYS_STATE says TAKEOFF (ArduCopter reports it for
//! GUIDED's takeoff submode until the target altitude is reached), or after a
//! MAV_CMD_NAV_TAKEOFF seen on the link (routed from the radio, or its accepted
//! COMMAND_ACK) until the vehicle is within 10 % of the asked altitude,
//! EXTENDED_SYS_STATE says IN_AIR, or [`TAKEOFF_MAX_S`] have passed. Without
//! EXTENDED_SYS_STATE the height above home alone decides. A setpoint sent
//! between the ACK and the climb replaces GUIDED's takeoff target: ArduCopter
//! then flies to it, at ground height — the takeoff undone.
//!
//! With FOLL_AUTO_TKOFF = 1 the companion takes off by itself (once per arming):
//! armed, in GUIDED, on the ground, a valid position, and its leader's ATCC says
//! airborne; to the leader's height less the offset, at least FOLL_TKOFF_ALT.

use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, MavCmd, MavLandedState, MavResult,
};

/// A takeoff seen on the link counts as in progress for at most this long, s.
pub const TAKEOFF_MAX_S: f64 = 30.0;
/// The takeoff is done within this fraction of the asked height.
const REACHED_FRACTION: f64 = 0.9;

/// What the autopilot says of the vehicle, for the takeoff rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    pub armed: bool,
    pub guided: bool,
    /// EXTENDED_SYS_STATE's landed state, when streamed.
    pub landed: Option<MavLandedState>,
    /// Height above home, m (GLOBAL_POSITION_INT relative_alt), when valid.
    pub height_m: Option<f64>,
}

/// Why a setpoint is held back.
#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    NotArmed,
    OnGround,
    /// Landed state TAKEOFF, or a takeoff seen on the link and not yet done.
    TakingOff {
        target_m: Option<f64>,
        height_m: Option<f64>,
    },
    /// Airborne but below FOLL_TKOFF_ALT.
    BelowSafeHeight {
        height_m: Option<f64>,
        safe_m: f64,
    },
}

impl Hold {
    pub fn describe(&self) -> String {
        let h = |x: &Option<f64>| x.map_or("?".to_string(), |v| format!("{v:.1}"));
        match self {
            Self::NotArmed => "not armed".into(),
            Self::OnGround => "on the ground".into(),
            Self::TakingOff { target_m, height_m } => match target_m {
                Some(t) => format!("taking off to {t:.1} m, at {} m", h(height_m)),
                None => format!("taking off, at {} m", h(height_m)),
            },
            Self::BelowSafeHeight { height_m, safe_m } => {
                format!("at {} m, below FOLL_TKOFF_ALT {safe_m:.1} m", h(height_m))
            }
        }
    }
}

/// The takeoff rule's state.
#[derive(Debug, Clone, Default)]
pub struct Takeoff {
    /// A takeoff seen on the link: (when, asked height if known).
    seen: Option<(f64, Option<f64>)>,
    /// The companion's own takeoff was asked for in this arming.
    auto_sent: bool,
    /// Landed state TAKEOFF seen since the takeoff was seen on the link.
    saw_takeoff_state: bool,
    /// Takeoffs seen on the link (counted).
    pub seen_count: u64,
}

impl Takeoff {
    /// A COMMAND_LONG on its way to the autopilot (routed from the radio).
    pub fn on_command(&mut self, c: &COMMAND_LONG_DATA, now_s: f64) {
        if c.command == MavCmd::MAV_CMD_NAV_TAKEOFF {
            let alt = f64::from(c.param7);
            self.seen = Some((now_s, (alt.is_finite() && alt > 0.0).then_some(alt)));
            self.saw_takeoff_state = false;
            self.seen_count += 1;
        }
    }

    /// A COMMAND_ACK from the autopilot.
    pub fn on_ack(&mut self, a: &COMMAND_ACK_DATA, now_s: f64) {
        if a.command == MavCmd::MAV_CMD_NAV_TAKEOFF && a.result == MavResult::MAV_RESULT_ACCEPTED {
            let target = self.seen.and_then(|(_, t)| t);
            if self.seen.is_none() {
                self.seen_count += 1;
            }
            self.seen = Some((now_s, target));
        }
    }

    /// Whether setpoints may go out now; `safe_m` = FOLL_TKOFF_ALT.
    pub fn gate(&mut self, f: &Flight, safe_m: f64, now_s: f64) -> Result<(), Hold> {
        if !f.armed {
            self.seen = None;
            self.auto_sent = false;
            return Err(Hold::NotArmed);
        }
        if let Some((at, target)) = self.seen {
            let reached = match (target, f.height_m) {
                (Some(t), Some(h)) => h >= REACHED_FRACTION * t,
                _ => false,
            };
            if f.landed == Some(MavLandedState::MAV_LANDED_STATE_TAKEOFF) {
                self.saw_takeoff_state = true;
            }
            // ArduCopter says TAKEOFF until GUIDED's takeoff target is reached, then
            // IN_AIR: that ends a takeoff whose height was not seen.
            let climbed = target.is_none()
                && self.saw_takeoff_state
                && f.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
            let done = reached || climbed || now_s - at > TAKEOFF_MAX_S;
            if done {
                self.seen = None;
                self.saw_takeoff_state = false;
            } else {
                return Err(Hold::TakingOff {
                    target_m: target,
                    height_m: f.height_m,
                });
            }
        }
        match f.landed {
            Some(MavLandedState::MAV_LANDED_STATE_TAKEOFF) => {
                return Err(Hold::TakingOff {
                    target_m: None,
                    height_m: f.height_m,
                });
            }
            Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND) => return Err(Hold::OnGround),
            _ => {}
        }
        match f.height_m {
            Some(h) if h >= safe_m => Ok(()),
            height_m if f.landed.is_some() || height_m.is_some_and(|h| h > 0.5) => {
                Err(Hold::BelowSafeHeight { height_m, safe_m })
            }
            _ => Err(Hold::OnGround),
        }
    }

    /// The companion's own takeoff: `Some(height above home)` to ask for now (once
    /// per arming). `leader_airborne` from its ATCC; `wanted_m` the leader's height
    /// above our home less the offset.
    pub fn auto(
        &mut self,
        enabled: bool,
        f: &Flight,
        leader_airborne: bool,
        wanted_m: Option<f64>,
        safe_m: f64,
        now_s: f64,
    ) -> Option<f64> {
        let on_ground = match f.landed {
            Some(l) => l == MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            None => f.height_m.is_some_and(|h| h < 0.5),
        };
        if !enabled
            || self.auto_sent
            || !f.armed
            || !f.guided
            || !on_ground
            || f.height_m.is_none()
            || !leader_airborne
            || self.seen.is_some()
        {
            return None;
        }
        let alt = wanted_m
            .filter(|w| w.is_finite())
            .unwrap_or(safe_m)
            .max(safe_m);
        self.auto_sent = true;
        self.seen = Some((now_s, Some(alt)));
        self.seen_count += 1;
        Some(alt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(landed: MavLandedState, h: f64) -> Flight {
        Flight {
            armed: true,
            guided: true,
            landed: Some(landed),
            height_m: Some(h),
        }
    }

    fn takeoff_cmd(alt: f32) -> COMMAND_LONG_DATA {
        COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            param7: alt,
            ..Default::default()
        }
    }

    /// The race seen with `sitl-bridge serve --speedup 2`: the takeoff accepted, the
    /// landed state still ON_GROUND then TAKEOFF for the climb: nothing may go out
    /// until the vehicle is up.
    #[test]
    fn no_setpoint_from_the_takeoff_ack_until_the_climb_is_done() {
        use MavLandedState::*;
        let mut t = Takeoff::default();
        let safe = 2.5;
        assert_eq!(
            t.gate(&flight(MAV_LANDED_STATE_ON_GROUND, 0.0), safe, 0.0),
            Err(Hold::OnGround)
        );
        t.on_command(&takeoff_cmd(10.0), 2.0);
        t.on_ack(
            &COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_NAV_TAKEOFF,
                result: MavResult::MAV_RESULT_ACCEPTED,
            },
            2.02,
        );
        // 50 ms later: still on the ground by EXTENDED_SYS_STATE (5 Hz).
        let h = t.gate(&flight(MAV_LANDED_STATE_ON_GROUND, 0.0), safe, 2.07);
        assert!(
            matches!(
                h,
                Err(Hold::TakingOff {
                    target_m: Some(10.0),
                    ..
                })
            ),
            "{h:?}"
        );
        // Climbing: TAKEOFF; an IN_AIR at 3 m (another vehicle's autopilot may end
        // its takeoff state early) still holds until 90 % of the asked 10 m.
        for (time, state, height) in [
            (2.5, MAV_LANDED_STATE_TAKEOFF, 0.5),
            (3.5, MAV_LANDED_STATE_TAKEOFF, 3.0),
            (3.6, MAV_LANDED_STATE_IN_AIR, 3.1),
            (5.0, MAV_LANDED_STATE_TAKEOFF, 8.9),
        ] {
            let g = t.gate(&flight(state, height), safe, time);
            assert!(matches!(g, Err(Hold::TakingOff { .. })), "{time}: {g:?}");
            assert!(
                g.unwrap_err()
                    .describe()
                    .starts_with("taking off to 10.0 m")
            );
        }
        assert_eq!(
            t.gate(&flight(MAV_LANDED_STATE_IN_AIR, 9.2), safe, 5.5),
            Ok(())
        );
        // Only the ACK seen (the height unknown): TAKEOFF, then IN_AIR ends it.
        let mut t = Takeoff::default();
        t.on_ack(
            &COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_NAV_TAKEOFF,
                result: MavResult::MAV_RESULT_ACCEPTED,
            },
            0.0,
        );
        let g = t.gate(&flight(MAV_LANDED_STATE_ON_GROUND, 0.0), safe, 0.1);
        assert!(
            matches!(g, Err(Hold::TakingOff { target_m: None, .. })),
            "{g:?}"
        );
        let g = t.gate(&flight(MAV_LANDED_STATE_TAKEOFF, 4.0), safe, 2.0);
        assert!(
            matches!(g, Err(Hold::TakingOff { target_m: None, .. })),
            "{g:?}"
        );
        assert_eq!(
            t.gate(&flight(MAV_LANDED_STATE_IN_AIR, 6.0), safe, 3.0),
            Ok(())
        );
        // A takeoff nobody saw (ack on another link): TAKEOFF alone holds.
        let mut t = Takeoff::default();
        let g = t.gate(&flight(MAV_LANDED_STATE_TAKEOFF, 4.0), safe, 0.0);
        assert!(
            matches!(g, Err(Hold::TakingOff { target_m: None, .. })),
            "{g:?}"
        );
        // Airborne, low: below the safe height.
        let g = t.gate(&flight(MAV_LANDED_STATE_IN_AIR, 1.0), safe, 1.0);
        assert!(matches!(g, Err(Hold::BelowSafeHeight { .. })), "{g:?}");
        // Without EXTENDED_SYS_STATE: the height decides.
        let f = Flight {
            landed: None,
            ..flight(MAV_LANDED_STATE_IN_AIR, 0.1)
        };
        assert_eq!(t.gate(&f, safe, 2.0), Err(Hold::OnGround));
        let f = Flight {
            height_m: Some(3.0),
            ..f
        };
        assert_eq!(t.gate(&f, safe, 2.0), Ok(()));
        // Disarmed.
        let f = Flight { armed: false, ..f };
        assert_eq!(t.gate(&f, safe, 3.0), Err(Hold::NotArmed));
    }

    #[test]
    fn the_own_takeoff_goes_once_when_armed_in_guided_on_the_ground_and_the_leader_is_up() {
        use MavLandedState::*;
        let mut t = Takeoff::default();
        let ground = flight(MAV_LANDED_STATE_ON_GROUND, 0.0);
        assert_eq!(t.auto(false, &ground, true, Some(10.0), 2.5, 0.0), None);
        assert_eq!(t.auto(true, &ground, false, Some(10.0), 2.5, 0.0), None);
        let loiter = Flight {
            guided: false,
            ..ground
        };
        assert_eq!(t.auto(true, &loiter, true, Some(10.0), 2.5, 0.0), None);
        assert_eq!(
            t.auto(true, &ground, true, Some(10.0), 2.5, 1.0),
            Some(10.0)
        );
        // Once per arming, and the climb it starts holds setpoints back.
        assert_eq!(t.auto(true, &ground, true, Some(10.0), 2.5, 1.1), None);
        assert!(matches!(
            t.gate(&flight(MAV_LANDED_STATE_TAKEOFF, 4.0), 2.5, 3.0),
            Err(Hold::TakingOff {
                target_m: Some(10.0),
                ..
            })
        ));
        // A leader lower than the safe height: the safe height.
        let mut t = Takeoff::default();
        assert_eq!(t.auto(true, &ground, true, Some(1.0), 2.5, 0.0), Some(2.5));
        // Disarming re-arms it.
        let _ = t.gate(
            &Flight {
                armed: false,
                ..ground
            },
            2.5,
            5.0,
        );
        assert_eq!(t.auto(true, &ground, true, None, 2.5, 6.0), Some(2.5));
    }
}
