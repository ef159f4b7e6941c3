//! The simulated vehicles: pure maths, no clocks, no sockets, no I/O except loading
//! airframe files.
//!
//! - [`airframe`]: the physical airframe (`[vehicle]` of an airframe TOML).
//! - [`copter`]: the 6-DoF rigid body with motors, drag and ground contact.
//! - [`wind`]: steady wind, gusts, Dryden turbulence.
//! - [`gps`]: receivers with lag, bias, common-mode error, RTK preset.
//! - [`nav`]: the navigation estimate the controller flies on.
//! - [`battery`]: a simple battery model.
//! - [`vehicle`]: the bundle the world loop steps ([`SimVehicle`], [`SimEnvironment`]).

pub mod airframe;
pub mod battery;
pub mod copter;
pub mod gps;
pub mod nav;
pub mod vehicle;
pub mod wind;

pub use airframe::{Airframe, AirframeError, FrameType, GRAVITY_MSS};
pub use battery::Battery;
pub use copter::{Copter, RigidBodyState};
pub use gps::{GpsCommonMode, GpsFix, GpsGlitch, GpsPreset, GpsReceiver};
pub use nav::{NavFilter, NavSource, NavState, truth_nav};
pub use vehicle::{GpsSetup, SimEnvironment, SimVehicle};
pub use wind::{Gust, Turbulence, WindConfig, WindField};
