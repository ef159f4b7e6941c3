//! The RF feed's cost per array frame: synthesis for one receiver (16 elements,
//! K = 256, default noise and ground reflection) from 1, 4 and 12 beacons, and
//! the encoding of the frame for the wire. The `scale` scenario makes 100
//! receivers × 50 frames/s = 5000 frames per simulated second.
//!
//! `cargo bench -p sitl-bridge --bench rf`

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3};
use rf_model::IfcId;
use rf_model::frontend::{self, ArrayFrame, LinkCounts, Message};
use sitl_bridge::rf::{FrameSynth, Receiver, RfConfig, Transmitter, TxWaveform};

/// `n` beacons of different codes on a ring of 10–40 m around the receiver, at
/// heights of 5–15 m.
fn transmitters(n: usize) -> Vec<Transmitter> {
    let codes: Vec<IfcId> = [(1, 0), (2, 1), (2, 2), (2, 3), (3, 1), (3, 2)]
        .iter()
        .map(|&(t, g)| IfcId::new(t, g).expect("a code of the family"))
        .collect();
    (0..n)
        .map(|i| {
            let az = i as f64 * 2.4;
            let r = 10.0 + 30.0 * (i as f64 / n.max(1) as f64);
            Transmitter {
                pos_ned_m: Vector3::new(r * az.cos(), r * az.sin(), -5.0 - (i % 3) as f64 * 5.0),
                power_dbm: 0.0,
                waveform: TxWaveform::Ifc(codes[i % codes.len()]),
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = RfConfig::default();
    let mut synth = FrameSynth::new(&cfg).expect("default RF config");
    let rx = Receiver {
        pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
        att: UnitQuaternion::from_euler_angles(0.05, -0.1, 1.0),
    };
    let mut g = c.benchmark_group("rf_frame_synthesis");
    g.throughput(Throughput::Elements(1));
    for n in [1usize, 4, 12] {
        let txs = transmitters(n);
        let mut seq = 0u32;
        g.bench_with_input(BenchmarkId::new("transmitters", n), &txs, |b, txs| {
            b.iter(|| {
                seq = seq.wrapping_add(1);
                black_box(synth.frame(0, seq, black_box(&rx), txs))
            })
        });
    }
    g.finish();

    let (samples, _) = synth.frame(0, 0, &rx, &transmitters(4));
    let msg = Message::Array(ArrayFrame {
        seq: 0,
        time_us: 0,
        sample_rate_hz: cfg.sample_rate_hz,
        freq_hz: cfg.array.freq_hz,
        lockstep: true,
        sent: LinkCounts::default(),
        samples,
    });
    c.bench_function("rf_frame_encode", |b| {
        b.iter(|| black_box(frontend::encode(black_box(&msg))))
    });
}

criterion_group! {
    name = benches;
    // Plots need system fonts the build machines may not have.
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
