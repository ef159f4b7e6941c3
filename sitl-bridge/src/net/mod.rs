//! The bridge's network side: MAVLink framing, TCP endpoints per vehicle port,
//! routing between a vehicle's ports as ArduPilot does, and `.tlog` writing.
//!
//! - [`bridge`]: the running bridge: world thread, clock, routing, endpoints, logs.
//! - [`frame`]: frame finding, checking and decoding on a byte stream; MAVLink 2
//!   encoding.
//! - [`endpoint`]: TCP listeners (GCS side 5760 + 10·i, companion side
//!   5762 + 10·i), one client at a time per port.
//! - [`rf_port`]: the RF front-end's TCP listeners (5766 + 10·i), one companion
//!   at a time.
//! - [`rf_feed`]: array frames every 1/frame_hz of simulated time for each vehicle
//!   whose companion is connected (synthesised by [`crate::rf`]), beacon settings
//!   into the world, acknowledgements for lockstep, counts of what was refused.
//! - [`radio`]: the radio medium (modem ports 5768 + 10·i, the ground station on
//!   UDP 14550): range, latency and loss per link.
//! - [`serve`]: the accept and session loops every listening port shares (one
//!   client at a time).
//! - [`routing`]: ArduPilot's `MAVLink_routing` rules.
//! - [`tlog`]: telemetry logs.

pub mod bridge;
pub mod endpoint;
pub mod frame;
pub mod radio;
pub mod rf_feed;
pub mod rf_port;
pub mod routing;
pub mod serve;
pub mod tlog;

pub use endpoint::{EndpointConfig, EndpointError, Endpoints, PortEvent, VehiclePorts};
pub use frame::{DecodeStats, Frame, FrameDecoder, encode_v2};
pub use rf_feed::{RfError, RfFeed, RfStats};
pub use rf_port::{RfEvent, RfPortError, RfPorts};
pub use routing::{RouteDecision, Router};
pub use tlog::{TlogError, TlogWriter};
