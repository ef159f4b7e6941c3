//! `companion run` behind its RF front-end: free-running array frames come at the
//! receiver's pace whatever the companion's, so when several are already waiting
//! the companion flies on the newest and skips (and counts) the stale ones. It
//! used to process every frame of a backlog in turn, and a companion slower than
//! the frame rate (a debug build, a small computer) flew on directions seconds old.

mod app_common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use app_common::{Started, autopilot_heartbeat, encode_frame, leader_samples, start_companion};

/// Free-running frames (the leader at az 135°), 20 ms of receiver time per seq,
/// all written at once: a backlog.
fn backlog(n: u32) -> Vec<u8> {
    (1..=n)
        .flat_map(|seq| encode_frame(seq, u64::from(seq) * 20_000, false, leader_samples(seq)))
        .collect()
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
    let dir = std::env::temp_dir().join(format!("companion-rf-backlog-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let telemetry = dir.join("telemetry");
    let Started {
        mut child,
        ap: mut ap_sock,
        rf: mut rf_sock,
        log: log_path,
    } = start_companion(&dir, 2, &["--telemetry".as_ref(), telemetry.as_os_str()]);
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
