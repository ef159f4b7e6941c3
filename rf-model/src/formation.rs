//! The formation frame: where a follower's slot is.
//!
//! A slot is an offset (forward, right, down) from the leader in a frame that turns
//! with the leader's heading. The leader's heading can jump: ArduCopter's default
//! WP_YAW_BEHAVIOR turns a leader 180° at ~200°/s at the end of a leg, which
//! swings a slot 2.8 m out at 9 m/s — faster than any follower flies and straight
//! across the leader. So the formation frame's heading is the leader's heading
//! passed through a second-order limiter: the slot moves round the leader with an
//! acceleration (tangential and centripetal) of at most `slot_accel_mss`, the way
//! the leader turned, and settles on the leader's heading when it stops turning.
//!
//! The companion flies this slot and the bridge's report judges against it, both
//! with [`SlotHeading`], so the figure a user reads is the error from the slot the
//! follower was asked to hold. `slot_accel_mss = 0` turns the limiter off (the
//! slot turns with the leader's heading at once, ArduPilot's FOLL_OFS_TYPE 1).

/// Highest slot rate and angular acceleration whatever the offset (a slot
/// close to the leader's vertical axis would otherwise have no bound).
pub const MAX_SLOT_RATE_DPS: f64 = 90.0;
/// See [`MAX_SLOT_RATE_DPS`], deg/s².
pub const MAX_SLOT_ANG_ACCEL_DPS2: f64 = 90.0;
/// Gain of the limiter's square-root law near the target, 1/s.
const GAIN_PER_S: f64 = 3.0;

/// The formation heading's limiter for one slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotHeading {
    max_rate_dps: f64,
    max_accel_dps2: f64,
    /// (heading, deg, unwrapped; rate, deg/s).
    state: Option<(f64, f64)>,
}

impl SlotHeading {
    /// The limiter for a slot `offset_frd_m` from its leader whose motion round
    /// the leader is limited to `slot_accel_mss` (≤ 0 or not finite: no limit).
    pub fn new(offset_frd_m: [f64; 3], slot_accel_mss: f64) -> Self {
        let r = offset_frd_m[0].hypot(offset_frd_m[1]);
        let limited = slot_accel_mss > 0.0 && slot_accel_mss.is_finite();
        let (max_rate_dps, max_accel_dps2) = match (limited, r > 1e-6) {
            (false, _) => (f64::INFINITY, f64::INFINITY),
            (true, false) => (MAX_SLOT_RATE_DPS, MAX_SLOT_ANG_ACCEL_DPS2),
            (true, true) => (
                (slot_accel_mss / r)
                    .sqrt()
                    .to_degrees()
                    .min(MAX_SLOT_RATE_DPS),
                (slot_accel_mss / r)
                    .to_degrees()
                    .min(MAX_SLOT_ANG_ACCEL_DPS2),
            ),
        };
        SlotHeading {
            max_rate_dps,
            max_accel_dps2,
            state: None,
        }
    }

    /// New limits for a changed offset or acceleration, keeping where the slot is.
    pub fn retune(&mut self, offset_frd_m: [f64; 3], slot_accel_mss: f64) {
        let state = self.state;
        *self = SlotHeading::new(offset_frd_m, slot_accel_mss);
        self.state = state;
    }

    /// Whether the slot turns at a bounded rate.
    pub fn is_limited(&self) -> bool {
        self.max_rate_dps.is_finite()
    }

    /// The slot's highest rate round the leader, deg/s.
    pub fn max_rate_dps(&self) -> f64 {
        self.max_rate_dps
    }

    /// Forget the state (a new leader, or following again after a gap): the next
    /// step starts on the leader's heading.
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// The formation heading (deg, unwrapped like the input) and its rate (deg/s)
    /// after `dt_s`, for a leader at unwrapped heading `leader_deg` turning at
    /// `leader_rate_dps`. A non-finite heading leaves the state as it was; a
    /// non-finite rate counts as 0 (no feed-forward).
    pub fn step(&mut self, leader_deg: f64, leader_rate_dps: f64, dt_s: f64) -> (f64, f64) {
        let leader_rate = if leader_rate_dps.is_finite() {
            leader_rate_dps
        } else {
            0.0
        };
        if !leader_deg.is_finite() {
            return self.state.unwrap_or((0.0, 0.0));
        }
        let start = (
            leader_deg,
            leader_rate.clamp(-self.max_rate_dps, self.max_rate_dps),
        );
        let (yaw, rate) = match self.state {
            Some((yaw, rate)) if self.is_limited() && dt_s > 0.0 && dt_s.is_finite() => {
                let err = leader_deg - yaw;
                let a = self.max_accel_dps2;
                let wanted = (leader_rate + sqrt_law(err, GAIN_PER_S, a))
                    .clamp(-self.max_rate_dps, self.max_rate_dps);
                let rate = rate + (wanted - rate).clamp(-a * dt_s, a * dt_s);
                let next = yaw + rate * dt_s;
                // Stepping past the leader's heading lands on it.
                if (leader_deg - next) * err < 0.0 {
                    start
                } else {
                    (next, rate)
                }
            }
            Some(s) if self.is_limited() => s,
            _ => start,
        };
        self.state = Some((yaw, rate));
        (yaw, rate)
    }
}

