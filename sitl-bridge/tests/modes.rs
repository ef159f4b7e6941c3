//! ALT_HOLD, POSHOLD, CIRCLE, SMART_RTL and FOLLOW on the full simulated
//! vehicles (rigid body, motors, GPS-aided estimate, controller), driven by
//! MAVLink as a ground station drives them: the mode number in HEARTBEAT, what
//! each mode flies, and ArduCopter's refusals (COMMAND_ACK and STATUSTEXT).

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavModeFlag, MavParamType, MavResult,
    PARAM_SET_DATA, PositionTargetTypemask as Tm, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;
use sitl_bridge::autopilot::{EKF_ORIGIN_DELAY_S, Outbox};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{CMAC_HOME, PHYSICS_HZ, World, WorldConfig};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

const ALT_HOLD: u32 = 2;
const GUIDED: u32 = 4;
const CIRCLE: u32 = 7;
const POSHOLD: u32 = 16;
const SMART_RTL: u32 = 21;
const FOLLOW: u32 = 23;

struct Sim {
    world: World,
    outs: Vec<Outbox>,
    /// (time s, vehicle index, message) of everything the autopilots sent.
    log: Vec<(f64, usize, MavMessage)>,
}

impl Sim {
    /// `n` vehicles with their EKF origins set, on the ground.
    fn new(n: usize) -> Self {
        let airframe = Airframe::from_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/airframes/default.toml"
        ))
        .expect("default airframe");
        let world = World::new(&WorldConfig::new(n, CMAC_HOME, airframe)).expect("world");
        let mut s = Self {
            world,
            outs: vec![Outbox::new(); n],
            log: Vec::new(),
        };
        s.run(EKF_ORIGIN_DELAY_S + 1.0);
        s
    }

    fn t(&self) -> f64 {
        self.world.time_s()
    }

    fn run(&mut self, seconds: f64) {
        self.run_watching(seconds, |_| {});
    }

    /// Runs `seconds`, calling `watch` after every autopilot step.
    fn run_watching(&mut self, seconds: f64, mut watch: impl FnMut(&World)) {
        for _ in 0..(seconds * PHYSICS_HZ).round() as usize {
            self.world.step(&mut self.outs);
            let t = self.world.time_s();
            for (i, out) in self.outs.iter_mut().enumerate() {
                self.log.extend(out.drain().map(|(_, m)| (t, i, m)));
            }
            if self.world.steps().is_multiple_of(4) {
                watch(&self.world);
            }
        }
    }

    /// Sends `msg` to vehicle `i`; returns what it answered at once.
    fn send(&mut self, i: usize, msg: MavMessage) -> Vec<MavMessage> {
        let mut out = Outbox::new();
        self.world.handle_msg(i, 0, &GCS, &msg, &mut out);
        let t = self.t();
        let r: Vec<MavMessage> = out.drain().map(|(_, m)| m).collect();
        self.log.extend(r.iter().cloned().map(|m| (t, i, m)));
        r
    }

    fn command(&mut self, i: usize, command: MavCmd, p1: f32, p2: f32, p7: f32) -> MavResult {
        let sysid = self.world.sysid(i);
        let r = self.send(
            i,
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                param7: p7,
                command,
                target_system: sysid,
                target_component: 1,
                ..COMMAND_LONG_DATA::DEFAULT
            }),
        );
        r.iter()
            .find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .expect("a COMMAND_ACK")
    }

    fn set_mode(&mut self, i: usize, mode: u32) -> MavResult {
        self.command(i, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, mode as f32, 0.0)
    }

    fn param(&mut self, i: usize, name: &str, value: f32) {
        let sysid = self.world.sysid(i);
        self.send(
            i,
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: sysid,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        );
        assert_eq!(
            self.world
                .vehicle(i)
                .unwrap()
                .autopilot()
                .params()
                .get(name),
            Some(f64::from(value)),
            "{name}"
        );
    }

    /// GUIDED, armed, taken off to `alt_m` and settled.
    fn take_off(&mut self, i: usize, alt_m: f32) {
        assert_eq!(self.set_mode(i, GUIDED), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(
            self.command(i, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            self.command(i, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, alt_m),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }

    /// Vehicle i's true position in its own home frame, metres NED.
    fn pos(&self, i: usize) -> Vector3<f64> {
        self.world.vehicle(i).unwrap().pos_ned_m()
    }

    fn velocity(&mut self, i: usize, v: [f32; 3]) {
        let sysid = self.world.sysid(i);
        let ignore_all_but_velocity = Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        self.send(
            i,
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                type_mask: ignore_all_but_velocity,
                vx: v[0],
                vy: v[1],
                vz: v[2],
                target_system: sysid,
                target_component: 1,
                ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
            }),
        );
    }

    /// Flies velocity `v` for `seconds`, resending it every second (GUIDED
    /// drops a velocity target after GUID_TIMEOUT).
    fn fly_velocity(&mut self, i: usize, v: [f32; 3], seconds: usize) {
        for _ in 0..seconds {
            self.velocity(i, v);
            self.run(1.0);
        }
    }

    fn texts_since(&self, i: usize, t0: f64) -> Vec<String> {
        self.log
            .iter()
            .filter(|(t, v, _)| *t >= t0 && *v == i)
            .filter_map(|(_, _, m)| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_string()),
                _ => None,
            })
            .collect()
    }

    /// The last HEARTBEAT of vehicle i: (custom_mode, armed).
    fn heartbeat(&self, i: usize) -> (u32, bool) {
        self.log
            .iter()
            .rev()
            .find_map(|(_, v, m)| match m {
                MavMessage::HEARTBEAT(h) if *v == i => Some((
                    h.custom_mode,
                    h.base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                )),
                _ => None,
            })
            .expect("a heartbeat")
    }
}

