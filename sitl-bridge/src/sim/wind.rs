//! Wind: steady wind, scheduled gusts and Dryden turbulence.
//!
//! - Steady: speed and the direction it blows *from*, degrees clockwise from north,
//!   as ArduPilot SITL's SIM_WIND_SPD and SIM_WIND_DIR.
//! - Gusts: a scheduled "1 − cos" gust (the shape of MIL-F-8785C's discrete gust):
//!   it rises from zero to its peak vector and back over its duration.
//! - Turbulence: Dryden, MIL-F-8785C low-altitude form (below 1000 ft): vertical
//!   intensity σ_w (SIM_WIND_TURB's role; this is its value in m/s), horizontal
//!   intensity σ_u = σ_v = σ_w / (0.177 + 0.000823·h)^0.4, scale lengths L_w = h and
//!   L_u = L_v = h / (0.177 + 0.000823·h)^1.2 (h in feet). Each component is shaped by
//!   the first-order discrete Dryden filter (exact Gauss–Markov discretisation
//!   `x ← e^(−V·dt/L)·x + σ·√(1 − e^(−2V·dt/L))·η`, as the discrete Dryden blocks of
//!   flight simulators do), driven by the airspeed V through the frozen field. u is
//!   along the mean wind, v across it, w vertical. Seeded: same seed, same gusts.
//!   Each vehicle carries its own [`Turbulence`] state (turbulence decorrelates over
//!   a few tens of metres); the steady wind and the gusts are shared ([`WindField`]).

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const FT_PER_M: f64 = 3.280_84;

/// A scheduled gust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    /// Start, s of simulated time.
    pub start_s: f64,
    /// Length, s.
    pub duration_s: f64,
    /// Wind added at the gust's peak, m/s, NED.
    pub peak_ned_mps: Vector3<f64>,
}

/// Wind settings for a world.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WindConfig {
    /// Steady wind speed, m/s (SIM_WIND_SPD).
    pub speed_mps: f64,
    /// Direction the steady wind blows from, degrees clockwise from north (SIM_WIND_DIR).
    pub from_deg: f64,
    /// Vertical turbulence intensity σ_w, m/s (SIM_WIND_TURB); 0 = none. Light
    /// turbulence is about 0.8, moderate 1.5 (MIL-F-8785C: σ_w = 0.1·W20).
    pub turbulence_mps: f64,
    /// Scheduled gusts.
    pub gusts: Vec<Gust>,
}

/// The shared part of the wind: steady wind plus gusts.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WindField {
    /// Settings (may be changed between steps, e.g. by SIM_WIND_* parameters).
    pub config: WindConfig,
}

impl WindField {
    /// A wind field with these settings.
    pub fn new(config: WindConfig) -> Self {
        Self { config }
    }

    /// Steady wind, m/s, NED (the air's velocity: a wind from the north blows south).
    pub fn steady_ned_mps(&self) -> Vector3<f64> {
        let from = self.config.from_deg.to_radians();
        -Vector3::new(from.cos(), from.sin(), 0.0) * self.config.speed_mps
    }

    /// Steady wind plus active gusts at `time_s`, m/s, NED.
    pub fn mean_ned_mps(&self, time_s: f64) -> Vector3<f64> {
        let mut w = self.steady_ned_mps();
        for g in &self.config.gusts {
            let t = time_s - g.start_s;
            if g.duration_s > 0.0 && (0.0..=g.duration_s).contains(&t) {
                let shape = 0.5 * (1.0 - (2.0 * std::f64::consts::PI * t / g.duration_s).cos());
                w += g.peak_ned_mps * shape;
            }
        }
        w
    }
}

/// One vehicle's Dryden turbulence state.
#[derive(Debug, Clone)]
pub struct Turbulence {
    uvw_mps: Vector3<f64>,
    rng: ChaCha8Rng,
    /// Time not yet integrated, s (the filters run at [`TURBULENCE_HZ`]).
    pending_s: f64,
    /// Dryden parameters cached for an altitude rounded to 1 m: (alt, σ_u, σ_w, L_u, L_w).
    cache: (f64, f64, f64, f64, f64),
}

/// Update rate of the turbulence filters, Hz. The field's bandwidth is V/L (a
/// fraction of a hertz to a few hertz near the ground), so 100 Hz with the value
/// held in between loses nothing and saves three quarters of the work at 400 Hz.
pub const TURBULENCE_HZ: f64 = 100.0;

/// Dryden intensities (σ_u, σ_w) and scale lengths (L_u, L_w), m, at altitude `alt_m`.
pub fn dryden_low_altitude(sigma_w_mps: f64, alt_m: f64) -> (f64, f64, f64, f64) {
    // The low-altitude model holds from 10 ft to 1000 ft.
    let h = (alt_m * FT_PER_M).clamp(10.0, 1000.0);
    let d = 0.177 + 0.000823 * h;
    let sigma_u = sigma_w_mps / d.powf(0.4);
    let l_u = h / d.powf(1.2) / FT_PER_M;
    let l_w = h / FT_PER_M;
    (sigma_u, sigma_w_mps, l_u, l_w)
}

impl Turbulence {
    /// Calm turbulence state with its own random stream.
    pub fn new(seed: u64) -> Self {
        Self {
            uvw_mps: Vector3::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending_s: 0.0,
            cache: (f64::NAN, 0.0, 0.0, 1.0, 1.0),
        }
    }

