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
    run_with(
        file,
        out,
        base_port,
        &workspace_bin("companion", "companion"),
        extra,
    )
}

/// [`run`] with `companion` as the companion program.
pub fn run_with(
    file: &Path,
    out: &Path,
    base_port: u16,
    companion: &Path,
    extra: &[&str],
) -> Output {
    let bridge = workspace_bin("sitl-bridge", "sitl-bridge");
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
    report_of(run(file, out, base_port, extra), out)
}

/// [`run_ok`] with `companion` as the companion program.
pub fn run_ok_with(
    file: &Path,
    out: &Path,
    base_port: u16,
    companion: &Path,
    extra: &[&str],
) -> Value {
    report_of(run_with(file, out, base_port, companion, extra), out)
}

/// The run's summary.json, failing with the run's output if it failed.
fn report_of(o: Output, out: &Path) -> Value {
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

/// Setpoints per second from vehicle `i`'s companion (component 191) to its
/// autopilot, SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT, counted in the run's
/// `tlogs/vehicle{i+1}.tlog` over the last `window_s` of them (the report's
/// `setpoint_rate_hz` counts GLOBAL_INT only).
pub fn setpoint_rate_from_tlog(out: &Path, i: usize, window_s: f64) -> f64 {
    use companion::link::Parser;
    use mavlink::dialects::ardupilotmega::MavMessage;
    let sysid = (i + 1) as u8;
    let path = out.join(format!("tlogs/vehicle{}.tlog", i + 1));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut times = Vec::new();
    let mut pos = 0;
    // Records: an 8-byte big-endian timestamp (µs), then one MAVLink frame.
    while pos + 10 < bytes.len() {
        let t_us = u64::from_be_bytes(bytes[pos..pos + 8].try_into().unwrap_or([0; 8]));
        let start = pos + 8;
        let len = match bytes[start] {
            0xFD => 12 + bytes[start + 1] as usize + if bytes[start + 2] & 1 == 1 { 13 } else { 0 },
            0xFE => 8 + bytes[start + 1] as usize,
            _ => break,
        };
        if start + len > bytes.len() {
            break;
        }
        let mut p = Parser::new();
        p.push(&bytes[start..start + len]);
        if let Some(Ok(f)) = p.next_frame() {
            if f.header.component_id == 191 {
                let target = match f.decode() {
                    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)) => Some(s.target_system),
                    Ok(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(s)) => Some(s.target_system),
                    _ => None,
                };
                if target == Some(sysid) {
                    times.push(t_us as f64 * 1e-6);
                }
            }
        }
        pos = start + len;
    }
    let Some(&last) = times.last() else {
        return 0.0;
    };
    times.iter().filter(|&&t| t > last - window_s).count() as f64 / window_s
}
