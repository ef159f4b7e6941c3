//! `companion run` against a fake RF front-end and a fake autopilot fed a hostile
//! RF stream (issue 12 §1, §2): a header with a huge length, a frame cut after 7
//! bytes, 20 000 stacked headers, a flipped payload byte and a frame stamped
//! 2^62 µs, between good lockstep frames. The first good frame after them is
//! processed (acknowledged) within 1 s of being sent, the companion's heartbeats
//! go on at 1 Hz of frame time, and the refusals are warned about at most once a
//! second (§6).

mod app_common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use app_common::{Started, autopilot_heartbeat, encode_frame, leader_samples, start_companion};
use rf_model::frontend::{Decoder, MAGIC, Message, VERSION};

/// A lockstep frame of the default array, 20 ms of frame time per seq.
fn array_frame(seq: u32, time_us: u64) -> Vec<u8> {
    encode_frame(seq, time_us, true, leader_samples(seq))
}

fn header(kind: u8, len: u32) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(&[VERSION, kind, 0, 0]);
    h.extend_from_slice(&len.to_le_bytes());
    h
}

/// Sends frame `seq` and waits for its acknowledgement; the wall time it took.
fn send_and_ack(
    rf: &mut TcpStream,
    dec: &mut Decoder,
    seq: u32,
    log: &std::path::Path,
) -> Duration {
    let t0 = Instant::now();
    rf.write_all(&array_frame(seq, u64::from(seq) * 20_000))
        .expect("write");
    wait_ack(rf, dec, seq, t0, log)
}

fn wait_ack(
    rf: &mut TcpStream,
    dec: &mut Decoder,
    seq: u32,
    t0: Instant,
    log: &std::path::Path,
) -> Duration {
    let mut buf = [0u8; 4096];
    loop {
        while let Some(m) = dec.next_message() {
            if let Ok(Message::Ack { seq: s, .. }) = m
                && s == seq
            {
                return t0.elapsed();
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no ack for frame {seq}; log:\n{}",
            std::fs::read_to_string(log).unwrap_or_default()
        );
        if let Ok(n) = rf.read(&mut buf) {
            dec.push(&buf[..n]);
        }
    }
}

/// Counts the companion's HEARTBEATs (sysid 1, component 191) on the autopilot link.
fn count_heartbeats(mut s: TcpStream, count: Arc<AtomicUsize>) {
    let mut buf = [0u8; 4096];
    let mut acc: Vec<u8> = Vec::new();
    while let Ok(n) = s.read(&mut buf) {
        if n == 0 {
            return;
        }
        acc.extend_from_slice(&buf[..n]);
        // MAVLink 2: FD len incompat compat seq sysid compid msgid(3).
        let mut i = 0;
        while i + 10 <= acc.len() {
            if acc[i] == 0xFD
                && acc[i + 1] == 9
                && acc[i + 5] == 1
                && acc[i + 6] == 191
                && acc[i + 7..i + 10] == [0, 0, 0]
            {
                count.fetch_add(1, Ordering::SeqCst);
                i += 10;
            } else {
                i += 1;
            }
        }
        let keep = acc.len().saturating_sub(9);
        acc.drain(..keep);
    }
}

#[test]
fn hostile_rf_bytes_cost_only_themselves_and_heartbeats_go_on() {
    let dir = std::env::temp_dir().join(format!("companion-hostile-rf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let Started {
        mut child,
        ap: mut ap_sock,
        rf: mut rf_sock,
        log: log_path,
    } = start_companion(&dir, 1, &[]);
    ap_sock.write_all(&autopilot_heartbeat(0)).expect("write");
    let beats = Arc::new(AtomicUsize::new(0));
    {
        let s = ap_sock.try_clone().expect("clone");
        let beats = beats.clone();
        std::thread::spawn(move || count_heartbeats(s, beats));
    }
    rf_sock
        .set_read_timeout(Some(Duration::from_millis(100)))
        .expect("timeout");
    let mut dec = Decoder::new();

    // 1 s of good frames.
    for seq in 1..=50 {
        send_and_ack(&mut rf_sock, &mut dec, seq, &log_path);
    }

    // The hostile bytes: a huge length, a frame cut after 7 bytes, 20 000 stacked
    // headers, a flipped payload byte, then a good-looking frame stamped 2^62 µs.
    let mut hostile = header(1, 20_000_000);
    hostile.extend_from_slice(&array_frame(51, 51 * 20_000)[..7]);
    for _ in 0..20_000 {
        hostile.extend_from_slice(&header(1, 43 + 16 * 256 * 8));
    }
    let mut flipped = array_frame(52, 52 * 20_000);
    flipped[12 + 43 + 100] ^= 0x01;
    hostile.extend_from_slice(&flipped);
    rf_sock.write_all(&hostile).expect("write");
    let t0 = Instant::now();
    rf_sock
        .write_all(&array_frame(53, 1u64 << 62))
        .expect("write");
    // Refused for its time, but acknowledged so that a simulator goes on.
    wait_ack(&mut rf_sock, &mut dec, 53, t0, &log_path);

    // The next good frame is processed within 1 s of being sent.
    let took = send_and_ack(&mut rf_sock, &mut dec, 54, &log_path);
    assert!(
        took < Duration::from_secs(1),
        "frame 54 acknowledged after {took:?}"
    );

    // 3 s of frame time on: heartbeats at 1 Hz of frame time go on.
    let before = beats.load(Ordering::SeqCst);
    for seq in 55..=205 {
        send_and_ack(&mut rf_sock, &mut dec, seq, &log_path);
    }
    std::thread::sleep(Duration::from_millis(300));
    let after = beats.load(Ordering::SeqCst);
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(
        after - before >= 2,
        "{} heartbeats in 3 s of frame time after the bad frames; log:\n{log}",
        after - before
    );
    assert!(child.0.try_wait().expect("try_wait").is_none(), "exited");
    // 20 000+ refusals, warned about at most once a second (the count held back
    // goes into the next warning; all are in the drops line).
    let warnings = log.lines().filter(|l| l.contains("refused frame")).count();
    assert!(
        (1..=5).contains(&warnings),
        "{warnings} refused-frame warnings:\n{log}"
    );
    assert!(log.contains("RF frame 53") && log.contains("time"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}
