//! Physics + estimator + flight controller for 100 vehicles: one simulated second
//! at 400 Hz per iteration (40 000 vehicle-steps). Criterion's throughput line is
//! vehicle-steps per second; the real-time factor is 1 s divided by the time per
//! iteration.
//!
//! `cargo bench -p sitl-bridge --bench physics`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use rf_model::geo::GeoPoint;
use sitl_bridge::control::{ControlParams, ControlTarget, FlightController, YawTarget};
use sitl_bridge::sim::{Airframe, GpsSetup, NavSource, SimEnvironment, SimVehicle, WindConfig};
use std::hint::black_box;

const DT: f64 = 1.0 / 400.0;
const N: usize = 100;
const HOME: GeoPoint = GeoPoint {
    lat_deg: -35.363261,
    lon_deg: 149.165230,
    alt_m: 584.0,
};

struct World {
    env: SimEnvironment,
    vehicles: Vec<(SimVehicle, FlightController, ControlTarget)>,
}

fn world(af: &Airframe, realistic: bool) -> World {
    // Realistic: light turbulence and the default GPS, the most expensive case.
    // Otherwise calm air and truth navigation: the rigid body and controller alone.
    let wind = if realistic {
        WindConfig {
            speed_mps: 4.0,
            from_deg: 240.0,
            turbulence_mps: 0.8,
            gusts: vec![],
        }
    } else {
        WindConfig::default()
    };
    let source = if realistic {
        NavSource::Gps
    } else {
        NavSource::Truth
    };
    let env = SimEnvironment::new(wind, GpsSetup::default_receivers(), 1);
    let vehicles = (0..N)
        .map(|i| {
            let start = Vector3::new((i / 10) as f64 * 5.0, (i % 10) as f64 * 5.0, 0.0);
            let v = SimVehicle::new(af, HOME, start, 0.0, source, &env, i as u64);
            let fc = FlightController::new(af, ControlParams::for_airframe(af));
            // A waypoint 50 m away: they climb and cruise during the measurement.
            let target = ControlTarget::Position {
                pos_ned_m: start + Vector3::new(50.0, 20.0, -15.0),
                vel_ff_ned_mps: Vector3::zeros(),
                accel_ff_ned_mss: Vector3::zeros(),
                yaw: YawTarget::Hold,
                limit_total: true,
            };
            (v, fc, target)
        })
        .collect();
    World { env, vehicles }
}

fn step_second(w: &mut World) {
    for _ in 0..400 {
        w.env.step(DT);
        for (v, fc, target) in w.vehicles.iter_mut() {
            let cmd = fc.update(DT, v.nav(), target);
            v.step(DT, &cmd, &w.env);
        }
    }
}

fn bench(c: &mut Criterion) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    );
    let af = match Airframe::from_file(path) {
        Ok(af) => af,
        Err(e) => panic!("{e}"),
    };
    let mut g = c.benchmark_group("physics");
    g.throughput(Throughput::Elements((N * 400) as u64));
    g.sample_size(20);
    for (name, realistic) in [
        ("100 vehicles x 1 s at 400 Hz, GPS nav, turbulence", true),
        ("100 vehicles x 1 s at 400 Hz, truth nav, calm", false),
    ] {
        let mut w = world(&af, realistic);
        // Lift off first so the measurement is of flying vehicles.
        step_second(&mut w);
        g.bench_function(name, |b| {
            b.iter(|| {
                step_second(&mut w);
                black_box(w.vehicles[0].0.truth().pos_ned_m)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
