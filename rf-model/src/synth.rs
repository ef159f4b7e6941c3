//! Snapshot synthesis: what an array receives from a set of far-field sources.
//!
//! Model, for snapshot n (absolute sample index, time t = n/f_s):
//!
//! x(n) = Σ_s a(dir_s)·s_s(n) + Σ_s Γ_s·(R_s/R'_s)·e^(−j·k·(R'_s − R_s))·a(dir'_s)·s_s(n) + w(n)
//!
//! where a(·) is the array's steering vector (element gain and phase errors included),
//! s_s the source's complex baseband waveform, the second sum the optional ground
//! reflection (image source at direction dir'_s and range R'_s), and w circular complex
//! Gaussian noise, independent between elements and snapshots.
//!
//! Units: a sample's squared magnitude is power in milliwatts, so `power_dbm` = 0 is a
//! unit-variance source and noise of `Noise::PowerDbm(0.0)` has unit variance per
//! element. `power_dbm` is the power each unit-gain element receives, so a 10 dBm
//! source in 0 dBm noise has an SNR of 10 dB per element.
//!
//! Waveforms (each with an independent uniform random carrier phase):
//! - [`Waveform::Gaussian`]: circular complex Gaussian, white at the sample rate.
//! - [`Waveform::Ifc`]: the beacon's Gold code, BPSK at `chip_rate_hz`, repeated
//!   periodically, starting at a uniform random code phase (a real number of chips, so
//!   the chip edges are not aligned with the samples). Sample n carries the chip active
//!   at its sampling instant, chip index ⌊n·R_c/f_s + φ_code⌋ mod 127; there is no pulse
//!   shaping. When f_s/R_c is not an integer the chips still have their exact average
//!   duration, but each lasts ⌊f_s/R_c⌋ or ⌈f_s/R_c⌉ samples.
//! - [`Waveform::Tone`]: a complex exponential at the given offset from the carrier.
//!
//! Ground reflection (see [`GroundReflection`]): a flat ground plane lies
//! `array_height_m` below the array's origin, parallel to the body x–y plane (the model
//! assumes a level body; a simulator with a tilted body computes the image direction in
//! the world frame and passes it as a source of its own). A source at range R and
//! elevation el sits at body position R·u; its image is its mirror through the ground
//! plane, at z' = 2h − z. The reflected path carries the same baseband samples
//! (narrowband: the extra delay (R' − R)/c is far shorter than a chip), the reflection
//! coefficient Γ, the extra spreading loss R/R' and the extra carrier phase −k·(R' − R).
//!
//! Randomness: all draws come from one generator in a fixed order (per-source phases
//! first, then per snapshot the Gaussian sources in order, then the noise of each
//! element), so the same seed gives the same samples. Successive blocks of a long
//! recording continue the codes, tones and noise when they are made with
//! [`synthesize_block`] (or a [`Synthesizer`]) from the same [`SourcePhase`]s, the same
//! generator and consecutive `start_sample`s.

use crate::geometry::{ArrayGeometry, Direction};
use crate::ifc::{CODE_LEN, IfcError, IfcId};
use crate::{C64, Cf32};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::{PI, TAU};

/// Array snapshots: M elements × K snapshots, column-major, so the memory order is
/// the "interleaved by sample" order of docs/conventions.md (all elements of snapshot 0, then snapshot 1, …).
pub type Snapshots = DMatrix<Cf32>;

/// Thermal noise density at 290 K, dBm/Hz.
pub const THERMAL_NOISE_DBM_PER_HZ: f64 = -174.0;

/// What a source transmits, at complex baseband.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Waveform {
    /// Circular complex Gaussian, white at the sample rate.
    Gaussian,
    /// The IFC beacon of `id`: its Gold code, BPSK at the configured chip rate.
    Ifc { id: IfcId },
    /// A complex tone at `freq_offset_hz` from the carrier, Hz.
    Tone { freq_offset_hz: f64 },
}

