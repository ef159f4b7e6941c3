//! ArduCopter's auto-yaw for position-controlled flight without a yaw demand
//! (`ArduCopter/autoyaw.cpp`, `AC_PosControl::calculate_yaw_and_rate_yaw`).
//!
//! WP_YAW_BEHAVIOR picks the default: 0 hold the heading, 1 look at the next
//! waypoint, 2 (the default) look at the next waypoint except in RTL, 3 look
//! ahead. It applies to AUTO's waypoint legs, and — because ArduCopter's
//! `ModeGuided::set_yaw_state` falls back to `auto_yaw.set_mode_to_default(false)`
//! when a setpoint carries neither yaw nor yaw rate — to GUIDED position,
//! position+velocity and velocity targets without yaw (MAV_CMD_DO_REPOSITION and
//! a GCS's "fly to here" too). Takeoff and landing hold the heading.
//!
//! "Look at the next waypoint" is the position controller's yaw: the direction
//! of its desired horizontal velocity, updated while that speed exceeds 5 % of
//! the horizontal speed limit (held below it). A leader that stops at a
//! waypoint and flies back therefore turns 180° as it sets off. "Look ahead"
//! follows the vehicle's own velocity above 1 m/s (`YAW_LOOK_AHEAD_MIN_SPEED`).

use nalgebra::Vector3;

use crate::control::{ControlTarget, YawTarget};

/// ArduCopter's WP_YAW_BEHAVIOR values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) enum WpYawBehavior {
    None,
    LookAtNextWp,
    #[default]
    LookAtNextWpExceptRtl,
    LookAhead,
}

impl WpYawBehavior {
    pub(crate) fn from_param(v: f64) -> Self {
        match v.round() as i64 {
            0 => Self::None,
            1 => Self::LookAtNextWp,
            3 => Self::LookAhead,
            _ => Self::LookAtNextWpExceptRtl,
        }
    }
}

/// The auto-yaw mode in force (`AutoYaw::default_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AutoYawMode {
    Hold,
    LookAtNextWp,
    LookAhead,
}

impl AutoYawMode {
    pub(crate) fn default_for(b: WpYawBehavior, rtl: bool) -> Self {
        match b {
            WpYawBehavior::None => Self::Hold,
            WpYawBehavior::LookAtNextWpExceptRtl if rtl => Self::Hold,
            WpYawBehavior::LookAtNextWp | WpYawBehavior::LookAtNextWpExceptRtl => {
                Self::LookAtNextWp
            }
            WpYawBehavior::LookAhead => Self::LookAhead,
        }
    }
}

/// Fraction of the horizontal speed limit above which the position
/// controller's yaw follows its desired velocity.
const LOOK_AT_WP_MIN_FRACTION: f64 = 0.05;
/// ArduCopter's YAW_LOOK_AHEAD_MIN_SPEED, m/s.
const LOOK_AHEAD_MIN_MPS: f64 = 1.0;

/// The heading auto-yaw last chose (held while the speed is below the
/// threshold).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct AutoYaw {
    last_rad: Option<f64>,
}

impl AutoYaw {
    /// Forgets the last heading (a new mode: hold until there is a direction).
    pub(crate) fn reset(&mut self) {
        self.last_rad = None;
    }

    /// Gives `target` the auto-yaw heading of `mode`; `speed_xy_mps` is the
    /// horizontal speed limit, `vehicle_vel` the vehicle's velocity.
    pub(crate) fn apply(
        &mut self,
        target: ControlTarget,
        mode: AutoYawMode,
        speed_xy_mps: f64,
        vehicle_vel: &Vector3<f64>,
    ) -> ControlTarget {
        let v = match (mode, &target) {
            (AutoYawMode::Hold, _) => return target,
            (AutoYawMode::LookAhead, _) => {
                (vehicle_vel.xy().norm() > LOOK_AHEAD_MIN_MPS).then(|| vehicle_vel.xy())
            }
            (
                AutoYawMode::LookAtNextWp,
                ControlTarget::Position {
                    vel_ff_ned_mps: v, ..
                }
                | ControlTarget::Velocity { vel_ned_mps: v, .. },
            ) => (v.xy().norm() > LOOK_AT_WP_MIN_FRACTION * speed_xy_mps).then(|| v.xy()),
            (AutoYawMode::LookAtNextWp, _) => None,
        };
        if let Some(v) = v {
            self.last_rad = Some(v.y.atan2(v.x));
        }
        let Some(yaw_rad) = self.last_rad else {
            return target;
        };
        with_yaw(target, YawTarget::Angle { yaw_rad })
    }
}

