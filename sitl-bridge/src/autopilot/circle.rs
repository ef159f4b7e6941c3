//! CIRCLE (mode 7), after `ArduCopter/mode_circle.cpp` and
//! `libraries/AC_WPNav/AC_Circle.cpp`:
//!
//! - On entry the centre is CIRCLE_RADIUS ahead of the stopping point along the
//!   vehicle's heading (`AC_Circle::init`), at the current altitude, and the
//!   angle starts where the vehicle is seen from the centre.
//! - The angle turns at CIRCLE_RATE (positive clockwise seen from above), ramped
//!   up from zero at `max(WPNAV_ACCEL / radius, 2°/s²)`, the rate capped so the
//!   speed stays below WPNAV_SPEED and `√(½·WPNAV_ACCEL·radius)`
//!   (`calc_velocities`). The vehicle faces the centre.
//! - Radius 0 turns the vehicle on the spot at CIRCLE_RATE (a panorama).
//! - With no RC in SITL the sticks are centred: radius and rate stay as set.

use nalgebra::Vector3;

use super::modes::NavCtx;
use crate::control::{ControlTarget, YawTarget};

/// `AC_CIRCLE_ANGULAR_ACCEL_MIN`, rad/s².
const ANGULAR_ACCEL_MIN: f64 = 2.0 * std::f64::consts::PI / 180.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Circle {
    centre_ned_m: Vector3<f64>,
    radius_m: f64,
    /// Angle of the target seen from the centre, radians clockwise from north.
    angle_rad: f64,
    angular_vel_radps: f64,
    angular_vel_max_radps: f64,
    angular_accel_radps2: f64,
}

impl Circle {
    /// Starts a circle from the vehicle's stopping point and heading.
    pub(crate) fn start(ctx: &NavCtx, yaw_rad: f64, radius_m: f64, rate_degps: f64) -> Self {
        let stop = ctx.stopping_point();
        let radius_m = radius_m.max(0.0);
        let (s, c) = yaw_rad.sin_cos();
        let centre = Vector3::new(stop.x + radius_m * c, stop.y + radius_m * s, stop.z);
        let rate = rate_degps.to_radians();
        let (vel_max, accel) = if radius_m > 0.0 {
            let v_max = ctx
                .lim
                .speed_xy_mps
                .min((0.5 * ctx.lim.accel_mss * radius_m).sqrt());
            let w_max = v_max / radius_m;
            (
                rate.clamp(-w_max, w_max),
                (ctx.lim.accel_mss / radius_m).max(ANGULAR_ACCEL_MIN),
            )
        } else {
            (rate, rate.abs().max(ANGULAR_ACCEL_MIN))
        };
        let angle = if radius_m > 0.0 {
            let d = ctx.pos_ned_m - centre;
            if d.xy().norm() > 1e-6 {
                d.y.atan2(d.x)
            } else {
                yaw_rad + std::f64::consts::PI
            }
        } else {
            yaw_rad
        };
        Self {
            centre_ned_m: centre,
            radius_m,
            angle_rad: angle,
            angular_vel_radps: 0.0,
            angular_vel_max_radps: vel_max,
            angular_accel_radps2: accel,
        }
    }

    pub(crate) fn centre(&self) -> Vector3<f64> {
        self.centre_ned_m
    }

    /// Advances the angle by `dt` and returns the target.
    pub(crate) fn step(&mut self, dt: f64) -> ControlTarget {
        let dw = self.angular_accel_radps2 * dt;
        let w_max = self.angular_vel_max_radps;
        self.angular_vel_radps = if w_max >= 0.0 {
            (self.angular_vel_radps + dw).min(w_max)
        } else {
            (self.angular_vel_radps - dw).max(w_max)
        };
        let w = self.angular_vel_radps;
        self.angle_rad = (self.angle_rad + w * dt).rem_euclid(std::f64::consts::TAU);
        if self.radius_m <= 0.0 {
            return ControlTarget::Position {
                pos_ned_m: self.centre_ned_m,
                vel_ff_ned_mps: Vector3::zeros(),
                accel_ff_ned_mss: Vector3::zeros(),
                yaw: YawTarget::Angle {
                    yaw_rad: self.angle_rad,
                },
                limit_total: true,
            };
        }
        let (s, c) = self.angle_rad.sin_cos();
        let r = self.radius_m;
        let radial = Vector3::new(c, s, 0.0);
        let tangent = Vector3::new(-s, c, 0.0);
        ControlTarget::Position {
            pos_ned_m: self.centre_ned_m + radial * r,
            vel_ff_ned_mps: tangent * (w * r),
            accel_ff_ned_mss: -radial * (w * w * r),
            // Face the centre.
            yaw: YawTarget::Angle {
                yaw_rad: (self.angle_rad + std::f64::consts::PI + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI,
            },
            limit_total: false,
        }
    }
}
