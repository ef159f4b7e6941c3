//! GPS receivers: rate, lag, a wandering bias with a common-mode part shared by
//! nearby vehicles, white noise, fix quality. Seeded: the same seeds give the same fixes.
//!
//! Error model per axis (north, east, down): `error = common + private + white`.
//! - `common`: a first-order Gauss–Markov process (a random walk pulled back to
//!   zero with time constant τ) in one [`GpsCommonMode`] that every receiver of a
//!   world samples. It stands for the errors that nearby receivers tracking the
//!   same satellites share (satellite clock and ephemeris, ionospheric and
//!   tropospheric delay), which decorrelate only over tens of kilometres.
//! - `private`: the same kind of process per receiver (multipath, receiver noise
//!   after smoothing), shorter τ.
//! - `white`: independent per fix.
//!
//! Default (non-RTK single-frequency receiver, u-blox M8/M9 class): common σ 0.9 m
//! horizontal / 1.5 m vertical per axis with τ = 300 s, private σ 0.35 m / 0.6 m with
//! τ = 60 s, white σ 0.25 m / 0.4 m, velocity white σ 0.08 m/s / 0.12 m/s; 5 Hz, 0.2 s
//! lag, 12 satellites, HDOP 0.9. Sources and reasoning: u-blox M8N datasheet CEP
//! 2.5 m (≈ 1.2 m 1-σ per horizontal axis in total: √(0.9² + 0.35² + 0.25²) ≈ 1.0 m)
//! and velocity accuracy 0.05 m/s; the GPS SPS Performance Standard (2020) for the
//! dominant satellite-side errors; relative-positioning studies of nearby
//! low-cost receivers showing that most of the absolute error is common to
//! receivers within a few hundred metres (the relative error is ~0.5 m); SIM_GPS_LAG
//! of ArduPilot SITL defaults to 100–200 ms. The numbers are engineering estimates
//! within those bounds, not a fit to one receiver.
//!
//! RTK (fixed): common σ 0.005 m / 0.01 m (the base station removes the shared
//! errors), private 0.005 m / 0.01 m, white 0.01 m / 0.02 m, velocity 0.02 m/s; 10 Hz,
//! 0.1 s lag, fix type 6 (RTK fixed), 20 satellites, HDOP 0.6.

use super::copter::RigidBodyState;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rf_model::geo::{GeoPoint, LocalFrame};
use std::collections::VecDeque;

/// MAVLink GPS_FIX_TYPE values used here.
pub mod fix_type {
    /// No fix.
    pub const NO_FIX: u8 = 1;
    /// 3-D fix.
    pub const FIX_3D: u8 = 3;
    /// RTK fixed integer solution.
    pub const RTK_FIXED: u8 = 6;
}

/// One Gauss–Markov process per axis: σ (horizontal per axis, vertical) and τ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkovSpec {
    /// Standard deviation per horizontal axis, m.
    pub sigma_h_m: f64,
    /// Standard deviation, vertical, m.
    pub sigma_v_m: f64,
    /// Correlation time, s.
    pub tau_s: f64,
}

/// A receiver's characteristics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsPreset {
    /// Fix rate, Hz.
    pub rate_hz: f64,
    /// Delay from measurement to report, s.
    pub lag_s: f64,
    /// Private (per receiver) bias.
    pub private: MarkovSpec,
    /// White position noise per horizontal axis, m.
    pub white_h_m: f64,
    /// White position noise, vertical, m.
    pub white_v_m: f64,
    /// White velocity noise per horizontal axis, m/s.
    pub vel_white_h_mps: f64,
    /// White velocity noise, vertical, m/s.
    pub vel_white_v_mps: f64,
    /// Reported fix type (see [`fix_type`]).
    pub fix_type: u8,
    /// Reported satellites.
    pub num_sats: u8,
    /// Reported horizontal dilution of precision.
    pub hdop: f64,
    /// Reported vertical dilution of precision.
    pub vdop: f64,
}

impl GpsPreset {
    /// Non-RTK receiver (see the module notes for the numbers).
    pub fn default_receiver() -> Self {
        Self {
            rate_hz: 5.0,
            lag_s: 0.2,
            private: MarkovSpec {
                sigma_h_m: 0.35,
                sigma_v_m: 0.6,
                tau_s: 60.0,
            },
            white_h_m: 0.25,
            white_v_m: 0.4,
            vel_white_h_mps: 0.08,
            vel_white_v_mps: 0.12,
            fix_type: fix_type::FIX_3D,
            num_sats: 12,
            hdop: 0.9,
            vdop: 1.4,
        }
    }

