//! The RF model of the world: what each vehicle's antenna array receives. The
//! network side that serves it to the companions over the RF front-end protocol
//! (`rf_model::frontend`) is [`crate::net::rf_port`] and [`crate::net::rf_feed`].
//!
//! - [`config`]: [`RfConfig`] (ports, frame rate and size, receiver and
//!   channel model) and the world's fixed [`Interferer`]s.
//! - [`synth`]: one frame for one receiver from every transmitter at its true
//!   position (path loss, ground image, noise), rotated into the body frame.

pub mod config;
pub mod synth;

pub use config::{
    AVERAGE_GROUND, DEFAULT_RF_BASE_PORT, Interferer, InterfererWaveform, RfConfig, RfConfigError,
};
pub use synth::{FrameSynth, Receiver, Transmitter, TxWaveform, fspl_db};
