//! MAVLink over TCP against a local listener: frames both ways, garbage skipped and
//! counted, reconnection after the server drops the connection or goes away.

mod link_common;

use std::time::Duration;

use companion::link::{Address, LinkConfig, LinkEvent, MavLink, SignatureCheck};
use link_common::*;
use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpListener;

fn config(port: u16) -> LinkConfig {
    LinkConfig {
        name: "autopilot",
        address: Address::Tcp {
            host: "127.0.0.1".into(),
            port,
        },
        sysid: 2,
        compid: 191,
        signing: None,
    }
}

async fn listener() -> (TcpListener, u16) {
    let l = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let port = l.local_addr().expect("addr").port();
    (l, port)
}

#[tokio::test]
async fn frames_flow_both_ways_with_the_links_ids_and_sequence() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    assert!(matches!(
        next_event(&mut link, "connect").await,
        LinkEvent::Connected { epoch: 1 }
    ));

    for seq in 0..3u8 {
        sock.write_all(&autopilot_frame(seq, &heartbeat(u32::from(seq))))
            .await
            .unwrap();
    }
    for seq in 0..3u8 {
        match next_event(&mut link, "a heartbeat").await {
            LinkEvent::Frame(f) => {
                assert_eq!(f.header.system_id, 1);
                assert_eq!(f.header.component_id, 1);
                assert_eq!(f.header.sequence, seq);
                assert_eq!(f.epoch, 1);
                assert_eq!(f.signature, SignatureCheck::Unsigned);
                match f.msg {
                    MavMessage::HEARTBEAT(h) => assert_eq!(h.custom_mode, u32::from(seq)),
                    other => panic!("expected HEARTBEAT, got {other:?}"),
                }
                assert_eq!(
                    &f.raw[..],
                    &autopilot_frame(seq, &heartbeat(u32::from(seq)))[..]
                );
            }
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    let sender = link.sender();
    assert!(link.send(&command(1.0)));
    assert!(sender.send(&command(2.0)));
    let raw = autopilot_frame(77, &heartbeat(9));
    assert!(link.send_raw(raw.clone().into()));
    let got = read_frames(&mut sock, 3).await;
    assert_eq!(
        got.iter()
            .map(|f| (f.header.system_id, f.header.component_id, f.header.sequence))
            .collect::<Vec<_>>(),
        vec![(2, 191, 0), (2, 191, 1), (1, 1, 77)]
    );
    assert_eq!(
        &got[2].raw[..],
        &raw[..],
        "send_raw writes the bytes unchanged"
    );
    match got[1].decode().unwrap() {
        MavMessage::COMMAND_LONG(c) => assert_eq!(c.param1, 2.0),
        other => panic!("expected COMMAND_LONG, got {other:?}"),
    }

    eventually("frames_out counted", || link.stats().frames_out == 3).await;
    let s = link.stats();
    assert_eq!(s.frames_in, 3);
    assert_eq!(s.read_this_epoch, 3);
    assert_eq!(s.written_this_epoch, 3);
    assert_eq!(s.unsigned, 3);
    assert_eq!(s.bad_frames, 0);
    assert_eq!(s.connects, 1);
    assert!(s.connected);
}

#[tokio::test]
async fn garbage_between_frames_is_skipped_and_counted() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;

    // Garbage without start bytes: every byte is skipped, no frame is lost.
    let garbage = b"NMEA $GPGGA,123519,4807.038,N*47\r\n";
    let mut bytes = Vec::new();
    for seq in 0..4u8 {
        bytes.extend_from_slice(garbage);
        bytes.extend(autopilot_frame(seq, &heartbeat(0)));
    }
    // A frame with a flipped payload byte (bad CRC), then a good one.
    let mut bad = autopilot_frame(4, &heartbeat(0x1234_5678));
    bad[11] ^= 0x01;
    bytes.extend(&bad);
    bytes.extend(autopilot_frame(5, &heartbeat(0)));
    // Byte by byte in places: resynchronisation must not depend on read boundaries.
    let (a, b) = bytes.split_at(bytes.len() / 3);
    for c in a.chunks(1) {
        sock.write_all(c).await.unwrap();
    }
    sock.write_all(b).await.unwrap();

    let mut seqs = Vec::new();
    while seqs.len() < 5 {
        if let LinkEvent::Frame(f) = next_event(&mut link, "frames after garbage").await {
            seqs.push(f.header.sequence);
        }
    }
    assert_eq!(seqs, vec![0, 1, 2, 3, 5]);
    let s = link.stats();
    assert_eq!(s.frames_in, 5);
    assert!(s.bad_crc >= 1, "{s:?}");
    assert_eq!(
        s.bad_frames,
        s.bad_crc + s.unknown_id + s.truncated + s.undecodable
    );
    // The garbage, plus at least the corrupted frame's start byte.
    assert!(s.skipped_bytes > 4 * garbage.len() as u64, "{s:?}");
    assert!(s.connected, "garbage never ends the link");
}

