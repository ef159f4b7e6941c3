//! The motor mixer: the paper's eq. 13 done as ArduPilot's `AP_MotorsMatrix` does it.
//!
//! Inputs are normalised: roll, pitch, yaw in −1..1 (rate-controller outputs) and the
//! collective as a thrust fraction 0..1 of each motor's maximum. Each motor's thrust
//! fraction is `throttle + roll·rf + pitch·pf + yaw·yf` with the factors of
//! [`Airframe::motors`](crate::sim::airframe::Airframe::motors). When that does not
//! fit in 0..1, authority is given up in ArduPilot's order: yaw first (scaled down
//! until it fits), then the collective is moved to make room for roll and pitch,
//! and only last are roll and pitch scaled down. The thrust fractions are then turned
//! into motor outputs through the inverse thrust curve (MOT_THST_EXPO, MOT_SPIN_MIN,
//! MOT_SPIN_MAX).

use super::params::{ControlParams, P};
use crate::sim::airframe::{Airframe, output_for_thrust_fraction};

/// Which limits the last mix ran into.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MixLimits {
    /// Yaw was reduced.
    pub yaw: bool,
    /// Roll and pitch were reduced.
    pub roll_pitch: bool,
    /// The collective was moved away from the demand.
    pub throttle: bool,
}

/// Mixer for one airframe.
#[derive(Debug, Clone)]
pub struct Mixer {
    rf: [f64; 4],
    pf: [f64; 4],
    yf: [f64; 4],
}

impl Mixer {
    /// The mixer for an airframe's motor layout.
    pub fn new(af: &Airframe) -> Self {
        let m = af.motors();
        Self {
            rf: m.map(|m| m.roll_factor),
            pf: m.map(|m| m.pitch_factor),
            yf: m.map(|m| m.yaw_factor),
        }
    }

    /// Per-motor thrust fractions (0..1) and the limits that were hit.
    pub fn mix_thrust(
        &self,
        roll: f64,
        pitch: f64,
        yaw: f64,
        throttle: f64,
    ) -> ([f64; 4], MixLimits) {
        let mut lim = MixLimits::default();
        let thr_in = throttle.clamp(0.0, 1.0);
        let mut rp: [f64; 4] = std::array::from_fn(|i| roll * self.rf[i] + pitch * self.pf[i]);
        let rp_hi = rp.iter().cloned().fold(f64::MIN, f64::max);
        let rp_lo = rp.iter().cloned().fold(f64::MAX, f64::min);
        // Roll/pitch span wider than the motors' range: scale them (last resort).
        let span = rp_hi - rp_lo;
        let (mut rp_hi, mut rp_lo) = (rp_hi, rp_lo);
        if span > 1.0 {
            let k = 1.0 / span;
            rp.iter_mut().for_each(|x| *x *= k);
            rp_hi *= k;
            rp_lo *= k;
            lim.roll_pitch = true;
        }
        // Move the collective only as far as roll and pitch need.
        let (lo, hi) = (-rp_lo, 1.0 - rp_hi);
        let thr = if lo <= hi {
            thr_in.clamp(lo, hi)
        } else {
            0.5 * (lo + hi)
        };
        if (thr - thr_in).abs() > 1e-12 {
            lim.throttle = true;
        }
        // Yaw gets what headroom is left.
        let mut yaw_scale: f64 = 1.0;
        for (r, yf) in rp.iter().zip(&self.yf) {
            let y = yaw * yf;
            let base = thr + r;
            if y > 0.0 && base + y > 1.0 {
                yaw_scale = yaw_scale.min(((1.0 - base) / y).max(0.0));
            } else if y < 0.0 && base + y < 0.0 {
                yaw_scale = yaw_scale.min((base / -y).max(0.0));
            }
        }
        if yaw_scale < 1.0 {
            lim.yaw = true;
        }
        let out: [f64; 4] =
            std::array::from_fn(|i| (thr + rp[i] + yaw_scale * yaw * self.yf[i]).clamp(0.0, 1.0));
        (out, lim)
    }

    /// Motor outputs (0..1) for normalised demands, through the thrust curve of `p`.
    pub fn mix(
        &self,
        p: &ControlParams,
        roll: f64,
        pitch: f64,
        yaw: f64,
        throttle: f64,
    ) -> ([f64; 4], MixLimits) {
        let (thrust, lim) = self.mix_thrust(roll, pitch, yaw, throttle);
        let (e, lo, hi) = (
            p.f(P::MOT_THST_EXPO),
            p.f(P::MOT_SPIN_MIN),
            p.f(P::MOT_SPIN_MAX),
        );
        (
            thrust.map(|t| output_for_thrust_fraction(t, e, lo, hi)),
            lim,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn airframe(name: &str) -> Airframe {
        Airframe::from_file(format!(
            "{}/../config/airframes/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }

    #[test]
    fn plus_frame_is_the_papers_eq13() {
        // Plus: roll from motors 1 (right) and 2 (left), pitch from 3 (front) and 4 (back).
        let m = Mixer::new(&airframe("paper-table1"));
        let (t, _) = m.mix_thrust(0.2, 0.0, 0.0, 0.5);
        assert!((t[0] - 0.4).abs() < 1e-12 && (t[1] - 0.6).abs() < 1e-12);
        assert!((t[2] - 0.5).abs() < 1e-12 && (t[3] - 0.5).abs() < 1e-12);
        let (t, _) = m.mix_thrust(0.0, 0.2, 0.0, 0.5);
        assert!((t[2] - 0.6).abs() < 1e-12 && (t[3] - 0.4).abs() < 1e-12);
        // Yaw: CCW motors (1, 2) up, CW (3, 4) down.
        let (t, _) = m.mix_thrust(0.0, 0.0, 0.2, 0.5);
        assert!(t[0] > 0.5 && t[1] > 0.5 && t[2] < 0.5 && t[3] < 0.5);
    }

    #[test]
    fn yaw_gives_way_first() {
        let m = Mixer::new(&airframe("default"));
        // Near full throttle with a roll demand: yaw has little room and is cut,
        // roll is kept whole.
        let (t, lim) = m.mix_thrust(0.4, 0.0, 1.0, 0.75);
        assert!(lim.yaw && !lim.roll_pitch, "{lim:?}");
        let roll_diff = (t[1] + t[2]) - (t[0] + t[3]);
        assert!(
            (roll_diff - 0.8).abs() < 1e-9,
            "roll authority kept: {roll_diff}"
        );
        assert!(t.iter().all(|&x| (0.0..=1.0).contains(&x)));
    }

    #[test]
    fn throttle_moves_before_roll_pitch_is_cut() {
        let m = Mixer::new(&airframe("default"));
        let (t, lim) = m.mix_thrust(0.8, 0.0, 0.0, 0.9);
        assert!(lim.throttle && !lim.roll_pitch);
        assert!(((t[1] + t[2]) - (t[0] + t[3]) - 1.6).abs() < 1e-9);
        let (_, lim) = m.mix_thrust(3.0, 0.0, 0.0, 0.5);
        assert!(lim.roll_pitch);
    }
}
