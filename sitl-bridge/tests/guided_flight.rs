//! The whole GUIDED flight over real TCP, as a ground station flies it:
//! connect → heartbeat → GUIDED → arm → takeoff to 10 m → 20 m north → LAND →
//! landed and disarmed.

mod common;

use std::time::Duration;

use common::{Client, GUIDED, LAND, STABILIZE, TestWorld};
use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavCmd, MavFrame, MavLandedState, MavMessage, MavModeFlag, MavResult, MavState,
    MavType, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};

/// Position-only type_mask: ignore velocity, acceleration, yaw and yaw rate.
fn position_only() -> PositionTargetTypemask {
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

#[test]
fn guided_takeoff_move_and_land() {
    let world = TestWorld::start(1);
    let mut gcs = Client::connect(world.gcs(0));
    gcs.send_heartbeat(MavType::MAV_TYPE_GCS);

    // HEARTBEAT as ArduCopter sends it: a disarmed quadrotor in STABILIZE.
    let hb = gcs.heartbeat(1);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(hb.custom_mode, STABILIZE);
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    assert_eq!(hb.mavlink_version, 3);

    gcs.request_streams(1, 10);
    gcs.set_mode(1, GUIDED);
    gcs.arm(1);
    let armed = gcs.wait_msg(1, Duration::from_secs(5), |m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.base_mode),
        _ => None,
    });
    assert!(armed.is_some_and(|b| b.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)));

    // Takeoff to 10 m; settled means 3 s (simulated) within 0.3 m of the height.
    // Horizontally it holds where it took off, which is where the GPS-aided
    // estimate put it (not exactly the origin).
    let r = gcs.command(
        1,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let hover = gcs.wait_down(1, -10.0, 0.3, 3.0, Duration::from_secs(60));
    eprintln!("hovering at {hover:?}");
    assert!(
        hover[0].hypot(hover[1]) < 3.0,
        "took off from home: {hover:?}"
    );

    // 20 m north in LOCAL_NED; arrived means 2 s within 0.5 m of the target.
    let target = [hover[0] + 20.0, hover[1], -10.0];
    gcs.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 0,
            x: target[0],
            y: target[1],
            z: target[2],
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: position_only(),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ));
    let p = gcs.wait_position(1, target, 0.5, 2.0, Duration::from_secs(60));
    eprintln!("arrived at {p:?}");

    // LAND: down, on the ground, disarmed by itself.
    gcs.set_mode(1, LAND);
    let landed = gcs.wait_msg(1, Duration::from_secs(90), |m| match m {
        MavMessage::EXTENDED_SYS_STATE(s)
            if s.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND =>
        {
            Some(())
        }
        _ => None,
    });
    assert!(landed.is_some(), "EXTENDED_SYS_STATE never said ON_GROUND");
    let disarmed = gcs.wait_msg(1, Duration::from_secs(30), |m| match m {
        MavMessage::HEARTBEAT(h)
            if !h
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) =>
        {
            Some(())
        }
        _ => None,
    });
    assert!(disarmed.is_some(), "never disarmed after landing");
    let pos = gcs.wait_msg(1, Duration::from_secs(5), |m| match m {
        MavMessage::LOCAL_POSITION_NED(p) => Some([p.x, p.y, p.z]),
        _ => None,
    });
    let pos = pos.expect("position after landing");
    assert!(pos[2].abs() < 0.2, "on the ground: {pos:?}");
    assert!(
        (pos[0] - target[0]).hypot(pos[1] - target[1]) < 1.5,
        "landed where it was: {pos:?}"
    );
}
