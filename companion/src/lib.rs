//! `companion`: the flight process of a swarm member.
//!
//! - [`df`]: direction finding (covariance, source counting, MUSIC, MVDR/LCMV,
//!   leader identification, the per-frame pipeline).
//! - [`offline`]: the pipeline over a SigMF recording (`companion doa`).

pub mod df;
pub mod offline;
