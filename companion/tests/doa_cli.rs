//! `companion doa` end to end: a SigMF recording written with rf-model, the binary run
//! on it, its JSON lines read back.

use rf_model::sigmf::{SigmfMeta, SigmfWriter};
use rf_model::synth::{Noise, Source, SynthConfig, Synthesizer, Waveform};
use rf_model::{ArrayGeometry, Cf32, Direction, IfcId};
use std::path::{Path, PathBuf};
use std::process::Command;

const SAMPLE_RATE_HZ: f64 = 2.0e6;
const CHIP_RATE_HZ: f64 = 1.0e6;

fn workdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("companion-doa-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn ifc(s: &str) -> Waveform {
    Waveform::Ifc {
        id: s.parse::<IfcId>().expect("valid code"),
    }
}

/// The paper's case 1 on the default array, SNR 20 dB per element (a leader a few metres away is received far above that).
fn write_case1(base: &Path, snapshots: usize, poison_block: Option<usize>) {
    let array = ArrayGeometry::default_airframe();
    let sources = vec![
        Source::new(Direction::new(45.0, 0.0), 20.0, ifc("2.1")),
        Source::new(Direction::new(60.0, 0.0), 20.0, ifc("2.2")),
        Source::new(Direction::new(150.0, 0.0), 20.0, ifc("2.3")),
    ];
    let cfg = SynthConfig::new(SAMPLE_RATE_HZ, CHIP_RATE_HZ, Noise::PowerDbm(0.0));
    let mut syn = Synthesizer::new(array.clone(), sources, cfg, 7).expect("synthesizer");
    let mut meta = SigmfMeta::new(SAMPLE_RATE_HZ, array.freq_hz, &array);
    meta.ifc_chip_rate_hz = Some(CHIP_RATE_HZ);
    let mut w = SigmfWriter::create(base, meta).expect("create recording");
    for b in 0..snapshots / 256 {
        let mut block = syn.next_block(256).expect("block");
        if poison_block == Some(b) {
            block[(3, 17)] = Cf32::new(f32::NAN, 0.0);
        }
        w.write_block(&block).expect("write");
    }
    w.finish().expect("finish");
}

fn companion() -> Command {
    Command::new(env!("CARGO_BIN_EXE_companion"))
}

/// The JSON lines of a `companion doa --json` that succeeded.
fn json_lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::str::from_utf8(&out.stdout)
        .expect("utf-8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is one JSON object"))
        .collect()
}

fn airframe() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/airframes/default.toml")
}

#[test]
fn doa_json_finds_case1_and_names_the_leader() {
    let dir = workdir("case1");
    let base = dir.join("case1");
    write_case1(&base, 256 * 8, None);
    let out = companion()
        .args(["doa", "--airframe"])
        .arg(airframe())
        .arg("--sigmf")
        .arg(base.with_extension("sigmf-meta"))
        .args([
            "--block",
            "256",
            "--sources",
            "auto",
            "--ifc",
            "2.1",
            "--json",
        ])
        .output()
        .expect("run companion");
    let lines = json_lines(&out);
    assert_eq!(lines.len(), 8, "one line per block of 256 snapshots");
    let truth = [45.0, 60.0, 150.0];
    for (i, line) in lines.iter().enumerate() {
        assert_eq!(line["sample_start"], serde_json::json!(i * 256));
        assert_eq!(line["num_sources"], serde_json::json!(3));
        let sources = line["sources"].as_array().expect("sources array");
        for &az in &truth {
            let best = sources
                .iter()
                .map(|s| {
                    let d = Direction::new(
                        s["az_deg"].as_f64().expect("az_deg"),
                        s["el_deg"].as_f64().expect("el_deg"),
                    );
                    d.angle_to_deg(&Direction::new(az, 0.0))
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 0.5,
                "block {i}: no source within 0.5° of {az}° ({best:.3}°)"
            );
            assert!(sources.iter().all(|s| s["spectrum_db"].is_number()));
        }
        let leader = &line["leader"];
        let leader_dir = Direction::new(
            leader["az_deg"].as_f64().expect("leader az"),
            leader["el_deg"].as_f64().expect("leader el"),
        );
        assert!(
            leader_dir.angle_to_deg(&Direction::new(45.0, 0.0)) < 0.5,
            "block {i}: {leader}"
        );
        assert_eq!(leader["ifc"], serde_json::json!("2.1"));
    }
}

#[test]
fn doa_without_the_expected_code_names_no_leader() {
    let dir = workdir("nocode");
    let base = dir.join("nocode");
    write_case1(&base, 256 * 4, None);
    let out = companion()
        .arg("doa")
        .arg("--sigmf")
        .arg(&base)
        .args(["--ifc", "3.7", "--json"])
        .output()
        .expect("run companion");
    assert!(out.status.success());
    for line in String::from_utf8(out.stdout).expect("utf-8").lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("json");
        assert!(v["leader"].is_null(), "{line}");
    }
}