/// One far-field source as seen from the receiving array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Source {
    /// Direction of arrival, body frame.
    pub dir: Direction,
    /// Received power per unit-gain element, dBm.
    pub power_dbm: f64,
    /// What the source transmits.
    pub waveform: Waveform,
    /// Distance to the source, metres; needed for the ground reflection, which is
    /// skipped for this source when `None`.
    pub range_m: Option<f64>,
}

impl Source {
    /// A source without range (no ground reflection).
    pub fn new(dir: Direction, power_dbm: f64, waveform: Waveform) -> Self {
        Self {
            dir,
            power_dbm,
            waveform,
            range_m: None,
        }
    }
}

/// Receiver noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// Noise power per element, dBm.
    PowerDbm(f64),
    /// Thermal noise: −174 dBm/Hz + 10·log10(bandwidth) + noise figure.
    Thermal {
        /// Noise bandwidth, Hz.
        bandwidth_hz: f64,
        /// Receiver noise figure, dB.
        noise_figure_db: f64,
    },
}

impl Noise {
    /// Noise power per element, dBm.
    pub fn power_dbm(&self) -> f64 {
        match *self {
            Noise::PowerDbm(p) => p,
            Noise::Thermal {
                bandwidth_hz,
                noise_figure_db,
            } => THERMAL_NOISE_DBM_PER_HZ + 10.0 * bandwidth_hz.log10() + noise_figure_db,
        }
    }

    /// Noise power per element, milliwatts (= the noise variance of a sample).
    pub fn power_mw(&self) -> f64 {
        dbm_to_mw(self.power_dbm())
    }
}

/// Reflection coefficient of the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reflectivity {
    /// A fixed complex coefficient (e.g. −1 for a perfect conductor at grazing
    /// incidence, horizontal polarisation).
    Coefficient(C64),
    /// Fresnel coefficient of a smooth dielectric half-space at the path's grazing
    /// angle ψ, with complex relative permittivity ε = ε_r − j·60·σ·λ.
    Fresnel {
        /// Relative permittivity ε_r (e.g. 15 for average ground, 81 for sea water).
        rel_permittivity: f64,
        /// Conductivity σ, S/m (e.g. 0.005 for average ground, 5 for sea water).
        conductivity_s_per_m: f64,
        /// Polarisation of the transmitted wave.
        polarization: Polarization,
    },
}

/// Polarisation of a wave relative to the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarization {
    /// E field parallel to the ground.
    Horizontal,
    /// E field in the plane of incidence (vertical antennas).
    Vertical,
}

impl Reflectivity {
    /// The coefficient at grazing angle `grazing_rad` (angle above the ground plane)
    /// and wavelength `lambda_m`.
    pub fn coefficient(&self, grazing_rad: f64, lambda_m: f64) -> C64 {
        match *self {
            Reflectivity::Coefficient(g) => g,
            Reflectivity::Fresnel {
                rel_permittivity,
                conductivity_s_per_m,
                polarization,
            } => {
                let eps = C64::new(rel_permittivity, -60.0 * conductivity_s_per_m * lambda_m);
                let (s, c) = grazing_rad.sin_cos();
                let root = (eps - c * c).sqrt();
                match polarization {
                    Polarization::Horizontal => (s - root) / (s + root),
                    Polarization::Vertical => (eps * s - root) / (eps * s + root),
                }
            }
        }
    }
}

/// A flat ground below the array (see the module documentation for the geometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundReflection {
    /// Height of the array's origin above the ground, metres (> 0).
    pub array_height_m: f64,
    /// How the ground reflects.
    pub reflectivity: Reflectivity,
}

impl GroundReflection {
    /// The image of a source at `dir`, `range_m` from the array: its direction, its
    /// complex path gain relative to the direct path, and the image's range. `None`
    /// when the source is at or below the ground, where no reflection reaches the array.
    pub fn image(
        &self,
        dir: &Direction,
        range_m: f64,
        lambda_m: f64,
    ) -> Option<(Direction, C64, f64)> {
        let h = self.array_height_m;
        let p = dir.unit_vector() * range_m;
        // Body z is down, the ground plane is z = h; the source's height above ground:
        let src_height_m = h - p.z;
        if src_height_m <= 0.0 || h <= 0.0 {
            return None;
        }
        let img = Vector3::new(p.x, p.y, 2.0 * h - p.z);
        let img_range_m = img.norm();
        let horiz_m = (p.x * p.x + p.y * p.y).sqrt();
        let grazing_rad = (h + src_height_m).atan2(horiz_m);
        let gamma = self.reflectivity.coefficient(grazing_rad, lambda_m);
        let extra_m = img_range_m - range_m;
        let k = TAU / lambda_m;
        let gain = gamma * (range_m / img_range_m) * C64::from_polar(1.0, -k * extra_m);
        Some((Direction::from_vector(&img), gain, img_range_m))
    }
}

