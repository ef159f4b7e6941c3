//! Straight-line navigation between two points: a position target that slides
//! along the segment with a trapezoidal speed profile (accelerate at
//! WPNAV_ACCEL, cruise at WPNAV_SPEED / WPNAV_SPEED_UP / WPNAV_SPEED_DN,
//! decelerate to stop at the end). ArduCopter shapes the same path with an
//! S-curve (jerk-limited); a trapezoid is the simpler stand-in, documented in
//! the README. Also the landing descent shared by LAND, RTL and AUTO, and the
//! takeoff climb shared by GUIDED and AUTO.

use nalgebra::Vector3;

use crate::control::{ControlTarget, YawTarget};

/// Speed and acceleration limits of a track, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Limits {
    pub speed_xy_mps: f64,
    pub speed_up_mps: f64,
    pub speed_dn_mps: f64,
    pub accel_mss: f64,
}

/// How far the target may run ahead of the vehicle before it waits, metres.
/// ArduPilot calls this the leash; it keeps the target reachable in wind.
const LEASH_M: f64 = 5.0;

/// A position target moving from `origin` to `dest`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Track {
    origin: Vector3<f64>,
    dest: Vector3<f64>,
    /// Unit vector origin → dest (zero for a zero-length track).
    dir: Vector3<f64>,
    len_m: f64,
    /// Distance travelled by the target along the track, metres.
    s_m: f64,
    /// Target speed along the track, m/s.
    v_mps: f64,
}

impl Track {
    /// Starts at `origin` with the vehicle's velocity `vel_ned_mps` projected on
    /// the track (so a moving vehicle does not first brake to zero).
    pub(crate) fn new(origin: Vector3<f64>, dest: Vector3<f64>, vel_ned_mps: Vector3<f64>) -> Self {
        let d = dest - origin;
        let len_m = d.norm();
        let dir = if len_m > 1e-9 {
            d / len_m
        } else {
            Vector3::zeros()
        };
        Self {
            origin,
            dest,
            dir,
            len_m,
            s_m: 0.0,
            v_mps: vel_ned_mps.dot(&dir).max(0.0),
        }
    }

    pub(crate) fn dest(&self) -> Vector3<f64> {
        self.dest
    }

    /// The target has reached the end of the track.
    pub(crate) fn target_at_end(&self) -> bool {
        self.s_m >= self.len_m
    }

    /// The fastest speed along `dir` that keeps each axis within its limit.
    fn cruise_mps(&self, lim: &Limits) -> f64 {
        let xy = self.dir.xy().norm();
        let mut v = f64::INFINITY;
        if xy > 1e-9 {
            v = v.min(lim.speed_xy_mps / xy);
        }
        let z = self.dir.z;
        if z < -1e-9 {
            v = v.min(lim.speed_up_mps / -z);
        } else if z > 1e-9 {
            v = v.min(lim.speed_dn_mps / z);
        }
        if v.is_finite() { v } else { 0.0 }
    }

    /// Advances the target by `dt` seconds and returns its position and
    /// velocity feed-forward.
    pub(crate) fn step(
        &mut self,
        dt: f64,
        lim: &Limits,
        vehicle_pos_ned_m: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let remaining = (self.len_m - self.s_m).max(0.0);
        let v_stop = (2.0 * lim.accel_mss * remaining).sqrt();
        let lagging = (self.position() - vehicle_pos_ned_m).norm() > LEASH_M;
        let v_want = if lagging {
            0.0
        } else {
            self.cruise_mps(lim).min(v_stop)
        };
        let dv = lim.accel_mss * dt;
        self.v_mps = if v_want > self.v_mps {
            (self.v_mps + dv).min(v_want)
        } else {
            // Braking to the stopping profile may need more than the nominal
            // accel when the speed limit drops; follow the profile exactly.
            v_want.max(self.v_mps - dv).min(v_stop)
        };
        self.s_m = (self.s_m + self.v_mps * dt).min(self.len_m);
        if self.s_m >= self.len_m {
            self.v_mps = 0.0;
        }
        (self.position(), self.dir * self.v_mps)
    }

    fn position(&self) -> Vector3<f64> {
        self.origin + self.dir * self.s_m
    }

    pub(crate) fn target(&self, yaw: YawTarget) -> ControlTarget {
        ControlTarget::Position {
            pos_ned_m: self.position(),
            vel_ff_ned_mps: self.dir * self.v_mps,
            accel_ff_ned_mss: Vector3::zeros(),
            yaw,
            limit_total: true,
        }
    }
}

/// A vertical takeoff to a fixed altitude, as ArduCopter's `_AutoTakeoff::run`
/// (takeoff.cpp) flies it: the position controller is handed the final
/// altitude with zero velocity (`input_pos_vel_accel_D_m(pos, 0, 0)`) over the
/// point it took off from, and its own jerk-limited reference (WPNAV_SPEED_UP,
/// WPNAV_ACCEL_Z, PSC_JERK_Z) shapes the climb and the stop, so the vehicle
/// does not overshoot. (A track whose target runs ahead at WPNAV_ACCEL and stops
/// dead leaves the reference, limited to WPNAV_ACCEL_Z, too fast to stop: 1.3 m
/// over 10 m.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Takeoff {
    dest: Vector3<f64>,
}

