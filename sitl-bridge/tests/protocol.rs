//! Parameters, ignored setpoints, garbage on the wire, reconnection and
//! routing to a companion, over real TCP.

mod common;

use std::time::Duration;

use common::{BRAKE, Client, GUIDED, TestWorld};
use mavlink::MavlinkVersion;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavParamType, MavResult, MavType,
    PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use sitl_bridge::net::frame::{encode_v1, encode_v2};

const TIMEOUT: Duration = Duration::from_secs(10);

fn param_read(name: &str) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
    })
}

fn param_value(gcs: &mut Client, name: &str) -> Option<f32> {
    gcs.wait_msg(1, TIMEOUT, |m| match m {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().ok() == Some(name) => Some(v.param_value),
        _ => None,
    })
}

#[test]
fn parameter_list_is_complete_and_a_set_value_sticks() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.heartbeat(1);
    gcs.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let mut count = None;
    let mut seen = std::collections::BTreeSet::new();
    let complete = gcs.wait_msg(1, Duration::from_secs(60), |m| match m {
        MavMessage::PARAM_VALUE(v) => {
            count.get_or_insert(v.param_count);
            assert_eq!(Some(v.param_count), count, "param_count changes mid-list");
            seen.insert(v.param_index);
            (seen.len() == usize::from(v.param_count)).then_some(())
        }
        _ => None,
    });
    let count = count.expect("no PARAM_VALUE at all");
    assert!(
        complete.is_some(),
        "got {} of {count} parameters",
        seen.len()
    );
    assert_eq!(
        seen.iter().copied().collect::<Vec<_>>(),
        (0..count).collect::<Vec<_>>()
    );
    assert!(count > 50, "an ArduCopter-like table: {count}");

    gcs.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 750.0,
        target_system: 1,
        target_component: 1,
        param_id: "WPNAV_SPEED".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    assert_eq!(
        param_value(&mut gcs, "WPNAV_SPEED"),
        Some(750.0),
        "PARAM_SET echo"
    );
    gcs.send(&param_read("WPNAV_SPEED"));
    assert_eq!(
        param_value(&mut gcs, "WPNAV_SPEED"),
        Some(750.0),
        "read back"
    );
}

#[test]
fn a_setpoint_outside_guided_is_ignored() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.heartbeat(1);
    gcs.request_streams(1, 10);
    gcs.set_mode(1, GUIDED);
    gcs.arm(1);
    let r = gcs.command(
        1,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0., 0., 0., 0., 0., 0., 5.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    gcs.wait_down(1, -5.0, 0.5, 1.0, Duration::from_secs(60));
    gcs.set_mode(1, BRAKE);
    let mask = PositionTargetTypemask::from_bits_truncate(0b0000_1101_1111_1000);
    gcs.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 20.0,
            y: 0.0,
            z: -5.0,
            type_mask: mask,
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        },
    ));
    // Five simulated seconds later it is still braked near the takeoff point.
    let mut first: Option<(u32, f32)> = None;
    let mut max_north = 0.0f32;
    let done = gcs.wait_msg(1, Duration::from_secs(30), |m| match m {
        MavMessage::LOCAL_POSITION_NED(p) => {
            let (t0, x0) = *first.get_or_insert((p.time_boot_ms, p.x));
            max_north = max_north.max(p.x - x0);
            (p.time_boot_ms - t0 >= 5000).then_some(())
        }
        _ => None,
    });
    assert!(done.is_some(), "no position stream");
    assert!(
        max_north < 1.0,
        "moved {max_north} m north on a setpoint in BRAKE"
    );
}

