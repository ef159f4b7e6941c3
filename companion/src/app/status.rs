//! The once-a-second status line and the drop counters it reports.

use std::fmt::Write;

/// Inputs that were dropped (never a panic): shown every 10 s when non-zero.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Drops {
    /// RF frames the decoder refused (bad CRC, truncated, NaN samples, …).
    pub rf_refused: u64,
    /// Array frames whose time was refused (off the local clock; see clock.rs).
    pub rf_time_refused: u64,
    /// Array frames direction finding refused (singular covariance, …).
    pub df_refused: u64,
    /// MAVLink frames the links dropped (bad CRC, unknown id, truncated) on the
    /// autopilot link.
    pub autopilot_bad: u64,
    /// … on the radio link.
    pub radio_bad: u64,
    /// Radio frames refused by the signing policy.
    pub radio_refused: u64,
    /// ATCCs that did not decode (bad tier/group, NaN).
    pub atcc_bad: u64,
    /// Leader-relative positions (LOCAL_POSITION_NED_COV) that did not decode.
    pub relative_bad: u64,
    /// Setpoints not sent because a value was not finite.
    pub setpoint_nonfinite: u64,
    /// Setpoints raised to FOLL_TKOFF_ALT above home.
    pub setpoint_floored: u64,
    /// Autopilot reports (POSITION_TARGET_*) whose acceleration was dropped.
    pub target_accel_dropped: u64,
    /// … whose position was not the setpoint's.
    pub target_position_off: u64,
    /// Radio ATCCs of another vehicle under this vehicle's system id.
    pub sysid_clash: u64,
    /// Radio ATCCs claiming the leader's code from another system id.
    pub leader_spoof: u64,
    /// Lockstep frames processed after the 1 s wait for link counts.
    pub sync_timeouts: u64,
    /// Free-running array frames skipped unprocessed because a newer one was
    /// already waiting (direction finding slower than the frame rate).
    pub rf_stale_skipped: u64,
}

impl Drops {
    pub fn any(&self) -> bool {
        *self != Drops::default()
    }

    /// "drops: rf 2, df 1, …" (non-zero counters only).
    pub fn line(&self) -> String {
        let items = [
            ("rf frames refused", self.rf_refused),
            ("rf frame times refused", self.rf_time_refused),
            ("df refused", self.df_refused),
            ("autopilot bad frames", self.autopilot_bad),
            ("radio bad frames", self.radio_bad),
            ("radio refused (signing)", self.radio_refused),
            ("bad ATCC", self.atcc_bad),
            ("bad leader-relative positions", self.relative_bad),
            ("non-finite setpoints", self.setpoint_nonfinite),
            ("setpoints raised to FOLL_TKOFF_ALT", self.setpoint_floored),
            (
                "setpoint acceleration dropped by the autopilot",
                self.target_accel_dropped,
            ),
            (
                "setpoint position not taken by the autopilot",
                self.target_position_off,
            ),
            ("ATCCs under our system id", self.sysid_clash),
            ("leader ATCCs from another system id", self.leader_spoof),
            ("lockstep sync timeouts", self.sync_timeouts),
            (
                "rf frames skipped (a newer one waiting)",
                self.rf_stale_skipped,
            ),
        ];
        let mut s = String::from("drops:");
        let mut first = true;
        for (name, n) in items {
            if n > 0 {
                let _ = write!(s, "{} {name} {n}", if first { "" } else { "," });
                first = false;
            }
        }
        s
    }
}

/// What the status line shows.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusInputs {
    /// The leader's code, None when following nobody.
    pub leader: Option<String>,
    /// Leader seen on the array in the last second: (az body deg, el body deg, SINR dB).
    pub seen: Option<(f64, f64, f64)>,
    /// Leader's ATCC heard in the last FOLL_TIMEOUT.
    pub heard: bool,
    /// Estimated offset error, m.
    pub offset_err_m: Option<f64>,
    /// Setpoints sent per second over the last second.
    pub setpoint_hz: f64,
    /// Follow state name.
    pub state: &'static str,
    /// What keeps setpoints from going out, if anything ("not armed", "waiting for
    /// the EKF origin (GPS_GLOBAL_ORIGIN …)", "taking off to 10.0 m, at 3.2 m", …).
    pub blocked: Option<String>,
    /// The links that are not up, with their addresses, and "waiting for autopilot
    /// heartbeat on …" — if any.
    pub autopilot: Option<String>,
}

/// `leader 2.1 seen az 135.0° el 0.2° SINR 31 dB | offset err 0.12 m | setpoints 20.0 Hz | follow`
pub fn status_line(s: &StatusInputs) -> String {
    let mut out = String::new();
    match &s.leader {
        None => out.push_str("no leader (tier 1 or following nobody)"),
        Some(l) => {
            let _ = write!(out, "leader {l} ");
            match s.seen {
                Some((az, el, sinr)) => {
                    let _ = write!(out, "seen az {az:.1}° el {el:.1}° SINR {sinr:.0} dB");
                }
                None => out.push_str("not seen"),
            }
            if !s.heard {
                out.push_str(", not heard");
            }
        }
    }
    match s.offset_err_m {
        Some(e) if e.is_finite() => {
            let _ = write!(out, " | offset err {e:.2} m");
        }
        _ => out.push_str(" | offset err -"),
    }
    let _ = write!(out, " | setpoints {:.1} Hz | {}", s.setpoint_hz, s.state);
    if let Some(b) = &s.blocked {
        let _ = write!(out, " ({b})");
    }
    if let Some(a) = &s.autopilot {
        let _ = write!(out, " | {a}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_line_reads_as_documented() {
        let s = StatusInputs {
            leader: Some("2.1".into()),
            seen: Some((135.0, 0.2, 31.2)),
            heard: true,
            offset_err_m: Some(0.1234),
            setpoint_hz: 20.0,
            state: "follow",
            blocked: None,
            autopilot: None,
        };
        assert_eq!(
            status_line(&s),
            "leader 2.1 seen az 135.0° el 0.2° SINR 31 dB | offset err 0.12 m | setpoints 20.0 Hz | follow"
        );
        let lost = StatusInputs {
            seen: None,
            heard: false,
            offset_err_m: None,
            setpoint_hz: 0.0,
            state: "hold",
            blocked: Some("not in GUIDED".into()),
            ..s.clone()
        };
        assert_eq!(
            status_line(&lost),
            "leader 2.1 not seen, not heard | offset err - | setpoints 0.0 Hz | hold (not in GUIDED)"
        );
    }

    #[test]
    fn drops_list_only_what_happened() {
        let d = Drops {
            rf_refused: 2,
            radio_refused: 1,
            ..Drops::default()
        };
        assert!(d.any());
        assert_eq!(
            d.line(),
            "drops: rf frames refused 2, radio refused (signing) 1"
        );
        assert!(!Drops::default().any());
    }
}
