//! ArduPilot's square-root controller and the kinematic shaping of position targets
//! (AP_Math `sqrt_controller`, AC_PosControl's jerk-limited target).

use nalgebra::Vector2;

/// ArduPilot's `sqrt_controller`: proportional (`p·error`) near zero and
/// `√(2·a·|error|)` far away, so the correction it asks for can be stopped with
/// acceleration `accel_max`. `accel_max ≤ 0` gives a plain P controller. The result
/// never overshoots the error within one step `dt_s`.
pub fn sqrt_controller(error: f64, p: f64, accel_max: f64, dt_s: f64) -> f64 {
    let rate = if accel_max <= 0.0 {
        error * p
    } else if p <= 0.0 {
        (2.0 * accel_max * error.abs()).sqrt().copysign(error)
    } else {
        let linear_dist = accel_max / (p * p);
        if error > linear_dist {
            (2.0 * accel_max * (error - linear_dist / 2.0)).sqrt()
        } else if error < -linear_dist {
            -(2.0 * accel_max * (-error - linear_dist / 2.0)).sqrt()
        } else {
            error * p
        }
    };
    if dt_s > 0.0 {
        let lim = error.abs() / dt_s;
        rate.clamp(-lim, lim)
    } else {
        rate
    }
}

/// The vector form: the same law on the error's length, along the error.
pub fn sqrt_controller_2d(error: Vector2<f64>, p: f64, accel_max: f64, dt_s: f64) -> Vector2<f64> {
    let len = error.norm();
    if len < 1e-12 {
        return Vector2::zeros();
    }
    error * (sqrt_controller(len, p, accel_max, dt_s) / len)
}

/// Inverse of [`sqrt_controller`]: the error at which it asks for `rate`
/// (used as the leash: how far the vehicle may lag its target).
pub fn sqrt_controller_inverse(rate: f64, p: f64, accel_max: f64) -> f64 {
    let rate = rate.abs();
    if accel_max <= 0.0 {
        return if p > 0.0 { rate / p } else { f64::INFINITY };
    }
    if p <= 0.0 {
        return rate * rate / (2.0 * accel_max);
    }
    let linear_rate = accel_max / p;
    if rate <= linear_rate {
        rate / p
    } else {
        rate * rate / (2.0 * accel_max) + accel_max / (2.0 * p * p)
    }
}

/// Limit a 2-D vector's length.
pub fn limit_2d(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max && n > 0.0 { v * (max / n) } else { v }
}

/// Limits for one kinematic reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeLimits {
    /// Position gain of the shaping (how the reference closes on its destination), 1/s.
    pub pos_p: f64,
    /// Acceleration limit, m/s².
    pub accel_max: f64,
    /// Jerk limit, m/s³.
    pub jerk_max: f64,
}

/// Fraction of the acceleration limit that the approach plans to brake with; the
/// rest absorbs the jerk-limited ramp-up of the deceleration.
pub const BRAKE_ACCEL_FRACTION: f64 = 0.7;

/// Speed toward a destination `error` away for a reference moving at `vel` (along
/// the error): the square-root controller on the error less the distance the
/// jerk-limited stage will still cover while it builds up the deceleration
/// (`vel·a/(2·j)`). Without that lead the reference overshoots by metres at
/// ArduCopter's default limits; with it by less than 2 cm (unit test).
pub fn approach_speed(error: f64, vel: f64, lim: &ShapeLimits) -> f64 {
    let lead = 0.5 * vel * lim.accel_max / lim.jerk_max;
    sqrt_controller(
        error - lead,
        lim.pos_p,
        BRAKE_ACCEL_FRACTION * lim.accel_max,
        0.0,
    )
}

/// The 2-D form of [`approach_speed`].
pub fn approach_speed_2d(
    error: Vector2<f64>,
    vel: Vector2<f64>,
    lim: &ShapeLimits,
) -> Vector2<f64> {
    let lead = vel * (0.5 * lim.accel_max / lim.jerk_max);
    sqrt_controller_2d(
        error - lead,
        lim.pos_p,
        BRAKE_ACCEL_FRACTION * lim.accel_max,
        0.0,
    )
}

/// Velocity demand toward a destination, then a jerk-limited acceleration that
/// reaches it: one axis of AC_PosControl's `shape_pos_vel_accel`. Returns the new
/// reference acceleration; the caller integrates velocity and position.
/// `limit_total` (AC_PosControl's `limit_output`): the correction plus the
/// feed-forward is bounded by `accel_max`; otherwise the correction alone is, and
/// the feed-forward comes on top.
pub fn shape_accel(
    vel_cmd: f64,
    ref_vel: f64,
    ref_accel: f64,
    accel_ff: f64,
    lim: &ShapeLimits,
    dt_s: f64,
    limit_total: bool,
) -> f64 {
    let kv = lim.jerk_max / lim.accel_max;
    let corr = sqrt_controller(vel_cmd - ref_vel, kv, lim.jerk_max, dt_s);
    let a_cmd = if limit_total {
        (corr + accel_ff).clamp(-lim.accel_max, lim.accel_max)
    } else {
        corr.clamp(-lim.accel_max, lim.accel_max) + accel_ff
    };
    let da = (a_cmd - ref_accel).clamp(-lim.jerk_max * dt_s, lim.jerk_max * dt_s);
    ref_accel + da
}

