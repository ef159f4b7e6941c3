//! The quick start's offline flow across processes: `rf-synth` writes a SigMF
//! recording of the paper's case 2 (leader straight ahead, neighbouring groups'
//! leaders at 30° and 150°), `companion doa` estimates it.

use std::process::Command;
use swarm_e2e::{scratch_dir, workspace_bin, workspace_root};

#[test]
fn rf_synth_then_companion_doa_finds_case_2() {
    let synth = workspace_bin("rf-model", "rf-synth");
    let companion = workspace_bin("companion", "companion");
    let dir = scratch_dir("case2");
    let airframe = workspace_root().join("config/airframes/default.toml");
    let base = dir.join("case2");

    let out = Command::new(&synth)
        .arg("--airframe")
        .arg(&airframe)
        .arg("--out")
        .arg(&base)
        .args(["--snapshots", "2560", "--noise-dbm", "0", "--seed", "3"])
        .args(["--source", "0,0,20,ifc:1.0"])
        .args(["--source", "30,0,20,ifc:2.2"])
        .args(["--source", "150,0,20,ifc:2.3"])
        .output()
        .expect("run rf-synth");
    assert!(
        out.status.success(),
        "rf-synth: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = Command::new(&companion)
        .arg("doa")
        .arg("--airframe")
        .arg(&airframe)
        .arg("--sigmf")
        .arg(base.with_extension("sigmf-meta"))
        .args([
            "--block",
            "256",
            "--sources",
            "auto",
            "--ifc",
            "1.0",
            "--json",
        ])
        .output()
        .expect("run companion doa");
    assert!(
        out.status.success(),
        "companion: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect();
    assert_eq!(lines.len(), 10, "2560 snapshots in blocks of 256");
    for line in &lines {
        assert_eq!(line["num_sources"], 3, "{line}");
        let leader = &line["leader"];
        let az = leader["az_deg"].as_f64().expect("a leader in every block");
        let off = (az + 180.0).rem_euclid(360.0) - 180.0;
        assert!(off.abs() < 0.5, "leader ahead within 0.5°: {line}");
        assert!(leader["el_deg"].as_f64().expect("el").abs() < 0.5, "{line}");
        assert_eq!(leader["ifc"], "1.0");
        let mut az: Vec<f64> = line["sources"]
            .as_array()
            .expect("sources")
            .iter()
            .map(|s| s["az_deg"].as_f64().expect("az"))
            .collect();
        az.sort_by(f64::total_cmp);
        // Sorted: ~0 (or ~360), 30, 150.
        let near = |x: f64, t: f64| ((x - t + 180.0).rem_euclid(360.0) - 180.0).abs() < 0.5;
        assert!(az.iter().any(|&a| near(a, 30.0)), "{line}");
        assert!(az.iter().any(|&a| near(a, 150.0)), "{line}");
    }
}
