//! The ArduCopter-like flight controller: position → velocity → acceleration →
//! attitude → rate → mixer (paper eq. 13). Pure maths: no clocks, no sockets.

pub mod target;

pub use target::{ControlTarget, NavState, YawTarget};
