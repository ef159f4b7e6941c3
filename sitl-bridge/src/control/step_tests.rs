//! Closed-loop step responses on the shipped airframes: controller + rigid body +
//! estimator, with truth navigation and with the default GPS. The numbers in the
//! crate README come from `cargo test -p sitl-bridge step_response -- --nocapture`.

use super::*;
use crate::sim::{Airframe, NavSource, SimEnvironment, SimVehicle};
use nalgebra::Vector3;
use rf_model::geo::GeoPoint;

const DT: f64 = 1.0 / 400.0;
const HOME: GeoPoint = GeoPoint {
    lat_deg: -35.363261,
    lon_deg: 149.165230,
    alt_m: 584.0,
};

fn airframe(name: &str) -> Airframe {
    Airframe::from_file(format!(
        "{}/../config/airframes/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn pos_target(p: Vector3<f64>) -> ControlTarget {
    ControlTarget::Position {
        pos_ned_m: p,
        vel_ff_ned_mps: Vector3::zeros(),
        accel_ff_ned_mss: Vector3::zeros(),
        yaw: YawTarget::Hold,
        limit_total: true,
    }
}

/// Step metrics of one axis, from samples (t since the step, value).
#[derive(Debug, Clone, Copy)]
struct Step {
    rise_s: f64,
    overshoot_pct: f64,
    settle_2pct_s: f64,
    settle_05m_s: f64,
    max_speed_mps: f64,
}

fn step_metrics(samples: &[(f64, f64, f64)], from: f64, to: f64) -> Step {
    let span = to - from;
    let frac = |x: f64| (x - from) / span;
    let t10 = samples
        .iter()
        .find(|s| frac(s.1) >= 0.1)
        .map_or(f64::NAN, |s| s.0);
    let t90 = samples
        .iter()
        .find(|s| frac(s.1) >= 0.9)
        .map_or(f64::NAN, |s| s.0);
    let peak = samples.iter().map(|s| frac(s.1)).fold(f64::MIN, f64::max);
    let settle = |band: f64| {
        samples
            .iter()
            .rev()
            .find(|s| (s.1 - to).abs() > band)
            .map_or(0.0, |s| s.0)
    };
    Step {
        rise_s: t90 - t10,
        overshoot_pct: ((peak - 1.0) * 100.0).max(0.0),
        settle_2pct_s: settle(0.02 * span.abs()),
        settle_05m_s: settle(0.5),
        max_speed_mps: samples.iter().map(|s| s.2.abs()).fold(0.0, f64::max),
    }
}

/// (time since the start of the leg s, true position, estimated position, true velocity).
type Sample = (f64, Vector3<f64>, Vector3<f64>, Vector3<f64>);

struct Flight {
    v: SimVehicle,
    fc: FlightController,
    env: SimEnvironment,
}

impl Flight {
    fn new(af: &Airframe, source: NavSource, seed: u64) -> Self {
        let env = SimEnvironment::calm(seed);
        let v = SimVehicle::new(af, HOME, Vector3::zeros(), 0.0, source, &env, seed);
        Self {
            v,
            fc: FlightController::new(af, ControlParams::for_airframe(af)),
            env,
        }
    }

    /// Fly `target` for `secs`; returns (t, truth, estimate) per step.
    fn fly(&mut self, target: ControlTarget, secs: f64) -> Vec<Sample> {
        let mut out = Vec::with_capacity((secs / DT) as usize);
        for k in 1..=(secs / DT).round() as usize {
            self.env.step(DT);
            let cmd = self.fc.update(DT, self.v.nav(), &target);
            self.v.step(DT, &cmd, &self.env);
            out.push((
                k as f64 * DT,
                self.v.truth().pos_ned_m,
                self.v.nav().pos_ned_m,
                self.v.truth().vel_ned_mps,
            ));
        }
        out
    }
}

struct Report {
    hover_est_m: f64,
    hover_truth_m: f64,
    hover_wander_m: f64,
    north: Step,
    north_truth_final_m: f64,
    up: Step,
}

fn run(name: &str, source: NavSource) -> Report {
    let af = airframe(name);
    let mut f = Flight::new(&af, source, 42);
    let hover = Vector3::new(0.0, 0.0, -10.0);
    f.fly(pos_target(hover), 25.0);
    // Hover: 20 s at 10 m. Estimate vs target is the control error; truth vs target
    // adds the GPS error; truth vs its own mean is the wander a viewer would see.
    let h = f.fly(pos_target(hover), 20.0);
    let hover_est_m = h.iter().map(|s| (s.2 - hover).norm()).fold(0.0, f64::max);
    let hxy = h
        .iter()
        .map(|s| (s.2 - hover).xy().norm())
        .fold(0.0, f64::max);
    let hz = h.iter().map(|s| (s.2 - hover).z.abs()).fold(0.0, f64::max);
    if std::env::var("STEP_DEBUG").is_ok() {
        for s in h.iter().step_by(100) {
            println!(
                "t {:.2} est {:.3} {:.3} truth {:.3} {:.3}",
                s.0, s.2.x, s.2.y, s.1.x, s.1.y
            );
        }
    }
    println!("{name} {source:?}: hover estimate error horizontal {hxy:.3} m, vertical {hz:.3} m");
    let hover_truth_m = h.iter().map(|s| (s.1 - hover).norm()).fold(0.0, f64::max);
    let mean = h.iter().map(|s| s.1).sum::<Vector3<f64>>() / h.len() as f64;
    let hover_wander_m = h.iter().map(|s| (s.1 - mean).norm()).fold(0.0, f64::max);
    // 20 m north, measured on the estimate (what the controller closes on).
    let x0 = f.v.nav().pos_ned_m.x;
    let truth_offset = f.v.truth().pos_ned_m - f.v.nav().pos_ned_m;
    let n = f.fly(pos_target(Vector3::new(20.0, 0.0, -10.0)), 30.0);
    let north = step_metrics(
        &n.iter().map(|s| (s.0, s.2.x, s.3.x)).collect::<Vec<_>>(),
        x0,
        20.0,
    );
    let north_truth_final_m =
        (n.last().unwrap().1 - truth_offset - Vector3::new(20.0, 0.0, -10.0)).norm();
    // 10 m up (altitude as a positive number).
    let z0 = -f.v.nav().pos_ned_m.z;
    let u = f.fly(pos_target(Vector3::new(20.0, 0.0, -20.0)), 30.0);
    let up = step_metrics(
        &u.iter().map(|s| (s.0, -s.2.z, s.3.z)).collect::<Vec<_>>(),
        z0,
        20.0,
    );
    Report {
        hover_est_m,
        hover_truth_m,
        hover_wander_m,
        north,
        north_truth_final_m,
        up,
    }
}

fn print(name: &str, nav: &str, r: &Report) {
    println!(
        "| {name} | {nav} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} |",
        r.hover_est_m,
        r.hover_truth_m,
        r.hover_wander_m,
        r.north.rise_s,
        r.north.overshoot_pct,
        r.north.settle_2pct_s,
        r.north.settle_05m_s,
        r.north.max_speed_mps,
        r.up.rise_s,
        r.up.overshoot_pct,
        r.up.settle_2pct_s,
        r.up.settle_05m_s,
    );
}

#[test]
fn step_response_default_airframe() {
    for (nav, src) in [("truth", NavSource::Truth), ("GPS", NavSource::Gps)] {
        let r = run("default", src);
        print("default", nav, &r);
        // Hover holds within 0.3 m of the target (on the estimate; with truth
        // navigation that is the truth).
        assert!(r.hover_est_m < 0.3, "{nav}: hover {}", r.hover_est_m);
        if src == NavSource::Truth {
            assert!(r.hover_truth_m < 0.3);
        } else {
            // The truth is off by the GPS error, metre-level.
            assert!(r.hover_truth_m < 3.0, "{}", r.hover_truth_m);
            assert!(r.north_truth_final_m < 3.0);
        }
        // ArduCopter at default gains: little overshoot, cruise limited by
        // WPNAV_SPEED (10 m/s; a 20 m move at 2.5 m/s² peaks lower).
        assert!(
            r.north.overshoot_pct < 5.0,
            "{nav}: overshoot {}",
            r.north.overshoot_pct
        );
        assert!(
            r.north.settle_05m_s < 12.0,
            "{nav}: settle {}",
            r.north.settle_05m_s
        );
        assert!(r.north.max_speed_mps <= 10.0 + 0.5);
        assert!(
            r.up.overshoot_pct < 5.0 && r.up.settle_05m_s < 15.0,
            "{nav}: up {:?}",
            r.up
        );
    }
}

#[test]
fn step_response_paper_airframe() {
    for (nav, src) in [("truth", NavSource::Truth), ("GPS", NavSource::Gps)] {
        let r = run("paper-table1", src);
        print("paper-table1", nav, &r);
        // Sluggish in attitude (Table 1 inertias), but it holds and arrives.
        assert!(r.hover_est_m < 0.3, "{nav}: hover {}", r.hover_est_m);
        assert!(
            r.north.overshoot_pct < 10.0,
            "{nav}: overshoot {}",
            r.north.overshoot_pct
        );
        assert!(
            r.north.settle_05m_s < 15.0,
            "{nav}: settle {}",
            r.north.settle_05m_s
        );
        assert!(
            r.up.overshoot_pct < 5.0 && r.up.settle_05m_s < 15.0,
            "{nav}: up {:?}",
            r.up
        );
    }
}

#[test]
fn yaw_of_matches_euler_yaw() {
    for &(r, p, y) in &[(0.1, -0.2, 2.5), (0.0, 0.0, -3.0), (0.5, 0.4, 0.3)] {
        let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, y);
        assert!((super::controller::yaw_of(&q) - y).abs() < 1e-12);
    }
}

#[test]
fn a_heading_step_does_not_throw_the_vehicle_sideways() {
    // Hover, then fly 10 m north while the heading target steps 180° (a leader
    // turning to face its next waypoint): the lean is asked for in the earth
    // frame, so the vehicle keeps to its line while it turns round.
    let af = airframe("default");
    let mut f = Flight::new(&af, NavSource::Truth, 1);
    let hold = Vector3::new(0.0, 0.0, -10.0);
    f.fly(pos_target(hold), 20.0);
    let tgt = ControlTarget::Position {
        pos_ned_m: hold + Vector3::new(10.0, 0.0, 0.0),
        vel_ff_ned_mps: Vector3::zeros(),
        accel_ff_ned_mss: Vector3::zeros(),
        yaw: YawTarget::Angle {
            yaw_rad: std::f64::consts::PI,
        },
        limit_total: true,
    };
    let mut worst_east = 0.0f64;
    let mut worst_back = 0.0f64;
    for _ in 0..(8.0 / DT) as usize {
        f.fly(tgt, DT);
        let p = f.v.truth().pos_ned_m;
        worst_east = worst_east.max(p.y.abs());
        worst_back = worst_back.max(-p.x);
    }
    assert!(worst_east < 0.3, "{worst_east} m off the line");
    assert!(worst_back < 0.1, "{worst_back} m the wrong way");
    let turned = super::controller::yaw_of(&f.v.truth().att);
    assert!(
        super::controller::wrap_pi(turned - std::f64::consts::PI).abs() < 0.05,
        "{turned}"
    );
}

#[test]
fn yaw_rate_target_turns_the_vehicle() {
    // Hover, then a 30°/s yaw-rate demand for 3 s: heading advances ≈ 90° and the
    // position holds.
    let af = airframe("default");
    let mut f = Flight::new(&af, NavSource::Truth, 1);
    let hold = Vector3::new(0.0, 0.0, -10.0);
    f.fly(pos_target(hold), 20.0);
    let y0 = super::controller::yaw_of(&f.v.truth().att);
    let rate = 30f64.to_radians();
    let tgt = ControlTarget::Position {
        pos_ned_m: hold,
        vel_ff_ned_mps: Vector3::zeros(),
        accel_ff_ned_mss: Vector3::zeros(),
        yaw: YawTarget::Rate {
            yaw_rate_radps: rate,
        },
        limit_total: true,
    };
    f.fly(tgt, 3.0);
    let turned = super::controller::wrap_pi(super::controller::yaw_of(&f.v.truth().att) - y0);
    // Within 15° of 90° (the rate loop needs a few tenths of a second to spin up).
    assert!(
        (turned.to_degrees() - 90.0).abs() < 15.0,
        "turned {}°",
        turned.to_degrees()
    );
    assert!((f.v.truth().pos_ned_m - hold).norm() < 0.3);
}

#[test]
fn landing_by_velocity_and_idle_on_the_ground() {
    let af = airframe("default");
    let mut f = Flight::new(&af, NavSource::Truth, 1);
    f.fly(pos_target(Vector3::new(0.0, 0.0, -5.0)), 15.0);
    let down = ControlTarget::Velocity {
        vel_ned_mps: Vector3::new(0.0, 0.0, 0.5),
        accel_ff_ned_mss: Vector3::zeros(),
        yaw: YawTarget::Hold,
    };
    f.fly(down, 15.0);
    assert!(f.v.truth().landed, "{:?}", f.v.truth());
    f.fly(ControlTarget::Idle { armed: false }, 1.0);
    assert!(f.v.truth().landed && f.v.truth().motor_thrust_n.iter().all(|&t| t < 0.01));
}

#[test]
fn holds_position_in_wind_turbulence_and_a_gust() {
    use crate::sim::{GpsSetup, Gust, WindConfig};
    // 8 m/s steady wind from the west, moderate turbulence (σ_w 1.5 m/s), and a 6 m/s
    // gust from the south lasting 3 s at t = 30 s. Truth navigation, default airframe.
    let af = airframe("default");
    let wind = WindConfig {
        speed_mps: 8.0,
        from_deg: 270.0,
        turbulence_mps: 1.5,
        gusts: vec![Gust {
            start_s: 30.0,
            duration_s: 3.0,
            peak_ned_mps: Vector3::new(6.0, 0.0, 0.0),
        }],
    };
    let env = SimEnvironment::new(wind, GpsSetup::default_receivers(), 7);
    let v = SimVehicle::new(&af, HOME, Vector3::zeros(), 0.0, NavSource::Truth, &env, 7);
    let mut f = Flight {
        v,
        fc: FlightController::new(&af, ControlParams::for_airframe(&af)),
        env,
    };
    let hold = Vector3::new(0.0, 0.0, -10.0);
    f.fly(pos_target(hold), 25.0);
    let before = f.fly(pos_target(hold), 5.0);
    let gust = f.fly(pos_target(hold), 10.0);
    let err = |s: &[Sample]| s.iter().map(|s| (s.1 - hold).norm()).fold(0.0, f64::max);
    let (e_turb, e_gust) = (err(&before), err(&gust));
    println!("wind hold: turbulence max error {e_turb:.2} m, with gust {e_gust:.2} m");
    // Measured 0.29 m and 0.62 m (seed 7); the bounds leave room for other seeds
    // while still failing on a controller that lets the wind push it off station.
    assert!(e_turb < 0.6, "turbulence {e_turb}");
    assert!(e_gust < 1.5, "gust {e_gust}");
    assert!(
        (gust.last().unwrap().1 - hold).norm() < 1.0,
        "recovers after the gust"
    );
    // The wind really blows: it leans into it (pitch/roll non-zero).
    assert!(f.v.truth().att.angle() > 0.05);
}

#[test]
fn step_response_heavy_airframe() {
    let r = run("heavy-3kg", NavSource::Truth);
    print("heavy-3kg", "truth", &r);
    assert!(r.hover_est_m < 0.3, "hover {}", r.hover_est_m);
    assert!(
        r.north.overshoot_pct < 5.0,
        "overshoot {}",
        r.north.overshoot_pct
    );
    assert!(
        r.north.settle_05m_s < 12.0,
        "settle {}",
        r.north.settle_05m_s
    );
    assert!(
        r.up.overshoot_pct < 5.0 && r.up.settle_05m_s < 15.0,
        "up {:?}",
        r.up
    );
}