/// Receiver and channel settings for synthesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthConfig {
    /// Complex sample rate, samples/s.
    pub sample_rate_hz: f64,
    /// IFC chip rate, chips/s (≤ the sample rate).
    pub chip_rate_hz: f64,
    /// Receiver noise.
    pub noise: Noise,
    /// Optional ground reflection.
    pub ground: Option<GroundReflection>,
}

impl SynthConfig {
    /// A configuration without ground reflection.
    pub fn new(sample_rate_hz: f64, chip_rate_hz: f64, noise: Noise) -> Self {
        Self {
            sample_rate_hz,
            chip_rate_hz,
            noise,
            ground: None,
        }
    }
}

/// Why a synthesis request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// A configuration value is outside its accepted range.
    #[error("synthesis: {what} = {value} is out of range; expected {expected}")]
    OutOfRange {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// A source's beacon identity has no code.
    #[error("synthesis: source {index}: {source}")]
    Ifc {
        index: usize,
        #[source]
        source: IfcError,
    },
    /// The phases given do not match the sources.
    #[error("synthesis: {phases} source phases given for {sources} sources")]
    PhaseCount { phases: usize, sources: usize },
    /// The array has no elements.
    #[error("synthesis: the array has no elements")]
    EmptyArray,
}

/// The random per-source constants that must persist across blocks of one recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourcePhase {
    /// Carrier phase, radians, uniform in [0, 2π).
    pub carrier_rad: f64,
    /// Code phase at sample 0, chips, uniform in [0, 127).
    pub code_chips: f64,
}

impl SourcePhase {
    /// Draw a carrier phase and a code phase.
    pub fn draw<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            carrier_rad: rng.random_range(0.0..TAU),
            code_chips: rng.random_range(0.0..CODE_LEN as f64),
        }
    }
}

/// Draw one [`SourcePhase`] per source.
pub fn draw_phases<R: Rng + ?Sized>(num_sources: usize, rng: &mut R) -> Vec<SourcePhase> {
    (0..num_sources).map(|_| SourcePhase::draw(rng)).collect()
}

/// Converts dBm to milliwatts.
pub fn dbm_to_mw(dbm: f64) -> f64 {
    10f64.powf(dbm / 10.0)
}

/// `num_snapshots` snapshots from sample 0, all randomness from `seed`.
pub fn synthesize(
    array: &ArrayGeometry,
    sources: &[Source],
    cfg: &SynthConfig,
    num_snapshots: usize,
    seed: u64,
) -> Result<Snapshots, SynthError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let phases = draw_phases(sources.len(), &mut rng);
    synthesize_block(array, sources, &phases, cfg, 0, num_snapshots, &mut rng)
}

