//! What the autopilot's mode logic asks of the flight controller, and what the
//! controller knows of the vehicle.

use nalgebra::Vector3;

/// Heading demand that accompanies a horizontal target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawTarget {
    /// Keep the current heading.
    Hold,
    /// Absolute heading, radians clockwise from north.
    Angle { yaw_rad: f64 },
    /// Turn at a rate, rad/s (positive clockwise seen from above).
    Rate { yaw_rate_radps: f64 },
}

/// One control demand, re-issued by the mode logic every control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlTarget {
    /// Motors stopped (disarmed) or spinning at idle on the ground (armed, landed).
    Idle { armed: bool },
    /// STABILIZE-like: level attitude, hold the current climb rate demand.
    Level { climb_rate_mps: f64, yaw: YawTarget },
    /// Fly to a local NED position with velocity and acceleration feed-forward.
    Position {
        pos_ned_m: Vector3<f64>,
        vel_ff_ned_mps: Vector3<f64>,
        accel_ff_ned_mss: Vector3<f64>,
        yaw: YawTarget,
        /// AC_PosControl's `limit_output`: true limits the total velocity and
        /// acceleration of the shaped reference (waypoint navigation); false
        /// limits only the correction, the feed-forward coming on top (GUIDED's
        /// position-velocity-acceleration targets, `input_pos_vel_accel_NE_cm(...,
        /// false)`).
        limit_total: bool,
    },
    /// Fly a NED velocity with acceleration feed-forward.
    Velocity {
        vel_ned_mps: Vector3<f64>,
        accel_ff_ned_mss: Vector3<f64>,
        yaw: YawTarget,
    },
    /// Fly a NED acceleration.
    Accel {
        accel_ned_mss: Vector3<f64>,
        yaw: YawTarget,
    },
}

/// The controller's view of the vehicle (the simulation's navigation estimate).
pub use crate::sim::NavState;
