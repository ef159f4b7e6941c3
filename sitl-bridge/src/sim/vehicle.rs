//! One simulated vehicle as the world loop steps it: body, battery, GPS, estimator,
//! and the shared environment (wind, GPS common mode).
//!
//! ```text
//! env.step(dt);
//! for (v, fc) in vehicles {
//!     let cmd = fc.update(dt, v.nav(), &target);
//!     v.step(dt, &cmd, &env);
//! }
//! ```

use super::airframe::Airframe;
use super::battery::Battery;
use super::copter::{Copter, RigidBodyState};
use super::gps::{
    GpsCommonMode, GpsFix, GpsGlitch, GpsPreset, GpsReceiver, MarkovSpec, default_common_mode,
    rtk_common_mode,
};
use super::nav::NavState;
use super::nav::{NavFilter, NavSource};
use super::wind::{Turbulence, WindConfig, WindField};
use nalgebra::Vector3;
use rf_model::geo::GeoPoint;

/// GPS quality of a world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSetup {
    /// Each receiver's characteristics.
    pub receiver: GpsPreset,
    /// The shared error.
    pub common: MarkovSpec,
}

impl GpsSetup {
    /// Non-RTK receivers.
    pub fn default_receivers() -> Self {
        Self {
            receiver: GpsPreset::default_receiver(),
            common: default_common_mode(),
        }
    }

    /// RTK-fixed receivers.
    pub fn rtk() -> Self {
        Self {
            receiver: GpsPreset::rtk(),
            common: rtk_common_mode(),
        }
    }
}

/// What all vehicles share: simulated time, wind, GPS common mode.
#[derive(Debug, Clone)]
pub struct SimEnvironment {
    /// Steady wind and gusts (its `config` may be changed between steps).
    pub wind: WindField,
    /// Shared GPS error.
    pub gps_common: GpsCommonMode,
    /// GPS quality.
    pub gps: GpsSetup,
    time_s: f64,
    mean_wind_ned_mps: Vector3<f64>,
}

impl SimEnvironment {
    /// An environment; `seed` seeds the common-mode GPS error.
    pub fn new(wind: WindConfig, gps: GpsSetup, seed: u64) -> Self {
        Self {
            wind: WindField::new(wind),
            gps_common: GpsCommonMode::new(gps.common, seed),
            gps,
            time_s: 0.0,
            mean_wind_ned_mps: Vector3::zeros(),
        }
    }

    /// Calm air, default GPS.
    pub fn calm(seed: u64) -> Self {
        Self::new(WindConfig::default(), GpsSetup::default_receivers(), seed)
    }

    /// Advance shared processes by `dt_s` (once per world step, before the vehicles).
    pub fn step(&mut self, dt_s: f64) {
        self.time_s += dt_s;
        self.gps_common.step(dt_s);
        // Evaluated once per step for all vehicles.
        self.mean_wind_ned_mps = self.wind.mean_ned_mps(self.time_s);
    }

    /// Steady wind plus gusts at the current time, m/s, NED.
    pub fn mean_wind_ned_mps(&self) -> Vector3<f64> {
        self.mean_wind_ned_mps
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
}

/// One vehicle's simulated hardware and estimator.
#[derive(Debug, Clone)]
pub struct SimVehicle {
    copter: Copter,
    battery: Battery,
    gps: GpsReceiver,
    nav: NavFilter,
    turbulence: Turbulence,
    wind_ned_mps: Vector3<f64>,
    new_fix: Option<GpsFix>,
}

impl SimVehicle {
    /// A vehicle on the ground at `pos_ned_m` of the local frame about `home`,
    /// heading `yaw_rad`. `seed` seeds its GPS, estimator and turbulence.
    pub fn new(
        af: &Airframe,
        home: GeoPoint,
        pos_ned_m: Vector3<f64>,
        yaw_rad: f64,
        nav_source: NavSource,
        env: &SimEnvironment,
        seed: u64,
    ) -> Self {
        let copter = Copter::new(af, pos_ned_m, yaw_rad);
        Self::from_copter(af, copter, home, nav_source, env, seed)
    }

    /// A vehicle around an existing body (e.g. one already airborne, for tests).
    pub fn from_copter(
        af: &Airframe,
        copter: Copter,
        home: GeoPoint,
        nav_source: NavSource,
        env: &SimEnvironment,
        seed: u64,
    ) -> Self {
        let s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        Self {
            nav: NavFilter::new(nav_source, copter.state(), s ^ 1),
            gps: GpsReceiver::new(env.gps.receiver, &env.gps.common, home, s ^ 2),
            turbulence: Turbulence::new(s ^ 3),
            battery: Battery::new(af),
            copter,
            wind_ned_mps: Vector3::zeros(),
            new_fix: None,
        }
    }

    /// The estimate the controller flies on.
    pub fn nav(&self) -> &NavState {
        self.nav.nav()
    }

    /// The true state (SIMSTATE).
    pub fn truth(&self) -> &RigidBodyState {
        self.copter.state()
    }

    /// The body.
    pub fn copter(&self) -> &Copter {
        &self.copter
    }

