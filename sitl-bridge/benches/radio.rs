//! The radio medium's cost on the world thread: one step with N idle modem
//! clients (the per-step overhead: accept and read attempts on every socket),
//! and one frame broadcast to N members (range checks, scheduling, delivery and
//! socket writes). Real sockets on 127.0.0.1; a reader thread drains the
//! clients so their sockets never fill.
//!
//! `cargo bench -p sitl-bridge --bench radio`

use std::io::Read;
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};
use nalgebra::Vector3;
use sitl_bridge::net::frame::encode_v2;
use sitl_bridge::net::radio::{RadioConfig, RadioMedium};

/// A medium with `n` connected clients, drained by a thread until `stop`.
fn setup(n: usize, stop: &Arc<AtomicBool>) -> (RadioMedium, Vec<Vector3<f64>>) {
    let cfg = RadioConfig {
        latency_s: 0.0,
        ..RadioConfig::ephemeral()
    };
    let mut m = RadioMedium::bind(&cfg, n).expect("binds");
    let pos: Vec<Vector3<f64>> = (0..n).map(|i| Vector3::new(i as f64, 0.0, -10.0)).collect();
    let clients: Vec<TcpStream> = m
        .ports()
        .iter()
        .map(|&a| {
            let s = TcpStream::connect(a).expect("connect");
            s.set_nonblocking(true).expect("non-blocking");
            s
        })
        .collect();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(0..n).all(|v| m.is_connected(v)) {
        assert!(Instant::now() < deadline, "clients not accepted");
        m.step(0.0, &pos);
    }
    let stop = Arc::clone(stop);
    std::thread::spawn(move || {
        let mut clients = clients;
        let mut buf = [0u8; 65536];
        while !stop.load(Ordering::Relaxed) {
            for c in clients.iter_mut() {
                while let Ok(k) = c.read(&mut buf) {
                    if k == 0 {
                        break;
                    }
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    });
    (m, pos)
}

fn heartbeat() -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
    )
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("radio");
    for n in [10usize, 100] {
        let stop = Arc::new(AtomicBool::new(false));
        let (mut m, pos) = setup(n, &stop);
        let mut t = 0.0;
        g.bench_with_input(BenchmarkId::new("idle_step", n), &n, |b, _| {
            b.iter(|| {
                t += 0.0025;
                m.step(t, &pos);
            })
        });
        let frame = heartbeat();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("broadcast_step", n), &n, |b, _| {
            b.iter(|| {
                t += 0.0025;
                m.inject_from_gcs(t, &frame);
                m.step(t, &pos);
            })
        });
        let s = m.stats();
        assert_eq!(s.dropped_backlog, 0, "the drain kept up: {s:?}");
        stop.store(true, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(5));
    }
    g.finish();
}

criterion_group! {
    name = benches;
    // The plots' font rendering is not needed for the numbers.
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
