//! Costs the simulator and the tools pay per frame: synthesis of one 256-snapshot
//! frame for the default array, the CRB of three sources, SigMF block reads, and the
//! RF front-end decoder on a hostile stream (20 000 stacked headers, then a frame).
//!
//! `cargo bench -p rf-model`

use criterion::{Criterion, criterion_group, criterion_main};
use rf_model::frontend::{Decoder, MAGIC, Message, VERSION, encode};
use rf_model::sigmf::{SigmfMeta, SigmfReader, SigmfWriter};
use rf_model::synth::{Synthesizer, synthesize};
use rf_model::{
    ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform, stochastic_crb,
};
use std::hint::black_box;

fn sources() -> Vec<Source> {
    let ifc = |t, g| Waveform::Ifc {
        id: IfcId { tier: t, group: g },
    };
    vec![
        Source::new(Direction::new(45.0, 0.0), 10.0, ifc(2, 1)),
        Source::new(Direction::new(60.0, 0.0), 10.0, ifc(2, 2)),
        Source::new(Direction::new(150.0, 0.0), 10.0, ifc(2, 3)),
    ]
}

fn bench(c: &mut Criterion) {
    let array = ArrayGeometry::default_airframe();
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
    let src = sources();

    c.bench_function("synthesize 16 el × 256 snapshots, 3 IFC sources", |b| {
        b.iter(|| synthesize(black_box(&array), black_box(&src), &cfg, 256, 1))
    });

    // 20 000 headers each claiming a 16 × 256 array frame, then one real frame.
    let mut hostile = Vec::new();
    for _ in 0..20_000 {
        hostile.extend_from_slice(&MAGIC);
        hostile.extend_from_slice(&[VERSION, 1, 0, 0]);
        hostile.extend_from_slice(&((43 + 16 * 256 * 8) as u32).to_le_bytes());
    }
    let good = synthesize(&array, &src, &cfg, 256, 1).expect("synthesis");
    let frame = rf_model::frontend::ArrayFrame {
        seq: 1,
        time_us: 20_000,
        sample_rate_hz: 2.0e6,
        freq_hz: array.freq_hz,
        lockstep: false,
        sent: Default::default(),
        samples: good,
    };
    hostile.extend_from_slice(&encode(&Message::Array(frame)));
    c.bench_function(
        "decode 20 000 stacked headers then one 16 × 256 frame",
        |b| {
            b.iter(|| {
                let mut d = Decoder::new();
                d.push(black_box(&hostile));
                let mut n = 0;
                while let Some(r) = d.next_message() {
                    n += usize::from(r.is_ok());
                }
                assert_eq!(n, 1);
            })
        },
    );

    let crb_src: Vec<_> = src.iter().map(|s| (s.dir, 10.0)).collect();
    c.bench_function("stochastic CRB, 16 el, 3 sources", |b| {
        b.iter(|| stochastic_crb(black_box(&array), black_box(&crb_src), 1.0, 256))
    });

    // A 1 Mi-snapshot recording (128 MiB) read back in 256-snapshot blocks.
    let dir = std::env::temp_dir().join(format!("rf-model-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let base = dir.join("rec");
    let mut syn = Synthesizer::new(array.clone(), src.clone(), cfg, 1).expect("valid sources");
    let mut w =
        SigmfWriter::create(&base, SigmfMeta::new(2.0e6, array.freq_hz, &array)).expect("create");
    for _ in 0..64 {
        w.write_block(&syn.next_block(16384).expect("block"))
            .expect("write");
    }
    w.finish().expect("finish");
    let mut group = c.benchmark_group("sigmf");
    group.sample_size(10);
    group.bench_function("read 1 Mi snapshots × 16 el in 256-snapshot blocks", |b| {
        b.iter(|| {
            let mut r = SigmfReader::open(&base).expect("open");
            let mut n = 0;
            while let Some(blk) = r.read_block(256).expect("read") {
                n += blk.ncols();
            }
            n
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
