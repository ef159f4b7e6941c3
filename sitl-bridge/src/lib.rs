//! `sitl-bridge`: the simulated world for the swarm.
//!
//! - [`sim`]: quadrotor rigid-body dynamics, motors, wind, GPS (pure maths, no I/O).
//! - [`control`]: the ArduCopter-like cascaded controller and mixer (pure maths).
//! - [`autopilot`]: one ArduCopter-like autopilot per vehicle: modes, commands,
//!   guided setpoints, missions, parameters and message streams, behind one MAVLink
//!   dispatcher.
//! - [`net`]: TCP endpoints, routing between a vehicle's ports, `.tlog` writing.
//! - [`rf`]: the RF feed: each vehicle's array frames synthesised from every
//!   beacon and interferer at its true position, served on its RF port.
//! - [`clock`]: real-time and lockstep pacing of the world's steps.
//! - [`world`]: N vehicles stepped together under a lockstep or real-time clock.

pub mod autopilot;
pub mod clock;
pub mod control;
pub mod net;
pub mod rf;
pub mod scenario;
pub mod sim;
pub mod world;
