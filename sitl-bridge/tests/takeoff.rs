//! GUIDED takeoff on the full simulated vehicle (rigid body, motors, GPS-aided
//! estimate, controller): the climb is shaped as ArduCopter's
//! (`ModeGuided::do_user_takeoff_start` → `wp_nav->set_wp_destination`, the
//! position controller's jerk-limited vertical reference), so the height
//! reported in GLOBAL_POSITION_INT.relative_alt does not overshoot the takeoff
//! altitude by more than 0.2 m and settles within 0.2 m of it.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use sitl_bridge::autopilot::{EKF_ORIGIN_DELAY_S, Outbox};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{CMAC_HOME, PHYSICS_HZ, World, WorldConfig};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn command(command: MavCmd, p1: f32, p2: f32, p7: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param7: p7,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

/// Takes off to `alt_m` and returns (time since the command s, relative_alt m)
/// of every GLOBAL_POSITION_INT over `seconds`.
fn takeoff_heights(alt_m: f32, seconds: f64) -> Vec<(f64, f64)> {
    let airframe = Airframe::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    ))
    .expect("default airframe");
    let mut world = World::new(&WorldConfig::new(1, CMAC_HOME, airframe)).expect("world");
    let mut outs = vec![Outbox::new()];
    for _ in 0..((EKF_ORIGIN_DELAY_S + 1.0) * PHYSICS_HZ) as usize {
        world.step(&mut outs);
    }
    outs[0].clear();
    let mut out = Outbox::new();
    for msg in [
        command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0),
        command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0),
        command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, alt_m),
    ] {
        world.handle_msg(0, 0, &GCS, &msg, &mut out);
    }
    let t0 = world.time_s();
    let mut heights = Vec::new();
    for _ in 0..(seconds * PHYSICS_HZ) as usize {
        world.step(&mut outs);
        let t = world.time_s() - t0;
        for (_, m) in outs[0].drain() {
            if let MavMessage::GLOBAL_POSITION_INT(g) = m {
                heights.push((t, f64::from(g.relative_alt) / 1000.0));
            }
        }
    }
    heights
}

fn check_takeoff(alt_m: f64) {
    let h = takeoff_heights(alt_m as f32, 20.0);
    let (t_peak, peak) = h
        .iter()
        .copied()
        .fold((0.0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
    let last: Vec<f64> = h.iter().filter(|s| s.0 > 15.0).map(|s| s.1).collect();
    let worst_late = last
        .iter()
        .map(|z| (z - alt_m).abs())
        .fold(0.0f64, f64::max);
    let t_reach = h
        .iter()
        .find(|s| s.1 >= alt_m - 0.2)
        .map_or(f64::INFINITY, |s| s.0);
    eprintln!(
        "takeoff {alt_m} m: within 0.2 m at {t_reach:.1} s, peak {peak:.3} m at {t_peak:.1} s, \
         |err| after 15 s ≤ {worst_late:.3} m"
    );
    assert!(
        peak <= alt_m + 0.2,
        "takeoff {alt_m} m peaked at {peak:.3} m"
    );
    // The climb at WPNAV_SPEED_UP (2.5 m/s) plus 4 s to speed up and brake at
    // WPNAV_ACCEL_Z (1 m/s²): measured 5.3 s for 5 m, 7.3 s for 10 m.
    let bound_s = 4.0 + alt_m / 2.5;
    assert!(t_reach < bound_s, "took {t_reach:.1} s to get within 0.2 m");
    assert!(
        !last.is_empty() && worst_late <= 0.2,
        "settled within {worst_late:.3} m"
    );
}

#[test]
fn takeoff_to_10_m_does_not_overshoot() {
    check_takeoff(10.0);
}

#[test]
fn takeoff_to_5_m_does_not_overshoot() {
    check_takeoff(5.0);
}