#[tokio::test]
async fn reconnects_after_the_server_drops_and_after_it_goes_away() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;
    assert!(link.send(&heartbeat(1)));
    read_frames(&mut sock, 1).await;
    sock.write_all(&autopilot_frame(0, &heartbeat(0)))
        .await
        .unwrap();
    next_event(&mut link, "frame").await;
    eventually("one written", || link.stats().written_this_epoch == 1).await;

    // 1. The server closes this connection but keeps listening.
    drop(sock);
    let (ev, _) = next_state_event(&mut link, "disconnect").await;
    match ev {
        LinkEvent::Disconnected { epoch, reason } => {
            assert_eq!(epoch, 1);
            assert!(reason.contains("closed"), "{reason}");
        }
        other => panic!("expected Disconnected, got {other:?}"),
    }
    assert!(!link.send(&heartbeat(2)), "not connected: refused");
    assert_eq!(link.stats().dropped_out, 1);
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    assert!(matches!(
        next_event(&mut link, "reconnect").await,
        LinkEvent::Connected { epoch: 2 }
    ));
    let s = link.stats();
    assert_eq!((s.epoch, s.connects), (2, 2));
    assert_eq!((s.written_this_epoch, s.read_this_epoch), (0, 0));
    assert!(link.send(&heartbeat(3)));
    let f = read_frames(&mut sock, 1).await;
    assert_eq!(
        f[0].header.sequence, 1,
        "the sequence continues across connections"
    );

    // 2. The server goes away entirely, then comes back on the same port.
    drop(sock);
    drop(l);
    let (ev, _) = next_state_event(&mut link, "disconnect").await;
    assert!(matches!(ev, LinkEvent::Disconnected { epoch: 2, .. }));
    // Let a few connection attempts fail (backoff 0.5 s, 1 s, ...).
    tokio::time::sleep(Duration::from_millis(1800)).await;
    let l = TcpListener::bind(("127.0.0.1", port))
        .await
        .expect("rebind the port");
    let (mut sock, _) = tokio::time::timeout(Duration::from_secs(8), l.accept())
        .await
        .expect("the link reconnects within the 5 s backoff cap")
        .unwrap();
    assert!(matches!(
        next_event(&mut link, "reconnect").await,
        LinkEvent::Connected { epoch: 3 }
    ));
    sock.write_all(&autopilot_frame(9, &heartbeat(0)))
        .await
        .unwrap();
    match next_event(&mut link, "frame on epoch 3").await {
        LinkEvent::Frame(f) => assert_eq!((f.epoch, f.header.sequence), (3, 9)),
        other => panic!("expected a frame, got {other:?}"),
    }
    assert_eq!(link.stats().connects, 3);
}

#[tokio::test]
async fn a_frame_behind_an_unfinished_false_start_arrives_when_the_line_goes_quiet() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;
    // Line noise that looks like a MAVLink 2 start announcing 250 bytes, then the
    // last frame before a quiet spell.
    let mut bytes = vec![0xFD, 250, 0x01, 0x00];
    bytes.extend(autopilot_frame(42, &heartbeat(0)));
    sock.write_all(&bytes).await.unwrap();
    let t0 = std::time::Instant::now();
    match next_event(&mut link, "the frame behind the false start").await {
        LinkEvent::Frame(f) => assert_eq!(f.header.sequence, 42),
        other => panic!("expected the frame, got {other:?}"),
    }
    // Given up after the 0.5 s idle time, not held until more traffic.
    assert!(t0.elapsed() < std::time::Duration::from_secs(2));
    assert_eq!(link.stats().skipped_bytes, 4);
}