/// Fraction of the climb speed below which a takeoff that has reached its
/// altitude is complete (ArduCopter's `vel_threshold_fraction`).
const TAKEOFF_DONE_SPEED_FRACTION: f64 = 0.1;
/// How close to the takeoff altitude the vehicle must be for the takeoff to be
/// complete, metres. ArduCopter tests its reference (within the stopping
/// distance at 10 % of the climb speed, 3 cm at the defaults); the autopilot
/// here sees the vehicle, which settles the last centimetres slowly.
const TAKEOFF_DONE_M: f64 = 0.2;

impl Takeoff {
    /// A climb from `from` to `alt_m` metres up (internal frame: z = −alt).
    pub(crate) fn new(from: &Vector3<f64>, alt_m: f64) -> Self {
        Self {
            dest: Vector3::new(from.x, from.y, -alt_m),
        }
    }

    pub(crate) fn dest(&self) -> Vector3<f64> {
        self.dest
    }

    /// At the altitude and climbing slower than 10 % of `speed_up_mps`.
    pub(crate) fn complete(
        &self,
        pos_ned_m: &Vector3<f64>,
        vel_ned_mps: &Vector3<f64>,
        speed_up_mps: f64,
    ) -> bool {
        pos_ned_m.z - self.dest.z < TAKEOFF_DONE_M
            && -vel_ned_mps.z < TAKEOFF_DONE_SPEED_FRACTION * speed_up_mps
    }

    pub(crate) fn target(&self, yaw: YawTarget) -> ControlTarget {
        ControlTarget::Position {
            pos_ned_m: self.dest,
            vel_ff_ned_mps: Vector3::zeros(),
            accel_ff_ned_mss: Vector3::zeros(),
            yaw,
            limit_total: true,
        }
    }
}

/// Descent speeds of a landing, m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LandSpeeds {
    /// Below `alt_low_m`.
    pub final_mps: f64,
    /// Above `alt_low_m`.
    pub high_mps: f64,
    /// Altitude above home where the final descent starts, metres.
    pub alt_low_m: f64,
}

/// Vertical descent over a fixed north/east point until touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lander {
    ne_m: (f64, f64),
    /// Down position of the target, metres (moves down at the descent speed).
    z_m: f64,
}

/// How far below the vehicle the descending target may get, metres: beyond
/// this the target waits, so touchdown is gentle and the target never digs
/// far into the ground.
const LAND_LEAD_M: f64 = 1.0;

impl Lander {
    pub(crate) fn new(pos_ned_m: &Vector3<f64>) -> Self {
        Self {
            ne_m: (pos_ned_m.x, pos_ned_m.y),
            z_m: pos_ned_m.z,
        }
    }

    pub(crate) fn step(
        &mut self,
        dt: f64,
        speeds: &LandSpeeds,
        vehicle_pos_ned_m: &Vector3<f64>,
        yaw: YawTarget,
    ) -> ControlTarget {
        let alt_m = -vehicle_pos_ned_m.z;
        let v = if alt_m > speeds.alt_low_m {
            speeds.high_mps
        } else {
            speeds.final_mps
        };
        self.z_m = (self.z_m + v * dt).min(vehicle_pos_ned_m.z + LAND_LEAD_M);
        ControlTarget::Position {
            pos_ned_m: Vector3::new(self.ne_m.0, self.ne_m.1, self.z_m),
            vel_ff_ned_mps: Vector3::new(0.0, 0.0, v),
            accel_ff_ned_mss: Vector3::zeros(),
            yaw,
            limit_total: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_cruises_at_the_limit_and_stops_at_the_end() {
        let lim = Limits {
            speed_xy_mps: 5.0,
            speed_up_mps: 2.5,
            speed_dn_mps: 1.5,
            accel_mss: 2.5,
        };
        let mut t = Track::new(
            Vector3::zeros(),
            Vector3::new(50.0, 0.0, 0.0),
            Vector3::zeros(),
        );
        let dt = 0.01;
        let mut vmax: f64 = 0.0;
        let mut steps = 0;
        while !t.target_at_end() && steps < 10_000 {
            // A vehicle that follows perfectly.
            let here = t.position();
            let (_, v) = t.step(dt, &lim, &here);
            vmax = vmax.max(v.norm());
            steps += 1;
        }
        assert!((vmax - 5.0).abs() < 1e-9, "cruise {vmax}");
        // 50 m at 5 m/s with 2 s ramps each end: 12 s (one step of slack).
        let time = steps as f64 * dt;
        assert!((time - 12.0).abs() < 0.05, "took {time} s");
        assert!((t.position() - t.dest()).norm() < 1e-9);
    }

    #[test]
    fn climb_is_limited_by_the_vertical_speed() {
        let lim = Limits {
            speed_xy_mps: 10.0,
            speed_up_mps: 2.5,
            speed_dn_mps: 1.5,
            accel_mss: 2.5,
        };
        let mut t = Track::new(
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, -30.0),
            Vector3::zeros(),
        );
        let mut vmax: f64 = 0.0;
        for _ in 0..1000 {
            let here = t.position();
            vmax = vmax.max(t.step(0.01, &lim, &here).1.norm());
        }
        assert!((vmax - 2.5).abs() < 1e-9, "{vmax}");
    }
}
