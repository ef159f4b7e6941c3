//! The navigation estimate the flight controller flies on ([`NavState`]).
//!
//! What a tuned EKF gives a real autopilot, built from the truth and the GPS:
//! - Attitude: truth rotated by a small, slowly wandering error (Gauss–Markov, σ
//!   0.1° about roll and pitch, 0.5° about yaw, τ 60 s: a good EKF with a compass).
//! - Rates: truth plus gyro white noise (σ 0.002 rad/s per sample).
//! - Acceleration: truth plus accelerometer white noise (σ 0.05 m/s² per sample).
//! - Height: a barometer (white σ 0.1 m per sample, drift σ 0.3 m with τ 600 s),
//!   fused every step with a 2 rad/s complementary crossover, as EKF3 uses the baro
//!   for height by default (EK3_SRC1_POSZ = 1); GPS height is not used.
//! - Position and velocity: a complementary filter. Each step predicts with the
//!   measured acceleration; each GPS fix corrects horizontal position and the
//!   velocity. The fix describes the vehicle
//!   `lag_s` ago, so the innovation is formed against the estimate saved at the
//!   instant the fix was measured (as EKF3 fuses delayed GPS against its delayed
//!   state), then applied to the current estimate. Gains: position 0.08 per fix,
//!   velocity 0.1 from the velocity innovation and 0.01 s⁻¹ from the position
//!   innovation — a time constant of about 2.5 s at 5 Hz, so white GPS noise is
//!   smoothed (to ≈ 0.05 m) while the slowly wandering bias passes through, as it
//!   does on a real vehicle. The
//!   difference between estimate and truth is then mainly the GPS error.
//!
//! [`NavSource::Truth`] bypasses all of that (for tests and tuning).

use super::copter::RigidBodyState;
use super::gps::{GpsEvent, GpsFix};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::VecDeque;

/// The navigation estimate (what an EKF would give), not necessarily the true
/// state: the flight controller's and the autopilot's view of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// Position, metres, local NED from home.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, m/s, NED.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude, body FRD → NED.
    pub att: UnitQuaternion<f64>,
    /// Body rates, rad/s, FRD.
    pub rate_frd_radps: Vector3<f64>,
    /// Acceleration, m/s², NED (what the EKF's corrected accelerometers give).
    pub accel_ned_mss: Vector3<f64>,
    /// True when the vehicle rests on the ground.
    pub landed: bool,
}

/// Where the controller's navigation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavSource {
    /// The true state, error-free.
    Truth,
    /// GPS-aided estimate (the realistic case).
    Gps,
}

const ATT_SIGMA_RP_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;
const ATT_SIGMA_YAW_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;
const ATT_TAU_S: f64 = 60.0;
const GYRO_SIGMA_RADPS: f64 = 0.002;
const ACCEL_SIGMA_MSS: f64 = 0.05;
const K_POS: f64 = 0.08;
const K_VEL: f64 = 0.1;
const K_VEL_FROM_POS_PER_S: f64 = 0.01;
const BARO_WHITE_M: f64 = 0.1;
const BARO_DRIFT_M: f64 = 0.3;
const BARO_TAU_S: f64 = 600.0;
/// Baro crossover 2 rad/s, damping 0.7: position gain 2ζω, velocity gain ω².
const K_BARO_POS_PER_S: f64 = 2.8;
const K_BARO_VEL_PER_S2: f64 = 4.0;

/// The estimator of one vehicle.
#[derive(Debug, Clone)]
pub struct NavFilter {
    source: NavSource,
    pos_ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    att_err_rad: Vector3<f64>,
    baro_drift_m: f64,
    att_err_q: UnitQuaternion<f64>,
    /// Time since the slow error processes were last advanced, s.
    slow_pending_s: f64,
    /// Estimates saved at GPS measurement instants: (time, pos, vel).
    history: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>,
    aligned: bool,
    rng: ChaCha8Rng,
    out: NavState,
}

impl NavFilter {
    /// An estimator starting at the true state (an EKF aligned on the ground).
    pub fn new(source: NavSource, truth: &RigidBodyState, seed: u64) -> Self {
        let mut f = Self {
            source,
            pos_ned_m: truth.pos_ned_m,
            vel_ned_mps: truth.vel_ned_mps,
            att_err_rad: Vector3::zeros(),
            baro_drift_m: 0.0,
            att_err_q: UnitQuaternion::identity(),
            slow_pending_s: 0.0,
            history: VecDeque::with_capacity(8),
            aligned: source == NavSource::Truth,
            rng: ChaCha8Rng::seed_from_u64(seed),
            out: truth_nav(truth),
        };
        f.out = f.compose(truth);
        f
    }

    /// Source.
    pub fn source(&self) -> NavSource {
        self.source
    }

    /// The estimate.
    pub fn nav(&self) -> &NavState {
        &self.out
    }

