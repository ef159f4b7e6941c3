//! SMART_RTL (mode 21), after `ArduCopter/mode_smart_rtl.cpp` and
//! `libraries/AP_SmartRTL/AP_SmartRTL.cpp`:
//!
//! - From arming, the path is recorded while the vehicle flies in any other
//!   mode: the arming point first, then a point whenever the vehicle is
//!   SRTL_ACCURACY from the last one. Points that lie within half of
//!   SRTL_ACCURACY of the straight line between their neighbours are merged as
//!   they come (ArduPilot simplifies the same way, with Ramer–Douglas–Peucker, in
//!   the background); ArduPilot's loop pruning is not done. When SRTL_POINTS are
//!   used up, SMART_RTL is off until the next arming ("SmartRTL deactivated:
//!   buffer full").
//! - Entry is refused without a path ("Mode change to SMART_RTL failed: init
//!   failed", as ArduCopter's `ModeSmartRTL::init` refuses while
//!   `AP_SmartRTL::is_active()` is false).
//! - The vehicle flies the path backwards point by point at WPNAV_SPEED; the
//!   last point (home) is raised 2 m (`PreLandPosition`), then it lands there
//!   and disarms.

use nalgebra::Vector3;

use super::modes::NavCtx;
use super::wpnav::Lander;
use crate::control::{ControlTarget, YawTarget};

/// Raw points kept unmerged at most before one is kept regardless.
const MAX_RUN: usize = 64;
/// The last point (home) is flown to this high above it before landing, m.
const PRE_LAND_RISE_M: f64 = 2.0;

/// The recorded path.
#[derive(Debug, Clone, Default)]
pub(crate) struct SmartRtlPath {
    /// Kept points, oldest (the arming point) first, internal NED frame.
    points: Vec<Vector3<f64>>,
    /// Raw points since the last kept one, not yet merged away.
    run: Vec<Vector3<f64>>,
    active: bool,
}

/// What [`SmartRtlPath::record`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RecordEvent {
    None,
    /// The buffer is full: SMART_RTL is off until the next arming.
    Full,
}

impl SmartRtlPath {
    /// Starts a new path at the arming point (`AP_SmartRTL::set_home`).
    pub(crate) fn reset(&mut self, home_ned_m: Vector3<f64>, max_points: usize) {
        self.points.clear();
        self.run.clear();
        self.active = max_points > 0;
        if self.active {
            self.points.push(home_ned_m);
        }
    }

    pub(crate) fn is_active(&self) -> bool {
        self.active && !self.points.is_empty()
    }

    /// The path so far (kept points, then the last raw one), oldest first.
    pub(crate) fn points(&self) -> Vec<Vector3<f64>> {
        let mut p = self.points.clone();
        p.extend(self.run.last());
        p
    }

    /// Takes the vehicle's position: a new raw point when it is `accuracy_m`
    /// from the last one; raw points are merged while every one of them stays
    /// within `accuracy_m / 2` of the line from the last kept point.
    pub(crate) fn record(
        &mut self,
        pos_ned_m: &Vector3<f64>,
        accuracy_m: f64,
        max_points: usize,
    ) -> RecordEvent {
        if !self.active {
            return RecordEvent::None;
        }
        let Some(&kept) = self.points.last() else {
            return RecordEvent::None;
        };
        let last = self.run.last().copied().unwrap_or(kept);
        if (pos_ned_m - last).norm() < accuracy_m.max(0.01) {
            return RecordEvent::None;
        }
        let eps = 0.5 * accuracy_m;
        let off_line = self
            .run
            .iter()
            .any(|p| distance_to_segment(p, &kept, pos_ned_m) > eps);
        if off_line || self.run.len() >= MAX_RUN {
            // The previous raw point ends a straight piece: keep it.
            if self.points.len() + 1 >= max_points {
                self.active = false;
                return RecordEvent::Full;
            }
            self.points.push(last);
            self.run.clear();
        }
        self.run.push(*pos_ned_m);
        RecordEvent::None
    }
}