/// ArduPilot's square-root controller without the time step: `p·e` near zero,
/// `√(2·a·(|e| − a/(2p²)))` beyond `a/p²`, a rate that can be stopped with `a`.
fn sqrt_law(err: f64, p: f64, a: f64) -> f64 {
    if !a.is_finite() {
        return err * p;
    }
    let linear = a / (p * p);
    if err.abs() <= linear {
        err * p
    } else {
        (2.0 * a * (err.abs() - linear / 2.0)).sqrt().copysign(err)
    }
}

/// The unwrapped heading sequence of `headings_deg` (each step taken the short way).
pub fn unwrap_deg(prev_unwrapped: f64, heading_deg: f64) -> f64 {
    prev_unwrapped + crate::geometry::wrap_deg_180(heading_deg - prev_unwrapped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A leader that yaws 180° at 200°/s at t = 1 s, then holds; the slot
    /// (−2, 2) m limited to 1 m/s².
    fn turn() -> (SlotHeading, Vec<(f64, f64, f64)>) {
        let mut f = SlotHeading::new([-2.0, 2.0, 0.0], 1.0);
        let dt = 0.02;
        let mut out = Vec::new();
        for k in 0..(15.0 / dt) as usize {
            let t = k as f64 * dt;
            let (leader, rate) = match t {
                t if t < 1.0 => (0.0, 0.0),
                t if t < 1.9 => (200.0 * (t - 1.0), 200.0),
                _ => (180.0, 0.0),
            };
            let (y, w) = f.step(leader, rate, dt);
            out.push((t, y, w));
        }
        (f, out)
    }

    #[test]
    fn the_slot_turns_within_its_acceleration_and_settles_on_the_leader() {
        let (f, out) = turn();
        let r = 8f64.sqrt();
        // ω_max = √(a/r) = 34.1°/s, α = a/r = 20.3°/s².
        assert!((f.max_rate_dps() - (1.0 / r).sqrt().to_degrees()).abs() < 1e-9);
        let mut prev: Option<(f64, f64)> = None;
        for &(_, y, w) in &out {
            assert!(w.abs() <= f.max_rate_dps() + 1e-9, "{w}");
            if let Some((_, w0)) = prev {
                let alpha = (w - w0) / 0.02;
                assert!(alpha.abs() <= (1.0 / r).to_degrees() + 1e-6, "{alpha}");
            }
            // The slot's acceleration round the leader: centripetal ω²r.
            assert!(w.to_radians().powi(2) * r <= 1.0 + 1e-9);
            assert!(y <= 180.0 + 1e-9, "never past the leader: {y}");
            prev = Some((y, w));
        }
        // 180° at ≤ 34°/s with the ramps takes about 7 s; settled by 10 s.
        let at = |t: f64| out.iter().find(|o| o.0 >= t).unwrap().1;
        assert!(at(4.0) < 150.0, "{}", at(4.0));
        assert!((at(10.0) - 180.0).abs() < 0.5, "{}", at(10.0));
        assert!((out.last().unwrap().1 - 180.0).abs() < 1e-6);
    }

    #[test]
    fn a_steady_turn_is_tracked_without_lag_and_no_limit_follows_at_once() {
        let mut f = SlotHeading::new([-2.0, 2.0, 0.0], 1.0);
        let mut y = 0.0;
        for k in 0..500 {
            let leader = 10.0 * k as f64 * 0.02;
            y = f.step(leader, 10.0, 0.02).0;
        }
        assert!((y - 10.0 * 499.0 * 0.02).abs() < 0.05, "{y}");
        let mut g = SlotHeading::new([-2.0, 2.0, 0.0], 0.0);
        assert!(!g.is_limited());
        g.step(0.0, 0.0, 0.02);
        assert_eq!(g.step(170.0, 0.0, 0.02).0, 170.0);
    }

    #[test]
    fn non_finite_input_keeps_the_state() {
        let mut f = SlotHeading::new([-2.0, 0.0, 0.0], 1.0);
        f.step(10.0, 0.0, 0.02);
        assert_eq!(f.step(f64::NAN, 0.0, 0.02).0, 10.0);
        assert_eq!(f.step(10.0, f64::NAN, 0.02).0, 10.0);
        assert!(f.step(20.0, 0.0, f64::NAN).0 == 10.0);
    }

    #[test]
    fn unwrap_takes_the_short_way() {
        assert!((unwrap_deg(350.0, 10.0) - 370.0).abs() < 1e-9);
        assert!((unwrap_deg(-170.0, 170.0) + 190.0).abs() < 1e-9);
    }
}