/// `target` with its heading demand replaced.
pub(crate) fn with_yaw(target: ControlTarget, yaw: YawTarget) -> ControlTarget {
    match target {
        ControlTarget::Position {
            pos_ned_m,
            vel_ff_ned_mps,
            accel_ff_ned_mss,
            limit_total,
            ..
        } => ControlTarget::Position {
            pos_ned_m,
            vel_ff_ned_mps,
            accel_ff_ned_mss,
            yaw,
            limit_total,
        },
        ControlTarget::Velocity {
            vel_ned_mps,
            accel_ff_ned_mss,
            ..
        } => ControlTarget::Velocity {
            vel_ned_mps,
            accel_ff_ned_mss,
            yaw,
        },
        ControlTarget::Accel { accel_ned_mss, .. } => ControlTarget::Accel { accel_ned_mss, yaw },
        ControlTarget::Level { climb_rate_mps, .. } => ControlTarget::Level {
            climb_rate_mps,
            yaw,
        },
        t @ ControlTarget::Idle { .. } => t,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pos(v: Vector3<f64>) -> ControlTarget {
        ControlTarget::Position {
            pos_ned_m: Vector3::zeros(),
            vel_ff_ned_mps: v,
            accel_ff_ned_mss: Vector3::zeros(),
            yaw: YawTarget::Hold,
            limit_total: true,
        }
    }

    fn yaw_of(t: ControlTarget) -> YawTarget {
        match t {
            ControlTarget::Position { yaw, .. } => yaw,
            _ => unreachable!(),
        }
    }

    #[test]
    fn looks_along_the_desired_velocity_and_holds_it_when_slow() {
        let mut a = AutoYaw::default();
        let m = AutoYawMode::LookAtNextWp;
        let z = Vector3::zeros();
        // Slower than 5 % of 10 m/s: no direction yet, the heading is held.
        assert_eq!(
            yaw_of(a.apply(pos(Vector3::new(0.4, 0.0, 0.0)), m, 10.0, &z)),
            YawTarget::Hold
        );
        // East at 2 m/s: 90°.
        let y = yaw_of(a.apply(pos(Vector3::new(0.0, 2.0, 0.0)), m, 10.0, &z));
        assert_eq!(
            y,
            YawTarget::Angle {
                yaw_rad: std::f64::consts::FRAC_PI_2
            }
        );
        // Stopping: the last direction is kept.
        assert_eq!(yaw_of(a.apply(pos(z), m, 10.0, &z)), y);
        // Hold leaves the target alone.
        assert_eq!(
            yaw_of(a.apply(
                pos(Vector3::new(5.0, 0.0, 0.0)),
                AutoYawMode::Hold,
                10.0,
                &z
            )),
            YawTarget::Hold
        );
    }

    #[test]
    fn wp_yaw_behavior_values_map_as_arducopter() {
        use WpYawBehavior as B;
        assert_eq!(
            AutoYawMode::default_for(B::from_param(0.0), false),
            AutoYawMode::Hold
        );
        assert_eq!(
            AutoYawMode::default_for(B::from_param(1.0), true),
            AutoYawMode::LookAtNextWp
        );
        assert_eq!(
            AutoYawMode::default_for(B::from_param(2.0), true),
            AutoYawMode::Hold
        );
        assert_eq!(
            AutoYawMode::default_for(B::from_param(2.0), false),
            AutoYawMode::LookAtNextWp
        );
        assert_eq!(
            AutoYawMode::default_for(B::from_param(3.0), false),
            AutoYawMode::LookAhead
        );
    }
}
