//! MAVLink over UDP: `udpin` listens and answers the last sender (as MAVProxy);
//! `udpout` sends to its address and reads the replies.

mod link_common;

use std::net::SocketAddr;

use companion::link::{Address, LinkConfig, LinkEvent, MavLink, Parser};
use link_common::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::net::UdpSocket;

fn config(address: Address) -> LinkConfig {
    LinkConfig {
        name: "radio",
        address,
        sysid: 3,
        compid: 191,
        signing: None,
    }
}

async fn recv_frame(sock: &UdpSocket) -> (companion::link::Frame, SocketAddr) {
    let mut buf = [0u8; 512];
    let (n, from) = tokio::time::timeout(WAIT, sock.recv_from(&mut buf))
        .await
        .expect("a datagram in time")
        .expect("recv");
    let mut p = Parser::new();
    p.push(&buf[..n]);
    (p.next_frame().expect("a frame").expect("valid"), from)
}

/// A free UDP port on 127.0.0.1 (bound, then released for the link to take).
async fn free_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    s.local_addr().unwrap().port()
}

#[tokio::test]
async fn udpin_connects_on_the_first_peer_and_answers_the_last_sender() {
    let port = free_port().await;
    let listen: SocketAddr = ([127, 0, 0, 1], port).into();
    let mut link = MavLink::spawn(config(Address::UdpIn(listen)));
    let gcs1 = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs2 = UdpSocket::bind("127.0.0.1:0").await.unwrap();

    // Nobody heard yet: nothing to answer.
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    assert!(!link.send(&heartbeat(0)));

    // The link may still be binding: send until it hears one.
    let frame = autopilot_frame(0, &heartbeat(7));
    let ev = loop {
        gcs1.send_to(&frame, listen).await.unwrap();
        if let Ok(Some(ev)) =
            tokio::time::timeout(std::time::Duration::from_millis(100), link.recv()).await
        {
            break ev;
        }
    };
    assert!(matches!(ev, LinkEvent::Connected { epoch: 1 }), "{ev:?}");
    match next_event(&mut link, "the first datagram's frame").await {
        LinkEvent::Frame(f) => {
            assert!(matches!(f.msg, MavMessage::HEARTBEAT(h) if h.custom_mode == 7))
        }
        other => panic!("expected a frame, got {other:?}"),
    }
    // Further copies sent while waiting for Connected.
    while let Ok(Some(_)) =
        tokio::time::timeout(std::time::Duration::from_millis(100), link.recv()).await
    {}

    assert!(link.send(&command(1.0)));
    let (f, from) = recv_frame(&gcs1).await;
    assert_eq!(from, listen);
    assert_eq!((f.header.system_id, f.header.component_id), (3, 191));

    // A second ground station speaks: replies go to it now.
    gcs2.send_to(&autopilot_frame(1, &heartbeat(8)), listen)
        .await
        .unwrap();
    match next_event(&mut link, "gcs2's frame").await {
        LinkEvent::Frame(f) => assert_eq!(f.header.sequence, 1),
        other => panic!("expected a frame, got {other:?}"),
    }
    assert!(link.send(&command(2.0)));
    let (f, _) = recv_frame(&gcs2).await;
    match f.decode().unwrap() {
        MavMessage::COMMAND_LONG(c) => assert_eq!(c.param1, 2.0),
        other => panic!("expected COMMAND_LONG, got {other:?}"),
    }
    assert_eq!(
        link.stats().connects,
        1,
        "a new peer is not a new connection"
    );
}

#[tokio::test]
async fn udpout_sends_to_its_address_and_reads_replies() {
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let to = gcs.local_addr().unwrap();
    let mut link = MavLink::spawn(config(Address::UdpOut(to)));
    assert!(matches!(
        next_event(&mut link, "bound").await,
        LinkEvent::Connected { epoch: 1 }
    ));
    for i in 0..3 {
        assert!(link.send(&heartbeat(i)));
    }
    let mut from = None;
    for seq in 0..3u8 {
        let (f, a) = recv_frame(&gcs).await;
        assert_eq!(f.header.sequence, seq);
        from = Some(a);
    }
    let from = from.unwrap();
    // Two frames in one datagram, then a datagram cut short: the two are read,
    // the truncated one counted.
    let mut two = autopilot_frame(10, &heartbeat(1));
    two.extend(autopilot_frame(11, &heartbeat(2)));
    gcs.send_to(&two, from).await.unwrap();
    let cut = autopilot_frame(12, &heartbeat(3));
    gcs.send_to(&cut[..cut.len() - 4], from).await.unwrap();
    gcs.send_to(&autopilot_frame(13, &heartbeat(4)), from)
        .await
        .unwrap();
    let mut seqs = Vec::new();
    while seqs.len() < 3 {
        if let LinkEvent::Frame(f) = next_event(&mut link, "replies").await {
            seqs.push(f.header.sequence);
        }
    }
    assert_eq!(seqs, vec![10, 11, 13]);
    let s = link.stats();
    assert_eq!((s.truncated, s.frames_in, s.read_this_epoch), (1, 3, 3));
    eventually("frames_out", || link.stats().frames_out == 3).await;
}
