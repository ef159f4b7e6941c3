//! A ground station's takeoff is not undone by the companion: with `sitl-bridge
//! serve --vehicles 2 --speedup 2`, both vehicles armed in GUIDED and given
//! MAV_CMD_NAV_TAKEOFF 10 m two seconds later, the follower climbs and is then
//! flown by its companion. (A user saw the companion send a setpoint at the
//! leader's ground height 50 ms after the takeoff was accepted, and the follower
//! never left the ground. That race depends on timing: on the previous build this
//! test's follower climbed, so the rule itself is tested in `app::takeoff`.)

mod companion_common;

use std::time::{Duration, Instant};

use companion_common::*;
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavModeFlag};

fn arm_in_guided(gcs: &mut Gcs, sysid: u8) {
    let mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
    gcs.command(
        sysid,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [mode, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let start = Instant::now();
    loop {
        gcs.command(
            sysid,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        let armed = gcs
            .inbox
            .wait_for(Instant::now(), Duration::from_millis(500), |r| {
                r.header.system_id == u32::from(sysid)
                    && r.header.component_id == 1
                    && matches!(&r.msg, MavMessage::HEARTBEAT(h)
                        if h.custom_mode == 4
                            && h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
            });
        if armed.is_some() {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "vehicle {sysid} did not arm in GUIDED"
        );
    }
}

#[test]
fn a_ground_station_takeoff_is_left_to_finish_before_the_companion_takes_over() {
    let d = dir("companion-takeoff");
    let ports = Ports { base: 16200 };
    let _bridge = start_bridge("bridge", &d, ports, 2, &["--speedup", "2"]);
    let _leader = start_companion(&d, ports, 0, &["--ifc", "1.0"]);
    let follower = start_companion(&d, ports, 1, &["--ifc", "2.1", "--offset", "-2,2,0"]);
    let mut gcs0 = Gcs::connect(ports.gcs(0));
    let mut gcs1 = Gcs::connect(ports.gcs(1));
    arm_in_guided(&mut gcs0, 1);
    arm_in_guided(&mut gcs1, 2);
    // Two (wall) seconds later, both take off to 10 m.
    std::thread::sleep(Duration::from_secs(2));
    for (gcs, sysid) in [(&mut gcs0, 1u8), (&mut gcs1, 2u8)] {
        gcs.command(
            sysid,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
        );
    }
    let up = gcs1
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(30), |r| {
            r.header.system_id == 2
                && matches!(&r.msg, MavMessage::GLOBAL_POSITION_INT(p) if p.relative_alt > 8_000)
        });
    assert!(
        up.is_some(),
        "the follower did not climb past 8 m; its companion's log:\n{}",
        follower.log_text()
    );
    // Once up, the companion flies it (setpoints from component 191 reach vehicle 2).
    let tlog = d.join("vehicle2.tlog");
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let n = read_tlog(&tlog)
            .iter()
            .filter(|(_, h, m)| {
                h.component_id == 191
                    && matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) if s.target_system == 2)
            })
            .count();
        if n > 20 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{n} setpoints after the climb; log:\n{}",
            follower.log_text()
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}