    /// RTK-fixed receiver.
    pub fn rtk() -> Self {
        Self {
            rate_hz: 10.0,
            lag_s: 0.1,
            private: MarkovSpec {
                sigma_h_m: 0.005,
                sigma_v_m: 0.01,
                tau_s: 60.0,
            },
            white_h_m: 0.01,
            white_v_m: 0.02,
            vel_white_h_mps: 0.02,
            vel_white_v_mps: 0.03,
            fix_type: fix_type::RTK_FIXED,
            num_sats: 20,
            hdop: 0.6,
            vdop: 0.9,
        }
    }
}

/// Common-mode settings matching [`GpsPreset::default_receiver`].
pub fn default_common_mode() -> MarkovSpec {
    MarkovSpec {
        sigma_h_m: 0.9,
        sigma_v_m: 1.5,
        tau_s: 300.0,
    }
}

/// Common-mode settings matching [`GpsPreset::rtk`].
pub fn rtk_common_mode() -> MarkovSpec {
    MarkovSpec {
        sigma_h_m: 0.005,
        sigma_v_m: 0.01,
        tau_s: 300.0,
    }
}

#[derive(Debug, Clone)]
struct Markov3 {
    x: Vector3<f64>,
    spec: MarkovSpec,
}

impl Markov3 {
    /// Started from its stationary distribution, so there is no warm-up.
    fn new(spec: MarkovSpec, rng: &mut ChaCha8Rng) -> Self {
        let x = Vector3::new(
            spec.sigma_h_m * rng.sample::<f64, _>(StandardNormal),
            spec.sigma_h_m * rng.sample::<f64, _>(StandardNormal),
            spec.sigma_v_m * rng.sample::<f64, _>(StandardNormal),
        );
        Self { x, spec }
    }

    fn step(&mut self, dt_s: f64, rng: &mut ChaCha8Rng) {
        let a = (-dt_s / self.spec.tau_s).exp();
        let k = (1.0 - a * a).sqrt();
        self.x.x = a * self.x.x + k * self.spec.sigma_h_m * rng.sample::<f64, _>(StandardNormal);
        self.x.y = a * self.x.y + k * self.spec.sigma_h_m * rng.sample::<f64, _>(StandardNormal);
        self.x.z = a * self.x.z + k * self.spec.sigma_v_m * rng.sample::<f64, _>(StandardNormal);
    }
}

/// The error that receivers in one area share. Step it once per world step; every
/// receiver reads it when it takes a fix.
#[derive(Debug, Clone)]
pub struct GpsCommonMode {
    bias: Markov3,
    rng: ChaCha8Rng,
}

impl GpsCommonMode {
    /// A common-mode process with its own random stream.
    pub fn new(spec: MarkovSpec, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Self {
            bias: Markov3::new(spec, &mut rng),
            rng,
        }
    }

    /// Advance by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        self.bias.step(dt_s, &mut self.rng);
    }

    /// Current shared error, m, NED.
    pub fn bias_ned_m(&self) -> Vector3<f64> {
        self.bias.x
    }
}

/// One reported fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// When the position was measured, s of simulated time (reported `lag_s` later).
    pub time_s: f64,
    /// Measured position, m, local NED of the receiver's home.
    pub pos_ned_m: Vector3<f64>,
    /// Measured position, WGS-84.
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
    /// Measured velocity, m/s, NED.
    pub vel_ned_mps: Vector3<f64>,
    /// MAVLink GPS_FIX_TYPE.
    pub fix_type: u8,
    /// Satellites used.
    pub num_sats: u8,
    /// Horizontal accuracy estimate (1 σ), m.
    pub eph_m: f64,
    /// Vertical accuracy estimate (1 σ), m.
    pub epv_m: f64,
    /// Dilutions of precision as GPS_RAW_INT reports them (×100 there).
    pub hdop: f64,
    pub vdop: f64,
}

/// What a receiver did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GpsEvent {
    /// A measurement was taken this step (reported `lag_s` later).
    pub sampled: bool,
    /// A fix was reported this step.
    pub reported: Option<GpsFix>,
}

/// One vehicle's receiver.
#[derive(Debug, Clone)]
pub struct GpsReceiver {
    preset: GpsPreset,
    frame: LocalFrame,
    private: Markov3,
    rng: ChaCha8Rng,
    next_sample_s: f64,
    last_sample_s: f64,
    pending: VecDeque<GpsFix>,
    latest: Option<GpsFix>,
    eph_m: f64,
    epv_m: f64,
    glitch: Option<GpsGlitch>,
}

