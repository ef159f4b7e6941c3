//! The RF front-end client against a fake front-end: array frames in (a corrupt one
//! refused and counted), beacon settings and acks out, the beacon re-sent on every
//! reconnect.

mod link_common;

use std::time::Duration;

use companion::link::{Address, RfEvent, RfLink};
use nalgebra::DMatrix;
use rf_model::Cf32;
use rf_model::IfcId;
use rf_model::frontend::{ArrayFrame, BeaconSettings, Decoder, LinkCounts, Message, encode};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use link_common::WAIT;

fn array_frame(seq: u32) -> ArrayFrame {
    // 4 elements × 8 snapshots, values that identify the frame.
    let samples = DMatrix::from_fn(4, 8, |m, k| Cf32::new(seq as f32, (m * 8 + k) as f32));
    ArrayFrame {
        seq,
        time_us: u64::from(seq) * 20_000,
        sample_rate_hz: 2.0e6,
        freq_hz: 2.4e9,
        lockstep: true,
        sent: LinkCounts {
            autopilot: seq * 3,
            radio: seq,
        },
        samples,
    }
}

async fn next(rf: &mut RfLink, what: &str) -> RfEvent {
    match tokio::time::timeout(WAIT, rf.recv()).await {
        Ok(Some(ev)) => ev,
        Ok(None) => panic!("RF task ended while waiting for {what}"),
        Err(_) => panic!("nothing within {WAIT:?} while waiting for {what}"),
    }
}

/// The next protocol message the fake front-end reads.
async fn read_message(sock: &mut TcpStream, dec: &mut Decoder) -> Message {
    let mut buf = [0u8; 1024];
    loop {
        if let Some(m) = dec.next_message() {
            return m.expect("a valid message from the client");
        }
        let n = tokio::time::timeout(WAIT, sock.read(&mut buf))
            .await
            .expect("a message in time")
            .expect("read");
        assert!(n > 0, "client closed");
        dec.push(&buf[..n]);
    }
}

#[tokio::test]
async fn frames_in_beacon_and_acks_out_beacon_again_after_reconnect() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let mut rf = RfLink::spawn(Address::Tcp {
        host: "127.0.0.1".into(),
        port,
    });
    let beacon = BeaconSettings {
        ifc: IfcId::new(2, 1).unwrap(),
        enabled: true,
        power_dbm: -3.0,
    };
    // Before connecting: remembered, not queued.
    assert!(!rf.send_beacon(beacon));

    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    assert!(matches!(
        next(&mut rf, "connect").await,
        RfEvent::Connected { epoch: 1 }
    ));
    let mut dec = Decoder::new();
    assert_eq!(
        read_message(&mut sock, &mut dec).await,
        Message::Beacon(beacon)
    );

    // Frame 0, garbage, a corrupted frame 1, frame 2.
    let mut bytes = encode(&Message::Array(array_frame(0)));
    bytes.extend_from_slice(b"noise");
    let mut bad = encode(&Message::Array(array_frame(1)));
    bad[100] ^= 0xFF; // a sample byte (byte 40 is the channel count, refused from the header)
    bytes.extend(&bad);
    bytes.extend(encode(&Message::Array(array_frame(2))));
    for c in bytes.chunks(100) {
        sock.write_all(c).await.unwrap();
    }
    let mut seqs = Vec::new();
    let mut refused = 0;
    while seqs.len() < 2 {
        match next(&mut rf, "array frames").await {
            RfEvent::Frame(f) => {
                assert_eq!(f, array_frame(f.seq), "frame {} arrives intact", f.seq);
                seqs.push(f.seq);
            }
            RfEvent::Refused(e) => {
                assert!(e.to_string().contains("checksum"), "{e}");
                refused += 1;
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(seqs, vec![0, 2]);
    assert_eq!(refused, 1);
    let s = rf.stats();
    assert_eq!((s.frames, s.refused), (2, 1));
    assert!(s.skipped_bytes >= 5, "{s:?}");

    let counts = LinkCounts {
        autopilot: 7,
        radio: 2,
    };
    assert!(rf.send_ack(2, counts));
    assert_eq!(
        read_message(&mut sock, &mut dec).await,
        Message::Ack {
            seq: 2,
            sent: counts
        }
    );

    // The front-end restarts: the client reconnects and re-sends the beacon unasked.
    drop(sock);
    loop {
        match next(&mut rf, "disconnect").await {
            RfEvent::Disconnected { epoch: 1, .. } => break,
            RfEvent::Disconnected { epoch, .. } => panic!("epoch {epoch}"),
            _ => {}
        }
    }
    assert!(!rf.send_ack(3, counts), "not connected");
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    assert!(matches!(
        next(&mut rf, "reconnect").await,
        RfEvent::Connected { epoch: 2 }
    ));
    let mut dec = Decoder::new();
    assert_eq!(
        read_message(&mut sock, &mut dec).await,
        Message::Beacon(beacon)
    );
    // A change takes effect at once and is the one re-sent next time.
    let off = BeaconSettings {
        enabled: false,
        ..beacon
    };
    assert!(rf.send_beacon(off));
    assert_eq!(
        read_message(&mut sock, &mut dec).await,
        Message::Beacon(off)
    );
    sock.write_all(&encode(&Message::Array(array_frame(3))))
        .await
        .unwrap();
    match next(&mut rf, "frame on the new connection").await {
        RfEvent::Frame(f) => assert_eq!(f.seq, 3),
        other => panic!("unexpected {other:?}"),
    }
    let ls = rf.link_stats();
    assert_eq!((ls.connects, ls.epoch, ls.dropped_out), (2, 2, 2));
    assert_eq!(
        ls.decode.frames, 3,
        "decoder counts add up across connections"
    );
    tokio::time::sleep(Duration::from_millis(10)).await;
}

#[tokio::test]
async fn a_udp_address_is_refused() {
    let mut rf = RfLink::spawn("udpin:127.0.0.1:0".parse().unwrap());
    let r = tokio::time::timeout(WAIT, rf.recv()).await;
    assert!(matches!(r, Ok(None)), "the client ends at once: {r:?}");
}
