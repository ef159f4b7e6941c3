//! The ArduCopter-like flight controller: position → velocity → acceleration →
//! attitude → rate → mixer (paper eq. 13). Pure maths: no clocks, no sockets.
//!
//! - [`target`]: what the mode logic asks for ([`ControlTarget`]) and what the
//!   controller knows of the vehicle ([`NavState`]).
//! - [`params`]: the parameter table (ArduPilot names, units, ranges, defaults).
//! - [`shaping`]: the square-root controller and the jerk-limited reference.
//! - [`mixer`]: thrust/torque allocation with ArduPilot's saturation order.
//! - [`controller`]: the cascade, [`FlightController`].

pub mod controller;
pub mod mixer;
pub mod params;
pub mod shaping;
pub mod target;

pub use controller::{ControllerOutput, FlightController};
pub use mixer::{MixLimits, Mixer};
pub use params::{ControlParams, P, ParamDef, ParamError};
pub use target::{ControlTarget, NavState, YawTarget};

#[cfg(test)]
mod step_tests;
