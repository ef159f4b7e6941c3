//! Scenarios end to end: `sitl-bridge run SCENARIO.toml`.
//!
//! - [`spec`]: the scenario file (vehicles, formation, interferers, mission,
//!   events) and its validation.
//! - [`metrics`]: formation figures on the true simulated state, from a
//!   recorded trace and the companions' telemetry (pure).
//! - [`report`]: `summary.json` and `summary.md`.
//! - [`plots`]: trajectories, MUSIC spectrum, MVDR beam pattern, errors over
//!   time (PNG and SVG).

pub mod cli;
pub mod metrics;
pub mod plots;
pub mod report;
pub mod runner;
pub mod script;
pub mod spec;

pub use spec::{Scenario, ScenarioError};
