//! `companion run` against a fake RF front-end and a fake autopilot (plain TCP
//! listeners): garbage, a truncated frame and a frame with a NaN sample are counted
//! and dropped, never fatal; a good lockstep frame is still processed and
//! acknowledged with the companion's MAVLink frame counts.

mod app_common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use app_common::{Started, autopilot_heartbeat, encode_frame, leader_samples, start_companion};
use rf_model::Cf32;
use rf_model::frontend::{Decoder, Message};

fn array_frame(seq: u32, lockstep: bool, nan: bool) -> Vec<u8> {
    let mut samples = leader_samples(seq);
    if nan {
        samples[(3, 7)] = Cf32::new(f32::NAN, 0.0);
    }
    encode_frame(seq, u64::from(seq) * 20_000, lockstep, samples)
}

#[test]
fn bad_rf_frames_and_mavlink_garbage_are_counted_and_a_good_frame_is_acknowledged() {
    let dir = std::env::temp_dir().join(format!("companion-app-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let Started {
        mut child,
        ap: mut ap_sock,
        rf: mut rf_sock,
        log: log_path,
    } = start_companion(&dir, 1, &[]);

    // Autopilot side: a heartbeat, garbage, a frame with a broken checksum, a heartbeat.
    ap_sock.write_all(&autopilot_heartbeat(0)).expect("write");
    ap_sock
        .write_all(b"\xfd\x09garbage-with-start-bytes\xfe\x05\xfd")
        .expect("write");
    let mut broken = autopilot_heartbeat(1);
    let n = broken.len();
    broken[n - 1] ^= 0xff;
    ap_sock.write_all(&broken).expect("write");
    ap_sock.write_all(&autopilot_heartbeat(2)).expect("write");

    // RF side: garbage, a truncated frame (its tail replaced by the next frame), a
    // frame with a NaN sample, then a good lockstep frame.
    rf_sock
        .write_all(b"SWRF garbage \x00\x01\x02")
        .expect("write");
    let cut = array_frame(1, false, false);
    rf_sock.write_all(&cut[..cut.len() / 2]).expect("write");
    rf_sock
        .write_all(&array_frame(2, false, true))
        .expect("write");
    rf_sock
        .write_all(&array_frame(3, true, false))
        .expect("write");

    // The Ack for frame 3, with the companion's autopilot-link frame count.
    rf_sock
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let mut dec = Decoder::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(10);
    let ack = loop {
        if let Ok(n) = rf_sock.read(&mut buf) {
            dec.push(&buf[..n]);
        }
        let mut found = None;
        while let Some(m) = dec.next_message() {
            if let Ok(Message::Ack { seq, sent }) = m {
                found = Some((seq, sent));
            }
        }
        if let Some(a) = found {
            break a;
        }
        assert!(
            Instant::now() < deadline,
            "no Ack; log:\n{}",
            std::fs::read_to_string(&log_path).unwrap_or_default()
        );
    };
    assert_eq!(ack.0, 3, "only the lockstep frame is acknowledged");
    assert!(
        ack.1.autopilot >= 1,
        "the Ack counts frames written to the autopilot: {ack:?}"
    );

    // Still alive ten seconds on (the drop counters are reported every 10 s).
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(11) {
        let _ = ap_sock.write_all(&autopilot_heartbeat(3));
        let _ = rf_sock.read(&mut buf);
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        child.0.try_wait().expect("try_wait").is_none(),
        "the companion exited"
    );
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    let drops = log
        .lines()
        .find(|l| l.contains("drops:"))
        .unwrap_or_else(|| panic!("no drops line:\n{log}"));
    assert!(drops.contains("rf frames refused"), "{drops}");
    assert!(drops.contains("autopilot bad frames"), "{drops}");
    assert!(log.contains("autopilot heartbeat from 1.1"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}
