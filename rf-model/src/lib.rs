//! `rf-model`: what an antenna array on a multirotor receives.
//!
//! - [`geometry`]: array geometries (element positions in body FRD, metres), the
//!   direction convention of docs/conventions.md and the array manifold (steering vectors).
//! - [`array`]: array geometries from an airframe file's `[array]` section (TOML).
//! - [`crb`]: the stochastic Cramér–Rao bound and the null-to-null beamwidth.
//! - [`formation`]: the formation frame's heading (a slot's bounded turn round its leader).
//! - [`ifc`]: the identification-friend-code (IFC) spreading-code family.
//! - [`synth`]: snapshot synthesis from sources, noise and a ground reflection.
//! - [`sigmf`]: SigMF recordings (core plus the `spatial` extension).
//! - [`frontend`]: the RF front-end protocol (array frames, beacon settings, acks).
//!
//! Complex baseband samples are `Complex<f32>` on the wire and on disk and
//! `Complex<f64>` inside the maths.

pub mod array;
pub mod crb;
pub mod formation;
pub mod frontend;
pub mod geo;
pub mod geometry;
pub mod ifc;
pub mod sigmf;
pub mod synth;
pub mod textpos;

pub use array::{ConfigError, load_airframe_array, parse_airframe_array};
pub use crb::{
    Beamwidth, CrbEntry, CrbError, KnownSource, known_waveform_crb, null_to_null_beamwidth_deg,
    stochastic_crb,
};
pub use geometry::{ArrayGeometry, Direction, Element, SPEED_OF_LIGHT_MPS};
pub use ifc::{IfcCode, IfcError, IfcId};
pub use sigmf::{SigmfError, SigmfMeta, SigmfReader, SigmfWriter, SourceAnnotation};
pub use synth::{
    GroundReflection, Noise, Reflectivity, Snapshots, Source, SourcePhase, SynthConfig, SynthError,
    Synthesizer, Waveform, synthesize, synthesize_block,
};

/// Complex sample as stored and transported (`cf32_le`).
pub type Cf32 = num_complex::Complex<f32>;
/// Complex number used in the maths.
pub type C64 = num_complex::Complex<f64>;