#[test]
fn alt_hold_holds_its_altitude_and_reports_mode_2() {
    let mut s = Sim::new(1);
    s.take_off(0, 10.0);
    s.run(12.0);
    assert_eq!(s.set_mode(0, ALT_HOLD), MavResult::MAV_RESULT_ACCEPTED);
    let z0 = s.pos(0).z;
    let mut worst = 0.0f64;
    s.run_watching(30.0, |w| {
        let z = w.vehicle(0).unwrap().pos_ned_m().z;
        worst = worst.max((z - z0).abs());
    });
    eprintln!(
        "ALT_HOLD: altitude within {worst:.3} m of {:.2} m for 30 s",
        -z0
    );
    assert!(worst < 0.3, "altitude wandered {worst:.3} m");
    assert_eq!(s.heartbeat(0), (ALT_HOLD, true));
}

#[test]
fn poshold_stops_and_holds_where_it_stopped() {
    let mut s = Sim::new(1);
    s.take_off(0, 10.0);
    s.run(12.0);
    s.fly_velocity(0, [4.0, 0.0, 0.0], 6);
    assert!(s.world.vehicle(0).unwrap().sim().truth().vel_ned_mps.x > 3.0);
    assert_eq!(s.set_mode(0, POSHOLD), MavResult::MAV_RESULT_ACCEPTED);
    s.run(8.0);
    let held = s.pos(0);
    let mut worst = 0.0f64;
    s.run_watching(20.0, |w| {
        let p = w.vehicle(0).unwrap().pos_ned_m();
        worst = worst.max((p - held).norm());
    });
    eprintln!("POSHOLD: within {worst:.3} m of where it stopped for 20 s");
    // The hold is on the GPS-aided estimate, whose error wanders by decimetres.
    assert!(worst < 1.0, "drifted {worst:.3} m");
    assert_eq!(s.heartbeat(0), (POSHOLD, true));
}

