//! Shared by the scenario tests: run `sitl-bridge run` as a user would and read
//! the report it writes.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use swarm_e2e::{workspace_bin, workspace_root};

/// A fresh, empty directory under the system's temp dir.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("swarm-scenario-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A shipped scenario file.
pub fn scenario(name: &str) -> PathBuf {
    workspace_root()
        .join("config/scenarios")
        .join(format!("{name}.toml"))
}

/// `sitl-bridge run FILE --out OUT --quiet --base-port PORT …` (lockstep);
/// ports are distinct per test so the tests can run side by side.
pub fn run(file: &Path, out: &Path, base_port: u16, extra: &[&str]) -> Output {
    let bridge = workspace_bin("sitl-bridge", "sitl-bridge");
    let companion = workspace_bin("companion", "companion");
    Command::new(bridge)
        .arg("run")
        .arg(file)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(["--base-port", &base_port.to_string()])
        // No UDP ground station: other tests may listen on 14550.
        .args(["--gcs-udp", "none"])
        .arg("--companion")
        .arg(companion)
        .args(extra)
        .output()
        .expect("run sitl-bridge")
}

/// Runs and reads `summary.json`, failing with the run's output if it failed.
pub fn run_ok(file: &Path, out: &Path, base_port: u16, extra: &[&str]) -> Value {
    let o = run(file, out, base_port, extra);
    assert!(
        o.status.success(),
        "sitl-bridge run failed ({}):\nstdout:\n{}\nstderr (last lines):\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        tail(&String::from_utf8_lossy(&o.stderr), 30)
    );
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// `vehicles[i].key` as a number (panics with the summary if absent or null).
pub fn num(summary: &Value, section: &[&str], i: usize, key: &str) -> f64 {
    let mut v = summary;
    for s in section {
        v = &v[*s];
    }
    v["vehicles"][i][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{section:?}.vehicles[{i}].{key} missing in {summary:#}"))
}
