//! Did the autopilot take the setpoint that was sent? ArduCopter reports what it
//! flies in POSITION_TARGET_LOCAL_NED (85; in GUIDED's PosVelAccel submode
//! position, velocity and acceleration, from the EKF origin) and
//! POSITION_TARGET_GLOBAL_INT (87; position only). The report is compared with the
//! setpoints sent in the last [`WINDOW_S`]: an acceleration reported as zero (or
//! ignored) while ours was not — what ArduCopter does with
//! SET_POSITION_TARGET_GLOBAL_INT, whose handler drops the acceleration — or a
//! position farther than [`POSITION_TOLERANCE_M`] from every one of them.

use std::collections::VecDeque;

use mavlink::dialects::ardupilotmega::{
    MavFrame, POSITION_TARGET_GLOBAL_INT_DATA, POSITION_TARGET_LOCAL_NED_DATA,
    PositionTargetTypemask as Tm,
};
use nalgebra::Vector3;
use rf_model::geo::{GeoPoint, LocalFrame};

/// Setpoints are compared with reports for this long after they were sent, s.
pub const WINDOW_S: f64 = 0.5;
/// A reported position this far from every recent setpoint is not ours, m.
pub const POSITION_TOLERANCE_M: f64 = 1.0;
/// Our acceleration counts as one from this magnitude on, m/s².
pub const ACCEL_MIN_MSS: f64 = 0.3;
/// A reported acceleration below this share of ours counts as dropped.
const ACCEL_KEPT_FRACTION: f64 = 0.2;

/// One setpoint as sent, NED from the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    pub at_s: f64,
    pub pos_ned_m: Vector3<f64>,
    pub accel_ned_mss: Vector3<f64>,
}

/// What the report showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mismatch {
    /// Our acceleration (magnitude, m/s²) came back as this.
    AccelDropped { sent_mss: f64, reported_mss: f64 },
    /// The reported position is this far from the nearest recent setpoint, m.
    PositionOff { distance_m: f64 },
}

impl Mismatch {
    pub fn describe(&self, report: &str) -> String {
        match self {
            Self::AccelDropped {
                sent_mss,
                reported_mss,
            } => format!(
                "autopilot dropped the setpoint's acceleration: sent {sent_mss:.2} m/s², {report} says {reported_mss:.2} m/s²"
            ),
            Self::PositionOff { distance_m } => format!(
                "autopilot flies another position: {report} is {distance_m:.1} m from the setpoints sent"
            ),
        }
    }
}

/// The comparison and its counters.
#[derive(Debug, Clone, Default)]
pub struct TargetCheck {
    sent: VecDeque<Sent>,
    /// Reports compared.
    pub reports: u64,
    /// Reports whose acceleration was dropped.
    pub accel_dropped: u64,
    /// Reports whose position was off.
    pub position_off: u64,
}

impl TargetCheck {
    /// A setpoint went out.
    pub fn on_sent(&mut self, s: Sent) {
        self.sent.push_back(s);
        while self
            .sent
            .front()
            .is_some_and(|f| s.at_s - f.at_s > WINDOW_S)
        {
            self.sent.pop_front();
        }
    }

    fn recent(&self, now_s: f64) -> impl Iterator<Item = &Sent> {
        self.sent.iter().filter(move |s| now_s - s.at_s <= WINDOW_S)
    }