#[test]
fn circle_flies_its_radius_around_a_centre_ahead_of_the_vehicle() {
    let mut s = Sim::new(1);
    s.take_off(0, 10.0);
    s.run(12.0);
    s.param(0, "CIRCLE_RADIUS", 1500.0);
    s.param(0, "CIRCLE_RATE", 15.0);
    let start = s.pos(0);
    let yaw = s
        .world
        .vehicle(0)
        .unwrap()
        .sim()
        .truth()
        .att
        .euler_angles()
        .2;
    assert_eq!(s.set_mode(0, CIRCLE), MavResult::MAV_RESULT_ACCEPTED);
    // The centre: 15 m ahead along the heading.
    let centre = start + Vector3::new(15.0 * yaw.cos(), 15.0 * yaw.sin(), 0.0);
    s.run(20.0);
    let (mut rmin, mut rmax) = (f64::MAX, 0.0f64);
    let mut turned = 0.0;
    let mut last: Option<f64> = None;
    // One full turn at 15°/s is 24 s.
    s.run_watching(26.0, |w| {
        let d = w.vehicle(0).unwrap().pos_ned_m() - centre;
        let r = d.xy().norm();
        rmin = rmin.min(r);
        rmax = rmax.max(r);
        let a = d.y.atan2(d.x);
        if let Some(a0) = last {
            let mut da = a - a0;
            if da > std::f64::consts::PI {
                da -= std::f64::consts::TAU;
            } else if da < -std::f64::consts::PI {
                da += std::f64::consts::TAU;
            }
            turned += da;
        }
        last = Some(a);
    });
    eprintln!(
        "CIRCLE 15 m at 15°/s: radius {rmin:.2}..{rmax:.2} m, turned {:.0}° in 26 s",
        turned.to_degrees()
    );
    assert!(rmin > 13.5 && rmax < 16.5, "radius {rmin:.2}..{rmax:.2} m");
    // Clockwise, at about the rate: 390° in 26 s.
    assert!(
        (turned.to_degrees() - 390.0).abs() < 40.0,
        "turned {:.0}°",
        turned.to_degrees()
    );
    assert!((s.pos(0).z + 10.0).abs() < 0.5, "altitude {}", -s.pos(0).z);
    assert_eq!(s.heartbeat(0), (CIRCLE, true));
}

