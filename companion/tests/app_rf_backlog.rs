//! `companion run` behind its RF front-end: free-running array frames come at the
//! receiver's pace whatever the companion's, so when several are already waiting
//! the companion flies on the newest and skips (and counts) the stale ones. It
//! used to process every frame of a backlog in turn, and a companion slower than
//! the frame rate (a debug build, a small computer) flew on directions seconds old.

mod app_common;

use std::io::{Read, Write};
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use app_common::{Kill, accept, autopilot_heartbeat};
use rf_model::frontend::{self, ArrayFrame, LinkCounts, Message};
use rf_model::{ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform, synthesize};

/// Free-running frames of the default array (the leader at az 135°), 20 ms of
/// receiver time per seq, all written at once: a backlog.
fn backlog(n: u32) -> Vec<u8> {
    let array = ArrayGeometry::default_airframe();
    let src = [Source::new(
        Direction::new(135.0, 0.0),
        -50.0,
        Waveform::Ifc {
            id: IfcId::SWARM_LEADER,
        },
    )];
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(-105.0));
    let mut bytes = Vec::new();
    for seq in 1..=n {
        let samples = synthesize(&array, &src, &cfg, 256, u64::from(seq)).expect("synthesis");
        bytes.extend(frontend::encode(&Message::Array(ArrayFrame {
            seq,
            time_us: u64::from(seq) * 20_000,
            sample_rate_hz: 2.0e6,
            freq_hz: array.freq_hz,
            lockstep: false,
            sent: LinkCounts::default(),
            samples,
        })));
    }
    bytes
}

/// The `seq` of every frame in frames.jsonl.
fn processed(frames: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(frames)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["seq"].as_u64())
        .collect()
}

#[test]
fn a_backlog_of_frames_is_skipped_to_the_newest() {
    const N: u32 = 40;
    let ap = TcpListener::bind("127.0.0.1:0").expect("bind");
    let rf = TcpListener::bind("127.0.0.1:0").expect("bind");
    let dir = std::env::temp_dir().join(format!("companion-rf-backlog-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let log_path = dir.join("companion.log");
    let child = Command::new(env!("CARGO_BIN_EXE_companion"))
        .args(["run", "--sysid", "2", "--ifc", "2.1", "--radio", "none"])
        .arg("--autopilot")
        .arg(format!("tcp:{}", ap.local_addr().expect("addr")))
        .arg("--rf")
        .arg(format!("tcp:{}", rf.local_addr().expect("addr")))
        .arg("--params-file")
        .arg(dir.join("p.toml"))
        .arg("--telemetry")
        .arg(dir.join("telemetry"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).expect("log"))
        .spawn()
        .expect("start companion");
    let mut child = Kill(child);
    let mut ap_sock = accept(&ap, Duration::from_secs(10));
    let mut rf_sock = accept(&rf, Duration::from_secs(10));
    ap_sock.write_all(&autopilot_heartbeat(0)).expect("write");
    // Drain what the companion sends the autopilot so its writes never block.
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while matches!(ap_sock.read(&mut buf), Ok(n) if n > 0) {}
    });

    let bytes = backlog(N);
    rf_sock.write_all(&bytes).expect("write");
    let frames = dir.join("telemetry/frames.jsonl");
    // Bounded wait for the newest frame to be flown on (telemetry is flushed
    // as it goes; a failure shows the log).
    let t0 = Instant::now();
    let mut seqs = processed(&frames);
    while !seqs.contains(&u64::from(N)) && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
        seqs = processed(&frames);
    }
    // The drops line is logged every 10 s of frame time; stopping the companion
    // is not needed for the warning, which comes with the first skip.
    std::thread::sleep(Duration::from_millis(200));
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(
        seqs.contains(&u64::from(N)),
        "the newest frame {N} was not processed (processed {seqs:?}); log:\n{log}"
    );
    assert!(
        seqs.len() < N as usize,
        "all {} frames of the backlog processed, none skipped; log:\n{log}",
        seqs.len()
    );
    assert!(
        log.contains("skipped: a newer one was waiting"),
        "no warning of the skipped frames; log:\n{log}"
    );
    assert!(child.0.try_wait().expect("try_wait").is_none(), "exited");
    let _ = std::fs::remove_dir_all(&dir);
}
