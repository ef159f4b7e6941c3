//! The RF feed: what each vehicle's antenna array receives, served to its
//! companion over the RF front-end protocol (`rf_model::frontend`).
//!
//! - [`config`]: [`RfConfig`] (ports, frame rate and size, receiver and
//!   channel model) and the world's fixed [`Interferer`]s.
//! - [`synth`]: one frame for one receiver from every transmitter at its true
//!   position (path loss, ground image, noise), rotated into the body frame.
//! - [`port`]: the TCP listeners, 5766 + 10·i, one companion at a time.
//! - [`feed`]: the bridge's side: frames every 1/frame_hz of simulated time
//!   for each vehicle whose companion is connected, beacon settings into the
//!   world, acknowledgements for lockstep, counts of what was refused.

pub mod config;
pub mod feed;
pub mod port;
pub mod synth;

pub use config::{
    AVERAGE_GROUND, DEFAULT_RF_BASE_PORT, Interferer, InterfererWaveform, RfConfig, RfConfigError,
};
pub use feed::{RfError, RfFeed, RfStats};
pub use port::{RfEvent, RfPortError, RfPorts};
pub use synth::{FrameSynth, Receiver, Transmitter, TxWaveform, fspl_db};
