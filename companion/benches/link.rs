//! The link's share of the frame-to-setpoint latency: encoding (and signing) a
//! SET_POSITION_TARGET_GLOBAL_INT, parsing and decoding a frame, and a setpoint
//! from `MavLink::send` to the peer's socket over TCP loopback.

use std::hint::black_box;

use companion::link::{
    Address, LinkConfig, LinkEvent, MavLink, Parser, Signer, SigningKey, encode_v2,
    signing::signature_of,
};
use criterion::{Criterion, criterion_group, criterion_main};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_GLOBAL_INT_DATA,
};
use tokio::io::AsyncReadExt;

fn setpoint() -> MavMessage {
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms: 123_456,
        lat_int: -353_632_610,
        lon_int: 1_491_652_300,
        alt: 10.0,
        vx: 5.0,
        vy: 0.1,
        vz: 0.0,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
        ..Default::default()
    })
}

const HEADER: MavHeader = MavHeader {
    system_id: 2,
    component_id: 191,
    sequence: 0,
};

fn codec(c: &mut Criterion) {
    let msg = setpoint();
    let key = SigningKey::from_passphrase("bench");
    c.bench_function("link/encode_setpoint", |b| {
        b.iter(|| encode_v2(HEADER, black_box(&msg), None))
    });
    let mut signer = Signer::new(key.clone(), 1);
    c.bench_function("link/encode_setpoint_signed", |b| {
        b.iter(|| encode_v2(HEADER, black_box(&msg), Some(&mut signer)))
    });
    let frame = encode_v2(HEADER, &msg, None);
    c.bench_function("link/parse_and_decode_setpoint", |b| {
        let mut p = Parser::new();
        b.iter(|| {
            p.push(black_box(&frame));
            let f = p.next_frame().expect("a frame").expect("valid");
            f.decode().expect("decodes")
        })
    });
    let signed = encode_v2(HEADER, &msg, Some(&mut signer));
    c.bench_function("link/signature_check", |b| {
        b.iter(|| signature_of(&key, black_box(&signed[..signed.len() - 6])))
    });
}

/// `send` on a connected link → the frame's bytes read by the peer (TCP loopback,
/// through the link's writer task).
fn send_to_peer(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let (link, mut peer) = rt.block_on(async {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let port = l.local_addr().expect("addr").port();
        let mut link = MavLink::spawn(LinkConfig {
            name: "autopilot",
            address: Address::Tcp {
                host: "127.0.0.1".into(),
                port,
            },
            sysid: 2,
            compid: 191,
            signing: None,
        });
        let (peer, _) = l.accept().await.expect("accept");
        peer.set_nodelay(true).expect("nodelay");
        match link.recv().await {
            Some(LinkEvent::Connected { .. }) => {}
            other => panic!("expected Connected, got {other:?}"),
        }
        (link, peer)
    });
    let msg = setpoint();
    let len = encode_v2(HEADER, &msg, None).len();
    let mut buf = vec![0u8; len];
    c.bench_function("link/send_to_peer_tcp_loopback", |b| {
        b.iter(|| {
            rt.block_on(async {
                assert!(link.send(&msg));
                peer.read_exact(&mut buf).await.expect("read");
            })
        })
    });
}

criterion_group!(benches, codec, send_to_peer);
criterion_main!(benches);