/// A fault: an offset added to every position the receiver measures during a
/// span of time (a multipath jump or spoofing, as SIM_GPS_GLITCH_* in
/// ArduPilot SITL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsGlitch {
    /// Added to the measured position, m, NED.
    pub offset_ned_m: Vector3<f64>,
    /// Start, s of simulated time.
    pub start_s: f64,
    /// End (exclusive), s of simulated time.
    pub end_s: f64,
}

impl GpsReceiver {
    /// A receiver whose local NED frame is about `home`.
    pub fn new(preset: GpsPreset, common: &MarkovSpec, home: GeoPoint, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let private = Markov3::new(preset.private, &mut rng);
        let total = |a: f64, b: f64, c: f64| (a * a + b * b + c * c).sqrt();
        Self {
            eph_m: total(common.sigma_h_m, preset.private.sigma_h_m, preset.white_h_m)
                * std::f64::consts::SQRT_2,
            epv_m: total(common.sigma_v_m, preset.private.sigma_v_m, preset.white_v_m),
            preset,
            frame: LocalFrame::new(home),
            private,
            rng,
            next_sample_s: 0.0,
            last_sample_s: 0.0,
            pending: VecDeque::with_capacity(4),
            latest: None,
            glitch: None,
        }
    }

    /// Schedules a glitch (replacing any earlier one): fixes measured in
    /// `[start_s, end_s)` carry its offset, and still arrive after the lag.
    pub fn set_glitch(&mut self, glitch: Option<GpsGlitch>) {
        self.glitch = glitch;
    }

    /// The glitch scheduled, if any.
    pub fn glitch(&self) -> Option<&GpsGlitch> {
        self.glitch.as_ref()
    }

    /// Characteristics.
    pub fn preset(&self) -> &GpsPreset {
        &self.preset
    }

    /// Change rate, lag, noise or reported fields in flight (ArduPilot's SIM_GPS_*).
    /// The private bias process keeps its state; the reported eph/epv follow the new
    /// white noise.
    pub fn set_preset(&mut self, preset: GpsPreset) {
        let sq = |x: f64| x * x;
        let eph2 = sq(self.eph_m / std::f64::consts::SQRT_2) - sq(self.preset.white_h_m)
            + sq(preset.white_h_m);
        let epv2 = sq(self.epv_m) - sq(self.preset.white_v_m) + sq(preset.white_v_m);
        self.eph_m = eph2.max(0.0).sqrt() * std::f64::consts::SQRT_2;
        self.epv_m = epv2.max(0.0).sqrt();
        self.preset = preset;
    }

    /// The last reported fix.
    pub fn latest(&self) -> Option<&GpsFix> {
        self.latest.as_ref()
    }

