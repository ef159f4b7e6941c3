//! Direction finding: from array snapshots to the directions of the sources, the
//! number of sources, a beamformer on the leader and the leader's identity.
//!
//! Pure maths, no I/O. One module per concept:
//! - [`covariance`]: sample covariance, forward–backward averaging, spatial smoothing.
//! - [`eig`]: Hermitian eigendecomposition (descending eigenvalues).
//! - [`detect`]: source counting (MDL, AIC) or a fixed count.
//! - [`music`]: 2-D (azimuth, elevation) MUSIC on any geometry with refinement.
//! - [`ula`]: 1-D MUSIC with its cone ambiguity, root-MUSIC and ESPRIT for a ULA.
//! - [`mvdr`]: MVDR and LCMV beamformers, beam patterns, output SINR.
//! - [`gold`]: every code of the IFC family at every code phase at once (fast
//!   m-sequence transform).
//! - [`coded`]: the code-aided leader: acquisition of every code, joint signatures,
//!   known-waveform ML direction with its Fisher accuracy.
//! - [`identify`]: leader identification among MUSIC sources by its IFC spreading
//!   code (the fallback at a fractional number of samples per chip).
//! - [`crb`]: the stochastic Cramér–Rao bound.
//! - [`pipeline`]: the whole per-frame chain with preallocated buffers.
//!
//! Conventions are docs/conventions.md's (see `rf_model::geometry`): azimuth clockwise from body
//! +x towards +y in [0, 360), elevation above the body x–y plane, steering vector
//! `a_k = exp(+j·2π·(p_k·u)/λ)`.

pub mod coded;
pub mod covariance;
pub mod crb;
pub mod detect;
pub mod eig;
pub mod gold;
pub mod ground;
pub mod identify;
pub mod music;
pub mod mvdr;
pub mod pipeline;
pub mod ula;

pub use coded::{CodeAided, CodedBeacon};
pub use covariance::{Smoothing, forward_backward, sample_covariance, sample_covariance_into};
pub use detect::Criterion;
pub use detect::{SourceCount, count_sources};
pub use eig::HermitianEigen;
pub use identify::{Identification, IdentifyConfig, LeaderEstimate, identify_leader};
pub use music::{Music2d, MusicConfig, MusicPeak};
pub use mvdr::{BeamPattern, lcmv_weights, mvdr_weights};
pub use pipeline::{DfConfig, DfPipeline, Estimator, FrameResult, SourceEstimate};

use rf_model::{C64, Cf32};

/// Array snapshots: M elements (rows) × K snapshots (columns), as received.
pub type Snapshots = nalgebra::DMatrix<Cf32>;
/// A complex matrix in the maths (covariances, subspaces).
pub type CMatrix = nalgebra::DMatrix<C64>;
/// A complex vector in the maths (steering vectors, weights).
pub type CVector = nalgebra::DVector<C64>;

/// Why direction finding refused its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DfError {
    /// A sample is NaN or infinite.
    #[error(
        "sample at element {element}, snapshot {snapshot} is not finite ({value}); expected finite complex samples"
    )]
    NonFiniteSample {
        element: usize,
        snapshot: usize,
        value: String,
    },
    /// The block holds no snapshots.
    #[error("no snapshots in the block; expected at least {needed}")]
    NoSnapshots { needed: usize },
    /// Too few snapshots for a full-rank covariance.
    #[error("{got} snapshots is too few for {elements} elements; expected at least {needed}")]
    TooFewSnapshots {
        got: usize,
        needed: usize,
        elements: usize,
    },
    /// The snapshots have a different number of rows from the array's elements.
    #[error("snapshots have {got} channels but the array has {expected} elements")]
    ChannelMismatch { got: usize, expected: usize },
    /// More sources requested or detected than the array can resolve.
    #[error(
        "{requested} sources is more than the array can resolve: {elements} elements resolve at most {max}"
    )]
    TooManySources {
        requested: usize,
        elements: usize,
        max: usize,
    },
    /// The covariance has no noise floor (all zeros, dead or duplicated channels).
    #[error(
        "covariance is singular (smallest eigenvalue {min_eig:.3e}, largest {max_eig:.3e}): expected receiver noise on every channel; check for all-zero, dead or duplicated channels"
    )]
    SingularCovariance { min_eig: f64, max_eig: f64 },
    /// Forward–backward averaging needs a centro-symmetric array.
    #[error(
        "forward-backward averaging needs a centro-symmetric array: element {element} at {pos_m:?} m has no mirror image through the array centre"
    )]
    NotCentroSymmetric { element: usize, pos_m: [f64; 3] },
    /// The geometry does not allow the requested operation (e.g. ULA-only methods).
    #[error("{operation} needs {needed}: {reason}")]
    Geometry {
        operation: &'static str,
        needed: &'static str,
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("{name} = {value} is out of range; expected {expected}")]
    Config {
        name: &'static str,
        value: String,
        expected: &'static str,
    },
    /// A numerical method failed to converge.
    #[error("{method} did not converge")]
    NoConvergence { method: &'static str },
}

/// Check a block of snapshots: non-empty, finite, enough snapshots for `elements`.
pub fn validate_snapshots(x: &Snapshots, elements: usize) -> Result<(), DfError> {
    if x.nrows() != elements {
        return Err(DfError::ChannelMismatch {
            got: x.nrows(),
            expected: elements,
        });
    }
    if x.ncols() == 0 {
        return Err(DfError::NoSnapshots { needed: elements });
    }
    if x.ncols() < elements {
        return Err(DfError::TooFewSnapshots {
            got: x.ncols(),
            needed: elements,
            elements,
        });
    }
    // Fast path: one vectorisable pass; the slow loop only locates a bad sample.
    if x.iter().all(|s| s.re.is_finite() && s.im.is_finite()) {
        return Ok(());
    }
    for (snapshot, col) in x.column_iter().enumerate() {
        for (element, s) in col.iter().enumerate() {
            if !(s.re.is_finite() && s.im.is_finite()) {
                return Err(DfError::NonFiniteSample {
                    element,
                    snapshot,
                    value: format!("{s}"),
                });
            }
        }
    }
    Ok(())
}
