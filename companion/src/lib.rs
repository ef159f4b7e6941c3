//! `companion`: the flight process of a swarm member.
//!
//! - [`app`]: `companion run`, the flight process's run loop.
//! - [`config`]: `companion run`'s configuration (TOML file + command line).
//! - [`df`]: direction finding (covariance, source counting, MUSIC, MVDR/LCMV,
//!   leader identification, the per-frame pipeline).
//! - [`link`]: MAVLink links (TCP, UDP, serial; signing; reconnect) and the RF
//!   front-end client.
//! - [`offline`]: the pipeline over a SigMF recording (`companion doa`).
//! - [`guidance`]: the follower's guidance law, leader-loss states, separation guard
//!   and the setpoint message.
//! - [`roles`], [`atcc`], [`params`]: who follows whom, the ATCC on the radio, the
//!   companion's parameter table.

pub mod app;
pub mod atcc;
pub mod config;
pub mod df;
pub mod guidance;
pub mod link;
pub mod offline;
pub mod params;
pub mod roles;
pub mod warn_limit;