/// `num_snapshots` snapshots starting at absolute sample `start_sample`, with the
/// per-source `phases` (one per source, see [`draw_phases`]) and Gaussian draws from
/// `rng`. Successive calls with consecutive `start_sample`s continue a recording.
pub fn synthesize_block<R: Rng + ?Sized>(
    array: &ArrayGeometry,
    sources: &[Source],
    phases: &[SourcePhase],
    cfg: &SynthConfig,
    start_sample: u64,
    num_snapshots: usize,
    rng: &mut R,
) -> Result<Snapshots, SynthError> {
    validate(array, sources, phases, cfg)?;
    let m = array.len();
    let lambda = array.wavelength_m();

    // Per source: the effective steering vector (direct path plus ground image) and
    // the generator of its baseband samples.
    let mut paths: Vec<(DVector<C64>, Baseband)> = Vec::with_capacity(sources.len());
    for (i, (src, ph)) in sources.iter().zip(phases).enumerate() {
        let mut a = array.steering(&src.dir);
        if let (Some(ground), Some(range_m)) = (cfg.ground, src.range_m)
            && let Some((img_dir, gain, _)) = ground.image(&src.dir, range_m, lambda)
        {
            a += array.steering(&img_dir) * gain;
        }
        let amp = dbm_to_mw(src.power_dbm).sqrt();
        let carrier = C64::from_polar(amp, ph.carrier_rad);
        let baseband = match src.waveform {
            Waveform::Gaussian => Baseband::Gaussian(carrier),
            Waveform::Ifc { id } => {
                let chips = id
                    .chips()
                    .map_err(|source| SynthError::Ifc { index: i, source })?;
                Baseband::Ifc {
                    carrier,
                    chips,
                    code_phase_chips: ph.code_chips,
                    chips_per_sample: cfg.chip_rate_hz / cfg.sample_rate_hz,
                }
            }
            Waveform::Tone { freq_offset_hz } => Baseband::Tone {
                carrier,
                cycles_per_sample: freq_offset_hz / cfg.sample_rate_hz,
            },
        };
        paths.push((a, baseband));
    }

    // Noise per real component: σ²/2 each for circular noise of variance σ².
    let noise_std = (cfg.noise.power_mw() / 2.0).sqrt();
    let mut out = Snapshots::zeros(m, num_snapshots);
    let mut col = vec![C64::new(0.0, 0.0); m];
    for k in 0..num_snapshots {
        let n = start_sample + k as u64;
        col.fill(C64::new(0.0, 0.0));
        for (a, bb) in &paths {
            let s = bb.sample(n, rng);
            for (c, ai) in col.iter_mut().zip(a.iter()) {
                *c += ai * s;
            }
        }
        for (i, c) in col.iter().enumerate() {
            let re: f64 = StandardNormal.sample(rng);
            let im: f64 = StandardNormal.sample(rng);
            let v = c + C64::new(re, im) * noise_std;
            out[(i, k)] = Cf32::new(v.re as f32, v.im as f32);
        }
    }
    Ok(out)
}

fn validate(
    array: &ArrayGeometry,
    sources: &[Source],
    phases: &[SourcePhase],
    cfg: &SynthConfig,
) -> Result<(), SynthError> {
    let range = |what, value: f64, ok: bool, expected| {
        if ok {
            Ok(())
        } else {
            Err(SynthError::OutOfRange {
                what,
                value,
                expected,
            })
        }
    };
    if array.is_empty() {
        return Err(SynthError::EmptyArray);
    }
    if phases.len() != sources.len() {
        return Err(SynthError::PhaseCount {
            phases: phases.len(),
            sources: sources.len(),
        });
    }
    let fs = cfg.sample_rate_hz;
    range("sample_rate_hz", fs, fs.is_finite() && fs > 0.0, "> 0")?;
    let rc = cfg.chip_rate_hz;
    range(
        "chip_rate_hz",
        rc,
        rc.is_finite() && rc > 0.0 && rc <= fs,
        "> 0 and ≤ sample_rate_hz",
    )?;
    let np = cfg.noise.power_dbm();
    range("noise power (dBm)", np, np.is_finite(), "a finite number")?;
    if let Some(g) = cfg.ground {
        let h = g.array_height_m;
        range("ground.array_height_m", h, h.is_finite() && h > 0.0, "> 0")?;
    }
    for src in sources {
        let p = src.power_dbm;
        range("source power_dbm", p, p.is_finite(), "a finite number")?;
        let el = src.dir.el_deg;
        range(
            "source el_deg",
            el,
            (-90.0..=90.0).contains(&el),
            "−90 ..= 90",
        )?;
        let az = src.dir.az_deg;
        range("source az_deg", az, az.is_finite(), "a finite number")?;
        if let Some(r) = src.range_m {
            range("source range_m", r, r.is_finite() && r > 0.0, "> 0")?;
        }
        if let Waveform::Tone { freq_offset_hz } = src.waveform {
            range(
                "tone freq_offset_hz",
                freq_offset_hz,
                freq_offset_hz.is_finite(),
                "a finite number",
            )?;
        }
    }
    Ok(())
}