    /// Advance by `dt_s` for a vehicle at `alt_m` above ground moving at
    /// `vel_ned_mps` in a mean wind `mean` (from [`WindField::mean_ned_mps`]) with
    /// vertical intensity `sigma_w_mps`; returns the total wind (mean +
    /// turbulence) it feels, m/s, NED.
    pub fn step(
        &mut self,
        dt_s: f64,
        mean: Vector3<f64>,
        sigma_w_mps: f64,
        alt_m: f64,
        vel_ned_mps: &Vector3<f64>,
    ) -> Vector3<f64> {
        let sigma_w = sigma_w_mps;
        if sigma_w <= 0.0 {
            self.uvw_mps = Vector3::zeros();
            return mean;
        }
        self.pending_s += dt_s;
        if self.pending_s >= 1.0 / TURBULENCE_HZ - 1e-12 {
            let dt = std::mem::take(&mut self.pending_s);
            self.advance(dt, sigma_w, alt_m, &(vel_ned_mps - mean));
        }
        let t = &self.uvw_mps;
        // u along the mean wind (north when calm), v to its right, w down.
        let horiz = Vector3::new(mean.x, mean.y, 0.0);
        let (ux, uy) = if horiz.norm() > 0.1 {
            let h = horiz.normalize();
            (h.x, h.y)
        } else {
            (1.0, 0.0)
        };
        mean + Vector3::new(ux * t.x - uy * t.y, uy * t.x + ux * t.y, t.z)
    }

    fn advance(&mut self, dt_s: f64, sigma_w: f64, alt_m: f64, air_ned_mps: &Vector3<f64>) {
        let alt_key = alt_m.round();
        if self.cache.0 != alt_key || self.cache.2 != sigma_w {
            let (su, sw, lu, lw) = dryden_low_altitude(sigma_w, alt_key);
            self.cache = (alt_key, su, sw, lu, lw);
        }
        let (_, su, sw, lu, lw) = self.cache;
        // The frozen field sweeps past at the airspeed; at least 1 m/s so that a
        // hovering vehicle in calm air still sees the field evolve.
        let v = air_ned_mps.norm().max(1.0);
        let au = (-v * dt_s / lu).exp();
        let aw = (-v * dt_s / lw).exp();
        let n: [f64; 3] = [
            self.rng.sample(StandardNormal),
            self.rng.sample(StandardNormal),
            self.rng.sample(StandardNormal),
        ];
        let t = &mut self.uvw_mps;
        t.x = au * t.x + su * (1.0 - au * au).sqrt() * n[0];
        t.y = au * t.y + su * (1.0 - au * au).sqrt() * n[1];
        t.z = aw * t.z + sw * (1.0 - aw * aw).sqrt() * n[2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_wind_blows_from_its_direction() {
        let f = WindField::new(WindConfig {
            speed_mps: 5.0,
            from_deg: 90.0,
            ..Default::default()
        });
        // From the east: the air moves west.
        let w = f.steady_ned_mps();
        assert!((w - Vector3::new(0.0, -5.0, 0.0)).norm() < 1e-12, "{w}");
    }

    #[test]
    fn gust_rises_peaks_and_ends() {
        let peak = Vector3::new(0.0, 6.0, 0.0);
        let f = WindField::new(WindConfig {
            gusts: vec![Gust {
                start_s: 10.0,
                duration_s: 4.0,
                peak_ned_mps: peak,
            }],
            ..Default::default()
        });
        assert_eq!(f.mean_ned_mps(9.9), Vector3::zeros());
        assert!((f.mean_ned_mps(12.0) - peak).norm() < 1e-12);
        assert!((f.mean_ned_mps(11.0).y - 3.0).abs() < 1e-9);
        assert_eq!(f.mean_ned_mps(14.1), Vector3::zeros());
    }

    #[test]
    fn dryden_statistics_match_the_specification() {
        // 10 minutes at 400 Hz, 30 m up, σ_w = 1 m/s in a 5 m/s wind.
        let f = WindField::new(WindConfig {
            speed_mps: 5.0,
            from_deg: 0.0,
            turbulence_mps: 1.0,
            gusts: vec![],
        });
        let mut t = Turbulence::new(7);
        let (n, dt) = (240_000, 0.0025);
        let (mut s2, mut sw2) = (0.0, 0.0);
        let mut mean = Vector3::zeros();
        for k in 0..n {
            let w = t.step(
                dt,
                f.mean_ned_mps(k as f64 * dt),
                1.0,
                30.0,
                &Vector3::zeros(),
            );
            let d = w - f.steady_ned_mps();
            s2 += d.x * d.x;
            sw2 += d.z * d.z;
            mean += d;
        }
        let (su, sw, _, _) = dryden_low_altitude(1.0, 30.0);
        let (su_m, sw_m) = ((s2 / n as f64).sqrt(), (sw2 / n as f64).sqrt());
        // Long correlation times (L_u/V ≈ 40 s) leave ~15 independent samples per
        // 10 min along u: allow 35 % on σ_u, 15 % on σ_w (L_w/V ≈ 6 s).
        assert!((su_m - su).abs() / su < 0.35, "σ_u {su_m} vs {su}");
        assert!((sw_m - sw).abs() / sw < 0.15, "σ_w {sw_m} vs {sw}");
        assert!(su > sw, "horizontal turbulence is stronger near the ground");
        // Same seed, same turbulence.
        let mut a = Turbulence::new(3);
        let mut b = Turbulence::new(3);
        for _ in 0..100 {
            assert_eq!(
                a.step(dt, f.steady_ned_mps(), 1.0, 30.0, &Vector3::zeros()),
                b.step(dt, f.steady_ned_mps(), 1.0, 30.0, &Vector3::zeros())
            );
        }
    }
}