#[test]
fn a_block_with_nan_samples_is_reported_and_the_rest_is_processed() {
    let dir = workdir("nan");
    let base = dir.join("nan");
    write_case1(&base, 256 * 4, Some(2));
    let out = companion()
        .arg("doa")
        .arg("--sigmf")
        .arg(&base)
        .arg("--json")
        .output()
        .expect("run companion");
    assert_eq!(
        out.status.code(),
        Some(2),
        "refused blocks give exit status 2"
    );
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .expect("utf-8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(lines.len(), 4, "nothing is lost: every block has its line");
    assert_eq!(lines[2]["sample_start"], serde_json::json!(512));
    let err = lines[2]["error"].as_str().expect("error line");
    assert!(err.contains("not finite"), "{err}");
    for i in [0, 1, 3] {
        assert_eq!(lines[i]["num_sources"], serde_json::json!(3));
    }
}

#[test]
fn bad_command_lines_and_files_get_clear_errors() {
    let dir = workdir("bad");
    let missing = dir.join("nothing.sigmf-meta");
    let out = companion()
        .arg("doa")
        .arg("--sigmf")
        .arg(&missing)
        .output()
        .expect("run companion");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nothing.sigmf-meta"), "names the file: {err}");

    let out = companion()
        .args(["doa", "--sigmf", "x.sigmf-meta", "--sources", "many"])
        .output()
        .expect("run companion");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected a number of sources"));

    let out = companion()
        .args(["doa", "--sigmf", "x.sigmf-meta", "--ifc", "banana"])
        .output()
        .expect("run companion");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--ifc"));

    let base = dir.join("rec");
    write_case1(&base, 256, None);
    let out = companion()
        .arg("doa")
        .arg("--sigmf")
        .arg(&base)
        .args(["--sources", "16"])
        .output()
        .expect("run companion");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("16"), "says how many were asked for: {err}");
}