    /// Advance to the body's time: measure when a fix is due, report fixes whose lag
    /// has passed.
    pub fn step(&mut self, truth: &RigidBodyState, common: &GpsCommonMode) -> GpsEvent {
        let t = truth.time_s;
        let mut ev = GpsEvent::default();
        if t + 1e-9 >= self.next_sample_s {
            self.next_sample_s += 1.0 / self.preset.rate_hz;
            if self.next_sample_s < t {
                self.next_sample_s = t + 1.0 / self.preset.rate_hz;
            }
            // The private bias only matters at fixes: advance it over the interval.
            self.private.step(t - self.last_sample_s, &mut self.rng);
            self.last_sample_s = t;
            let p = &self.preset;
            let mut n = || self.rng.sample::<f64, _>(StandardNormal);
            let white = Vector3::new(p.white_h_m * n(), p.white_h_m * n(), p.white_v_m * n());
            let vel_noise = Vector3::new(
                p.vel_white_h_mps * n(),
                p.vel_white_h_mps * n(),
                p.vel_white_v_mps * n(),
            );
            let glitch = self
                .glitch
                .filter(|g| t + 1e-9 >= g.start_s && t + 1e-9 < g.end_s)
                .map_or_else(Vector3::zeros, |g| g.offset_ned_m);
            let pos = truth.pos_ned_m + common.bias_ned_m() + self.private.x + white + glitch;
            let geo = self.frame.geo_of(&pos);
            self.pending.push_back(GpsFix {
                time_s: t,
                pos_ned_m: pos,
                lat_deg: geo.lat_deg,
                lon_deg: geo.lon_deg,
                alt_m: geo.alt_m,
                vel_ned_mps: truth.vel_ned_mps + vel_noise,
                fix_type: p.fix_type,
                num_sats: p.num_sats,
                eph_m: self.eph_m,
                epv_m: self.epv_m,
                hdop: p.hdop,
                vdop: p.vdop,
            });
            ev.sampled = true;
        }
        while let Some(f) = self.pending.front() {
            if f.time_s + self.preset.lag_s <= t + 1e-9 {
                let f = *f;
                self.pending.pop_front();
                self.latest = Some(f);
                ev.reported = Some(f);
            } else {
                break;
            }
        }
        ev
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    const HOME: GeoPoint = GeoPoint {
        lat_deg: -35.363261,
        lon_deg: 149.165230,
        alt_m: 584.0,
    };

    fn still(t: f64) -> RigidBodyState {
        RigidBodyState {
            time_s: t,
            pos_ned_m: Vector3::new(10.0, -5.0, -20.0),
            vel_ned_mps: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            rate_frd_radps: Vector3::zeros(),
            accel_ned_mss: Vector3::zeros(),
            motor_thrust_n: [0.0; 4],
            landed: false,
        }
    }

    /// Run `secs` of two receivers side by side; returns their fixes.
    fn run(
        preset: GpsPreset,
        common: MarkovSpec,
        secs: f64,
        seed: u64,
    ) -> (Vec<GpsFix>, Vec<GpsFix>) {
        let dt = 0.0025;
        let mut cm = GpsCommonMode::new(common, seed);
        let mut a = GpsReceiver::new(preset, &common, HOME, seed + 1);
        let mut b = GpsReceiver::new(preset, &common, HOME, seed + 2);
        let (mut fa, mut fb) = (vec![], vec![]);
        for k in 1..=(secs / dt) as usize {
            cm.step(dt);
            let s = still(k as f64 * dt);
            fa.extend(a.step(&s, &cm).reported);
            fb.extend(b.step(&s, &cm).reported);
        }
        (fa, fb)
    }

    #[test]
    fn rate_and_lag() {
        let (f, _) = run(
            GpsPreset::default_receiver(),
            default_common_mode(),
            10.0,
            1,
        );
        // 5 Hz for 10 s, the last 0.2 s still in flight.
        assert!((48..=50).contains(&f.len()), "{}", f.len());
        let d: Vec<f64> = f.windows(2).map(|w| w[1].time_s - w[0].time_s).collect();
        // Fixes are taken on physics steps, so an interval may be one step (2.5 ms) short.
        assert!(d.iter().all(|x| (x - 0.2).abs() <= 0.0025 + 1e-9), "{d:?}");
    }

    #[test]
    fn error_is_metre_level_and_mostly_common() {
        // Hour-long run so the 300 s common mode is sampled ~12 times; the
        // tolerances below are ~3 σ of those estimates.
        let (fa, fb) = run(
            GpsPreset::default_receiver(),
            default_common_mode(),
            3600.0,
            11,
        );
        let truth = still(0.0).pos_ned_m;
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let abs_n: Vec<f64> = fa.iter().map(|f| f.pos_ned_m.x - truth.x).collect();
        let rel_n: Vec<f64> = fa
            .iter()
            .zip(&fb)
            .map(|(a, b)| a.pos_ned_m.x - b.pos_ned_m.x)
            .collect();
        let (a, r) = (rms(&abs_n), rms(&rel_n));
        assert!((0.4..2.0).contains(&a), "absolute north error rms {a}");
        // Relative error between two receivers: √2·√(0.35² + 0.25²) ≈ 0.6 m.
        assert!((0.3..0.9).contains(&r), "relative north error rms {r}");
        let f = fa[0];
        assert_eq!((f.fix_type, f.num_sats), (fix_type::FIX_3D, 12));
        let p = rf_model::geo::LocalFrame::new(HOME)
            .ned_of(&GeoPoint::new(f.lat_deg, f.lon_deg, f.alt_m));
        assert!(
            (p - f.pos_ned_m).norm() < 1e-3,
            "lat/lon/alt agree with NED"
        );
    }

    #[test]
    fn rtk_is_centimetre_level() {
        let (fa, _) = run(GpsPreset::rtk(), rtk_common_mode(), 120.0, 5);
        let truth = still(0.0).pos_ned_m;
        let worst = fa
            .iter()
            .map(|f| (f.pos_ned_m - truth).norm())
            .fold(0.0, f64::max);
        // 5 σ of the combined ~2 cm 3-D error.
        assert!(worst < 0.1, "{worst}");
        assert_eq!(fa[0].fix_type, fix_type::RTK_FIXED);
    }

    #[test]
    fn same_seed_same_fixes() {
        let a = run(GpsPreset::default_receiver(), default_common_mode(), 5.0, 9);
        let b = run(GpsPreset::default_receiver(), default_common_mode(), 5.0, 9);
        assert_eq!(a.0, b.0);
        let c = run(
            GpsPreset::default_receiver(),
            default_common_mode(),
            5.0,
            10,
        );
        assert_ne!(a.0, c.0);
    }
}