/// Distance from `p` to the segment a–b, horizontally.
fn dist_to_segment_xy(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (p, a, b) = (p.xy(), a.xy(), b.xy());
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

#[test]
fn smart_rtl_is_refused_without_a_path_then_retraces_it_and_lands() {
    let mut s = Sim::new(1);
    let t0 = s.t();
    // Disarmed, never armed: no path.
    assert_eq!(s.set_mode(0, SMART_RTL), MavResult::MAV_RESULT_FAILED);
    assert!(
        s.texts_since(0, t0)
            .iter()
            .any(|t| t == "Mode change to SMART_RTL failed: init failed"),
        "{:?}",
        s.texts_since(0, t0)
    );

    s.take_off(0, 10.0);
    s.run(12.0);
    // An L: 30 m north, then 30 m east.
    let home = s.pos(0);
    s.fly_velocity(0, [3.0, 0.0, 0.0], 10);
    s.fly_velocity(0, [0.0, 0.0, 0.0], 4);
    let corner = s.pos(0);
    s.fly_velocity(0, [0.0, 3.0, 0.0], 10);
    s.fly_velocity(0, [0.0, 0.0, 0.0], 4);
    let end = s.pos(0);
    assert!((corner - home).xy().norm() > 25.0 && (end - corner).xy().norm() > 25.0);

    assert_eq!(s.set_mode(0, SMART_RTL), MavResult::MAV_RESULT_ACCEPTED);
    let (mut off_path, mut near_corner) = (0.0f64, f64::MAX);
    s.run_watching(90.0, |w| {
        let v = w.vehicle(0).unwrap();
        if !v.autopilot().is_armed() {
            return;
        }
        let p = v.pos_ned_m();
        let d = dist_to_segment_xy(&p, &end, &corner).min(dist_to_segment_xy(&p, &corner, &home));
        off_path = off_path.max(d);
        near_corner = near_corner.min((p - corner).xy().norm());
    });
    let landed_at = s.pos(0);
    eprintln!(
        "SMART_RTL: at most {off_path:.2} m off the flown path, {near_corner:.2} m from the corner, \
         landed {:.2} m from home",
        (landed_at - home).xy().norm()
    );
    // The straight line home would pass 21 m from the corner.
    // Measured 1.76 m (the corner is cut within WPNAV_RADIUS).
    assert!(off_path < 2.5, "left the path by {off_path:.2} m");
    assert!(near_corner < 2.5, "cut the corner: {near_corner:.2} m");
    assert!((landed_at - home).xy().norm() < 1.5);
    assert_eq!(s.heartbeat(0), (SMART_RTL, false), "landed and disarmed");
}

#[test]
fn follow_is_refused_without_foll_enable() {
    let mut s = Sim::new(1);
    s.take_off(0, 5.0);
    s.run(8.0);
    let t0 = s.t();
    assert_eq!(s.set_mode(0, FOLLOW), MavResult::MAV_RESULT_FAILED);
    assert_eq!(
        s.texts_since(0, t0),
        [
            "Set FOLL_ENABLE = 1",
            "Mode change to FOLLOW failed: init failed"
        ]
    );
    s.run(1.0);
    assert_eq!(s.heartbeat(0), (GUIDED, true));
}

#[test]
fn follow_holds_its_offset_from_a_moving_lead() {
    // Vehicle 0 (sysid 1) leads; vehicle 1 (sysid 2) follows 8 m south and
    // 4 m west of it, 2 m higher.
    let mut s = Sim::new(2);
    s.take_off(0, 10.0);
    s.take_off(1, 10.0);
    s.run(12.0);
    s.param(1, "FOLL_ENABLE", 1.0);
    s.param(1, "FOLL_SYSID", 1.0);
    s.param(1, "FOLL_OFS_X", -8.0);
    s.param(1, "FOLL_OFS_Y", -4.0);
    s.param(1, "FOLL_OFS_Z", -2.0);
    assert_eq!(s.set_mode(1, FOLLOW), MavResult::MAV_RESULT_ACCEPTED);
    let offset = Vector3::new(-8.0, -4.0, -2.0);
    // The lead flies north at 1 m/s (velocity targets resent within
    // GUID_TIMEOUT).
    let mut worst = 0.0f64;
    let mut worst_z = 0.0f64;
    for k in 0..60 {
        s.velocity(0, [1.0, 0.0, 0.0]);
        let settled = k >= 30;
        s.run_watching(1.0, |w| {
            if !settled {
                return;
            }
            let lead = w.vehicle(0).unwrap().world_pos_ned_m();
            let me = w.vehicle(1).unwrap().world_pos_ned_m();
            let e = me - (lead + offset);
            worst = worst.max(e.xy().norm());
            worst_z = worst_z.max(e.z.abs());
        });
    }
    let reports = s.world.vehicle(1).unwrap().autopilot().follow_reports();
    eprintln!(
        "FOLLOW at 1 m/s: offset held within {worst:.2} m horizontally, {worst_z:.2} m vertically \
         over the last 30 s; {reports} reports of the lead"
    );
    // The lead's velocity is fed forward, so the steady error is what the
    // GPS-aided estimates of both vehicles and the 4 Hz reports leave.
    assert!(worst < 1.5, "offset error {worst:.2} m");
    assert!(worst_z < 0.5, "height error {worst_z:.2} m");
    assert!(reports > 200, "{reports} reports");
    assert_eq!(s.heartbeat(1), (FOLLOW, true));
}
