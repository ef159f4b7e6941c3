//! Physics and autopilot for 100 vehicles stepped in lockstep, no companions
//! and no sockets: how many vehicle-steps per second one core runs, and the
//! real-time factor that gives at 400 Hz.
//!
//! Measured with the autopilot at its default 100 Hz and at the full 400 Hz.
//! Every vehicle is airborne in GUIDED, holding a hover at 10 m, so the whole
//! cascade (autopilot modes and streams, position → rate control, mixer,
//! rigid body) runs each step.
//!
//! `cargo bench -p sitl-bridge --bench world`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use sitl_bridge::autopilot::Outbox;
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{AUTOPILOT_DIVISOR, Home, World, WorldConfig};

const VEHICLES: usize = 100;

fn command(sysid: u8, command: MavCmd, p1: f32, p2: f32, p7: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param7: p7,
        command,
        target_system: sysid,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

fn run(world: &mut World, outs: &mut [Outbox], steps: usize) {
    for _ in 0..steps {
        world.step(outs);
        for o in outs.iter_mut() {
            o.clear();
        }
    }
}

/// 100 vehicles hovering at 10 m in GUIDED, the autopilot running every
/// `divisor` physics steps.
fn hovering_world(divisor: u32) -> (World, Vec<Outbox>) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    );
    let af = Airframe::from_file(path).expect("default airframe");
    let mut cfg = WorldConfig::new(VEHICLES, Home::default(), af);
    cfg.autopilot_divisor = divisor;
    let mut world = World::new(&cfg).expect("world");
    let mut outs = vec![Outbox::new(); VEHICLES];
    // GPS fixes and the EKF origin first, as arming checks want them.
    run(
        &mut world,
        &mut outs,
        ((sitl_bridge::autopilot::EKF_ORIGIN_DELAY_S + 1.0) * 400.0) as usize,
    );
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    for (i, out) in outs.iter_mut().enumerate() {
        let sys = world.sysid(i);
        for msg in [
            command(sys, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0),
            command(sys, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0),
            command(sys, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 10.0),
        ] {
            world.handle_msg(i, 0, &gcs, &msg, out);
        }
    }
    // Climb and settle.
    run(&mut world, &mut outs, 400 * 15);
    let airborne = world
        .vehicles()
        .iter()
        .filter(|v| v.pos_ned_m().z < -9.0)
        .count();
    assert_eq!(airborne, VEHICLES, "every vehicle hovers before timing");
    (world, outs)
}

fn bench_world(c: &mut Criterion) {
    let steps_per_iter = 40; // 0.1 s simulated
    let mut g = c.benchmark_group("world");
    g.throughput(Throughput::Elements((VEHICLES * steps_per_iter) as u64));
    g.measurement_time(Duration::from_secs(10));
    for (divisor, label) in [
        (
            AUTOPILOT_DIVISOR,
            "100 vehicles, autopilot 100 Hz (default), 0.1 s",
        ),
        (1, "100 vehicles, autopilot 400 Hz, 0.1 s"),
    ] {
        let (mut world, mut outs) = hovering_world(divisor);
        g.bench_function(label, |b| {
            b.iter(|| run(black_box(&mut world), &mut outs, steps_per_iter))
        });

        // The same work timed as a run: the real-time factor a user sees, by
        // the wall clock and by the CPU time this thread got (what one core
        // does, whatever else the machine is running).
        let sim_s = 5.0;
        let steps = (sim_s / world.dt_s()) as usize;
        let cpu0 = thread_cpu_s();
        let t0 = Instant::now();
        run(&mut world, &mut outs, steps);
        let wall = t0.elapsed().as_secs_f64();
        let cpu = thread_cpu_s().zip(cpu0).map(|(b, a)| b - a);
        println!(
            "world ({label}): {sim_s} s simulated in {wall:.3} s wall: real-time factor {:.1}x, {:.0} vehicle-steps/s",
            sim_s / wall,
            (VEHICLES * steps) as f64 / wall
        );
        if let Some(cpu) = cpu {
            println!(
                "world ({label}): {cpu:.3} s on one core: real-time factor {:.1}x, {:.0} vehicle-steps/s",
                sim_s / cpu,
                (VEHICLES * steps) as f64 / cpu
            );
        }
    }
    g.finish();
}

/// CPU time of the calling thread, s (Linux: the first field of
/// /proc/thread-self/schedstat is nanoseconds spent on a CPU).
fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

criterion_group!(benches, bench_world);
criterion_main!(benches);