    /// The battery.
    pub fn battery(&self) -> &Battery {
        &self.battery
    }

    /// The GPS receiver's characteristics.
    pub fn gps_preset(&self) -> &GpsPreset {
        self.gps.preset()
    }

    /// Change the GPS receiver's characteristics in flight.
    pub fn set_gps_preset(&mut self, preset: GpsPreset) {
        self.gps.set_preset(preset);
    }

    /// Schedules a GPS glitch (`None` clears it).
    pub fn set_gps_glitch(&mut self, glitch: Option<GpsGlitch>) {
        self.gps.set_glitch(glitch);
    }

    /// The GPS glitch scheduled, if any.
    pub fn gps_glitch(&self) -> Option<&GpsGlitch> {
        self.gps.glitch()
    }

    /// The last GPS fix reported.
    pub fn gps_fix(&self) -> Option<&GpsFix> {
        self.gps.latest()
    }

    /// The GPS fix reported in the last step, if one was (taken once).
    pub fn take_new_fix(&mut self) -> Option<GpsFix> {
        self.new_fix.take()
    }

    /// The wind at the vehicle in the last step, m/s, NED.
    pub fn wind_ned_mps(&self) -> Vector3<f64> {
        self.wind_ned_mps
    }

    /// Advance by `dt_s` with motor outputs `motor_cmd` (0..1).
    pub fn step(&mut self, dt_s: f64, motor_cmd: &[f64; 4], env: &SimEnvironment) {
        let s = self.copter.state();
        let alt_m = self.copter.ground_down_m() - s.pos_ned_m.z;
        let vel = s.vel_ned_mps;
        self.wind_ned_mps = self.turbulence.step(
            dt_s,
            env.mean_wind_ned_mps,
            env.wind.config.turbulence_mps,
            alt_m,
            &vel,
        );
        self.copter.step(dt_s, motor_cmd, &self.wind_ned_mps);
        let truth = self.copter.state();
        self.battery.step(dt_s, &truth.motor_thrust_n);
        let ev = self.gps.step(truth, &env.gps_common);
        if ev.reported.is_some() {
            self.new_fix = ev.reported;
        }
        self.nav.step(dt_s, truth, &ev);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOME: GeoPoint = GeoPoint {
        lat_deg: -35.363261,
        lon_deg: 149.165230,
        alt_m: 584.0,
    };
    const DT: f64 = 0.0025;

    fn airframe() -> Airframe {
        Airframe::from_file(format!(
            "{}/../config/airframes/default.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }

    #[test]
    fn estimate_error_is_the_gps_error() {
        let af = airframe();
        let mut env = SimEnvironment::calm(3);
        let mut v = SimVehicle::new(
            &af,
            HOME,
            Vector3::new(1.0, 2.0, 0.0),
            0.0,
            NavSource::Gps,
            &env,
            8,
        );
        let mut fixes = 0;
        for _ in 0..(60.0 / DT) as usize {
            env.step(DT);
            v.step(DT, &[0.0; 4], &env);
            fixes += v.take_new_fix().is_some() as usize;
        }
        assert!(
            (295..=300).contains(&fixes),
            "{fixes} fixes in 60 s at 5 Hz"
        );
        let err = v.nav().pos_ned_m - v.truth().pos_ned_m;
        let fix = v.gps_fix().unwrap();
        let gps_err = fix.pos_ned_m - v.truth().pos_ned_m;
        // Horizontally the estimate sits on the (smoothed) GPS: within 0.5 m of the
        // last fix's error (white σ 0.25 m on that fix), and metre-level overall.
        assert!(
            (err.xy() - gps_err.xy()).norm() < 0.5,
            "est {err} gps {gps_err}"
        );
        assert!(err.xy().norm() > 0.01 && err.xy().norm() < 4.0, "{err}");
        // Vertically it follows the barometer (drift σ 0.3 m).
        assert!(err.z.abs() < 1.0, "{err}");
        // Truth navigation is exact.
        let t = SimVehicle::new(
            &af,
            HOME,
            Vector3::new(1.0, 2.0, 0.0),
            0.0,
            NavSource::Truth,
            &env,
            8,
        );
        assert_eq!(t.nav().pos_ned_m, t.truth().pos_ned_m);
    }

    #[test]
    fn same_seed_same_run() {
        let af = airframe();
        let wind = WindConfig {
            speed_mps: 5.0,
            from_deg: 30.0,
            turbulence_mps: 1.0,
            gusts: vec![],
        };
        let run = |seed: u64| {
            let mut env = SimEnvironment::new(wind.clone(), GpsSetup::default_receivers(), seed);
            let mut v =
                SimVehicle::new(&af, HOME, Vector3::zeros(), 0.0, NavSource::Gps, &env, seed);
            for _ in 0..2000 {
                env.step(DT);
                v.step(DT, &[0.7; 4], &env);
            }
            (
                v.truth().pos_ned_m,
                v.nav().pos_ned_m,
                v.battery().consumed_mah,
            )
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4).0, run(5).0);
    }
}
