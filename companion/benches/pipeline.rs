//! The whole per-frame direction-finding pipeline on the default array (16
//! elements), 256 snapshots, 3 IFC beacons (the paper's case 1), leader expected —
//! and its stages, to see where the time goes; and the code-aided pipeline with 20
//! beacons of distinct codes at 2 samples per chip (the bridge's rate).
//!
//! Two clocks: criterion's wall clock, and the calling thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`, group `cpu/…`), which is the time on one core and does
//! not count the time the thread waits for the CPU when other processes share the
//! machine.

use companion::df::covariance::{CovarianceWorkspace, sample_covariance_into};
use companion::df::identify::{CodeCorrelator, IdentifyConfig};
use companion::df::{
    CMatrix, CodeAided, DfConfig, DfPipeline, HermitianEigen, Music2d, MusicConfig,
};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, criterion_group, criterion_main};
use rf_model::{ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform, synthesize};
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

/// 20 beacons of distinct codes (IFC 2.1 ..= 3.4), 0–10 dB per element, directions
/// spread over the circle and −20°..30° in elevation, 2 samples per chip, K = 256.
fn frame20() -> (ArrayGeometry, rf_model::Snapshots, IfcId) {
    let array = ArrayGeometry::default_airframe();
    let sources: Vec<Source> = (0..20)
        .map(|i| {
            let id = IfcId::from_code_index(1 + i).expect("family index");
            let dir = Direction::new(18.0 * i as f64 + 5.0, -20.0 + (i * 37 % 50) as f64);
            Source::new(dir, (i * 7 % 11) as f64, Waveform::Ifc { id })
        })
        .collect();
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
    let x = synthesize(&array, &sources, &cfg, 256, 3).expect("valid synthesis");
    (array, x, IfcId::from_code_index(1).expect("IFC 2.1"))
}

/// The calling thread's CPU time, nanoseconds.
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

fn thread_cpu_ns() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as f64 * 1e9 + ts.tv_nsec as f64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = f64;
    type Value = f64;
    fn start(&self) -> f64 {
        thread_cpu_ns()
    }
    fn end(&self, start: f64) -> f64 {
        thread_cpu_ns() - start
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // Values are nanoseconds, as the wall clock's.
        WALL.formatter()
    }
}

fn bench_cpu(c: &mut Criterion<ThreadCpuTime>) {
    let (array, x) = frame();
    let config = DfConfig {
        expected_ifc: Some(IfcId::new(2, 1).expect("IFC 2.1 exists")),
        ..DfConfig::default()
    };
    let mut pipeline = DfPipeline::new(&array, config).expect("valid pipeline");
    c.bench_function("cpu/pipeline 16 el, 256 snap, 3 src", |b| {
        b.iter(|| black_box(pipeline.process(black_box(&x)).expect("frame")))
    });

    // One source's code correlation at every code phase, at the bridge's default
    // 2 samples per chip (254 phases per 127-chip period), 256 snapshots.
    let x2 = {
        let ifc = Waveform::Ifc {
            id: IfcId::new(2, 1).expect("IFC 2.1 exists"),
        };
        let sources = [Source::new(Direction::new(45.0, 2.0), 15.0, ifc)];
        let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
        synthesize(&array, &sources, &cfg, 256, 2).expect("valid synthesis")
    };
    let mut ws = CovarianceWorkspace::new(16, 256);
    ws.load(&x2);
    let w = array.steering(&Direction::new(45.0, 2.0)).unscale(16.0);
    let mut corr = CodeCorrelator::new(IdentifyConfig {
        samples_per_chip: 2.0,
        ..IdentifyConfig::new(IfcId::new(2, 1).expect("IFC 2.1 exists"))
    })
    .expect("correlator");
    c.bench_function("cpu/code correlation, 1 source, 254 phases", |b| {
        b.iter(|| black_box(corr.correlate_series(black_box(&ws.series), &w)))
    });

    let (array, x20, leader) = frame20();
    let config = DfConfig {
        expected_ifc: Some(leader),
        samples_per_chip: 2.0,
        ..DfConfig::default()
    };
    let mut pipeline = DfPipeline::new(&array, config).expect("valid pipeline");
    assert!(
        pipeline.process(&x20).expect("frame").leader.is_some(),
        "the bench frame names its leader"
    );
    c.bench_function(
        "cpu/pipeline 16 el, 256 snap, 20 beacons, code-aided",
        |b| b.iter(|| black_box(pipeline.process(black_box(&x20)).expect("frame"))),
    );
    let mut ws = CovarianceWorkspace::new(16, 256);
    let mut r = CMatrix::zeros(16, 16);
    sample_covariance_into(&x20, &mut ws, &mut r).expect("block");
    let mut coded = CodeAided::new(&array, leader, 2, 1e-6).expect("estimator");
    let mut music = Music2d::new(&array, MusicConfig::default()).expect("grid");
    c.bench_function("cpu/stage: code-aided leader, 20 beacons", |b| {
        b.iter(|| {
            black_box(
                coded
                    .process(black_box(&ws.series), &r, &mut music, -60.0, 60.0)
                    .expect("frame"),
            )
        })
    });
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
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = bench_cpu
}
criterion_main!(benches, cpu);