/// Complex baseband sample generator of one source (amplitude and carrier phase folded
/// into `carrier`).
enum Baseband {
    Gaussian(C64),
    Ifc {
        carrier: C64,
        chips: Vec<i8>,
        code_phase_chips: f64,
        chips_per_sample: f64,
    },
    Tone {
        carrier: C64,
        cycles_per_sample: f64,
    },
}

impl Baseband {
    fn sample<R: Rng + ?Sized>(&self, n: u64, rng: &mut R) -> C64 {
        match self {
            Baseband::Gaussian(c) => {
                let re: f64 = StandardNormal.sample(rng);
                let im: f64 = StandardNormal.sample(rng);
                c * C64::new(re, im) * std::f64::consts::FRAC_1_SQRT_2
            }
            Baseband::Ifc {
                carrier,
                chips,
                code_phase_chips,
                chips_per_sample,
            } => {
                // Reduce the sample index first so the chip position stays exact for
                // any recording length: the code repeats every L chips.
                let t_chips = (n as f64) * chips_per_sample + code_phase_chips;
                let idx = (t_chips.floor() as u64 % CODE_LEN as u64) as usize;
                carrier * f64::from(chips[idx])
            }
            Baseband::Tone {
                carrier,
                cycles_per_sample,
            } => {
                // Fractional cycles only, to keep the phase exact on long recordings.
                let cycles = (n as f64 * cycles_per_sample).fract();
                carrier * C64::from_polar(1.0, 2.0 * PI * cycles)
            }
        }
    }
}

/// A long recording made block by block: the sources' phases and the generator persist
/// between blocks, so a recording made in blocks equals one made at once.
pub struct Synthesizer {
    array: ArrayGeometry,
    sources: Vec<Source>,
    phases: Vec<SourcePhase>,
    cfg: SynthConfig,
    rng: ChaCha8Rng,
    next_sample: u64,
}

