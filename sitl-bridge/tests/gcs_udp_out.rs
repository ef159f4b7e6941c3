//! `serve --udp-out`: every vehicle's GCS port mirrored to a UDP address, as
//! MAVProxy's `--out` gives ArduPilot SITL users (MAVSDK listens on
//! `udpin://0.0.0.0:14540`). A GCS there hears each vehicle from a socket of its
//! own and is answered there, replies addressed to it.

mod common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig};
use sitl_bridge::net::endpoint::EndpointConfig;
use sitl_bridge::net::frame::{FrameDecoder, encode_v2};
use sitl_bridge::world::{Home, World, WorldConfig};

#[test]
fn gcs_udp_out_is_heard_and_answers() {
    let gcs = UdpSocket::bind("127.0.0.1:0").expect("a UDP port");
    gcs.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let world = World::new(&WorldConfig::new(2, Home::default(), common::airframe()))
        .expect("world builds");
    let cfg = BridgeConfig {
        gcs_udp_out: Some(gcs.local_addr().expect("address")),
        ..BridgeConfig::new(
            EndpointConfig {
                bind: "127.0.0.1".parse().expect("address"),
                base_port: 0,
                vehicles: 2,
            },
            ClockMode::RealTime {
                speedup: common::SPEEDUP,
            },
        )
    };
    let bridge = Bridge::start(world, &cfg).expect("bridge starts");

    // Both vehicles' heartbeats arrive, each from its own source address.
    let mut sources = std::collections::BTreeMap::new();
    let mut buf = [0u8; 2048];
    let mut decoder = FrameDecoder::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while sources.len() < 2 && Instant::now() < deadline {
        let Ok((n, from)) = gcs.recv_from(&mut buf) else {
            continue;
        };
        decoder.push(&buf[..n]);
        while let Some(f) = decoder.next_frame() {
            if matches!(f.message, MavMessage::HEARTBEAT(_)) && f.header.component_id == 1 {
                sources.insert(f.header.system_id, from);
            }
        }
    }
    assert_eq!(sources.len(), 2, "heartbeats of sysid 1 and 2: {sources:?}");
    assert_ne!(sources[&1], sources[&2]);

    // A command to vehicle 2 at its source address is answered there, the ACK
    // addressed to the sender (COMMAND_ACK's target fields: payload bytes 8, 9).
    let me = MavHeader {
        system_id: 245,
        component_id: 158,
        sequence: 0,
    };
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        param1: 148.0, // AUTOPILOT_VERSION
        target_system: 2,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    gcs.send_to(&encode_v2(me, &cmd), sources[&2])
        .expect("send");
    let mut ack = None;
    let mut version = false;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(ack.is_some() && version) && Instant::now() < deadline {
        let Ok((n, from)) = gcs.recv_from(&mut buf) else {
            continue;
        };
        let mut d = FrameDecoder::new();
        d.push(&buf[..n]);
        while let Some(f) = d.next_frame() {
            match &f.message {
                MavMessage::COMMAND_ACK(a) if f.header.system_id == 2 => {
                    assert_eq!(from, sources[&2]);
                    let payload = &f.bytes[10..10 + usize::from(f.bytes[1])];
                    ack = Some((a.command, a.result, payload.get(8..10).map(<[u8]>::to_vec)));
                }
                MavMessage::AUTOPILOT_VERSION(_) if f.header.system_id == 2 => version = true,
                _ => {}
            }
        }
    }
    assert_eq!(
        ack,
        Some((
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            MavResult::MAV_RESULT_ACCEPTED,
            Some(vec![245, 158])
        ))
    );
    assert!(version, "AUTOPILOT_VERSION follows the ACK");
    bridge.stop();
    bridge.join().expect("bridge stops");
}
