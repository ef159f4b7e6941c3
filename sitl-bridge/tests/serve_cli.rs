//! The `sitl-bridge serve` binary: printed ports, logs, clean exits, and
//! refusals that say what was wrong.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sitl_bridge::net::frame::FrameDecoder;

const BIN: &str = env!("CARGO_BIN_EXE_sitl-bridge");

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sitl-serve-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// (timestamp µs, system id) of every record in a tlog.
fn read_tlog(path: &Path) -> Vec<(u64, u32)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = Vec::new();
    let mut at = 0;
    while at + 8 < bytes.len() {
        let t = u64::from_be_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
        let mut d = FrameDecoder::new();
        let end = (at + 8 + 300).min(bytes.len());
        d.push(&bytes[at + 8..end]);
        let f = d
            .next_frame()
            .unwrap_or_else(|| panic!("no frame at offset {}", at + 8));
        // The record's frame starts right after its timestamp.
        assert_eq!(&bytes[at + 8..at + 8 + f.bytes.len()], f.bytes.as_slice());
        at += 8 + f.bytes.len();
        out.push((t, f.header.system_id));
    }
    assert_eq!(at, bytes.len(), "trailing bytes in {}", path.display());
    out
}

#[test]
fn serve_prints_its_ports_runs_for_the_duration_and_writes_a_log_per_vehicle() {
    let logs = temp_dir("duration");
    let out = Command::new(BIN)
        .args([
            "serve",
            "--vehicles",
            "2",
            "--base-port",
            "0",
            "--speedup",
            "20",
        ])
        .args(["--duration", "3", "--logs"])
        .arg(&logs)
        .output()
        .expect("run sitl-bridge");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (i, line) in stdout.lines().take(2).enumerate() {
        let want = format!("vehicle {i} sysid {} gcs tcp:127.0.0.1:", i + 1);
        assert!(line.starts_with(&want), "{line}");
        assert!(line.contains(" companion tcp:127.0.0.1:"), "{line}");
        assert!(line.contains(" rf tcp:127.0.0.1:"), "{line}");
    }
    assert!(
        stdout.contains("stopped at t = 3.00 s simulated"),
        "{stdout}"
    );
    let now_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_micros() as u64;
    for sysid in [1u32, 2] {
        let recs = read_tlog(&logs.join(format!("vehicle{sysid}.tlog")));
        assert!(recs.len() > 20, "vehicle {sysid}: {} records", recs.len());
        assert!(recs.iter().all(|&(_, s)| s == sysid), "only its own frames");
        assert!(
            recs.windows(2).all(|w| w[0].0 <= w[1].0),
            "timestamps in order"
        );
        // Simulated 3 s from the start: within the last minute.
        let first = recs[0].0;
        assert!(
            now_us.abs_diff(first) < 60_000_000,
            "first stamp {first} vs now {now_us}"
        );
        let span_s = (recs[recs.len() - 1].0 - first) as f64 / 1e6;
        assert!(
            (2.0..=3.01).contains(&span_s),
            "stamps span {span_s} s of 3 s simulated"
        );
    }
    let _ = std::fs::remove_dir_all(&logs);
}

#[test]
fn ctrl_c_stops_the_bridge_cleanly_and_flushes_the_log() {
    let logs = temp_dir("sigint");
    let mut child = Command::new(BIN)
        .args(["serve", "--base-port", "0", "--logs"])
        .arg(&logs)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start sitl-bridge");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let first = lines.next().and_then(Result::ok).unwrap_or_default();
    assert!(first.starts_with("vehicle 0 sysid 1 gcs"), "{first}");
    // The log is flushed while running: it grows before the bridge stops.
    let log = logs.join("vehicle1.tlog");
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::fs::metadata(&log).map_or(0, |m| m.len()) == 0 {
        assert!(
            Instant::now() < deadline,
            "nothing flushed to the log within 10 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    let exit = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("sitl-bridge ignored SIGINT for 10 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(exit.success(), "{exit:?}");
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(
        rest.iter().any(|l| l.starts_with("stopped at t = ")),
        "{rest:?}"
    );
    // Over a second at 1× real time: the streams' first second at least.
    let recs = read_tlog(&log);
    assert!(recs.len() > 10, "{} records", recs.len());
    let _ = std::fs::remove_dir_all(&logs);
}

/// Runs `sitl-bridge ARGS`, expecting it to stop with exit status `code`; its stderr.
fn exits(code: i32, args: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(args)
        .output()
        .expect("run sitl-bridge");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    err
}

/// A usage or input error: exit status 2 (clap's convention).
fn refused(args: &[&str]) -> String {
    exits(2, args)
}

#[test]
fn bad_options_are_refused_with_the_accepted_range() {
    let e = refused(&["serve", "--home", "95,2,3,4"]);
    assert!(
        e.contains("latitude 95 is out of range; expected -90 ..= 90 degrees"),
        "{e}"
    );
    let e = refused(&["serve", "--home", "1,2,3"]);
    assert!(e.contains("expected LAT,LON,ALT,YAW"), "{e}");
    let e = refused(&["serve", "--vehicles", "0"]);
    assert!(e.contains("0 is out of range; expected 1 ..= 254"), "{e}");
    let e = refused(&["serve", "--speedup", "0", "--duration", "1"]);
    assert!(e.contains("(0, 1000]"), "{e}");
    let e = refused(&["serve", "--rf-hz", "0"]);
    assert!(
        e.contains("0 is out of range; expected (0, 1000] frames/s"),
        "{e}"
    );
    let e = refused(&["serve", "--lockstep", "--speedup", "2"]);
    assert!(e.contains("cannot be used with"), "{e}");
    let e = refused(&[
        "serve",
        "--airframe",
        "/nonexistent/frame.toml",
        "--duration",
        "1",
    ]);
    assert!(e.contains("/nonexistent/frame.toml"), "{e}");
    let e = refused(&["serve", "--base-port", "65530", "--vehicles", "2"]);
    assert!(e.contains("ports up to 65542 are needed"), "{e}");
    let bad_airframe = std::env::temp_dir().join(format!("serve-bad-{}.toml", std::process::id()));
    std::fs::write(&bad_airframe, "this is = = not toml").expect("write");
    let e = refused(&[
        "serve",
        "--airframe",
        bad_airframe.to_str().expect("utf-8 path"),
        "--duration",
        "1",
    ]);
    assert!(e.contains(&*bad_airframe.to_string_lossy()), "{e}");
}

#[test]
fn a_port_in_use_is_named() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = taken.local_addr().expect("addr").port();
    // A failure to start, not a usage error: exit status 1.
    let e = exits(
        1,
        &["serve", "--base-port", &port.to_string(), "--duration", "1"],
    );
    assert!(
        e.contains(&format!(
            "cannot listen on 127.0.0.1:{port} (vehicle 0, GCS port)"
        )),
        "{e}"
    );
}
