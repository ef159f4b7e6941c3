//! One array frame for one receiver: every transmitter at its true position,
//! seen from the receiver's true position and attitude.
//!
//! For each transmitter (another vehicle's beacon or a fixed interferer):
//! - direction: the world-frame vector to it, rotated into the receiver's body
//!   frame (FRD) by the receiver's true attitude, as docs/conventions.md's az/el;
//! - power per element: P_rx = P_tx − FSPL(R, f_c), FSPL = 20·log10(4πR/λ)
//!   (isotropic transmitter, 0 dBi elements; element gain errors apply on top);
//! - ground: the flat ground at the world home's height (world down = 0)
//!   reflects the transmitter's image, mirrored in the world frame (so a
//!   tilted body sees it where it really is), with the `rf_model` reflection
//!   coefficient at the grazing angle, the extra spreading loss R/R' and the
//!   extra carrier phase −k·(R' − R), coherent with the direct path;
//! - waveform: the IFC code of its id, BPSK at the chip rate, or a tone; each
//!   frame draws a fresh carrier phase and code phase (seeded per frame);
//! - culled when its direct-path power is more than 30 dB below the noise.
//!
//! Thermal noise (kTB over the sample rate plus the noise figure) is circular
//! Gaussian, independent per element and snapshot. Samples are f32 with
//! |x|² in mW per element, as `rf_model::synth`.
//!
//! Cost: the noise dominates (M·K normal pairs); a source adds M complex
//! multiply–adds per snapshot. Code tables are built once per code.

use std::collections::BTreeMap;
use std::f64::consts::TAU;

use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rf_model::ifc::CODE_LEN;
use rf_model::synth::{Reflectivity, dbm_to_mw};
use rf_model::{ArrayGeometry, C64, Cf32, IfcId, Snapshots};

use super::config::{RfConfig, RfConfigError, finite3};

/// Sources weaker than the noise by more than this are left out, dB.
pub const CULL_BELOW_NOISE_DB: f64 = 30.0;
/// Transmitters closer than this to the receiver are left out (the same
/// airframe), m.
const MIN_RANGE_M: f64 = 1e-3;

/// What a transmitter sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TxWaveform {
    Ifc(IfcId),
    /// Offset from the carrier, Hz.
    Tone {
        freq_offset_hz: f64,
    },
}

/// A transmitter at its true position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transmitter {
    /// World NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// EIRP, dBm.
    pub power_dbm: f64,
    pub waveform: TxWaveform,
}

/// The receiving vehicle's true pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Receiver {
    /// World NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Body (FRD) to NED.
    pub att: UnitQuaternion<f64>,
}

/// Free-space path loss at range `range_m` for wavelength `lambda_m`, dB.
pub fn fspl_db(range_m: f64, lambda_m: f64) -> f64 {
    20.0 * (4.0 * std::f64::consts::PI * range_m / lambda_m).log10()
}

/// A transmitter as one frame will carry it.
#[derive(Debug, Clone, Copy)]
struct Path {
    /// Index into `FrameSynth::steer` (M entries each).
    steer_at: usize,
    waveform: TxWaveform,
}

/// Makes frames; keeps its code tables and scratch space between frames.
#[derive(Debug)]
pub struct FrameSynth {
    array: ArrayGeometry,
    snapshots: usize,
    chips_per_sample: f64,
    sample_rate_hz: f64,
    noise_dbm: f64,
    noise_std: f32,
    ground: Option<Reflectivity>,
    seed: u64,
    /// ±1 chips per code, built on first use.
    codes: BTreeMap<IfcId, Vec<f32>>,
    /// Effective steering vectors (direct + ground image) times amplitude, one
    /// block of M per path of the current frame.
    steer: Vec<C64>,
    scratch: Vec<C64>,
    /// One path's steering vector in f32, for the inner loop.
    col32: Vec<Cf32>,
    paths: Vec<Path>,
}

/// Why a transmitter cannot be synthesised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TxError {
    #[error("beacon {0} has no IFC code: {1}")]
    Code(IfcId, rf_model::IfcError),
}