    /// Advance with the body state after a step and the GPS event of that step.
    pub fn step(&mut self, dt_s: f64, truth: &RigidBodyState, gps: &GpsEvent) {
        if self.source == NavSource::Truth {
            self.out = truth_nav(truth);
            return;
        }
        let mut n = || self.rng.sample::<f64, _>(StandardNormal);
        let accel = truth.accel_ned_mss + Vector3::new(n(), n(), n()) * ACCEL_SIGMA_MSS;
        if truth.landed {
            // On the ground the EKF knows the vehicle is still (zero-velocity update).
            self.vel_ned_mps = Vector3::zeros();
        } else {
            self.pos_ned_m += self.vel_ned_mps * dt_s + 0.5 * accel * dt_s * dt_s;
            self.vel_ned_mps += accel * dt_s;
        }
        // The attitude error and the baro drift wander over tens of seconds: advance
        // them at 10 Hz (exact Gauss–Markov steps over the elapsed time).
        self.slow_pending_s += dt_s;
        if self.slow_pending_s >= 0.1 {
            let dt = std::mem::take(&mut self.slow_pending_s);
            let a = (-dt / ATT_TAU_S).exp();
            let k = (1.0 - a * a).sqrt();
            let mut n = || self.rng.sample::<f64, _>(StandardNormal);
            self.att_err_rad = Vector3::new(
                a * self.att_err_rad.x + k * ATT_SIGMA_RP_RAD * n(),
                a * self.att_err_rad.y + k * ATT_SIGMA_RP_RAD * n(),
                a * self.att_err_rad.z + k * ATT_SIGMA_YAW_RAD * n(),
            );
            self.att_err_q = UnitQuaternion::from_scaled_axis(self.att_err_rad);
            let b = (-dt / BARO_TAU_S).exp();
            self.baro_drift_m = b * self.baro_drift_m + (1.0 - b * b).sqrt() * BARO_DRIFT_M * n();
        }
        // Barometric height (down), fused every step.
        let mut n = || self.rng.sample::<f64, _>(StandardNormal);
        let baro_down_m = truth.pos_ned_m.z + self.baro_drift_m + BARO_WHITE_M * n();
        let dz = baro_down_m - self.pos_ned_m.z;
        self.pos_ned_m.z += K_BARO_POS_PER_S * dt_s * dz;
        if !truth.landed {
            self.vel_ned_mps.z += K_BARO_VEL_PER_S2 * dt_s * dz;
        }
        if gps.sampled {
            self.history
                .push_back((truth.time_s, self.pos_ned_m, self.vel_ned_mps));
            if self.history.len() > 16 {
                self.history.pop_front();
            }
        }
        if let Some(fix) = &gps.reported {
            self.fuse(fix);
        }
        self.out = self.compose(truth);
        self.out.accel_ned_mss = accel;
    }

    fn fuse(&mut self, fix: &GpsFix) {
        if !self.aligned {
            // The first fix sets the estimate, as the EKF does when it starts using GPS.
            self.pos_ned_m.x = fix.pos_ned_m.x;
            self.pos_ned_m.y = fix.pos_ned_m.y;
            self.vel_ned_mps = fix.vel_ned_mps;
            self.aligned = true;
            self.history.clear();
            return;
        }
        while let Some(&(t, _, _)) = self.history.front() {
            if t < fix.time_s - 1e-9 {
                self.history.pop_front();
            } else {
                break;
            }
        }
        let (then_pos, then_vel) = match self.history.front() {
            Some(&(t, p, v)) if (t - fix.time_s).abs() < 1e-6 => (p, v),
            _ => (self.pos_ned_m, self.vel_ned_mps),
        };
        // Horizontal only: height comes from the barometer.
        let mut dp = fix.pos_ned_m - then_pos;
        dp.z = 0.0;
        let dv = fix.vel_ned_mps - then_vel;
        self.pos_ned_m += dp * K_POS;
        self.vel_ned_mps += dv * K_VEL + dp * K_VEL_FROM_POS_PER_S;
        // The saved estimates move with the correction so later fixes compare fairly.
        for h in self.history.iter_mut() {
            h.1 += dp * K_POS;
            h.2 += dv * K_VEL + dp * K_VEL_FROM_POS_PER_S;
        }
    }

    fn compose(&mut self, truth: &RigidBodyState) -> NavState {
        if self.source == NavSource::Truth {
            return truth_nav(truth);
        }
        let mut n = || self.rng.sample::<f64, _>(StandardNormal);
        let gyro = Vector3::new(n(), n(), n()) * GYRO_SIGMA_RADPS;
        NavState {
            pos_ned_m: self.pos_ned_m,
            vel_ned_mps: self.vel_ned_mps,
            att: self.att_err_q * truth.att,
            rate_frd_radps: truth.rate_frd_radps + gyro,
            accel_ned_mss: truth.accel_ned_mss,
            landed: truth.landed,
        }
    }
}

/// The true state as a navigation estimate.
pub fn truth_nav(s: &RigidBodyState) -> NavState {
    NavState {
        pos_ned_m: s.pos_ned_m,
        vel_ned_mps: s.vel_ned_mps,
        att: s.att,
        rate_frd_radps: s.rate_frd_radps,
        accel_ned_mss: s.accel_ned_mss,
        landed: s.landed,
    }
}