#[tokio::test]
async fn a_valid_frame_the_dialect_cannot_decode_counts_as_read_not_delivered() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;
    // COMMAND_ACK (id 77) for command 11 (SET_MODE), which MavCmd does not define:
    // a frame an ArduPilot-like autopilot does send.
    let mut f = vec![0xFD, 3, 0, 0, 5, 1, 1, 77, 0, 0, 11, 0, 0];
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(77));
    f.extend(crc.to_le_bytes());
    sock.write_all(&f).await.unwrap();
    sock.write_all(&autopilot_frame(6, &heartbeat(0)))
        .await
        .unwrap();
    match next_event(&mut link, "the heartbeat after it").await {
        LinkEvent::Frame(f) => assert_eq!(f.header.sequence, 6),
        other => panic!("expected the heartbeat, got {other:?}"),
    }
    let s = link.stats();
    assert_eq!((s.undecodable, s.bad_frames, s.frames_in), (1, 1, 1));
    assert_eq!(s.read_this_epoch, 2, "both frames were written by the peer");
    assert_eq!(link.read_handled_this_epoch(), 2);

    // Lockstep: an undecodable frame last still counts as seen once nothing waits,
    // and a frame not yet returned by recv() does not.
    sock.write_all(&autopilot_frame(7, &heartbeat(0)))
        .await
        .unwrap();
    sock.write_all(&f).await.unwrap();
    eventually("both read", || link.stats().read_this_epoch == 4).await;
    assert_eq!(
        link.read_handled_this_epoch(),
        2,
        "the heartbeat waits in the queue"
    );
    match next_event(&mut link, "heartbeat 7").await {
        LinkEvent::Frame(f) => assert_eq!((f.header.sequence, f.read_this_epoch), (7, 3)),
        other => panic!("expected the heartbeat, got {other:?}"),
    }
    assert_eq!(link.read_handled_this_epoch(), 4);
}

#[tokio::test]
async fn a_peer_that_never_reads_fills_the_queue_and_send_refuses_without_blocking() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;
    // Socket buffers take a few MB; the queue takes OUT_QUEUE_FRAMES more.
    let mut accepted = 0u32;
    let mut refused = 0u64;
    for i in 0..400_000u32 {
        if link.send(&heartbeat(i)) {
            accepted += 1;
        } else {
            refused += 1;
            if refused > 1000 {
                break;
            }
            tokio::task::yield_now().await;
        }
    }
    assert!(
        refused > 1000,
        "the queue never filled: {accepted} accepted"
    );
    let s = link.stats();
    assert_eq!(s.dropped_out, refused);
    assert_eq!(
        s.written_this_epoch, accepted,
        "only accepted frames are counted"
    );
    assert!(s.connected, "a full queue is not a disconnect");
    // The peer catches up: frames come out in order, nothing accepted is lost.
    let got = read_frames(&mut sock, accepted as usize).await;
    assert!(
        got.windows(2)
            .all(|w| w[1].header.sequence == w[0].header.sequence.wrapping_add(1))
    );
}

#[tokio::test]
async fn dropping_the_link_closes_the_connection() {
    let (l, port) = listener().await;
    let mut link = MavLink::spawn(config(port));
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;
    drop(link);
    let mut buf = [0u8; 16];
    let n = tokio::time::timeout(WAIT, tokio::io::AsyncReadExt::read(&mut sock, &mut buf))
        .await
        .expect("the socket closes in time")
        .expect("read");
    assert_eq!(n, 0, "EOF once the link is dropped");
}

#[tokio::test]
async fn an_unreachable_server_is_retried_without_events() {
    let (l, port) = listener().await;
    drop(l);
    let mut link = MavLink::spawn(config(port));
    // Nothing listens: no Connected, sends refused and counted.
    let r = tokio::time::timeout(Duration::from_millis(1200), link.recv()).await;
    assert!(r.is_err(), "no event while nothing listens: {r:?}");
    assert!(!link.send(&heartbeat(0)));
    let s = link.stats();
    assert_eq!((s.connects, s.dropped_out, s.connected), (0, 1, false));
}
