//! `companion run` against `sitl-bridge serve`, over real sockets: the startup
//! sequence as a ground station and the autopilot's log see it.

mod companion_common;

use std::time::{Duration, Instant};

use companion_common::*;
use mavlink::dialects::ardupilotmega::{MavAutopilot, MavCmd, MavMessage, MavType};

fn is_companion_heartbeat(r: &Rx, sysid: u8) -> bool {
    r.header.system_id == u32::from(sysid)
        && r.header.component_id == 191
        && matches!(&r.msg, MavMessage::HEARTBEAT(h)
            if h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                && h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID)
}

#[test]
fn the_companion_heartbeats_and_asks_for_its_streams_after_the_autopilot_heartbeat() {
    let d = dir("companion-startup");
    let ports = Ports { base: 16000 };
    let bridge = start_bridge("bridge", &d, ports, 1, &[]);
    let gcs = Gcs::connect(ports.gcs(0));
    let t0 = Instant::now();
    let mut comp = start_companion(&d, ports, 0, &["--ifc", "1.0"]);
    let first = gcs.inbox.wait_for(t0, Duration::from_secs(15), |r| {
        is_companion_heartbeat(r, 1)
    });
    assert!(
        first.is_some(),
        "no companion heartbeat on the GCS port; log:\n{}",
        comp.log_text()
    );
    // 1 Hz: five (±1) in the next five seconds. (The mission clock switches from the
    // wall clock to frame time when the first array frame arrives, so one gap near
    // the start may be short.)
    let first = first.unwrap();
    std::thread::sleep(Duration::from_secs(6));
    let window = first.at + Duration::from_millis(500)..first.at + Duration::from_millis(5500);
    let n = gcs
        .inbox
        .all()
        .iter()
        .filter(|r| window.contains(&r.at) && is_companion_heartbeat(r, 1))
        .count();
    assert!((4..=6).contains(&n), "{n} companion heartbeats in 5 s");

    // The interval requests reach the autopilot after its heartbeat reached the
    // companion; the bridge's .tlog has every frame that came in.
    let tlog = d.join("vehicle1.tlog");
    let deadline = Instant::now() + Duration::from_secs(10);
    let wanted = |frames: &[(u64, mavlink::MavHeader, MavMessage)], id: f32, interval_us: f32| {
        frames.iter().position(|(_, h, m)| {
            h.system_id == 1
                && h.component_id == 191
                && matches!(m, MavMessage::COMMAND_LONG(c)
                    if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                        && c.param1 == id && c.param2 == interval_us
                        && c.target_system == 1 && c.target_component == 1)
        })
    };
    let (gpi, att, frames) = loop {
        let frames = read_tlog(&tlog);
        let gpi = wanted(&frames, 33.0, 20_000.0);
        let att = wanted(&frames, 30.0, 20_000.0);
        if let (Some(g), Some(a)) = (gpi, att) {
            break (g, a, frames);
        }
        assert!(
            Instant::now() < deadline,
            "no SET_MESSAGE_INTERVAL for GLOBAL_POSITION_INT and ATTITUDE at 50 Hz in {}; companion log:\n{}",
            tlog.display(),
            comp.log_text()
        );
        std::thread::sleep(Duration::from_millis(300));
    };
    let first_ap_heartbeat = frames
        .iter()
        .position(|(_, h, m)| {
            h.system_id == 1 && h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_))
        })
        .expect("the autopilot's heartbeat is logged");
    assert!(gpi > first_ap_heartbeat && att > first_ap_heartbeat);
    // The stream comes at the asked rate on the companion's port: the companion says
    // so in its status line by being past "waiting for autopilot heartbeat".
    comp.terminate();
    let log = comp.log_text();
    assert!(log.contains("autopilot heartbeat from 1.1"), "{log}");
    drop(bridge);
}

#[test]
fn an_unreachable_autopilot_is_waited_for_not_fatal() {
    let d = dir("companion-no-autopilot");
    let ports = Ports { base: 16050 };
    // The companion starts first: nothing listens on its ports yet.
    let mut comp = start_companion(&d, ports, 0, &["--ifc", "2.1"]);
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        comp.child.try_wait().expect("try_wait").is_none(),
        "the companion exited:\n{}",
        comp.log_text()
    );
    let log = comp.log_text();
    assert!(
        log.contains(&format!(
            "waiting for autopilot heartbeat on tcp:127.0.0.1:{}",
            ports.companion(0)
        )),
        "{log}"
    );
    // The bridge comes up: the companion connects by itself and is seen.
    let _bridge = start_bridge("bridge", &d, ports, 1, &[]);
    let gcs = Gcs::connect(ports.gcs(0));
    let hb = gcs
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(15), |r| {
            is_companion_heartbeat(r, 1)
        });
    assert!(
        hb.is_some(),
        "no heartbeat after the autopilot appeared:\n{}",
        comp.log_text()
    );
}