fn distance_to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 < 1e-12 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Flying to `path[next]`, then the ones before it.
    Follow {
        next: usize,
    },
    Land(Lander),
}

/// A SMART_RTL return in progress.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SmartRtl {
    /// The path to fly, oldest first; flown from the end.
    path: Vec<Vector3<f64>>,
    phase: Phase,
}

impl SmartRtl {
    /// Starts the return along `path` (oldest first).
    pub(crate) fn start(mut path: Vec<Vector3<f64>>) -> Self {
        if let Some(home) = path.first_mut() {
            home.z -= PRE_LAND_RISE_M;
        }
        Self {
            phase: Phase::Follow {
                next: path.len().saturating_sub(1),
            },
            path,
        }
    }

    pub(crate) fn is_landing(&self) -> bool {
        matches!(self.phase, Phase::Land(_))
    }

    pub(crate) fn wp_destination(&self) -> Option<Vector3<f64>> {
        match self.phase {
            Phase::Follow { next } => self.path.get(next).copied(),
            Phase::Land(_) => None,
        }
    }

    pub(crate) fn step(&mut self, ctx: &NavCtx, yaw: YawTarget) -> ControlTarget {
        // Bounded: one pass per point reached plus the landing.
        for _ in 0..4 {
            match &mut self.phase {
                Phase::Follow { next } => {
                    let Some(&dest) = self.path.get(*next) else {
                        self.phase = Phase::Land(Lander::new(&ctx.pos_ned_m));
                        continue;
                    };
                    // Each point is a destination of its own, reached within
                    // WPNAV_RADIUS (`wp_nav->reached_wp_destination()`); then
                    // the next one is set.
                    if (dest - ctx.pos_ned_m).norm() < ctx.wp_radius_m {
                        if *next == 0 {
                            self.phase = Phase::Land(Lander::new(&dest));
                        } else {
                            *next -= 1;
                        }
                        continue;
                    }
                    // The position controller's own jerk-limited path to the
                    // point (as AC_WPNav's S-curve: straight, stopping at the
                    // point unless the next one is set first).
                    return ControlTarget::Position {
                        pos_ned_m: dest,
                        vel_ff_ned_mps: Vector3::zeros(),
                        accel_ff_ned_mss: Vector3::zeros(),
                        yaw,
                        limit_total: true,
                    };
                }
                Phase::Land(l) => {
                    if ctx.landed {
                        return ControlTarget::Idle { armed: true };
                    }
                    return l.step(ctx.dt, &ctx.land, &ctx.pos_ned_m, yaw);
                }
            }
        }
        NavCtx::hold(ctx.pos_ned_m, yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_pieces_merge_and_corners_are_kept() {
        let mut p = SmartRtlPath::default();
        p.reset(Vector3::zeros(), 300);
        // 40 m north, then 30 m east, sampled every 0.1 m.
        for i in 0..=400 {
            p.record(&Vector3::new(f64::from(i) * 0.1, 0.0, -10.0), 2.0, 300);
        }
        for i in 0..=300 {
            p.record(&Vector3::new(40.0, f64::from(i) * 0.1, -10.0), 2.0, 300);
        }
        let pts = p.points();
        // Home, the corner (within the 2 m sampling), the end.
        assert!(pts.len() <= 4, "{pts:?}");
        assert!(
            pts.iter()
                .any(|q| (q - Vector3::new(40.0, 0.0, -10.0)).norm() < 2.5),
            "{pts:?}"
        );
    }

    #[test]
    fn a_full_buffer_turns_it_off() {
        let mut p = SmartRtlPath::default();
        p.reset(Vector3::zeros(), 5);
        let mut full = false;
        // A zigzag: every point is a corner.
        for i in 0..40 {
            let e = if i % 2 == 0 { 0.0 } else { 5.0 };
            full |=
                p.record(&Vector3::new(f64::from(i) * 5.0, e, -10.0), 2.0, 5) == RecordEvent::Full;
        }
        assert!(full && !p.is_active());
    }
}
