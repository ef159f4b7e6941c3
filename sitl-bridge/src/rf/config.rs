//! What the RF feed does: ports, frame rate and size, receiver and channel
//! model, and the fixed interferers of a world.

use nalgebra::Vector3;
use rf_model::synth::{Polarization, Reflectivity};
use rf_model::{ArrayGeometry, IfcId};

/// Vehicle 0's RF front-end port; vehicle i uses this + 10·i.
pub const DEFAULT_RF_BASE_PORT: u16 = 5766;
/// Array frames per simulated second.
pub const DEFAULT_FRAME_HZ: f64 = 50.0;
/// Snapshots per array frame.
pub const DEFAULT_SNAPSHOTS: usize = 256;
/// Complex sample rate, samples/s.
pub const DEFAULT_SAMPLE_RATE_HZ: f64 = 2.0e6;
/// IFC chip rate, chips/s (2 samples per chip at the default sample rate).
pub const DEFAULT_CHIP_RATE_HZ: f64 = 1.0e6;
/// Receiver noise figure, dB.
pub const DEFAULT_NOISE_FIGURE_DB: f64 = 6.0;
/// Average ground (ITU-R P.527 "medium dry"): ε_r 15, σ 0.005 S/m, seen by
/// vertical elements.
pub const AVERAGE_GROUND: Reflectivity = Reflectivity::Fresnel {
    rel_permittivity: 15.0,
    conductivity_s_per_m: 0.005,
    polarization: Polarization::Vertical,
};
/// Highest accepted frame rate, frames/s (one per step at the highest physics rate).
pub const MAX_FRAME_HZ: f64 = 1000.0;
/// Largest number of snapshots per frame (the protocol's limit).
pub const MAX_SNAPSHOTS: usize = 65536;

/// The RF feed's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RfConfig {
    /// Serve RF ports and synthesise frames at all.
    pub enabled: bool,
    /// Vehicle 0's RF port; vehicle i listens on base + 10·i, on the bridge's
    /// bind address. 0 lets the system choose every port (tests).
    pub base_port: u16,
    /// Array frames per simulated second, Hz, in (0, 1000]. A frame goes out at
    /// the first physics step at or after each multiple of 1/frame_hz.
    pub frame_hz: f64,
    /// Snapshots per frame, 1 ..= 65536.
    pub snapshots: usize,
    /// Complex sample rate, samples/s (> 0; also the noise bandwidth).
    pub sample_rate_hz: f64,
    /// IFC chip rate, chips/s, in (0, sample_rate_hz].
    pub chip_rate_hz: f64,
    /// Receiver noise figure, dB, 0 ..= 30.
    pub noise_figure_db: f64,
    /// Flat-ground reflection (the two-ray model of `rf_model::synth`, computed
    /// in the world frame so a tilted body is right too); `None`: free space.
    pub ground_reflection: Option<Reflectivity>,
    /// Every vehicle's receiving array, with its element errors (the airframe
    /// file's `[array]`); its carrier is the beacons' carrier.
    pub array: ArrayGeometry,
    /// Seeds the noise and the per-frame code and carrier phases.
    pub seed: u64,
}

impl Default for RfConfig {
    /// The SITL defaults: enabled on 5766 + 10·i, 50 frames/s of 256 snapshots
    /// at 2 MS/s, IFC at 1 Mchip/s, NF 6 dB, average ground, the default
    /// airframe's array, seed 1.
    fn default() -> Self {
        Self::new(ArrayGeometry::default_airframe())
    }
}

impl RfConfig {
    /// The defaults with this receiving array.
    pub fn new(array: ArrayGeometry) -> Self {
        Self {
            enabled: true,
            base_port: DEFAULT_RF_BASE_PORT,
            frame_hz: DEFAULT_FRAME_HZ,
            snapshots: DEFAULT_SNAPSHOTS,
            sample_rate_hz: DEFAULT_SAMPLE_RATE_HZ,
            chip_rate_hz: DEFAULT_CHIP_RATE_HZ,
            noise_figure_db: DEFAULT_NOISE_FIGURE_DB,
            ground_reflection: Some(AVERAGE_GROUND),
            array,
            seed: 1,
        }
    }