impl FrameSynth {
    pub fn new(cfg: &RfConfig) -> Result<Self, RfConfigError> {
        cfg.validate()?;
        let noise_dbm = cfg.noise_dbm();
        Ok(Self {
            array: cfg.array.clone(),
            snapshots: cfg.snapshots,
            chips_per_sample: cfg.chip_rate_hz / cfg.sample_rate_hz,
            sample_rate_hz: cfg.sample_rate_hz,
            noise_dbm,
            // Per real component: σ²/2 each for circular noise of variance σ².
            noise_std: (dbm_to_mw(noise_dbm) / 2.0).sqrt() as f32,
            ground: cfg.ground_reflection,
            seed: cfg.seed,
            codes: BTreeMap::new(),
            steer: Vec::new(),
            scratch: vec![C64::new(0.0, 0.0); cfg.array.len()],
            col32: vec![Cf32::new(0.0, 0.0); cfg.array.len()],
            paths: Vec::new(),
        })
    }

    pub fn array(&self) -> &ArrayGeometry {
        &self.array
    }

    /// Noise power per element, dBm.
    pub fn noise_dbm(&self) -> f64 {
        self.noise_dbm
    }

    /// Checks that a code can be synthesised (and builds its table).
    pub fn prepare_code(&mut self, id: IfcId) -> Result<(), TxError> {
        if self.codes.contains_key(&id) {
            return Ok(());
        }
        let chips = id.chips().map_err(|e| TxError::Code(id, e))?;
        self.codes
            .insert(id, chips.iter().map(|&c| f32::from(c)).collect());
        Ok(())
    }