/// `companion doa` with `extra` options on a valid recording: the exit status and
/// stderr.
fn doa_refusal(base: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let out = companion()
        .arg("doa")
        .arg("--sigmf")
        .arg(base)
        .args(extra)
        .output()
        .expect("run companion");
    assert!(
        out.stdout.is_empty(),
        "{extra:?}: nothing processed, got {}",
        String::from_utf8_lossy(&out.stdout)
    );
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn usage_and_input_errors_exit_2_naming_the_cause() {
    let dir = workdir("usage");
    let base = dir.join("rec");
    write_case1(&base, 256, None);
    for (extra, says) in [
        (
            &["--sources", "100"][..],
            "100 sources is more than the array can resolve: 16 elements resolve at most",
        ),
        (
            &["--el-min", "30", "--el-max", "10"][..],
            "--el-min 30 is above --el-max 10",
        ),
        (
            &["--el-max", "95"][..],
            "--el-max 95: expected -90 ..= 90 degrees",
        ),
        (
            &["--loading", "NaN"][..],
            "--loading NaN: expected 0 ..= 10",
        ),
        (&["--chip-rate=-1"][..], "--chip-rate -1"),
    ] {
        let (code, err) = doa_refusal(&base, extra);
        assert_eq!(code, Some(2), "{extra:?}: {err}");
        assert!(err.contains(says), "{extra:?}: {err}");
    }

    // A recording whose metadata is out of range, and one that is missing.
    let meta = base.with_extension("sigmf-meta");
    let text = std::fs::read_to_string(&meta).expect("meta");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["global"]["core:sample_rate"] = serde_json::json!(-1.0);
    std::fs::write(&meta, v.to_string()).expect("write meta");
    let (code, err) = doa_refusal(&base, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("field `global.core:sample_rate` is -1"),
        "{err}"
    );
    let (code, err) = doa_refusal(&dir.join("absent"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("absent.sigmf-meta"), "{err}");
}

#[test]
fn help_explains_every_option() {
    let out = companion().args(["doa", "--help"]).output().expect("run");
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for opt in [
        "--airframe",
        "--sigmf",
        "--block",
        "--sources",
        "--ifc",
        "--chip-rate",
        "--el-min",
        "--el-max",
        "--loading",
        "--forward-backward",
        "--json",
    ] {
        assert!(help.contains(opt), "--help lists {opt}");
    }
}

/// 20 beacons of distinct codes (IFC 2.1 ..= 3.4) on the default array, more than
/// its 16 elements: 0–10 dB per element, directions around the circle, elevations
/// −20°..29°, 8 blocks of 256 snapshots at 2 samples per chip (seed 11). Every
/// block names the leader (IFC 2.6 at 95°, 6.0 dB) within 1° by the code-aided
/// estimator, with its standard deviations, and lists the beacons found by code.
#[test]
fn doa_json_names_the_leader_among_twenty_beacons() {
    let dir = workdir("twenty");
    let base = dir.join("twenty");
    let array = ArrayGeometry::default_airframe();
    let sources: Vec<Source> = (0..20)
        .map(|i| {
            let id = IfcId::from_code_index(1 + i).expect("family index");
            let d = Direction::new(18.0 * i as f64 + 5.0, -20.0 + (i * 37 % 50) as f64);
            Source::new(d, (i * 7 % 11) as f64, Waveform::Ifc { id })
        })
        .collect();
    let leader = sources[5];
    assert_eq!(leader.waveform, ifc("2.6"));
    let cfg = SynthConfig::new(SAMPLE_RATE_HZ, CHIP_RATE_HZ, Noise::PowerDbm(0.0));
    let mut syn = Synthesizer::new(array.clone(), sources, cfg, 11).expect("synthesizer");
    let mut meta = SigmfMeta::new(SAMPLE_RATE_HZ, array.freq_hz, &array);
    meta.ifc_chip_rate_hz = Some(CHIP_RATE_HZ);
    let mut w = SigmfWriter::create(&base, meta).expect("create recording");
    for _ in 0..8 {
        w.write_block(&syn.next_block(256).expect("block"))
            .expect("write");
    }
    w.finish().expect("finish");
    let out = companion()
        .args(["doa", "--sigmf"])
        .arg(base.with_extension("sigmf-meta"))
        .args(["--block", "256", "--ifc", "2.6", "--json"])
        .output()
        .expect("run companion");
    let lines = json_lines(&out);
    assert_eq!(lines.len(), 8);
    for (i, line) in lines.iter().enumerate() {
        let l = &line["leader"];
        let d = Direction::new(
            l["az_deg"].as_f64().expect("leader az"),
            l["el_deg"].as_f64().expect("leader el"),
        );
        assert!(d.angle_to_deg(&leader.dir) < 1.0, "block {i}: {l}");
        assert_eq!(l["ifc"], serde_json::json!("2.6"));
        assert_eq!(l["estimator"], serde_json::json!("code-aided"), "{l}");
        for key in ["az_std_deg", "el_std_deg"] {
            let s = l[key].as_f64().expect("std");
            assert!(s > 0.0 && s < 1.0, "block {i}: {key} = {s}");
        }
        let idx = l["source_index"].as_u64().expect("index") as usize;
        assert_eq!(
            line["sources"][idx]["estimator"],
            serde_json::json!("code-aided")
        );
        let beacons = line["beacons"].as_array().expect("beacons");
        assert!(beacons.len() >= 18, "block {i}: {} beacons", beacons.len());
        assert!(beacons.iter().any(|b| b["ifc"] == "2.6"));
    }
}