/// The 2-D form of [`shape_accel`].
pub fn shape_accel_2d(
    vel_cmd: Vector2<f64>,
    ref_vel: Vector2<f64>,
    ref_accel: Vector2<f64>,
    accel_ff: Vector2<f64>,
    lim: &ShapeLimits,
    dt_s: f64,
    limit_total: bool,
) -> Vector2<f64> {
    let kv = lim.jerk_max / lim.accel_max;
    let corr = sqrt_controller_2d(vel_cmd - ref_vel, kv, lim.jerk_max, dt_s);
    let a_cmd = if limit_total {
        limit_2d(corr + accel_ff, lim.accel_max)
    } else {
        limit_2d(corr, lim.accel_max) + accel_ff
    };
    ref_accel + limit_2d(a_cmd - ref_accel, lim.jerk_max * dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqrt_controller_is_linear_near_zero_and_sqrt_far() {
        assert!((sqrt_controller(0.5, 1.0, 2.5, 0.0) - 0.5).abs() < 1e-12);
        // Far: √(2·2.5·(10 − 1.25)) = √43.75.
        assert!((sqrt_controller(10.0, 1.0, 2.5, 0.0) - 43.75f64.sqrt()).abs() < 1e-12);
        assert!((sqrt_controller(-10.0, 1.0, 2.5, 0.0) + 43.75f64.sqrt()).abs() < 1e-12);
        // Never asks for more than the error in one step.
        assert!((sqrt_controller(0.001, 1000.0, 0.0, 0.0025) - 0.4).abs() < 1e-12);
    }

    #[test]
    fn inverse_round_trips() {
        for &e in &[0.1, 1.0, 2.5, 7.0, 30.0] {
            let r = sqrt_controller(e, 1.0, 2.5, 0.0);
            assert!(
                (sqrt_controller_inverse(r, 1.0, 2.5) - e).abs() < 1e-9,
                "{e}"
            );
        }
    }

    #[test]
    fn shaped_reference_respects_limits_and_arrives() {
        let lim = ShapeLimits {
            pos_p: 1.0,
            accel_max: 2.5,
            jerk_max: 5.0,
        };
        let dt = 0.0025;
        let (mut p, mut v, mut a) = (0.0f64, 0.0f64, 0.0f64);
        let (mut vmax, mut amax, mut overshoot) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..(30.0 / dt) as usize {
            let vc = approach_speed(20.0 - p, v, &lim).clamp(-10.0, 10.0);
            let na = shape_accel(vc, v, a, 0.0, &lim, dt, true);
            assert!((na - a).abs() <= lim.jerk_max * dt + 1e-12);
            a = na;
            v += a * dt;
            p += v * dt;
            vmax = vmax.max(v.abs());
            amax = amax.max(a.abs());
            overshoot = overshoot.max(p - 20.0);
        }
        assert!((p - 20.0).abs() < 0.01, "{p}");
        assert!(vmax <= 10.0 + 1e-9 && amax <= 2.5 + 1e-9);
        // The jerk-limited reference may run slightly past; 2 cm at most.
        assert!(overshoot < 0.02, "{overshoot}");
    }

    /// Lag of a reference chasing a path that accelerates at 2.4 m/s² (limit
    /// 2.5) to 6 m/s, started at rest 0.4 s after the path: (lag at 2 s, worst lag
    /// after 4 s).
    fn late_reference_lag(limit_total: bool) -> (f64, f64) {
        let lim = ShapeLimits {
            pos_p: 1.0,
            accel_max: 2.5,
            jerk_max: 5.0,
        };
        let dt = 0.0025;
        let path = |t: f64| -> (f64, f64, f64) {
            // Accelerate at 2.4 m/s² for 2.5 s (to 6 m/s), then cruise.
            let t = t.max(0.0);
            if t < 2.5 {
                (1.2 * t * t, 2.4 * t, 2.4)
            } else {
                (7.5 + 6.0 * (t - 2.5), 6.0, 0.0)
            }
        };
        let (mut p, mut v, mut a) = (0.0f64, 0.0f64, 0.0f64);
        let (mut at3, mut worst) = (0.0, 0.0f64);
        for k in 0..(8.0 / dt) as usize {
            let t = k as f64 * dt;
            let (pc, vc, ac) = path(t + 0.4);
            let vcmd = vc + approach_speed(pc - p, v - vc, &lim);
            a = shape_accel(vcmd, v, a, ac, &lim, dt, limit_total);
            v += a * dt;
            p += v * dt;
            let (pc, _, _) = path(t + dt + 0.4);
            if (t - 2.0).abs() < dt / 2.0 {
                at3 = pc - p;
            }
            if t > 4.0 {
                worst = worst.max((pc - p).abs());
            }
        }
        (at3, worst)
    }

    #[test]
    fn guided_reference_catches_a_path_at_the_acceleration_limit() {
        // ArduCopter's GUIDED shapes with limit_output = false: the correction has
        // its own acceleration budget on top of the path's, so a late start is
        // made up while the path still accelerates.
        let (free_at2, free_worst) = late_reference_lag(false);
        let (total_at2, total_worst) = late_reference_lag(true);
        // Measured: 1.24 m at 2 s and 0.29 m at worst after 4 s, against 3.05 m
        // and 1.69 m with the total bounded (waypoint navigation's shaping),
        // which has only 0.1 m/s² to catch up with.
        assert!(free_worst < 0.4, "{free_worst}");
        assert!(free_at2 < 0.5 * total_at2, "{free_at2} {total_at2}");
        assert!(total_worst > 1.0, "{total_worst}");
    }
}
