//! The own vehicle's acceleration from its autopilot's stream (ATTITUDE and
//! GLOBAL_POSITION_INT at 50 Hz), for the ATCC's FOLLOW_TARGET `acc` field.
//!
//! A multirotor accelerates horizontally by tilting its thrust: holding altitude,
//! `a_ne = −g·(z_b,n, z_b,e)/z_b,d`, `z_b` the body down axis in NED (g·tan(tilt)
//! rotated by the heading). That is current — the tilt comes before the velocity
//! changes — and as clean as the attitude (0.1° is 0.02 m/s²), but it leaves out
//! drag and wind, which a steadily flying vehicle tilts against (0.1–0.5 m/s² for
//! the default airframe in a few m/s of wind). The reported velocity knows them but
//! is quantised (1 cm/s), so differencing it at 50 Hz gives ±0.5 m/s² of noise.
//! Both are combined in a second-order observer per axis: the velocity is predicted
//! with the tilt acceleration plus a bias `b` (drag, wind, thrust error) and the
//! innovation of the reported velocity corrects both; the acceleration is the tilt
//! acceleration plus `b`. Vertically the tilt says nothing (the thrust magnitude is
//! not reported), so `b` alone is the low-passed vertical acceleration there.

use nalgebra::{Rotation3, Vector3};

/// Standard gravity, m/s².
const G_MSS: f64 = 9.806_65;
/// Natural frequency of the bias observer, rad/s: the drag changes with airspeed
/// over a stop (about a second), the velocity noise wants it slow.
const OMEGA_RADPS: f64 = 2.0;
/// Damping of the observer.
const ZETA: f64 = 0.7;
/// A gap longer than this restarts the observer (a link outage), s.
const MAX_GAP_S: f64 = 0.5;
/// Time after a (re)start before the estimate is given out (the bias settles), s.
const SETTLE_S: f64 = 1.0;
/// Steeper than this the tilt is not a hover-balanced thrust (z_b,d below cos 60°):
/// its horizontal part is left out and the observer carries on from the velocity.
const MIN_COS_TILT: f64 = 0.5;

/// The acceleration observer of one vehicle (see the module's comment).
#[derive(Debug, Clone, Default)]
pub struct AccelEstimator {
    state: Option<State>,
}

#[derive(Debug, Clone, Copy)]
struct State {
    time_s: f64,
    vel_ned_mps: Vector3<f64>,
    bias_ned_mss: Vector3<f64>,
    tilt_ned_mss: Vector3<f64>,
    since_s: f64,
}

/// The horizontal acceleration a hover-balanced thrust gives at this attitude
/// (ZYX Euler, radians), NED m/s²; zero vertically.
pub fn tilt_accel_ned_mss(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Vector3<f64> {
    let z_b = Rotation3::from_euler_angles(roll_rad, pitch_rad, yaw_rad) * Vector3::z();
    if z_b.z < MIN_COS_TILT {
        return Vector3::zeros();
    }
    Vector3::new(-G_MSS * z_b.x / z_b.z, -G_MSS * z_b.y / z_b.z, 0.0)
}

impl AccelEstimator {
    pub fn new() -> Self {
        Self::default()
    }

    /// One sample: the reported velocity (NED, m/s) at `time_s` (the autopilot's
    /// clock, s) and the attitude then (ZYX Euler, radians). Non-finite samples are
    /// ignored; a clock going back or a gap restarts the observer.
    pub fn update(
        &mut self,
        time_s: f64,
        vel_ned_mps: Vector3<f64>,
        roll_rad: f64,
        pitch_rad: f64,
        yaw_rad: f64,
    ) {
        let finite = [time_s, roll_rad, pitch_rad, yaw_rad]
            .iter()
            .chain(vel_ned_mps.iter())
            .all(|v| v.is_finite());
        if !finite {
            return;
        }
        let tilt = tilt_accel_ned_mss(roll_rad, pitch_rad, yaw_rad);
        let fresh = State {
            time_s,
            vel_ned_mps,
            bias_ned_mss: Vector3::zeros(),
            tilt_ned_mss: tilt,
            since_s: 0.0,
        };
        let s = match self.state {
            Some(s) if time_s > s.time_s && time_s - s.time_s <= MAX_GAP_S => {
                let dt = time_s - s.time_s;
                let (k_v, k_b) = (2.0 * ZETA * OMEGA_RADPS, OMEGA_RADPS * OMEGA_RADPS);
                // Predict with the acceleration held over the step, then correct.
                let predicted = s.vel_ned_mps + (s.tilt_ned_mss + s.bias_ned_mss) * dt;
                let e = vel_ned_mps - predicted;
                State {
                    time_s,
                    vel_ned_mps: predicted + k_v * dt * e,
                    bias_ned_mss: s.bias_ned_mss + k_b * dt * e,
                    tilt_ned_mss: tilt,
                    since_s: s.since_s + dt,
                }
            }
            // The same sample again (a repeated message) changes nothing.
            Some(s) if time_s == s.time_s => s,
            _ => fresh,
        };
        self.state = Some(s);
    }

    /// The acceleration now, NED m/s²; `None` before the observer has settled.
    pub fn accel_ned_mss(&self) -> Option<Vector3<f64>> {
        self.state
            .filter(|s| s.since_s >= SETTLE_S)
            .map(|s| s.tilt_ned_mss + s.bias_ned_mss)
    }

    /// Forget everything (the autopilot link dropped).
    pub fn reset(&mut self) {
        self.state = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_gives_g_tan_tilt_along_the_heading() {
        // Nose down 10° heading east: forward (east) at g·tan 10°.
        let a = tilt_accel_ned_mss(0.0, -10f64.to_radians(), 90f64.to_radians());
        let want = G_MSS * 10f64.to_radians().tan();
        assert!((a - Vector3::new(0.0, want, 0.0)).norm() < 1e-9, "{a}");
        // Rolled right 5° heading north: to the right (east).
        let a = tilt_accel_ned_mss(5f64.to_radians(), 0.0, 0.0);
        assert!((a.y - G_MSS * 5f64.to_radians().tan()).abs() < 1e-9, "{a}");
        assert!(a.x.abs() < 1e-12);
        // Level: nothing.
        assert_eq!(tilt_accel_ned_mss(0.0, 0.0, 1.0), Vector3::zeros());
    }
}
