use companion::df::covariance::{CovarianceWorkspace, sample_covariance_into};
use companion::df::gold::GoldBank;
use companion::df::{CMatrix, CodeAided, Music2d, MusicConfig};
use rf_model::{ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform, synthesize};
use std::time::Instant;
#[test]
fn timing() {
    let array = ArrayGeometry::default_airframe();
    let sources: Vec<Source> = (0..20).map(|i| {
        let id = IfcId::from_code_index(1 + i).unwrap();
        Source::new(Direction::new(18.0 * i as f64 + 5.0, -20.0 + (i * 37 % 50) as f64), (i * 7 % 11) as f64, Waveform::Ifc { id })
    }).collect();
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
    let x = synthesize(&array, &sources, &cfg, 256, 3).unwrap();
    let mut ws = CovarianceWorkspace::new(16, 256);
    let mut r = CMatrix::zeros(16, 16);
    sample_covariance_into(&x, &mut ws, &mut r).unwrap();
    let mut coded = CodeAided::new(&array, IfcId::from_code_index(1).unwrap(), 2, 1e-6).unwrap();
    let mut music = Music2d::new(&array, MusicConfig::default()).unwrap();
    for _ in 0..20 { coded.process(&ws.series, &r, &mut music, -60.0, 60.0).unwrap(); }
    let t = Instant::now();
    for _ in 0..200 { coded.process(&ws.series, &r, &mut music, -60.0, 60.0).unwrap(); }
    eprintln!("TIMING coded {:?}", t.elapsed() / 200);
    let mut bank = GoldBank::new(2).unwrap();
    let sums = vec![0.5f32; 2 * 127 * 32];
    let t = Instant::now();
    for _ in 0..200 { std::hint::black_box(bank.search(&sums, 32)); }
    eprintln!("TIMING bank {:?}", t.elapsed() / 200);
}