    /// One frame for `rx` (vehicle `rx_index`, frame `seq`) from `txs`; returns
    /// the samples and how many transmitters were above the culling threshold.
    /// Transmitters with a code that has none, a non-finite position, or at
    /// the receiver's own position are left out.
    pub fn frame(
        &mut self,
        rx_index: usize,
        seq: u32,
        rx: &Receiver,
        txs: &[Transmitter],
    ) -> (Snapshots, usize) {
        let m = self.array.len();
        let k_len = self.snapshots;
        let lambda = self.array.wavelength_m();
        let k_wave = TAU / lambda;
        let cull_dbm = self.noise_dbm - CULL_BELOW_NOISE_DB;
        // One generator per (receiver, frame): frames do not depend on history.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(
            self.seed
                ^ (rx_index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ u64::from(seq).wrapping_mul(0xD1B5_4A32_D192_ED03),
        );

        self.steer.clear();
        self.paths.clear();
        let rx_height_m = -rx.pos_ned_m.z;
        for tx in txs {
            if !finite3(&tx.pos_ned_m) || !tx.power_dbm.is_finite() {
                continue;
            }
            if let TxWaveform::Ifc(id) = tx.waveform
                && self.prepare_code(id).is_err()
            {
                continue;
            }
            let d_ned = tx.pos_ned_m - rx.pos_ned_m;
            let range_m = d_ned.norm();
            if range_m < MIN_RANGE_M {
                continue;
            }
            let p_rx_dbm = tx.power_dbm - fspl_db(range_m, lambda);
            if p_rx_dbm < cull_dbm {
                continue;
            }
            let amp = dbm_to_mw(p_rx_dbm).sqrt();
            let carrier = C64::from_polar(amp, rng.random_range(0.0..TAU));
            let at = self.steer.len();
            self.steer.resize(at + m, C64::new(0.0, 0.0));
            let u_body = rx.att.inverse_transform_vector(&(d_ned / range_m));
            self.array
                .steering_into(&u_body, &mut self.steer[at..at + m]);
            let tx_height_m = -tx.pos_ned_m.z;
            if let Some(refl) = self.ground
                && tx_height_m > 0.0
                && rx_height_m > 0.0
            {
                // The image below the ground plane (world down = 0).
                let img = Vector3::new(tx.pos_ned_m.x, tx.pos_ned_m.y, -tx.pos_ned_m.z);
                let d_img = img - rx.pos_ned_m;
                let img_range_m = d_img.norm();
                let horiz_m = d_img.xy().norm();
                let grazing_rad = (rx_height_m + tx_height_m).atan2(horiz_m);
                let gamma = refl.coefficient(grazing_rad, lambda);
                let gain = gamma
                    * (range_m / img_range_m)
                    * C64::from_polar(1.0, -k_wave * (img_range_m - range_m));
                let u_img = rx.att.inverse_transform_vector(&(d_img / img_range_m));
                self.array.steering_into(&u_img, &mut self.scratch);
                for (a, b) in self.steer[at..at + m].iter_mut().zip(&self.scratch) {
                    *a += b * gain;
                }
            }
            for a in &mut self.steer[at..at + m] {
                *a *= carrier;
            }
            self.paths.push(Path {
                steer_at: at,
                waveform: tx.waveform,
            });
        }

        let mut out = Snapshots::from_element(m, k_len, Cf32::new(0.0, 0.0));
        let data = out.as_mut_slice();
        let col32 = &mut self.col32;
        for p in &self.paths {
            for (c, a) in col32
                .iter_mut()
                .zip(&self.steer[p.steer_at..p.steer_at + m])
            {
                *c = Cf32::new(a.re as f32, a.im as f32);
            }
            match p.waveform {
                TxWaveform::Ifc(id) => {
                    let Some(chips) = self.codes.get(&id) else {
                        continue;
                    };
                    let phase0 = rng.random_range(0.0..CODE_LEN as f64);
                    for (k, col) in data.chunks_exact_mut(m).enumerate() {
                        let t = phase0 + k as f64 * self.chips_per_sample;
                        let s = chips[(t as usize) % CODE_LEN];
                        for (x, c) in col.iter_mut().zip(col32.iter()) {
                            *x += c * s;
                        }
                    }
                }
                TxWaveform::Tone { freq_offset_hz } => {
                    let step = TAU * freq_offset_hz / self.sample_rate_hz;
                    for (k, col) in data.chunks_exact_mut(m).enumerate() {
                        // Phase from the index, not a running product: exact at any K.
                        let (s, c) = ((k as f64 * step) % TAU).sin_cos();
                        let r = Cf32::new(c as f32, s as f32);
                        for (x, a) in col.iter_mut().zip(col32.iter()) {
                            *x += a * r;
                        }
                    }
                }
            }
        }
        let sd = self.noise_std;
        for x in data.iter_mut() {
            let re: f32 = rng.sample(StandardNormal);
            let im: f32 = rng.sample(StandardNormal);
            *x += Cf32::new(re * sd, im * sd);
        }
        (out, self.paths.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rf_model::Direction;

    fn cfg(ground: bool) -> RfConfig {
        RfConfig {
            ground_reflection: ground.then_some(super::super::config::AVERAGE_GROUND),
            ..RfConfig::default()
        }
    }

    fn covariance(x: &Snapshots) -> DMatrix<C64> {
        let xd = x.map(|c| C64::new(f64::from(c.re), f64::from(c.im)));
        &xd * xd.adjoint() / C64::new(x.ncols() as f64, 0.0)
    }

    /// |aᴴv|²/|a|² for the dominant eigenvector v of the sample covariance.
    fn alignment(x: &Snapshots, a: &DVector<C64>) -> f64 {
        let r = covariance(x);
        // Power iteration: the dominant eigenvalue is far above the rest here.
        let mut v = DVector::from_element(r.nrows(), C64::new(1.0, 0.0));
        for _ in 0..200 {
            v = &r * &v;
            let n = v.norm();
            v /= C64::new(n, 0.0);
        }
        (a.adjoint() * &v)[0].norm_sqr() / a.norm_squared()
    }

    fn mean_power_dbm(x: &Snapshots) -> f64 {
        let p: f64 = x.iter().map(|c| f64::from(c.norm_sqr())).sum::<f64>() / x.len() as f64;
        10.0 * p.log10()
    }

    const BEACON: TxWaveform = TxWaveform::Ifc(IfcId { tier: 1, group: 0 });

    #[test]
    fn the_direction_is_rotated_into_the_body_frame_and_the_power_is_ptx_minus_fspl() {
        let mut s = FrameSynth::new(&cfg(false)).expect("config");
        // The transmitter 20 m north and 5 m up; the receiver yawed 90° (facing
        // east), so it is on the receiver's left (az 270°), 14° up.
        let rx = Receiver {
            pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
            att: UnitQuaternion::from_euler_angles(0.0, 0.0, 90f64.to_radians()),
        };
        let tx = Transmitter {
            pos_ned_m: Vector3::new(20.0, 0.0, -15.0),
            power_dbm: 0.0,
            waveform: BEACON,
        };
        let (x, used) = s.frame(0, 7, &rx, &[tx]);
        assert_eq!(used, 1);
        assert_eq!(x.shape(), (16, 256));
        let el = (5.0f64).atan2(20.0).to_degrees();
        let a = s.array().steering(&Direction::new(270.0, el));
        // Fails for the unrotated direction (az 0): checked below.
        assert!(alignment(&x, &a) > 0.99, "{}", alignment(&x, &a));
        let wrong = s.array().steering(&Direction::new(0.0, el));
        assert!(alignment(&x, &wrong) < 0.5);
        // 20.6 m at 2.4 GHz: FSPL 66.3 dB; noise −105 dBm is negligible.
        let want = -fspl_db(20.0f64.hypot(5.0), s.array().wavelength_m());
        let got = mean_power_dbm(&x);
        assert!((got - want).abs() < 0.2, "{got} vs {want} dBm");
    }

    #[test]
    fn noise_alone_is_kt_b_plus_nf_and_far_weak_sources_are_culled() {
        let mut s = FrameSynth::new(&cfg(true)).expect("config");
        let rx = Receiver {
            pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
            att: UnitQuaternion::identity(),
        };
        // −174 + 63 + 6 = −105 dBm; 4096 samples: ±0.1 dB.
        let (x, used) = s.frame(0, 0, &rx, &[]);
        assert_eq!(used, 0);
        assert!(
            (mean_power_dbm(&x) - -105.0).abs() < 0.15,
            "{}",
            mean_power_dbm(&x)
        );
        // −80 dBm at 1000 km: 160 dB of path loss puts it 135 dB under the noise.
        let far = Transmitter {
            pos_ned_m: Vector3::new(1.0e6, 0.0, -10.0),
            power_dbm: -80.0,
            waveform: BEACON,
        };
        assert_eq!(s.frame(0, 0, &rx, &[far]).1, 0);
        // A code that does not exist is left out, not a panic.
        let bogus = Transmitter {
            waveform: TxWaveform::Ifc(IfcId {
                tier: 99,
                group: 99,
            }),
            pos_ned_m: Vector3::new(5.0, 0.0, -10.0),
            power_dbm: 0.0,
        };
        assert_eq!(s.frame(0, 0, &rx, &[bogus]).1, 0);
    }

    #[test]
    fn the_ground_image_arrives_from_below_with_the_reflection_gain_and_phase() {
        let rx = Receiver {
            pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
            att: UnitQuaternion::identity(),
        };
        let tx = Transmitter {
            pos_ned_m: Vector3::new(30.0, 0.0, -10.0),
            power_dbm: 0.0,
            waveform: BEACON,
        };
        let mirror = RfConfig {
            ground_reflection: Some(Reflectivity::Coefficient(C64::new(-1.0, 0.0))),
            ..RfConfig::default()
        };
        let mut s = FrameSynth::new(&mirror).expect("config");
        let (x, _) = s.frame(0, 3, &rx, &[tx]);
        // Direct path at el 0, R = 30 m; image 20 m below: R' = √(30² + 20²),
        // el −33.7°, gain −1·(R/R')·e^(−jk(R'−R)).
        let (r, r_img) = (30.0f64, 30.0f64.hypot(20.0));
        let lambda = s.array().wavelength_m();
        let gain = -(r / r_img) * C64::from_polar(1.0, -TAU / lambda * (r_img - r));
        let direct = s.array().steering(&Direction::new(0.0, 0.0));
        let image_el = -(20.0f64.atan2(30.0)).to_degrees();
        let image = s.array().steering(&Direction::new(0.0, image_el));
        let total = &direct + &image * gain;
        let on_total = alignment(&x, &total);
        let on_direct = alignment(&x, &direct);
        assert!(on_total > 0.99, "{on_total}");
        assert!(on_direct < 0.9, "{on_direct}");
        // Received power follows |a_total|²/M (two-ray interference).
        let want = 10.0 * (total.norm_squared() / 16.0).log10() - fspl_db(r, lambda);
        let got = mean_power_dbm(&x);
        assert!((got - want).abs() < 0.2, "{got} vs {want} dBm");
        // Same seed and frame, same samples; the next frame differs.
        let (again, _) = s.frame(0, 3, &rx, &[tx]);
        assert_eq!(again, x);
        let (other, _) = s.frame(0, 4, &rx, &[tx]);
        assert_ne!(other, x);
        // No reflection for a receiver on the ground.
        let grounded = Receiver {
            pos_ned_m: Vector3::zeros(),
            ..rx
        };
        let (y, _) = s.frame(0, 3, &grounded, &[tx]);
        let to_tx = s
            .array()
            .steering(&Direction::new(0.0, (10.0f64).atan2(30.0).to_degrees()));
        assert!(alignment(&y, &to_tx) > 0.99);
    }
}
