//! Latency inside the companion from an array frame's bytes in to the setpoint's
//! bytes out: RF front-end frame decode → direction finding (16 elements, 256
//! snapshots, the leader and two neighbouring leaders' beacons at SITL powers) →
//! guidance (DoA fix, update) → SET_POSITION_TARGET_GLOBAL_INT encoded as MAVLink 2.
//!
//! Prints a percentile table over 2000 frames (20 distinct noise draws cycled) in
//! wall time and in the thread's CPU time (which leaves out the time the thread
//! waited for a core on a shared machine), then criterion's estimate of the same
//! step. Target: p99 ≤ 2 ms.

use std::hint::black_box;
use std::time::Instant;

use companion::df::{DfConfig, DfPipeline};
use companion::guidance::{
    DoaFix, Guidance, GuidanceConfig, LeaderTrack, Offset, OwnState, setpoint_message,
};
use companion::link::encode_v2;
use criterion::{Criterion, criterion_group, criterion_main};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use nalgebra::Vector3;
use rf_model::frontend::{self, ArrayFrame, Decoder, LinkCounts, Message};
use rf_model::geo::{GeoPoint, geo_from_ned};
use rf_model::{ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform, synthesize};

const SAMPLE_RATE_HZ: f64 = 2.0e6;
const CHIP_RATE_HZ: f64 = 1.0e6;
const FRAMES: usize = 2000;

struct Rig {
    frames: Vec<Vec<u8>>,
    decoder: Decoder,
    df: DfPipeline,
    guidance: Guidance,
    own: OwnState,
}

fn rig() -> Rig {
    let array = ArrayGeometry::default_airframe();
    let ifc = |t, g| Waveform::Ifc {
        id: IfcId::new(t, g).expect("IFC in the family"),
    };
    // Leader 1.0 at 2.8 m (≈ −49 dBm at 2.4 GHz from 0 dBm), two group leaders
    // farther off; thermal noise over 2 MHz with a 6 dB noise figure ≈ −105 dBm.
    let sources = [
        Source::new(Direction::new(135.0, 0.0), -49.0, ifc(1, 0)),
        Source::new(Direction::new(60.0, 2.0), -58.0, ifc(2, 2)),
        Source::new(Direction::new(200.0, -3.0), -60.0, ifc(2, 3)),
    ];
    let cfg = SynthConfig::new(SAMPLE_RATE_HZ, CHIP_RATE_HZ, Noise::PowerDbm(-105.0));
    let frames = (0..20u64)
        .map(|seed| {
            let samples = synthesize(&array, &sources, &cfg, 256, seed).expect("valid synthesis");
            frontend::encode(&Message::Array(ArrayFrame {
                seq: seed as u32,
                time_us: seed * 20_000,
                sample_rate_hz: SAMPLE_RATE_HZ,
                freq_hz: array.freq_hz,
                lockstep: true,
                sent: LinkCounts::default(),
                samples,
            }))
        })
        .collect();
    let df = DfPipeline::new(
        &array,
        DfConfig {
            expected_ifc: Some(IfcId::SWARM_LEADER),
            samples_per_chip: SAMPLE_RATE_HZ / CHIP_RATE_HZ,
            ..DfConfig::default()
        },
    )
    .expect("valid pipeline");
    let home = GeoPoint::new(-35.363261, 149.165230, 600.0);
    let own = OwnState {
        pos: home,
        vel_ned_mps: Vector3::new(5.0, 0.0, 0.0),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
        time_s: 0.0,
    };
    let mut guidance = Guidance::new(GuidanceConfig {
        offset: Offset::from_preset(2.0 * 2f64.sqrt(), 135.0, 0.0),
        ..GuidanceConfig::default()
    });
    let leader = geo_from_ned(&home, &Vector3::new(-2.0, 2.0, 0.0));
    guidance.on_atcc(
        &LeaderTrack {
            pos: leader,
            vel_ned_mps: Vector3::new(5.0, 0.0, 0.0),
            accel_ned_mss: None,
            yaw_deg: 0.0,
            sender_time_s: 0.0,
            receive_time_s: 0.0,
            beacon_power_dbm: 0.0,
        },
        0.0,
    );
    Rig {
        frames,
        decoder: Decoder::new(),
        df,
        guidance,
        own,
    }
}

/// One frame through the chain; returns the setpoint's bytes.
fn step(r: &mut Rig, i: usize) -> Vec<u8> {
    r.decoder.push(&r.frames[i % r.frames.len()]);
    let Some(Ok(Message::Array(frame))) = r.decoder.next_message() else {
        panic!("the frame decodes");
    };
    let now = 0.02 * (i % 20) as f64;
    let result = r.df.process(&frame.samples).expect("direction finding");
    let fix = DoaFix::from_frame(&result, now);
    let own = OwnState {
        time_s: now,
        ..r.own
    };
    r.guidance.on_doa(fix, &own, now);
    let out = r.guidance.update(&own, now);
    let sp = out
        .setpoint
        .expect("a setpoint while the leader is heard and seen");
    let msg = setpoint_message(&sp, 2, 1, (now * 1000.0) as u32).expect("finite setpoint");
    let header = MavHeader {
        system_id: 2,
        component_id: 191,
        sequence: i as u8,
    };
    encode_v2(
        header,
        &MavMessage::SET_POSITION_TARGET_GLOBAL_INT(msg),
        None,
    )
}

/// The calling thread's CPU time, µs.
fn thread_cpu_us() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as f64 * 1e6 + ts.tv_nsec as f64 / 1e3
}

fn percentiles() {
    let mut r = rig();
    for i in 0..50 {
        black_box(step(&mut r, i)); // warm caches and filters
    }
    let (mut wall, mut cpu): (Vec<f64>, Vec<f64>) = (0..FRAMES)
        .map(|i| {
            let (t, c) = (Instant::now(), thread_cpu_us());
            black_box(step(&mut r, i));
            (t.elapsed().as_secs_f64() * 1e6, thread_cpu_us() - c)
        })
        .unzip();
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| v[((p / 100.0) * (v.len() - 1) as f64).round() as usize];
    println!(
        "\nframe in -> setpoint out, {FRAMES} frames (16 elements, 256 snapshots, 3 beacons):"
    );
    println!("  {:>6} {:>10} {:>10}", "pct", "wall", "thread CPU");
    for p in [50.0, 90.0, 99.0, 99.9, 100.0] {
        println!("  {:>5}% {:>7.0} µs {:>7.0} µs", p, q(&wall, p), q(&cpu, p));
    }
    let verdict = |v: &[f64]| {
        if q(v, 99.0) <= 2000.0 {
            "met"
        } else {
            "NOT met"
        }
    };
    println!(
        "  target p99 <= 2000 µs: wall {}, CPU {}\n",
        verdict(&wall),
        verdict(&cpu)
    );
}

fn bench(c: &mut Criterion) {
    percentiles();
    let mut r = rig();
    let mut i = 0;
    c.bench_function("frame bytes -> setpoint bytes", |b| {
        b.iter(|| {
            i += 1;
            black_box(step(&mut r, i))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
