//! The whole per-frame direction-finding pipeline on the default array (16
//! elements), 256 snapshots, 3 IFC beacons (the paper's case 1), leader expected —
//! and its stages, to see where the time goes.

use companion::df::covariance::{sample_covariance_into, CovarianceWorkspace};
use companion::df::{CMatrix, DfConfig, DfPipeline, HermitianEigen, Music2d, MusicConfig};
use criterion::{criterion_group, criterion_main, Criterion};
use rf_model::{synthesize, ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform};
use std::hint::black_box;

fn frame() -> (ArrayGeometry, rf_model::Snapshots) {
    let array = ArrayGeometry::default_airframe();
    let ifc = |g| Waveform::Ifc {
        id: IfcId::new(2, g).expect("IFC 2.g exists"),
    };
    let sources = [
        Source::new(Direction::new(45.0, 2.0), 15.0, ifc(1)),
        Source::new(Direction::new(60.0, 0.0), 20.0, ifc(2)),
        Source::new(Direction::new(150.0, 3.0), 15.0, ifc(3)),
    ];
    let cfg = SynthConfig::new(1.0e6, 1.0e6, Noise::PowerDbm(0.0));
    let x = synthesize(&array, &sources, &cfg, 256, 1).expect("valid synthesis");
    (array, x)
}

fn bench(c: &mut Criterion) {
    let (array, x) = frame();
    let config = DfConfig {
        expected_ifc: Some(IfcId::new(2, 1).expect("IFC 2.1 exists")),
        ..DfConfig::default()
    };
    let mut pipeline = DfPipeline::new(&array, config).expect("valid pipeline");
    c.bench_function("pipeline 16 el, 256 snap, 3 src", |b| {
        b.iter(|| black_box(pipeline.process(black_box(&x)).expect("frame")))
    });

    let mut ws = CovarianceWorkspace::new(16, 256);
    let mut r = CMatrix::zeros(16, 16);
    c.bench_function("stage: covariance", |b| {
        b.iter(|| sample_covariance_into(black_box(&x), &mut ws, &mut r).expect("block"))
    });
    c.bench_function("stage: eigendecomposition", |b| {
        b.iter(|| black_box(HermitianEigen::new(black_box(&r)).expect("eig")))
    });
    let eig = HermitianEigen::new(&r).expect("eig");
    let es = eig.vectors.columns(0, 3).into_owned();
    let mut music = Music2d::new(&array, MusicConfig::default()).expect("grid");
    c.bench_function("stage: MUSIC grid + refinement", |b| {
        b.iter(|| black_box(music.search(black_box(&es), 3).expect("peaks")))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