impl Synthesizer {
    /// A synthesizer whose randomness comes from `seed`; the same seed and the same
    /// block sizes give the same samples as [`synthesize`] for the same total length.
    pub fn new(
        array: ArrayGeometry,
        sources: Vec<Source>,
        cfg: SynthConfig,
        seed: u64,
    ) -> Result<Self, SynthError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let phases = draw_phases(sources.len(), &mut rng);
        validate(&array, &sources, &phases, &cfg)?;
        Ok(Self {
            array,
            sources,
            phases,
            cfg,
            rng,
            next_sample: 0,
        })
    }

    /// The next `num_snapshots` snapshots.
    pub fn next_block(&mut self, num_snapshots: usize) -> Result<Snapshots, SynthError> {
        let block = synthesize_block(
            &self.array,
            &self.sources,
            &self.phases,
            &self.cfg,
            self.next_sample,
            num_snapshots,
            &mut self.rng,
        )?;
        self.next_sample += num_snapshots as u64;
        Ok(block)
    }

    /// Absolute index of the next block's first sample.
    pub fn next_sample(&self) -> u64 {
        self.next_sample
    }

    /// The per-source phases drawn at construction.
    pub fn phases(&self) -> &[SourcePhase] {
        &self.phases
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::SPEED_OF_LIGHT_MPS;

    fn ula4() -> ArrayGeometry {
        let f = 2.4e9;
        let lambda = SPEED_OF_LIGHT_MPS / f;
        let pos: Vec<_> = (0..4)
            .map(|k| Vector3::new(0.0, k as f64 * lambda / 2.0, 0.0))
            .collect();
        ArrayGeometry::from_positions(&pos, f)
    }

    fn cfg(noise_dbm: f64) -> SynthConfig {
        SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(noise_dbm))
    }

    fn mean_power(x: &Snapshots, row: usize) -> f64 {
        x.row(row).iter().map(|v| v.norm_sqr() as f64).sum::<f64>() / x.ncols() as f64
    }

    #[test]
    fn same_seed_gives_identical_samples_and_another_seed_does_not() {
        let arr = ula4();
        let src = [
            Source::new(Direction::new(45.0, 0.0), 10.0, Waveform::Gaussian),
            Source::new(
                Direction::new(60.0, 5.0),
                5.0,
                Waveform::Ifc {
                    id: IfcId::SWARM_LEADER,
                },
            ),
        ];
        let a = synthesize(&arr, &src, &cfg(0.0), 300, 7).unwrap();
        let b = synthesize(&arr, &src, &cfg(0.0), 300, 7).unwrap();
        let c = synthesize(&arr, &src, &cfg(0.0), 300, 8).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn powers_follow_the_dbm_convention() {
        // 20 000 snapshots: the sample mean power has a relative std of ~1/√20000 ≈ 0.7 %
        // per element; 5 % tolerance.
        let arr = ula4();
        let noise_only = synthesize(&arr, &[], &cfg(0.0), 20_000, 1).unwrap();
        let src = [Source::new(
            Direction::new(30.0, 0.0),
            10.0,
            Waveform::Gaussian,
        )];
        let with_src = synthesize(&arr, &src, &cfg(-100.0), 20_000, 1).unwrap();
        for row in 0..4 {
            assert!((mean_power(&noise_only, row) - 1.0).abs() < 0.05);
            assert!((mean_power(&with_src, row) - 10.0).abs() < 0.5);
        }
    }

    #[test]
    fn thermal_noise_follows_bandwidth_and_noise_figure() {
        let n = Noise::Thermal {
            bandwidth_hz: 1.0e6,
            noise_figure_db: 6.0,
        };
        assert!((n.power_dbm() - (-108.0)).abs() < 1e-9);
        // 5 000 snapshots × 4 elements: relative std of the mean ≈ 0.7 %; 5 % tolerance.
        let x = synthesize(&ula4(), &[], &SynthConfig::new(2e6, 1e6, n), 5000, 3).unwrap();
        let p: f64 = (0..4).map(|r| mean_power(&x, r)).sum::<f64>() / 4.0;
        assert!((10.0 * p.log10() - (-108.0)).abs() < 0.2, "{p}");
    }

    #[test]
    fn noiseless_source_has_the_array_phase_progression() {
        let arr = ula4();
        let dir = Direction::new(40.0, 10.0);
        let src = [Source::new(
            dir,
            0.0,
            Waveform::Tone {
                freq_offset_hz: 1234.0,
            },
        )];
        let x = synthesize(&arr, &src, &cfg(-300.0), 64, 5).unwrap();
        let a = arr.steering(&dir);
        for k in 0..64 {
            for i in 1..4 {
                let got = C64::new(x[(i, k)].re as f64, x[(i, k)].im as f64)
                    / C64::new(x[(0, k)].re as f64, x[(0, k)].im as f64);
                assert!((got - a[i] / a[0]).norm() < 1e-5);
            }
        }
    }

    #[test]
    fn ifc_beacon_carries_its_code_at_the_chip_rate() {
        // One element, no noise, 4 samples per chip: despreading with the right code at
        // the right phase recovers full energy; other codes stay at the Gold bound.
        let arr = ArrayGeometry::from_positions(&[Vector3::zeros()], 2.4e9);
        let id = IfcId { tier: 2, group: 5 };
        let cfg = SynthConfig::new(4.0e6, 1.0e6, Noise::PowerDbm(-300.0));
        let src = [Source::new(
            Direction::new(0.0, 0.0),
            0.0,
            Waveform::Ifc { id },
        )];
        let x = synthesize(&arr, &src, &cfg, 4 * CODE_LEN, 11).unwrap();
        // Take one sample per chip, from the middle of each chip.
        let mut best_own: f64 = 0.0;
        let mut best_other: f64 = 0.0;
        let own = id.chips().unwrap();
        let other = IfcId { tier: 2, group: 6 }.chips().unwrap();
        for offset in 0..4 {
            let rx: Vec<C64> = (0..CODE_LEN)
                .map(|c| {
                    let v = x[(0, 4 * c + offset)];
                    C64::new(v.re as f64, v.im as f64)
                })
                .collect();
            for lag in 0..CODE_LEN {
                let corr = |code: &[i8]| {
                    (0..CODE_LEN)
                        .map(|n| rx[n] * f64::from(code[(n + lag) % CODE_LEN]))
                        .sum::<C64>()
                        .norm()
                        / CODE_LEN as f64
                };
                best_own = best_own.max(corr(&own));
                best_other = best_other.max(corr(&other));
            }
        }
        assert!((best_own - 1.0).abs() < 1e-5, "{best_own}");
        assert!(best_other <= 17.0 / 127.0 + 1e-5, "{best_other}");
    }

    #[test]
    fn blocks_continue_a_recording_exactly() {
        let arr = ula4();
        let src = vec![
            Source::new(
                Direction::new(45.0, 0.0),
                10.0,
                Waveform::Ifc {
                    id: IfcId::SWARM_LEADER,
                },
            ),
            Source::new(Direction::new(150.0, 0.0), 10.0, Waveform::Gaussian),
        ];
        let cfg = SynthConfig::new(3.3e6, 1.0e6, Noise::PowerDbm(0.0));
        let whole = synthesize(&arr, &src, &cfg, 1000, 42).unwrap();
        let mut syn = Synthesizer::new(arr, src, cfg, 42).unwrap();
        let a = syn.next_block(400).unwrap();
        let b = syn.next_block(600).unwrap();
        assert_eq!(syn.next_sample(), 1000);
        assert_eq!(whole.columns(0, 400), a);
        assert_eq!(whole.columns(400, 600), b);
    }

    #[test]
    fn non_integer_samples_per_chip_take_the_chip_at_each_sampling_instant() {
        // 2.5 samples per chip: 127 chips take 317.5 samples, two periods exactly 635.
        let arr = ArrayGeometry::from_positions(&[Vector3::zeros()], 2.4e9);
        let id = IfcId::SWARM_LEADER;
        let cfg = SynthConfig::new(2.5e6, 1.0e6, Noise::PowerDbm(-300.0));
        let src = vec![Source::new(
            Direction::new(0.0, 0.0),
            0.0,
            Waveform::Ifc { id },
        )];
        let mut syn = Synthesizer::new(arr, src, cfg, 2).unwrap();
        let phase = syn.phases()[0];
        let x = syn.next_block(1270).unwrap();
        let chips = id.chips().unwrap();
        let chip_at = |k: usize| {
            let idx = (k as f64 * 0.4 + phase.code_chips).floor() as usize % CODE_LEN;
            f32::from(chips[idx])
        };
        let mut per_chip = vec![0usize; CODE_LEN];
        for k in 0..1270 {
            // Relative to sample 0, the sign follows the documented chip rule.
            let rel = x[(0, k)] * x[(0, 0)].conj() / x[(0, 0)].norm_sqr();
            assert!(
                (rel.re - chip_at(k) * chip_at(0)).abs() < 1e-4,
                "sample {k}"
            );
            assert!(rel.im.abs() < 1e-4);
            if k < 635 {
                per_chip[(k as f64 * 0.4 + phase.code_chips).floor() as usize % CODE_LEN] += 1;
            }
            if k >= 635 {
                assert_eq!(x[(0, k)], x[(0, k - 635)], "period of 635 samples");
            }
        }
        // Over two periods every chip got 2 + 3 samples: the average duration is exact.
        assert!(per_chip.iter().all(|&n| n == 5), "{per_chip:?}");
    }

    #[test]
    fn ground_image_geometry_mirrors_through_the_plane() {
        let g = GroundReflection {
            array_height_m: 10.0,
            reflectivity: Reflectivity::Coefficient(C64::new(-1.0, 0.0)),
        };
        // Source at the array's height, 100 m ahead: image at 20 m below, so its
        // elevation is −atan(20/100) and its range √(100² + 20²).
        let (dir, gain, r) = g
            .image(&Direction::new(0.0, 0.0), 100.0, 0.125)
            .expect("image exists");
        assert!((dir.el_deg + (20.0f64 / 100.0).atan().to_degrees()).abs() < 1e-9);
        assert!(dir.az_deg.abs() < 1e-9);
        assert!((r - (100.0f64.powi(2) + 400.0).sqrt()).abs() < 1e-9);
        assert!((gain.norm() - 100.0 / r).abs() < 1e-9);
        // A source below the ground has no image.
        assert!(g.image(&Direction::new(0.0, -30.0), 100.0, 0.125).is_none());
    }

    #[test]
    fn fresnel_coefficient_tends_to_minus_one_at_grazing_incidence() {
        let lambda = SPEED_OF_LIGHT_MPS / 2.4e9;
        for pol in [Polarization::Horizontal, Polarization::Vertical] {
            let r = Reflectivity::Fresnel {
                rel_permittivity: 15.0,
                conductivity_s_per_m: 0.005,
                polarization: pol,
            };
            let g = r.coefficient(1e-4, lambda);
            assert!((g - C64::new(-1.0, 0.0)).norm() < 0.01, "{pol:?}: {g}");
        }
        // Normal incidence on a lossless dielectric: (1 − √ε)/(1 + √ε) for horizontal.
        let r = Reflectivity::Fresnel {
            rel_permittivity: 4.0,
            conductivity_s_per_m: 0.0,
            polarization: Polarization::Horizontal,
        };
        assert!((r.coefficient(PI / 2.0, lambda) - C64::new(-1.0 / 3.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn ground_reflection_adds_the_image_path_only_with_a_range() {
        let arr = ula4();
        let dir = Direction::new(20.0, 0.0);
        let mut c = cfg(-300.0);
        c.ground = Some(GroundReflection {
            array_height_m: 5.0,
            reflectivity: Reflectivity::Coefficient(C64::new(-0.5, 0.0)),
        });
        let tone = Waveform::Tone {
            freq_offset_hz: 0.0,
        };
        let without = synthesize(&arr, &[Source::new(dir, 0.0, tone)], &c, 4, 9).unwrap();
        let ranged = Source {
            range_m: Some(50.0),
            ..Source::new(dir, 0.0, tone)
        };
        let with = synthesize(&arr, &[ranged], &c, 4, 9).unwrap();
        let lambda = arr.wavelength_m();
        let (img, gain, _) = c.ground.unwrap().image(&dir, 50.0, lambda).unwrap();
        let a = arr.steering(&dir) + arr.steering(&img) * gain;
        let s0 = C64::new(without[(0, 0)].re as f64, without[(0, 0)].im as f64);
        for i in 0..4 {
            let got = C64::new(with[(i, 0)].re as f64, with[(i, 0)].im as f64);
            // The direct-only sample fixes the source's carrier phase.
            let want = a[i] * s0 / arr.steering(&dir)[0];
            assert!((got - want).norm() < 1e-5, "element {i}");
        }
    }

    #[test]
    fn bad_requests_are_refused_with_the_field_and_range() {
        let arr = ula4();
        let mut c = cfg(0.0);
        c.chip_rate_hz = 3.0e6;
        let err = synthesize(&arr, &[], &c, 10, 0).unwrap_err();
        assert!(err.to_string().contains("chip_rate_hz = 3000000"), "{err}");
        let bad_id = Waveform::Ifc {
            id: IfcId { tier: 1, group: 3 },
        };
        let src = [Source::new(Direction::new(0.0, 0.0), 0.0, bad_id)];
        let err = synthesize(&arr, &src, &cfg(0.0), 10, 0).unwrap_err();
        assert!(
            err.to_string().contains("source 0: IFC 1.3 has no code"),
            "{err}"
        );
        let nan = [Source::new(
            Direction::new(0.0, 0.0),
            f64::NAN,
            Waveform::Gaussian,
        )];
        assert!(matches!(
            synthesize(&arr, &nan, &cfg(0.0), 10, 0),
            Err(SynthError::OutOfRange {
                what: "source power_dbm",
                ..
            })
        ));
        let empty = ArrayGeometry::from_positions(&[], 2.4e9);
        assert_eq!(
            synthesize(&empty, &[], &cfg(0.0), 1, 0),
            Err(SynthError::EmptyArray)
        );
    }
}
