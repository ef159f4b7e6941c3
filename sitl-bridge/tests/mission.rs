//! Mission upload and download round trip over TCP, then AUTO flies it.

mod common;

use std::time::Duration;

use common::{AUTO, Client, GUIDED, TestWorld};
use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult, MavResult, MavType,
};
use sitl_bridge::autopilot::GeoPoint;
use sitl_bridge::world::CMAC_HOME;

const TIMEOUT: Duration = Duration::from_secs(10);

fn item(seq: u16, command: MavCmd, frame: MavFrame, pos: GeoPoint) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: (pos.lat_deg * 1e7).round() as i32,
        y: (pos.lon_deg * 1e7).round() as i32,
        z: pos.alt_m as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: 0,
        autocontinue: 1,
    }
}

/// `north_m`, `east_m` from home, `alt_m` above home.
fn offset(north_m: f64, east_m: f64, alt_m: f64) -> GeoPoint {
    let lat_m = 111_132.0; // metres per degree of latitude near 35°S
    let lon_m = lat_m * CMAC_HOME.lat_deg.to_radians().cos();
    GeoPoint {
        lat_deg: CMAC_HOME.lat_deg + north_m / lat_m,
        lon_deg: CMAC_HOME.lon_deg + east_m / lon_m,
        alt_m,
    }
}

fn mission() -> Vec<MISSION_ITEM_INT_DATA> {
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT;
    vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_GLOBAL,
            offset(0.0, 0.0, 584.0),
        ),
        item(1, MavCmd::MAV_CMD_NAV_TAKEOFF, rel, offset(0.0, 0.0, 10.0)),
        item(
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            offset(15.0, 0.0, 10.0),
        ),
        item(
            3,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            offset(15.0, 15.0, 12.0),
        ),
    ]
}

fn upload(gcs: &mut Client, items: &[MISSION_ITEM_INT_DATA]) {
    gcs.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
    }));
    let mut sent = vec![false; items.len()];
    loop {
        let ev = gcs.wait_msg(1, TIMEOUT, |m| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(Ok(r.seq)),
            MavMessage::MISSION_ACK(a) => Some(Err(a.mavtype)),
            _ => None,
        });
        match ev.expect("upload stalled: no request or ack within 10 s") {
            Ok(seq) => {
                let it = items
                    .get(usize::from(seq))
                    .unwrap_or_else(|| panic!("requested item {seq} of {}", items.len()));
                sent[usize::from(seq)] = true;
                gcs.send(&MavMessage::MISSION_ITEM_INT(it.clone()));
            }
            Err(result) => {
                assert_eq!(result, MavMissionResult::MAV_MISSION_ACCEPTED);
                break;
            }
        }
    }
    assert!(
        sent.iter().all(|&s| s),
        "every item was requested: {sent:?}"
    );
}

fn download(gcs: &mut Client) -> Vec<MISSION_ITEM_INT_DATA> {
    gcs.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        },
    ));
    let count = gcs
        .wait_msg(1, TIMEOUT, |m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        })
        .expect("MISSION_COUNT");
    let mut items = Vec::new();
    for seq in 0..count {
        gcs.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
        }));
        let it = gcs
            .wait_msg(1, TIMEOUT, |m| match m {
                MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => Some(i.clone()),
                _ => None,
            })
            .unwrap_or_else(|| panic!("item {seq} not sent"));
        items.push(it);
    }
    gcs.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
    }));
    items
}

#[test]
fn mission_round_trip_then_auto_flies_it() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.send_heartbeat(MavType::MAV_TYPE_GCS);
    gcs.heartbeat(1);
    gcs.request_streams(1, 10);

    let sent = mission();
    upload(&mut gcs, &sent);
    let got = download(&mut gcs);
    assert_eq!(got.len(), sent.len());
    // Item 0 is home; the others come back as they went.
    for (s, g) in sent.iter().zip(&got).skip(1) {
        assert_eq!(g.command, s.command, "item {}", s.seq);
        assert_eq!(g.frame, s.frame, "item {}", s.seq);
        assert!(
            (g.x - s.x).abs() <= 1 && (g.y - s.y).abs() <= 1,
            "item {}: {g:?}",
            s.seq
        );
        assert!((g.z - s.z).abs() < 0.01, "item {}", s.seq);
    }
    assert!(
        (got[0].x - sent[0].x).abs() <= 2,
        "home latitude: {:?}",
        got[0]
    );

    gcs.set_mode(1, GUIDED);
    gcs.arm(1);
    gcs.set_mode(1, AUTO);
    let r = gcs.command(1, MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);

    let mut reached = Vec::new();
    let done = gcs.wait_msg(1, Duration::from_secs(90), |m| match m {
        MavMessage::MISSION_ITEM_REACHED(r) => {
            reached.push(r.seq);
            (r.seq == 3).then_some(())
        }
        _ => None,
    });
    assert!(
        done.is_some(),
        "last waypoint never reached; reached {reached:?}"
    );
    assert!(
        reached.contains(&2),
        "waypoint 2 reached before 3: {reached:?}"
    );
    // It holds at the last waypoint: 15 m N, 15 m E of CMAC, 12 m up (1 m: the
    // test's flat-earth offsets and the waypoint radius). LOCAL_POSITION_NED is
    // NED from the EKF origin, which the autopilot set from its (erring) GPS as
    // ArduCopter does, so the waypoint's place in it comes from GPS_GLOBAL_ORIGIN.
    let r = gcs.command(
        1,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let origin = gcs
        .wait_msg(1, TIMEOUT, |m| match m {
            MavMessage::GPS_GLOBAL_ORIGIN(o) => Some(o.clone()),
            _ => None,
        })
        .expect("GPS_GLOBAL_ORIGIN");
    let wp = offset(15.0, 15.0, 12.0);
    let lat_m = 111_132.0;
    let lon_m = lat_m * CMAC_HOME.lat_deg.to_radians().cos();
    let north = (wp.lat_deg - f64::from(origin.latitude) * 1e-7) * lat_m;
    let east = (wp.lon_deg - f64::from(origin.longitude) * 1e-7) * lon_m;
    assert!(north.abs() < 20.0 && east.abs() < 20.0, "{origin:?}");
    gcs.wait_position(
        1,
        [north as f32, east as f32, -12.0],
        1.0,
        1.0,
        Duration::from_secs(30),
    );
}
