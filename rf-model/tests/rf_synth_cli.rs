//! `rf-synth` as a user runs it: a recording written from the command line reads
//! back with its array, chip rate and true sources; bad command lines are refused.

use rf_model::ArrayGeometry;
use rf_model::sigmf::SigmfReader;
use std::process::Command;

fn rf_synth() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rf-synth"))
}

#[test]
fn a_recording_from_the_command_line_reads_back() {
    let dir = std::env::temp_dir().join(format!("rf-synth-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let base = dir.join("rec");
    let out = rf_synth()
        .arg("--out")
        .arg(&base)
        .args(["--snapshots", "1000", "--seed", "5", "--chip-rate", "5e5"])
        .args(["--source", "45,0,10,ifc:2.1", "--source", "150,5,3"])
        .output()
        .expect("run rf-synth");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let mut r = SigmfReader::open(&base.with_extension("sigmf-meta")).expect("valid recording");
    assert_eq!(r.num_snapshots(), 1000);
    let meta = r.meta().clone();
    assert_eq!(meta.num_channels, 16);
    assert_eq!(meta.ifc_chip_rate_hz, Some(5e5));
    assert_eq!(meta.sources.len(), 2);
    assert!((meta.sources[1].dir.az_deg - 150.0).abs() < 1e-9);
    let array = r.array_geometry().expect("geometry").expect("has geometry");
    let default = ArrayGeometry::default_airframe();
    for (a, b) in array.elements.iter().zip(&default.elements) {
        assert!((a.pos_m - b.pos_m).norm() < 1e-9, "default array recorded");
    }
    let block = r.read_block(1000).expect("read").expect("data");
    // Noise 0 dBm + 10 dBm + 3 dBm per element: mean power ≈ 10^0 + 10^1 + 10^0.3 mW.
    let p: f64 = block.iter().map(|x| x.norm_sqr() as f64).sum::<f64>() / block.len() as f64;
    let expected = 1.0 + 10.0 + 10f64.powf(0.3);
    assert!(
        (p / expected - 1.0).abs() < 0.1,
        "mean power {p:.2} mW, expected {expected:.2}"
    );
}

#[test]
fn bad_command_lines_are_refused_with_the_reason() {
    let out = rf_synth()
        .args(["--out", "x", "--source", "45,100,10"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("elevation"));

    let out = rf_synth()
        .args(["--out", "x", "--source", "45,0,10,ifc:99.99"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("99"));
}