#[test]
fn garbage_between_frames_is_skipped() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.heartbeat(1);
    let mut junk: Vec<u8> = b"\x00\xffnot mavlink\xfd\x09\x00".to_vec();
    let h = gcs.header();
    junk.extend(encode_v2(h, &param_read("WPNAV_SPEED")));
    // A frame with a broken checksum, then more junk and a good frame.
    let h = gcs.header();
    let mut bad = encode_v2(h, &param_read("LAND_SPEED"));
    let n = bad.len();
    bad[n - 1] ^= 0xA5;
    junk.extend(bad);
    junk.extend(b"\xfe\x03\x01");
    let h = gcs.header();
    junk.extend(encode_v2(h, &param_read("WPNAV_ACCEL")));
    gcs.send_raw(&junk);
    assert!(
        param_value(&mut gcs, "WPNAV_SPEED").is_some(),
        "frame after junk"
    );
    assert!(
        param_value(&mut gcs, "WPNAV_ACCEL").is_some(),
        "frame after a bad frame"
    );
}

#[test]
fn mavlink1_in_is_understood_and_answered_in_mavlink2() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.heartbeat(1);
    let h = gcs.header();
    gcs.send_raw(&encode_v1(h, &param_read("WPNAV_SPEED")));
    let version = gcs.wait_for(TIMEOUT, |f| match &f.message {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().ok() == Some("WPNAV_SPEED") => {
            Some(f.version)
        }
        _ => None,
    });
    assert_eq!(version, Some(MavlinkVersion::V2));
}

#[test]
fn a_client_that_reconnects_is_served_again() {
    let world = TestWorld::start(1);
    for round in 0..3 {
        let mut gcs = Client::connect(world.gcs(0));
        let hb = gcs.heartbeat(1);
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR, "round {round}");
        gcs.send(&param_read("WPNAV_SPEED"));
        assert!(
            param_value(&mut gcs, "WPNAV_SPEED").is_some(),
            "round {round}"
        );
        drop(gcs);
    }
}

#[test]
fn one_client_at_a_time_the_next_is_served_when_the_first_leaves() {
    let world = TestWorld::start(1);
    let mut first = Client::connect(world.gcs(0));
    first.heartbeat(1);
    // The second connection waits in the backlog: nothing for it meanwhile
    // (heartbeats come 10 times a wall second at this speed-up).
    let mut second = Client::connect(world.gcs(0));
    let early = second.wait_for(Duration::from_millis(1000), |_| Some(()));
    assert!(
        early.is_none(),
        "a second client was served while the first was connected"
    );
    first.heartbeat(1);
    drop(first);
    let hb = second.heartbeat(1);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
}

#[test]
fn the_gcs_sees_and_talks_to_a_companion_on_the_other_port() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    let mut companion = Client::connect_as(world.companion(0), 1, 191);
    gcs.send_heartbeat(MavType::MAV_TYPE_GCS);
    companion.send_heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);

    // The GCS hears the companion's heartbeat through the autopilot.
    let seen = gcs.wait_for(TIMEOUT, |f| match &f.message {
        MavMessage::HEARTBEAT(h) if f.header.system_id == 1 && f.header.component_id == 191 => {
            Some(h.mavtype)
        }
        _ => None,
    });
    assert_eq!(seen, Some(MavType::MAV_TYPE_ONBOARD_CONTROLLER));
    // And the companion hears the GCS's.
    let heard = companion.wait_for(TIMEOUT, |f| match &f.message {
        MavMessage::HEARTBEAT(h) if f.header.system_id == 255 => Some(h.mavtype),
        _ => None,
    });
    assert_eq!(heard, Some(MavType::MAV_TYPE_GCS));

    // A command for component 191 reaches the companion, with the GCS as sender,
    // and the autopilot does not answer it.
    gcs.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        param1: 0.0,
        target_system: 1,
        target_component: 191,
        ..COMMAND_LONG_DATA::DEFAULT
    }));
    let got = companion.wait_for(TIMEOUT, |f| match &f.message {
        MavMessage::COMMAND_LONG(c) if c.target_component == 191 => {
            Some((f.header.system_id, f.header.component_id))
        }
        _ => None,
    });
    assert_eq!(got, Some((255, 190)));
    let ack = gcs.wait_msg(1, Duration::from_secs(2), |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_REQUEST_MESSAGE => Some(()),
        _ => None,
    });
    assert!(
        ack.is_none(),
        "the autopilot answered a command for the companion"
    );
}