    /// Checks every value against its accepted range.
    pub fn validate(&self) -> Result<(), RfConfigError> {
        let check = |key: &'static str, value: f64, ok: bool, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(RfConfigError::OutOfRange {
                    key,
                    value,
                    expected,
                })
            }
        };
        let f = self.frame_hz;
        check(
            "frame_hz",
            f,
            f.is_finite() && f > 0.0 && f <= MAX_FRAME_HZ,
            "(0, 1000] frames/s",
        )?;
        let k = self.snapshots;
        check(
            "snapshots",
            k as f64,
            (1..=MAX_SNAPSHOTS).contains(&k),
            "1 ..= 65536",
        )?;
        let fs = self.sample_rate_hz;
        check(
            "sample_rate_hz",
            fs,
            fs.is_finite() && fs > 0.0 && fs <= 1e10,
            "(0, 1e10] samples/s",
        )?;
        let rc = self.chip_rate_hz;
        check(
            "chip_rate_hz",
            rc,
            rc.is_finite() && rc > 0.0 && rc <= fs,
            "(0, sample_rate_hz] chips/s",
        )?;
        let nf = self.noise_figure_db;
        check(
            "noise_figure_db",
            nf,
            nf.is_finite() && (0.0..=30.0).contains(&nf),
            "0 ..= 30 dB",
        )?;
        if self.array.is_empty() {
            return Err(RfConfigError::EmptyArray);
        }
        let fc = self.array.freq_hz;
        check("array carrier", fc, fc.is_finite() && fc > 0.0, "> 0 Hz")?;
        Ok(())
    }

    /// Noise power per element, dBm: kTB over the sample rate plus the noise figure.
    pub fn noise_dbm(&self) -> f64 {
        rf_model::synth::THERMAL_NOISE_DBM_PER_HZ
            + 10.0 * self.sample_rate_hz.log10()
            + self.noise_figure_db
    }
}

/// An RF setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RfConfigError {
    #[error("RF feed: {key} = {value} is out of range; expected {expected}")]
    OutOfRange {
        key: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("RF feed: the receiving array has no elements")]
    EmptyArray,
    #[error("RF interferer {index}: {what} = {value} is out of range; expected {expected}")]
    Interferer {
        index: usize,
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
}

/// What a fixed interferer transmits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InterfererWaveform {
    /// An IFC beacon of this code (e.g. a neighbouring group's leader, or a
    /// rogue transmitter), BPSK at the feed's chip rate.
    Ifc(IfcId),
    /// An unmodulated carrier at the array's carrier frequency (CW jammer).
    Tone,
    /// An unmodulated carrier offset from the array's carrier, Hz.
    ToneAt { freq_offset_hz: f64 },
}

/// A fixed transmitter of the world, always on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interferer {
    /// Position in the world's NED frame (from the world's home), metres; a
    /// height above ground is a negative down.
    pub pos_ned_m: Vector3<f64>,
    pub waveform: InterfererWaveform,
    /// Transmit power (EIRP, isotropic antenna), dBm.
    pub power_dbm: f64,
}

impl Interferer {
    /// Checks the position and power (index names it in the error).
    pub fn validate(&self, index: usize) -> Result<(), RfConfigError> {
        let err = |what, value, expected| RfConfigError::Interferer {
            index,
            what,
            value,
            expected,
        };
        for (what, v) in [
            ("pos_ned_m north", self.pos_ned_m.x),
            ("pos_ned_m east", self.pos_ned_m.y),
            ("pos_ned_m down", self.pos_ned_m.z),
        ] {
            if !(v.is_finite() && v.abs() <= 1e6) {
                return Err(err(what, v, "-1e6 ..= 1e6 m"));
            }
        }
        if !(self.power_dbm.is_finite() && (-100.0..=60.0).contains(&self.power_dbm)) {
            return Err(err("power_dbm", self.power_dbm, "-100 ..= 60 dBm"));
        }
        if let InterfererWaveform::ToneAt { freq_offset_hz } = self.waveform
            && !freq_offset_hz.is_finite()
        {
            return Err(err(
                "freq_offset_hz",
                freq_offset_hz,
                "a finite number of Hz",
            ));
        }
        Ok(())
    }
}

/// Where a position or direction is not finite.
pub(crate) fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}
