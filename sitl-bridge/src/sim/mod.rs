//! The simulated vehicles: pure maths, no clocks, no sockets, no I/O except loading
//! airframe files.
//!
//! - [`airframe`]: the physical airframe (`[vehicle]` of an airframe TOML).
//! - [`copter`]: the 6-DoF rigid body with motors, drag and ground contact.

pub mod airframe;
pub mod copter;

pub use airframe::{Airframe, AirframeError, FrameType, GRAVITY_MSS};
pub use copter::{Copter, RigidBodyState};
