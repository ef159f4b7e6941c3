//! `companion`: the flight process of a swarm member.
//!
//! - [`df`]: direction finding (covariance, source counting, MUSIC, MVDR/LCMV,
//!   leader identification, the per-frame pipeline).
//! - [`link`]: MAVLink links (TCP, UDP, serial; signing; reconnect) and the RF
//!   front-end client.
//! - [`offline`]: the pipeline over a SigMF recording (`companion doa`).

pub mod df;
pub mod link;
pub mod offline;