    /// POSITION_TARGET_LOCAL_NED at `now_s`.
    pub fn on_local(&mut self, r: &POSITION_TARGET_LOCAL_NED_DATA, now_s: f64) -> Option<Mismatch> {
        if r.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
            return None;
        }
        let pos = (!r.type_mask.contains(Tm::POSITION_TARGET_TYPEMASK_X_IGNORE))
            .then(|| Vector3::new(f64::from(r.x), f64::from(r.y), f64::from(r.z)));
        // An ignored acceleration is none flown.
        let acc = if r.type_mask.contains(Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE) {
            Vector3::zeros()
        } else {
            Vector3::new(f64::from(r.afx), f64::from(r.afy), f64::from(r.afz))
        };
        self.compare(pos, Some(acc), now_s)
    }

    /// POSITION_TARGET_GLOBAL_INT at `now_s` (position only: ArduCopter sends no
    /// velocity or acceleration in it); `home_amsl_m` for a relative altitude.
    pub fn on_global(
        &mut self,
        r: &POSITION_TARGET_GLOBAL_INT_DATA,
        origin: &LocalFrame,
        home_amsl_m: Option<f64>,
        now_s: f64,
    ) -> Option<Mismatch> {
        if r.type_mask.contains(Tm::POSITION_TARGET_TYPEMASK_X_IGNORE) {
            return None;
        }
        #[allow(deprecated)]
        let alt = match r.coordinate_frame {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => f64::from(r.alt),
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => f64::from(r.alt) + home_amsl_m?,
            _ => return None,
        };
        let p = GeoPoint::new(
            f64::from(r.lat_int) * 1e-7,
            f64::from(r.lon_int) * 1e-7,
            alt,
        );
        self.compare(Some(origin.ned_of(&p)), None, now_s)
    }

    fn compare(
        &mut self,
        pos: Option<Vector3<f64>>,
        acc: Option<Vector3<f64>>,
        now_s: f64,
    ) -> Option<Mismatch> {
        let recent: Vec<Sent> = self.recent(now_s).copied().collect();
        if recent.is_empty()
            || !pos
                .iter()
                .chain(acc.iter())
                .all(|v| v.iter().all(|x| x.is_finite()))
        {
            return None;
        }
        self.reports += 1;
        if let Some(p) = pos {
            let d = recent
                .iter()
                .map(|s| (s.pos_ned_m - p).norm())
                .fold(f64::INFINITY, f64::min);
            if d > POSITION_TOLERANCE_M {
                self.position_off += 1;
                return Some(Mismatch::PositionOff { distance_m: d });
            }
        }
        if let Some(a) = acc {
            // Dropped: every recent setpoint had an acceleration, and the report
            // keeps almost none of the smallest of them.
            let smallest = recent
                .iter()
                .map(|s| s.accel_ned_mss.norm())
                .fold(f64::INFINITY, f64::min);
            if smallest >= ACCEL_MIN_MSS && a.norm() < ACCEL_KEPT_FRACTION * smallest {
                self.accel_dropped += 1;
                return Some(Mismatch::AccelDropped {
                    sent_mss: smallest,
                    reported_mss: a.norm(),
                });
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(t: f64, x: f64, ax: f64) -> Sent {
        Sent {
            at_s: t,
            pos_ned_m: Vector3::new(x, 2.0, -10.0),
            accel_ned_mss: Vector3::new(ax, 0.0, 0.0),
        }
    }

    /// ArduCopter's report in PosVelAccel (mask: yaw and yaw rate ignored).
    fn report(x: f32, afx: f32) -> POSITION_TARGET_LOCAL_NED_DATA {
        POSITION_TARGET_LOCAL_NED_DATA {
            x,
            y: 2.0,
            z: -10.0,
            afx,
            type_mask: Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        }
    }

    #[test]
    fn a_dropped_acceleration_and_a_foreign_position_are_found() {
        let mut c = TargetCheck::default();
        // Nothing sent: nothing to compare.
        assert_eq!(c.on_local(&report(0.0, 0.0), 0.0), None);
        // A braking leader: 2.5 m/s² sent at 20 Hz while moving north.
        for k in 0..10 {
            c.on_sent(sent(k as f64 * 0.05, 10.0 + 0.25 * k as f64, -2.5));
        }
        // LOCAL_NED kept it (the report lags one setpoint).
        assert_eq!(c.on_local(&report(12.0, -2.5), 0.47), None);
        // GLOBAL_INT: ArduCopter flies position and velocity, acceleration zero.
        let m = c.on_local(&report(12.0, 0.0), 0.47).expect("dropped");
        assert_eq!(
            m,
            Mismatch::AccelDropped {
                sent_mss: 2.5,
                reported_mss: 0.0
            }
        );
        assert!(
            m.describe("POSITION_TARGET_LOCAL_NED")
                .contains("sent 2.50 m/s²")
        );
        // A report that ignores the acceleration counts as dropped too.
        let mut r = report(12.0, -2.5);
        r.type_mask |= Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
        assert!(matches!(
            c.on_local(&r, 0.47),
            Some(Mismatch::AccelDropped { .. })
        ));
        // Another target (a GCS goto, an origin mismatch) 5 m away.
        let m = c.on_local(&report(17.0, -2.5), 0.47).expect("off");
        assert!(
            matches!(m, Mismatch::PositionOff { distance_m } if (distance_m - 4.75).abs() < 1e-6)
        );
        assert_eq!((c.reports, c.accel_dropped, c.position_off), (4, 2, 1));
        // A cruising setpoint without acceleration: a zero report is right.
        let mut c = TargetCheck::default();
        c.on_sent(sent(1.0, 5.0, 0.0));
        assert_eq!(c.on_local(&report(5.0, 0.0), 1.1), None);
        // Too old to compare.
        assert_eq!(c.on_local(&report(50.0, 0.0), 2.0), None);
    }

    #[test]
    fn the_global_report_is_compared_by_position() {
        let origin = LocalFrame::new(GeoPoint::new(-35.36, 149.16, 584.0));
        let mut c = TargetCheck::default();
        c.on_sent(sent(0.0, 10.0, 0.0));
        let g = origin.geo_of(&Vector3::new(10.2, 2.0, -10.0));
        let mut r = POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: (g.lat_deg * 1e7).round() as i32,
            lon_int: (g.lon_deg * 1e7).round() as i32,
            alt: g.alt_m as f32,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL,
            // ArduCopter's: velocity, acceleration, yaw and yaw rate ignored.
            type_mask: Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            ..Default::default()
        };
        assert_eq!(c.on_global(&r, &origin, None, 0.1), None);
        // Relative altitude: home 4 m below the origin, so 14 m above home.
        // As the bridge sends it (the dialect marks the _INT name superseded).
        #[allow(deprecated)]
        let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        r.coordinate_frame = rel;
        r.alt = 14.0;
        assert_eq!(c.on_global(&r, &origin, Some(580.0), 0.1), None);
        r.alt = 20.0;
        assert!(matches!(
            c.on_global(&r, &origin, Some(580.0), 0.1),
            Some(Mismatch::PositionOff { .. })
        ));
        // No home known: a relative report cannot be placed.
        assert_eq!(c.on_global(&r, &origin, None, 0.1), None);
    }
}
