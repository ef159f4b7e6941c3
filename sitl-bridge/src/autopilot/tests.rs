//! Message-sequence tests of the autopilot against a kinematic plant: the
//! control target is integrated directly (position targets approached at a
//! bounded speed, velocity and acceleration targets followed exactly), so the
//! tests check the autopilot's logic, not the flight dynamics.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::control::{ControlTarget, NavState, YawTarget};

const DT: f64 = 0.02;
const HOME: GeoPoint = GeoPoint {
    lat_deg: -35.363262,
    lon_deg: 149.165237,
    alt_m: 584.0,
};

struct Sim {
    ap: Autopilot,
    t: f64,
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    yaw_rad: f64,
    gps: bool,
    target: ControlTarget,
    /// Everything the autopilot emitted, with the time.
    log: Vec<(f64, Dest, MavMessage)>,
}

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    }
}

impl Sim {
    /// An autopilot whose EKF origin is set at the first 3-D fix (most tests
    /// are about what comes after; `with_origin_delay` for the wait itself).
    fn new() -> Self {
        Self::with_origin_delay(0.0)
    }

    fn with_origin_delay(delay_s: f64) -> Self {
        let mut ap = Autopilot::new(1, HOME, 2, ParamTable::autopilot_only());
        ap.set_ekf_origin_delay(delay_s);
        Self {
            ap,
            t: 0.0,
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            yaw_rad: 0.0,
            gps: true,
            target: ControlTarget::Idle { armed: false },
            log: Vec::new(),
        }
    }

    fn landed(&self) -> bool {
        self.pos.z >= -0.01 && self.vel.z >= -0.01
    }

    fn step(&mut self) {
        let nav = NavState {
            pos_ned_m: self.pos,
            vel_ned_mps: self.vel,
            att: UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad),
            rate_frd_radps: Vector3::zeros(),
            accel_ned_mss: Vector3::zeros(),
            landed: self.landed(),
        };
        let truth = TruthState {
            pos_ned_m: self.pos,
            vel_ned_mps: self.vel,
            att: nav.att,
            rate_frd_radps: Vector3::zeros(),
            accel_frd_mss: Vector3::new(0.0, 0.0, -9.80665),
        };
        // A 5 Hz GPS.
        let gps_due = ((self.t / DT).round() as u64).is_multiple_of(10);
        let gps = (self.gps && gps_due).then(|| GpsReport {
            fix: GpsFixKind::Fix3d,
            pos: geo::geo_from_ned(&HOME, &self.pos),
            vel_ned_mps: self.vel,
            h_acc_m: 0.5,
            v_acc_m: 0.8,
            satellites: 12,
            time_unix_s: 1.8e9 + self.t,
        });
        let input = SensorInput {
            time_s: self.t,
            nav: &nav,
            truth: &truth,
            gps,
            nav_ok: self.gps,
            battery: BatteryReading::default(),
            landed: self.landed(),
            throttle: 0.5,
        };
        let mut out = Outbox::new();
        self.target = self.ap.update(&input, &mut out);
        let t = self.t;
        self.log.extend(out.drain().map(|(d, m)| (t, d, m)));
        self.integrate();
        self.t += DT;
    }

    fn integrate(&mut self) {
        match self.target {
            ControlTarget::Idle { .. } => {
                if self.landed() {
                    self.vel = Vector3::zeros();
                }
            }
            ControlTarget::Level { .. } => self.vel = Vector3::zeros(),
            ControlTarget::Position {
                pos_ned_m,
                vel_ff_ned_mps,
                ..
            } => {
                let v = vel_ff_ned_mps + (pos_ned_m - self.pos) * 2.0;
                self.vel = if v.norm() > 12.0 {
                    v * (12.0 / v.norm())
                } else {
                    v
                };
            }
            ControlTarget::Velocity { vel_ned_mps, .. } => self.vel = vel_ned_mps,
            ControlTarget::Accel { accel_ned_mss, .. } => self.vel += accel_ned_mss * DT,
        }
        self.pos += self.vel * DT;
        if self.pos.z > 0.0 {
            self.pos.z = 0.0;
            self.vel.z = self.vel.z.min(0.0);
        }
    }

    fn run(&mut self, seconds: f64) {
        let n = (seconds / DT).round() as usize;
        for _ in 0..n {
            self.step();
        }
    }

    /// Sends a message on `chan` and returns what the autopilot answered at once.
    fn send(&mut self, chan: Chan, msg: MavMessage) -> Vec<(Dest, MavMessage)> {
        let mut out = Outbox::new();
        self.ap.handle_msg(chan, &gcs(), &msg, self.t, &mut out);
        let r: Vec<_> = out.drain().collect();
        let t = self.t;
        self.log.extend(r.iter().cloned().map(|(d, m)| (t, d, m)));
        r
    }

    /// Sends `msg` from `from` with the extension fields `ext`; the replies with
    /// their wire fields.
    fn send_wire(
        &mut self,
        chan: Chan,
        from: MavHeader,
        ext: RxExt,
        msg: MavMessage,
    ) -> Vec<(Dest, MavMessage, Option<WireExt>)> {
        let mut out = Outbox::new();
        self.ap
            .handle_msg_ext(chan, &from, &msg, ext, self.t, &mut out);
        out.drain_for_wire()
    }

    fn command(&mut self, command: MavCmd, p: [f32; 7]) -> Vec<(Dest, MavMessage)> {
        self.send(
            0,
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            }),
        )
    }

    fn set_mode(&mut self, mode: u32) -> Vec<(Dest, MavMessage)> {
        self.send(
            0,
            MavMessage::SET_MODE(SET_MODE_DATA {
                custom_mode: mode,
                target_system: 1,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            }),
        )
    }

    fn arm(&mut self) -> Vec<(Dest, MavMessage)> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    /// GUIDED, armed and hovering at `alt_m`.
    fn airborne(alt_m: f64) -> Self {
        let mut s = Sim::new();
        s.run(1.0);
        s.set_mode(4);
        assert_eq!(ack_result(&s.arm()), Some(MavResult::MAV_RESULT_ACCEPTED));
        let r = s.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt_m as f32],
        );
        assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
        s.run(alt_m / 2.5 + 6.0);
        s
    }

    fn setpoint_local(&mut self, frame: MavFrame, mask: u16, p: [f32; 3], v: [f32; 3], yaw: f32) {
        self.send(
            0,
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: p[0],
                y: p[1],
                z: p[2],
                vx: v[0],
                vy: v[1],
                vz: v[2],
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                target_system: 1,
                target_component: 1,
                coordinate_frame: frame,
            }),
        );
    }

    fn texts_since(&self, t0: f64) -> Vec<String> {
        self.log
            .iter()
            .filter(|(t, _, _)| *t >= t0)
            .filter_map(|(_, _, m)| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_string()),
                _ => None,
            })
            .collect()
    }

    fn last_heartbeat(&self) -> HEARTBEAT_DATA {
        self.log
            .iter()
            .rev()
            .find_map(|(_, _, m)| match m {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
            .expect("a heartbeat was sent")
    }
}

fn ack_result(msgs: &[(Dest, MavMessage)]) -> Option<MavResult> {
    let acks: Vec<_> = msgs
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .collect();
    assert!(acks.len() <= 1, "more than one ACK: {acks:?}");
    acks.first().copied()
}

fn texts(msgs: &[(Dest, MavMessage)]) -> Vec<String> {
    msgs.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect()
}

// Masks of the accepted combinations (bit values from PositionTargetTypemask).
const POS_ONLY: u16 = 0b0000_1001_1111_1000; // vel, acc, yaw rate ignored; yaw used
const VEL_ONLY: u16 = 0b0000_1001_1100_0111; // pos, acc, yaw rate ignored
const LOCAL: MavFrame = MavFrame::MAV_FRAME_LOCAL_NED;

#[test]
fn heartbeat_fields_and_rate() {
    let mut s = Sim::new();
    s.run(5.0);
    let hbs: Vec<_> = s
        .log
        .iter()
        .filter_map(|(_, d, m)| match m {
            MavMessage::HEARTBEAT(h) => Some((*d, h.clone())),
            _ => None,
        })
        .collect();
    // 1 Hz over 5 s: sent at t = 0, 1, 2, 3, 4.
    assert_eq!(hbs.len(), 5);
    let (dest, h) = hbs[0].clone();
    assert_eq!(dest, Dest::AllChans);
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(h.custom_mode, 0);
    assert!(
        h.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert!(
        !h.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(h.system_status, MavState::MAV_STATE_STANDBY);
    assert_eq!(h.mavlink_version, 3);

    let r = s.set_mode(4);
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    s.arm();
    s.run(1.0);
    let h = s.last_heartbeat();
    assert_eq!(h.custom_mode, 4);
    assert!(
        h.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
}

#[test]
fn guided_arming_needs_a_fix_then_takeoff_and_every_local_frame() {
    let mut s = Sim::new();
    s.gps = false;
    s.run(1.0);
    // Disarmed: GUIDED is allowed without a position (ArduCopter checks at arming).
    assert_eq!(
        ack_result(&s.set_mode(4)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let r = s.arm();
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_FAILED));
    assert_eq!(texts(&r), vec!["PreArm: Need 3D Fix".to_string()]);
    assert!(!s.ap.is_armed());

    s.gps = true;
    s.run(1.0);
    assert_eq!(ack_result(&s.arm()), Some(MavResult::MAV_RESULT_ACCEPTED));
    let r = s.command(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    // The climb runs at WPNAV_SPEED_UP (2.5 m/s): 4 s plus the ramps.
    s.run(10.0);
    assert!(
        (s.pos.z + 10.0).abs() < 0.3,
        "takeoff altitude {}",
        -s.pos.z
    );
    assert!(s.pos.xy().norm() < 0.1);

    // LOCAL_NED: absolute, from home.
    s.setpoint_local(LOCAL, POS_ONLY, [20.0, 0.0, -10.0], [0.0; 3], 0.0);
    s.run(12.0);
    assert!(
        (s.pos - Vector3::new(20.0, 0.0, -10.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );

    // LOCAL_OFFSET_NED: from the current position, NED axes.
    s.setpoint_local(
        MavFrame::MAV_FRAME_LOCAL_OFFSET_NED,
        POS_ONLY,
        [0.0, 10.0, -2.0],
        [0.0; 3],
        0.0,
    );
    s.run(10.0);
    assert!(
        (s.pos - Vector3::new(20.0, 10.0, -12.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );

    // BODY_OFFSET_NED and BODY_NED: x forward along the heading (east here).
    s.yaw_rad = std::f64::consts::FRAC_PI_2;
    s.run(0.1);
    s.setpoint_local(
        MavFrame::MAV_FRAME_BODY_OFFSET_NED,
        POS_ONLY,
        [5.0, 0.0, 0.0],
        [0.0; 3],
        0.0,
    );
    s.run(8.0);
    assert!(
        (s.pos - Vector3::new(20.0, 15.0, -12.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );
    s.setpoint_local(
        MavFrame::MAV_FRAME_BODY_NED,
        POS_ONLY,
        [0.0, 5.0, 0.0],
        [0.0; 3],
        0.0,
    );
    s.run(8.0);
    // Body right with heading east is south.
    assert!(
        (s.pos - Vector3::new(15.0, 15.0, -12.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );
    // Body-frame yaw is relative to the heading: 0 keeps facing east.
    match s.target {
        ControlTarget::Position {
            yaw: crate::control::YawTarget::Angle { yaw_rad },
            ..
        } => assert!((yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-6),
        t => panic!("expected a position target with yaw, got {t:?}"),
    }

    // Velocity in BODY_NED is rotated too: forward (east) at 2 m/s.
    s.setpoint_local(
        MavFrame::MAV_FRAME_BODY_NED,
        VEL_ONLY,
        [0.0; 3],
        [2.0, 0.0, 0.0],
        0.0,
    );
    s.run(0.5);
    assert!(
        (s.vel - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-6,
        "{:?}",
        s.vel
    );
}

#[test]
fn global_setpoint_relative_alt() {
    let mut s = Sim::airborne(10.0);
    let dest = geo::geo_from_ned(&HOME, &Vector3::new(-15.0, 8.0, 0.0));
    s.send(
        0,
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: geo::deg_e7(dest.lat_deg),
            lon_int: geo::deg_e7(dest.lon_deg),
            alt: 15.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(POS_ONLY),
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            target_system: 1,
            ..Default::default()
        }),
    );
    s.run(12.0);
    assert!(
        (s.pos - Vector3::new(-15.0, 8.0, -15.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );
    // Terrain frames are refused: the vehicle stops where it is.
    s.send(
        0,
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: geo::deg_e7(HOME.lat_deg),
            lon_int: geo::deg_e7(HOME.lon_deg),
            alt: 15.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(POS_ONLY),
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            target_system: 1,
            ..Default::default()
        }),
    );
    s.run(5.0);
    assert_eq!(s.ap.guided_rejected(), 1);
    assert!(
        (s.pos - Vector3::new(-15.0, 8.0, -15.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );
}

#[test]
fn setpoint_outside_guided_is_ignored() {
    let mut s = Sim::airborne(10.0);
    assert_eq!(
        ack_result(&s.set_mode(5)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    s.run(2.0);
    let before = s.pos;
    let ignored = s.ap.ignored_msgs();
    s.setpoint_local(LOCAL, POS_ONLY, [30.0, 0.0, -10.0], [0.0; 3], 0.0);
    s.run(5.0);
    assert!((s.pos - before).norm() < 0.1, "moved to {:?}", s.pos);
    assert_eq!(s.ap.ignored_msgs(), ignored + 1);
}

#[test]
fn invalid_setpoint_stops_the_vehicle() {
    let mut s = Sim::airborne(10.0);
    s.setpoint_local(LOCAL, VEL_ONLY, [0.0; 3], [3.0, 0.0, 0.0], 0.0);
    s.run(1.0);
    assert!((s.vel.x - 3.0).abs() < 1e-6);
    // NaN velocity: refused, the vehicle brakes to its stopping point and holds.
    s.setpoint_local(LOCAL, VEL_ONLY, [0.0; 3], [f32::NAN, 0.0, 0.0], 0.0);
    s.run(4.0);
    let held = s.pos;
    s.run(3.0);
    assert!(s.vel.norm() < 0.05, "still moving {:?}", s.vel);
    assert!((s.pos - held).norm() < 0.1);
    assert_eq!(s.ap.guided_rejected(), 1);
    // Position + acceleration without velocity is not a combination ArduCopter takes.
    s.setpoint_local(
        LOCAL,
        0b0000_1100_0011_1000,
        [40.0, 0.0, -10.0],
        [0.0; 3],
        0.0,
    );
    s.run(3.0);
    assert_eq!(s.ap.guided_rejected(), 2);
    assert!((s.pos - held).norm() < 0.1);
}

#[test]
fn velocity_target_times_out_after_guid_timeout() {
    let mut s = Sim::airborne(10.0);
    s.setpoint_local(LOCAL, VEL_ONLY, [0.0; 3], [2.0, 1.0, 0.0], 0.0);
    s.run(2.9);
    assert!(
        (s.vel - Vector3::new(2.0, 1.0, 0.0)).norm() < 1e-6,
        "{:?}",
        s.vel
    );
    // GUID_TIMEOUT is 3 s: by 3.1 s after the last setpoint the target is zero.
    s.run(0.2);
    assert!(s.vel.norm() < 1e-6, "{:?}", s.vel);
    let p = s.pos;
    s.run(2.0);
    assert!((s.pos - p).norm() < 1e-6);
}

fn item(
    seq: u16,
    command: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    lat_lon: (i32, i32),
    z: f32,
) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        x: lat_lon.0,
        y: lat_lon.1,
        z,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: 0,
        autocontinue: 1,
    })
}

fn ll(ned: Vector3<f64>) -> (i32, i32) {
    let g = geo::geo_from_ned(&HOME, &ned);
    (geo::deg_e7(g.lat_deg), geo::deg_e7(g.lon_deg))
}

/// Home, takeoff to 10 m, a waypoint 30 m north, land.
fn test_mission() -> Vec<MavMessage> {
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_GLOBAL_INT,
            [0.0; 4],
            (0, 0),
            0.0,
        ),
        item(1, MavCmd::MAV_CMD_NAV_TAKEOFF, rel, [0.0; 4], (0, 0), 10.0),
        item(
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            [0.0; 4],
            ll(Vector3::new(30.0, 0.0, 0.0)),
            10.0,
        ),
        item(3, MavCmd::MAV_CMD_NAV_LAND, rel, [0.0; 4], (0, 0), 0.0),
    ]
}

fn upload(s: &mut Sim, items: &[MavMessage]) -> Vec<(Dest, MavMessage)> {
    upload_part(s, items.len() as u16, items)
}

/// Announces `count` items and sends only `items`.
fn upload_part(s: &mut Sim, count: u16, items: &[MavMessage]) -> Vec<(Dest, MavMessage)> {
    let mut replies = s.send(
        0,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: 1,
            target_component: 1,
        }),
    );
    for it in items {
        replies.extend(s.send(0, it.clone()));
    }
    replies
}

#[test]
fn a_change_speed_item_with_nan_altitude_is_accepted_as_mavsdk_sends_it() {
    let mut s = Sim::new();
    s.run(1.0);
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    let items = [
        item(
            0,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_GLOBAL_INT,
            [0.0; 4],
            (0, 0),
            0.0,
        ),
        item(
            1,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            [0.0; 4],
            ll(Vector3::new(30.0, 0.0, 0.0)),
            10.0,
        ),
        item(
            2,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            MavFrame::MAV_FRAME_MISSION,
            [1.0, 5.0, -1.0, 0.0],
            (0, 0),
            f32::NAN,
        ),
    ];
    let replies = upload(&mut s, &items);
    let ack = replies.iter().find_map(|(_, m)| match m {
        MavMessage::MISSION_ACK(a) => Some(a.mavtype),
        _ => None,
    });
    assert_eq!(ack, Some(MavMissionResult::MAV_MISSION_ACCEPTED));
    assert_eq!(s.ap.mission().num_items(), 3);
}

#[test]
fn mission_upload_and_download_round_trip() {
    let mut s = Sim::new();
    s.run(1.0);
    let items = test_mission();
    let replies = upload(&mut s, &items);
    let requested: Vec<u16> = replies
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        })
        .collect();
    assert_eq!(requested, vec![0, 1, 2, 3]);
    let acks: Vec<_> = replies
        .iter()
        .filter_map(|(d, m)| match m {
            MavMessage::MISSION_ACK(a) => Some((*d, a.mavtype)),
            _ => None,
        })
        .collect();
    assert_eq!(
        acks,
        vec![(Dest::Chan(0), MavMissionResult::MAV_MISSION_ACCEPTED)]
    );
    assert!(
        texts(&replies)
            .iter()
            .any(|t| t.starts_with("Flight plan received"))
    );

    let r = s.send(
        1,
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
    );
    let count = match &r[..] {
        [(Dest::Chan(1), MavMessage::MISSION_COUNT(c))] => c.count,
        other => panic!("expected MISSION_COUNT, got {other:?}"),
    };
    assert_eq!(count, 4);
    for seq in 0..count {
        let r = s.send(
            1,
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
            }),
        );
        let got = match &r[..] {
            [(Dest::Chan(1), MavMessage::MISSION_ITEM_INT(i))] => i.clone(),
            other => panic!("expected MISSION_ITEM_INT, got {other:?}"),
        };
        assert_eq!(got.seq, seq);
        if seq == 0 {
            // Item 0 is home.
            assert_eq!(got.x, geo::deg_e7(HOME.lat_deg));
            assert_eq!(got.y, geo::deg_e7(HOME.lon_deg));
            assert!((got.z - 584.0).abs() < 1e-3);
        } else {
            let MavMessage::MISSION_ITEM_INT(sent) = &items[usize::from(seq)] else {
                unreachable!()
            };
            assert_eq!(
                (got.command, got.frame, got.x, got.y, got.z),
                (sent.command, sent.frame, sent.x, sent.y, sent.z)
            );
        }
    }
    // Clearing leaves home only.
    let r = s.send(
        0,
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA::default()),
    );
    assert!(
        matches!(&r[..], [(_, MavMessage::MISSION_ACK(a))] if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert_eq!(s.ap.mission().num_items(), 1);
}

#[test]
fn stalled_upload_is_retried_then_cancelled() {
    let mut s = Sim::new();
    s.run(1.0);
    let items = test_mission();
    upload_part(&mut s, 4, &items[..2]);
    let t0 = s.t;
    s.run(10.0);
    let rerequests = s
        .log
        .iter()
        .filter(|(t, _, m)| {
            *t >= t0 && matches!(m, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 2)
        })
        .count();
    // Re-requested about once a second until the 8 s timeout.
    assert!((6..=8).contains(&rerequests), "{rerequests} re-requests");
    let cancelled = s.log.iter().any(|(t, d, m)| {
        *t >= t0 + 7.9
            && *d == Dest::Chan(0)
            && matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)
    });
    assert!(cancelled);
    assert!(
        s.texts_since(t0)
            .contains(&"Mission upload timeout".to_string())
    );
    assert_eq!(
        s.ap.mission().num_items(),
        1,
        "the stalled plan was not kept"
    );
}

#[test]
fn auto_refused_without_mission_then_flies_one() {
    let mut s = Sim::airborne(10.0);
    let r = s.set_mode(3);
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_FAILED));
    assert!(
        texts(&r)[0].starts_with("Mode change to AUTO failed"),
        "{:?}",
        texts(&r)
    );
    assert_eq!(s.ap.mode(), FlightMode::Guided);

    // Back on the ground, upload, and fly the mission from GUIDED.
    let mut s = Sim::new();
    s.run(1.0);
    upload(&mut s, &test_mission());
    s.set_mode(4);
    s.arm();
    let t0 = s.t;
    assert_eq!(
        ack_result(&s.set_mode(3)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let mut max_north: f64 = 0.0;
    for _ in 0..(60.0 / DT) as usize {
        s.step();
        max_north = max_north.max(s.pos.x);
    }
    let reached: Vec<u16> = s
        .log
        .iter()
        .filter(|(t, _, _)| *t >= t0)
        .filter_map(|(_, _, m)| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
            _ => None,
        })
        .collect();
    assert_eq!(reached, vec![1, 2, 3]);
    assert!(
        s.texts_since(t0)
            .contains(&"Reached command #2".to_string())
    );
    assert!((max_north - 30.0).abs() < 0.5, "{max_north}");
    assert!(
        (s.pos.x - 30.0).abs() < 0.5 && s.pos.z.abs() < 0.01,
        "landed at {:?}",
        s.pos
    );
    assert!(!s.ap.is_armed(), "disarmed after the landing");
}

#[test]
fn rtl_returns_lands_and_disarms() {
    let mut s = Sim::airborne(10.0);
    s.setpoint_local(LOCAL, POS_ONLY, [40.0, -20.0, -10.0], [0.0; 3], 0.0);
    s.run(15.0);
    let r = s.command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]);
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    let mut max_alt: f64 = 0.0;
    for _ in 0..(60.0 / DT) as usize {
        s.step();
        max_alt = max_alt.max(-s.pos.z);
    }
    // Climbs to RTL_ALT (15 m), comes home, lands, disarms.
    assert!((max_alt - 15.0).abs() < 0.3, "{max_alt}");
    assert!(s.pos.norm() < 0.3, "{:?}", s.pos);
    assert!(!s.ap.is_armed());
    assert!(s.texts_since(0.0).contains(&"Disarming motors".to_string()));
}

#[test]
fn armed_on_the_ground_disarms_after_disarm_delay() {
    let mut s = Sim::new();
    s.run(1.0);
    s.set_mode(4);
    s.arm();
    s.run(9.5);
    assert!(s.ap.is_armed());
    s.run(1.0);
    assert!(!s.ap.is_armed(), "DISARM_DELAY is 10 s");
}

#[test]
fn parameter_protocol() {
    let mut s = Sim::new();
    s.run(0.1);
    let t0 = s.t;
    s.send(
        1,
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA::default()),
    );
    s.step();
    let first_step = s
        .log
        .iter()
        .filter(|(t, _, m)| *t >= t0 && matches!(m, MavMessage::PARAM_VALUE(_)))
        .count();
    s.run(1.0);
    let values: Vec<PARAM_VALUE_DATA> = s
        .log
        .iter()
        .filter(|(t, d, _)| *t >= t0 && *d == Dest::Chan(1))
        .filter_map(|(_, _, m)| match m {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect();
    let n = s.ap.params().len();
    assert!(first_step < n, "the list is paced, not one burst");
    assert_eq!(values.len(), n);
    let mut idx: Vec<u16> = values.iter().map(|v| v.param_index).collect();
    idx.sort();
    assert_eq!(idx, (0..n as u16).collect::<Vec<_>>());
    assert!(values.iter().all(|v| usize::from(v.param_count) == n));

    let read = |s: &mut Sim, name: &str, index: i16| -> PARAM_VALUE_DATA {
        let r = s.send(
            0,
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: index,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            }),
        );
        match &r[..] {
            [(Dest::Chan(0), MavMessage::PARAM_VALUE(p))] => p.clone(),
            other => panic!("expected one PARAM_VALUE, got {other:?}"),
        }
    };
    let by_name = read(&mut s, "RTL_ALT", -1);
    assert_eq!(by_name.param_value, 1500.0);
    assert_eq!(by_name.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    let by_index = read(&mut s, "", by_name.param_index as i16);
    assert_eq!(by_index.param_id.to_str().unwrap(), "RTL_ALT");

    let set = |s: &mut Sim, name: &str, v: f32| {
        s.send(
            0,
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: v,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        )
    };
    let r = set(&mut s, "WPNAV_SPEED", 750.0);
    assert!(
        matches!(&r[..], [(Dest::AllChans, MavMessage::PARAM_VALUE(p))] if p.param_value == 750.0)
    );
    assert_eq!(read(&mut s, "WPNAV_SPEED", -1).param_value, 750.0);
    assert_eq!(s.ap.take_param_changes(), vec![("WPNAV_SPEED", 750.0)]);

    let r = set(&mut s, "WPNAV_SPEED", 99_999.0);
    assert_eq!(
        texts(&r),
        vec!["WPNAV_SPEED 99999 out of range [20, 2000] cm/s".to_string()]
    );
    assert!(
        r.iter()
            .any(|(_, m)| matches!(m, MavMessage::PARAM_VALUE(p) if p.param_value == 750.0))
    );
    assert_eq!(read(&mut s, "WPNAV_SPEED", -1).param_value, 750.0);
}

fn count_on(s: &Sim, t0: f64, chan: Chan, id: u32) -> usize {
    use mavlink::Message;
    s.log
        .iter()
        .filter(|(t, d, m)| *t >= t0 && *d == Dest::Chan(chan) && m.message_id() == id)
        .count()
}

#[test]
fn message_interval_changes_one_channel_only() {
    use mavlink::MessageData;
    let id = GLOBAL_POSITION_INT_DATA::ID;
    let mut s = Sim::new();
    let r = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [id as f32, 50_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    // The command came in on channel 0: 20 Hz there, the 4 Hz default on channel 1.
    s.run(2.0);
    assert!(
        (39..=41).contains(&count_on(&s, 0.0, 0, id)),
        "{}",
        count_on(&s, 0.0, 0, id)
    );
    assert!(
        (8..=9).contains(&count_on(&s, 0.0, 1, id)),
        "{}",
        count_on(&s, 0.0, 1, id)
    );

    let r = s.command(
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
        [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert!(
        r.iter()
            .any(|(_, m)| matches!(m, MavMessage::MESSAGE_INTERVAL(i) if i.interval_us == 50_000))
    );

    // −1 turns it off; REQUEST_DATA_STREAM POSITION on channel 1 sets that channel only.
    s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [id as f32, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    s.send(
        1,
        MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
            req_message_rate: 10,
            target_system: 1,
            target_component: 1,
            req_stream_id: MavDataStream::MAV_DATA_STREAM_POSITION,
            start_stop: 1,
        }),
    );
    let t0 = s.t;
    s.run(2.0);
    assert_eq!(count_on(&s, t0, 0, id), 0);
    assert!((19..=21).contains(&count_on(&s, t0, 1, id)));
}

#[test]
fn request_message_autopilot_version() {
    use mavlink::MessageData;
    let mut s = Sim::new();
    let r = s.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [
            AUTOPILOT_VERSION_DATA::ID as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    );
    assert!(
        matches!(&r[0].1, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)
    );
    let MavMessage::AUTOPILOT_VERSION(v) = &r[1].1 else {
        panic!("expected AUTOPILOT_VERSION after the ACK, got {:?}", r[1]);
    };
    use MavProtocolCapability as C;
    for bit in [
        C::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
        C::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ] {
        assert!(v.capabilities.contains(bit), "{bit:?}");
    }
    assert_eq!(v.flight_sw_version >> 24, 4);
    let r = s.command(
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert!(matches!(&r[1].1, MavMessage::AUTOPILOT_VERSION(_)));
}

#[test]
fn every_command_gets_exactly_one_ack() {
    let cmds = [
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavCmd::MAV_CMD_DO_SET_MODE,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        MavCmd::MAV_CMD_NAV_LAND,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        MavCmd::MAV_CMD_DO_SET_HOME,
        MavCmd::MAV_CMD_MISSION_START,
        MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        // Not implemented here:
        MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION,
        MavCmd::MAV_CMD_DO_DIGICAM_CONTROL,
        MavCmd::MAV_CMD_NAV_LOITER_TIME,
        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
    ];
    let mut s = Sim::new();
    s.run(1.0);
    for (i, &command) in cmds.iter().enumerate() {
        let long = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let int = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        });
        for msg in [long, int] {
            let r = s.send(i % 2, msg);
            let acks: Vec<_> = r
                .iter()
                .filter_map(|(d, m)| match m {
                    MavMessage::COMMAND_ACK(a) => Some((*d, a.clone())),
                    _ => None,
                })
                .collect();
            assert_eq!(acks.len(), 1, "{command:?}: {r:?}");
            assert_eq!(acks[0].0, Dest::Chan(i % 2));
            assert_eq!(acks[0].1.command, command);
            if i >= 13 {
                assert_eq!(acks[0].1.result, MavResult::MAV_RESULT_UNSUPPORTED);
            }
        }
    }
}

#[test]
fn land_mode_descends_and_disarms() {
    let mut s = Sim::airborne(10.0);
    let r = s.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    s.run(2.0);
    // Above LAND_ALT_LOW (10 m) at WPNAV_SPEED_DN, below at LAND_SPEED (0.5 m/s).
    s.run(14.0);
    assert!(s.vel.z <= 0.6, "{}", s.vel.z);
    s.run(10.0);
    assert!(s.landed());
    assert!(!s.ap.is_armed());
    let t = s.texts_since(0.0);
    assert!(t.contains(&"Landed".to_string()) && t.contains(&"Disarming motors".to_string()));
}

#[test]
fn arming_refused_in_a_mode_that_cannot_arm() {
    let mut s = Sim::new();
    s.run(1.0);
    s.set_mode(6);
    let r = s.arm();
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_FAILED));
    assert_eq!(texts(&r), vec!["Arm: RTL mode not armable".to_string()]);
    // The force code skips the checks.
    let r = s.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 2989.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
}

#[test]
fn telemetry_reports_position_heading_and_truth() {
    let mut s = Sim::airborne(10.0);
    s.yaw_rad = -0.5;
    s.run(1.0);
    let gpi = s
        .log
        .iter()
        .rev()
        .find_map(|(_, _, m)| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some(g.clone()),
            _ => None,
        })
        .expect("GLOBAL_POSITION_INT streams by default");
    assert!((f64::from(gpi.relative_alt) - 10_000.0).abs() < 300.0);
    assert_eq!(
        gpi.hdg,
        ((-0.5f64).to_degrees() + 360.0).mul_add(100.0, 0.0).round() as u16
    );
    assert!(gpi.time_boot_ms > 10_000);
    let ess = s.log.iter().rev().find_map(|(_, _, m)| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.clone()),
        _ => None,
    });
    assert_eq!(
        ess.map(|e| e.landed_state),
        Some(MavLandedState::MAV_LANDED_STATE_IN_AIR)
    );
    assert!(
        s.log
            .iter()
            .any(|(_, _, m)| matches!(m, MavMessage::SIMSTATE(_)))
    );
    // The active target is reported on request.
    use mavlink::MessageData;
    let r = s.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [
            POSITION_TARGET_LOCAL_NED_DATA::ID as f32,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    );
    let Some(MavMessage::POSITION_TARGET_LOCAL_NED(pt)) = r.get(1).map(|x| &x.1) else {
        panic!("{r:?}");
    };
    assert!((pt.z + 10.0).abs() < 0.1);
}

#[test]
fn messages_between_updates_do_not_stall_the_control_step() {
    let mut s = Sim::new();
    s.run(1.0);
    s.set_mode(4);
    s.arm();
    s.command(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    // A GCS heartbeat before every step, stamped with the step's own time.
    for _ in 0..(10.0 / DT) as usize {
        s.send(1, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        s.step();
    }
    assert!((s.pos.z + 10.0).abs() < 0.3, "altitude {}", -s.pos.z);
}

#[test]
fn rtl_on_the_ground_stays_on_the_ground() {
    let mut s = Sim::new();
    s.run(1.0);
    s.set_mode(4);
    s.arm();
    assert_eq!(
        ack_result(&s.set_mode(6)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    s.run(5.0);
    assert!(s.landed() && s.pos.z == 0.0, "{:?}", s.pos);
    assert_eq!(s.target, ControlTarget::Idle { armed: true });
}

#[test]
fn losing_gps_in_flight_reports_critical() {
    let mut s = Sim::airborne(10.0);
    assert_eq!(s.last_heartbeat().system_status, MavState::MAV_STATE_ACTIVE);
    s.gps = false;
    s.run(2.5);
    assert_eq!(
        s.last_heartbeat().system_status,
        MavState::MAV_STATE_CRITICAL
    );
    let bad = s.log.iter().rev().find_map(|(_, _, m)| match m {
        MavMessage::SYS_STATUS(st) => Some(st.onboard_control_sensors_health),
        _ => None,
    });
    assert!(bad.is_some_and(|h| !h.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS)));
}

#[test]
fn legacy_mission_request_is_answered_with_a_warning() {
    let mut s = Sim::new();
    s.run(0.1);
    upload(&mut s, &test_mission());
    let req = |seq| {
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: 1,
            target_component: 1,
        })
    };
    let r = s.send(0, req(2));
    assert_eq!(
        texts(&r),
        vec!["got MISSION_REQUEST; use MISSION_REQUEST_INT!".to_string()]
    );
    let item = r.iter().find_map(|(_, m)| match m {
        MavMessage::MISSION_ITEM(i) => Some(i.clone()),
        _ => None,
    });
    let item = item.expect("MISSION_ITEM answers MISSION_REQUEST");
    assert_eq!(item.seq, 2);
    assert_eq!(item.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
    let north = geo::ned_from_geo(
        &HOME,
        &GeoPoint {
            lat_deg: f64::from(item.x),
            lon_deg: f64::from(item.y),
            alt_m: HOME.alt_m,
        },
    );
    // degrees in f32: about 1 m of resolution at this latitude.
    assert!(
        (north.x - 30.0).abs() < 1.5 && north.y.abs() < 1.5,
        "{north:?}"
    );
    // Warned once per channel.
    assert!(texts(&s.send(0, req(1))).is_empty());
}

#[test]
fn reposition_flies_there_in_guided() {
    let mut s = Sim::airborne(10.0);
    s.set_mode(5);
    s.run(1.0);
    let (lat, lon) = ll(Vector3::new(0.0, 20.0, 0.0));
    let reposition = |flags: f32| {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: -1.0,
            param2: flags,
            x: lat,
            y: lon,
            z: 12.0,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        })
    };
    // Without MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, LOITER is kept and the request denied.
    let r = s.send(0, reposition(0.0));
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_DENIED));
    let r = s.send(0, reposition(1.0));
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(s.ap.mode(), FlightMode::Guided);
    s.run(12.0);
    assert!(
        (s.pos - Vector3::new(0.0, 20.0, -12.0)).norm() < 0.5,
        "{:?}",
        s.pos
    );
}

#[test]
fn set_mode_message_is_acknowledged_as_command_11_on_the_wire() {
    let mut s = Sim::new();
    s.run(1.0);
    let mut out = Outbox::new();
    let msg = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 4,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    s.ap.handle_msg(0, &gcs(), &msg, s.t, &mut out);
    let sent = out.drain_for_wire();
    let acks: Vec<_> = sent
        .iter()
        .filter_map(|(d, m, ext)| match (m, ext) {
            (MavMessage::COMMAND_ACK(a), Some(WireExt::CommandAck { command_id, .. })) => {
                Some((*d, a.result, *command_id))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        acks,
        vec![(Dest::Chan(0), MavResult::MAV_RESULT_ACCEPTED, 11)],
        "one ACK, to the requester, command 11 as ArduCopter sends it"
    );

    // MAV_CMD_DO_SET_MODE is acknowledged under its own id.
    let mut out = Outbox::new();
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 5.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    s.ap.handle_msg(0, &gcs(), &cmd, s.t, &mut out);
    let ids: Vec<_> = out
        .drain_for_wire()
        .into_iter()
        .filter_map(|(_, _, ext)| match ext {
            Some(WireExt::CommandAck { command_id, .. }) => Some(command_id),
            _ => None,
        })
        .collect();
    assert_eq!(
        ids,
        vec![MavCmd::MAV_CMD_DO_SET_MODE as u16],
        "one ACK under the command's own id"
    );
}

fn global_positions(s: &Sim) -> Vec<(f64, GLOBAL_POSITION_INT_DATA)> {
    s.log
        .iter()
        .filter_map(|(t, _, m)| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some((*t, g.clone())),
            _ => None,
        })
        .collect()
}

fn request(s: &mut Sim, id: u32) -> (Option<MavResult>, Vec<MavMessage>) {
    let r = s.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let rest = r
        .iter()
        .filter(|(_, m)| !matches!(m, MavMessage::COMMAND_ACK(_)))
        .map(|(_, m)| m.clone())
        .collect();
    (ack_result(&r), rest)
}

/// ArduCopter's boot: GLOBAL_POSITION_INT all zeros, no LOCAL_POSITION_NED nor
/// home, arming in GUIDED refused with "PreArm: Need Position Estimate", until
/// the EKF sets its origin (7.5 s); then the origin and home are announced and
/// the position is valid.
#[test]
fn global_position_is_zero_until_the_ekf_origin_then_valid() {
    use mavlink::MessageData;
    let mut s = Sim::with_origin_delay(EKF_ORIGIN_DELAY_S);
    s.set_mode(4);
    s.run(5.0);
    // The periodic pre-arm report (4 s after boot) names the missing estimate.
    assert!(
        s.texts_since(0.0)
            .contains(&"PreArm: Need Position Estimate".to_string()),
        "{:?}",
        s.texts_since(0.0)
    );
    let r = s.arm();
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_FAILED));
    assert_eq!(
        texts(&r),
        vec!["PreArm: Need Position Estimate".to_string()]
    );
    assert_eq!(
        request(&mut s, HOME_POSITION_DATA::ID),
        (Some(MavResult::MAV_RESULT_ACCEPTED), vec![])
    );
    assert_eq!(
        request(&mut s, GPS_GLOBAL_ORIGIN_DATA::ID),
        (Some(MavResult::MAV_RESULT_ACCEPTED), vec![])
    );
    let r = s.command(
        MavCmd::MAV_CMD_DO_SET_HOME,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ack_result(&r), Some(MavResult::MAV_RESULT_FAILED));
    let ekf_flags = |s: &Sim| {
        s.log.iter().rev().find_map(|(_, _, m)| match m {
            MavMessage::EKF_STATUS_REPORT(e) => Some(e.flags.bits()),
            _ => None,
        })
    };
    assert_eq!(
        ekf_flags(&s),
        Some(1 | 4 | 32 | 128),
        "constant-position mode"
    );
    s.run(5.0);

    let gpi = global_positions(&s);
    let before: Vec<_> = gpi
        .iter()
        .filter(|(t, _)| *t < EKF_ORIGIN_DELAY_S)
        .collect();
    let after: Vec<_> = gpi
        .iter()
        .filter(|(t, _)| *t >= EKF_ORIGIN_DELAY_S)
        .collect();
    assert!(
        before.len() >= 50 && after.len() >= 10,
        "{} / {}",
        before.len(),
        after.len()
    );
    for (t, g) in &before {
        assert_eq!(
            (g.lat, g.lon, g.alt, g.relative_alt),
            (0, 0, 0, 0),
            "at {t} s"
        );
    }
    for (t, g) in &after {
        let lat = f64::from(g.lat) * 1e-7;
        let lon = f64::from(g.lon) * 1e-7;
        assert!(
            (lat - HOME.lat_deg).abs() < 1e-6 && (lon - HOME.lon_deg).abs() < 1e-6,
            "at {t} s: {lat}, {lon}"
        );
        assert_eq!(g.alt, 584_000, "at {t} s");
    }
    // LOCAL_POSITION_NED only from the origin on.
    let first_local = s
        .log
        .iter()
        .find(|(_, _, m)| matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
        .map(|(t, _, _)| *t);
    assert!(
        first_local.is_some_and(|t| t >= EKF_ORIGIN_DELAY_S),
        "{first_local:?}"
    );
    // The origin is announced once, with GPS_GLOBAL_ORIGIN and HOME_POSITION.
    let origin_texts: Vec<f64> = s
        .log
        .iter()
        .filter(|(_, _, m)| {
            matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("") == "EKF3 IMU0 origin set")
        })
        .map(|(t, _, _)| *t)
        .collect();
    assert_eq!(origin_texts.len(), 1);
    assert!((origin_texts[0] - EKF_ORIGIN_DELAY_S).abs() <= DT + 1e-9);
    assert!(s.log.iter().any(|(t, d, m)| *t >= EKF_ORIGIN_DELAY_S
        && *d == Dest::AllChans
        && matches!(m, MavMessage::GPS_GLOBAL_ORIGIN(o) if o.altitude == 584_000)));
    assert!(s.log.iter().any(|(t, _, m)| *t >= EKF_ORIGIN_DELAY_S
        && matches!(m, MavMessage::HOME_POSITION(h) if h.altitude == 584_000)));
    assert_eq!(ekf_flags(&s), Some(831));
    let (r, m) = request(&mut s, GPS_GLOBAL_ORIGIN_DATA::ID);
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(
        matches!(m.as_slice(), [MavMessage::GPS_GLOBAL_ORIGIN(_)]),
        "{m:?}"
    );
    assert_eq!(ack_result(&s.arm()), Some(MavResult::MAV_RESULT_ACCEPTED));
}

/// The local frame is the EKF origin's: a vehicle that moved before its origin
/// was set reports LOCAL_POSITION_NED ≈ 0 there and flies LOCAL_NED targets
/// from it.
#[test]
fn local_frame_is_relative_to_the_ekf_origin() {
    let mut s = Sim::with_origin_delay(2.0);
    // Pushed 3 m east on the ground before the origin (as a vehicle carried out).
    s.pos = Vector3::new(0.0, 3.0, 0.0);
    s.run(3.0);
    let last_local = |s: &Sim| {
        s.log.iter().rev().find_map(|(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(l) => Some(l.clone()),
            _ => None,
        })
    };
    let l = last_local(&s).expect("LOCAL_POSITION_NED after the origin");
    assert!(l.x.abs() < 1e-3 && l.y.abs() < 1e-3, "{l:?}");
    s.set_mode(4);
    assert_eq!(ack_result(&s.arm()), Some(MavResult::MAV_RESULT_ACCEPTED));
    s.command(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    s.run(10.0);
    s.setpoint_local(LOCAL, POS_ONLY, [10.0, 0.0, -10.0], [0.0; 3], 0.0);
    s.run(15.0);
    assert!(
        (s.pos - Vector3::new(10.0, 3.0, -10.0)).norm() < 0.2,
        "{:?}",
        s.pos
    );
    let l = last_local(&s).unwrap();
    assert!((l.x - 10.0).abs() < 0.2 && l.y.abs() < 0.2, "{l:?}");
}

fn global_target(mask: u16, pos_ned: Vector3<f64>, v: [f32; 3], a: [f32; 3]) -> MavMessage {
    let g = geo::geo_from_ned(&HOME, &pos_ned);
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms: 0,
        lat_int: geo::deg_e7(g.lat_deg),
        lon_int: geo::deg_e7(g.lon_deg),
        alt: (-pos_ned.z) as f32,
        vx: v[0],
        vy: v[1],
        vz: v[2],
        afx: a[0],
        afy: a[1],
        afz: a[2],
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    })
}

fn local_target(mask: u16, p: [f32; 3], v: [f32; 3], a: [f32; 3]) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: p[0],
        y: p[1],
        z: p[2],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        afx: a[0],
        afy: a[1],
        afz: a[2],
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_retain(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: LOCAL,
    })
}

fn local_report(s: &mut Sim) -> POSITION_TARGET_LOCAL_NED_DATA {
    use mavlink::MessageData;
    match request(s, POSITION_TARGET_LOCAL_NED_DATA::ID) {
        (Some(MavResult::MAV_RESULT_ACCEPTED), m) => match m.as_slice() {
            [MavMessage::POSITION_TARGET_LOCAL_NED(p)] => p.clone(),
            other => panic!("{other:?}"),
        },
        other => panic!("{other:?}"),
    }
}

/// Position + velocity + acceleration, yaw used, yaw rate ignored: what the
/// companion sends.
const POS_VEL_ACC: u16 = 0b0000_1000_0000_0000;

/// SET_POSITION_TARGET_GLOBAL_INT: ArduCopter's `set_destination_posvel` takes
/// no acceleration, whatever the mask; SET_POSITION_TARGET_LOCAL_NED's
/// `set_destination_posvelaccel` does. Shown by POSITION_TARGET_LOCAL_NED and by
/// the flown response (the target's velocity grows only with the LOCAL_NED one).
#[test]
fn acceleration_ignored_in_global_int_and_taken_in_local_ned() {
    use mavlink::MessageData;
    let mut s = Sim::airborne(10.0);
    let here = s.pos;
    s.send(
        0,
        global_target(POS_VEL_ACC, here, [2.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    );
    s.run(1.0);
    let r = local_report(&mut s);
    assert_eq!((r.afx, r.afy, r.afz), (0.0, 0.0, 0.0), "{r:?}");
    assert!((r.vx - 2.0).abs() < 1e-6, "{r:?}");
    assert!(
        !r.type_mask
            .intersects(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE),
        "pos+vel+accel sub-mode: acceleration reported (as zero)"
    );
    let ControlTarget::Position { vel_ff_ned_mps, .. } = s.target else {
        panic!("{:?}", s.target);
    };
    assert!((vel_ff_ned_mps.x - 2.0).abs() < 1e-9, "{vel_ff_ned_mps:?}");
    // No waypoint in a pos+vel sub-mode: POSITION_TARGET_GLOBAL_INT stays silent.
    assert_eq!(
        request(&mut s, POSITION_TARGET_GLOBAL_INT_DATA::ID),
        (Some(MavResult::MAV_RESULT_ACCEPTED), vec![])
    );

    // The same target as LOCAL_NED: the acceleration is taken.
    let l = s.pos;
    s.send(
        0,
        local_target(
            POS_VEL_ACC,
            [l.x as f32, l.y as f32, l.z as f32],
            [2.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ),
    );
    let r = local_report(&mut s);
    assert_eq!((r.afx, r.afy, r.afz), (1.0, 0.0, 0.0), "{r:?}");
    s.run(1.0);
    let ControlTarget::Position {
        vel_ff_ned_mps,
        accel_ff_ned_mss,
        ..
    } = s.target
    else {
        panic!("{:?}", s.target);
    };
    assert!((accel_ff_ned_mss.x - 1.0).abs() < 1e-9);
    assert!((vel_ff_ned_mps.x - 3.0).abs() < 0.05, "{vel_ff_ned_mps:?}");
    assert!((s.vel.x - 3.0).abs() < 0.2, "flown: {:?}", s.vel);

    // A velocity + acceleration GLOBAL_INT target takes the acceleration.
    s.send(
        0,
        global_target(
            0b0000_1000_0000_0111,
            here,
            [1.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
        ),
    );
    let r = local_report(&mut s);
    assert_eq!(r.afx, 0.5, "{r:?}");
}

/// ArduCopter reads a group as ignored when any of its bits is set, and stops
/// on FORCE_SET with acceleration.
#[test]
fn partly_ignored_group_is_ignored_and_force_set_stops() {
    let mut s = Sim::airborne(10.0);
    // Only X_IGNORE of the position group: position ignored, velocity flown.
    s.send(
        0,
        local_target(
            0b0000_1001_1100_0001,
            [50.0, 0.0, -10.0],
            [2.0, 0.0, 0.0],
            [0.0; 3],
        ),
    );
    s.run(1.0);
    assert!((s.vel.x - 2.0).abs() < 1e-6, "{:?}", s.vel);
    assert_eq!(s.ap.guided_rejected(), 0);
    // FORCE_SET with the acceleration used: stop.
    s.send(
        0,
        local_target(0b0000_1010_0000_0000, [0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]),
    );
    assert_eq!(s.ap.guided_rejected(), 1);
    s.run(5.0);
    assert!(s.vel.norm() < 0.05, "{:?}", s.vel);
}

fn target_yaw(s: &Sim) -> YawTarget {
    match s.target {
        ControlTarget::Position { yaw, .. } | ControlTarget::Velocity { yaw, .. } => yaw,
        other => panic!("{other:?}"),
    }
}

/// Out 30 m north and back in AUTO: with ArduCopter's default WP_YAW_BEHAVIOR
/// (2) the target heading faces each leg (0°, then 180°); with 0 it holds.
#[test]
fn auto_yaws_to_the_next_waypoint_and_turns_at_the_end_of_a_leg() {
    use mavlink::MessageData;
    let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    let mission = vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_GLOBAL_INT,
            [0.0; 4],
            (0, 0),
            0.0,
        ),
        item(1, MavCmd::MAV_CMD_NAV_TAKEOFF, rel, [0.0; 4], (0, 0), 10.0),
        item(
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            [0.0; 4],
            ll(Vector3::new(30.0, 0.0, 0.0)),
            10.0,
        ),
        item(
            3,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            rel,
            [0.0; 4],
            ll(Vector3::zeros()),
            10.0,
        ),
    ];
    for behavior in [2.0, 0.0] {
        let mut s = Sim::new();
        s.send(
            0,
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: behavior as f32,
                target_system: 1,
                target_component: 1,
                param_id: "WP_YAW_BEHAVIOR".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_INT8,
            }),
        );
        s.run(1.0);
        upload(&mut s, &mission);
        s.set_mode(4);
        s.arm();
        s.set_mode(3);
        let (mut out_leg, mut back_leg) = (Vec::new(), Vec::new());
        let mut pos_target = None;
        for _ in 0..(45.0 / DT) as usize {
            s.step();
            let leg = s.ap.mission().current();
            if s.pos.z < -9.0 {
                match leg {
                    2 if s.pos.x > 5.0 && s.pos.x < 25.0 => out_leg.push(target_yaw(&s)),
                    3 if s.pos.x > 5.0 && s.pos.x < 25.0 => back_leg.push(target_yaw(&s)),
                    _ => {}
                }
            }
            if leg == 2 && pos_target.is_none() {
                pos_target = request(&mut s, POSITION_TARGET_GLOBAL_INT_DATA::ID)
                    .1
                    .into_iter()
                    .next();
            }
        }
        assert!(
            out_leg.len() > 50 && back_leg.len() > 50,
            "{} {}",
            out_leg.len(),
            back_leg.len()
        );
        if behavior == 2.0 {
            for y in &out_leg {
                assert!(
                    matches!(y, YawTarget::Angle { yaw_rad } if yaw_rad.abs() < 1e-6),
                    "{y:?}"
                );
            }
            for y in &back_leg {
                assert!(
                    matches!(y, YawTarget::Angle { yaw_rad } if (yaw_rad.abs() - std::f64::consts::PI).abs() < 1e-6),
                    "{y:?}"
                );
            }
        } else {
            assert!(
                out_leg
                    .iter()
                    .chain(&back_leg)
                    .all(|y| *y == YawTarget::Hold)
            );
        }
        // The waypoint leg's destination, as ArduCopter reports it.
        let Some(MavMessage::POSITION_TARGET_GLOBAL_INT(p)) = pos_target else {
            panic!("{pos_target:?}");
        };
        assert_eq!((p.lat_int, p.lon_int), ll(Vector3::new(30.0, 0.0, 0.0)));
        assert!((p.alt - 594.0).abs() < 0.01, "AMSL {}", p.alt);
        assert_eq!(p.coordinate_frame, MavFrame::MAV_FRAME_GLOBAL);
        assert_eq!(p.type_mask.bits(), 0xFDF8);
    }
}

/// A GUIDED position target without yaw turns the vehicle to face where it is
/// going (ArduCopter's auto-yaw default); one with yaw holds that yaw.
#[test]
fn guided_target_without_yaw_faces_its_direction_of_travel() {
    let mut s = Sim::airborne(10.0);
    // East, yaw ignored.
    s.setpoint_local(
        LOCAL,
        0b0000_1101_1111_1000,
        [0.0, 20.0, -10.0],
        [0.0; 3],
        0.0,
    );
    s.run(3.0);
    assert!(
        matches!(target_yaw(&s), YawTarget::Angle { yaw_rad } if (yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-6),
        "{:?}",
        target_yaw(&s)
    );
    // North with yaw 0.3 rad: the given yaw.
    s.setpoint_local(LOCAL, POS_ONLY, [20.0, 20.0, -10.0], [0.0; 3], 0.3);
    s.run(3.0);
    assert!(
        matches!(target_yaw(&s), YawTarget::Angle { yaw_rad } if (yaw_rad - 0.3).abs() < 1e-6),
        "{:?}",
        target_yaw(&s)
    );
}

/// A MAVProxy-like requester: system 255, component 190 is `gcs()`; this one
/// differs so that a reply addressed to a constant cannot pass.
fn requester() -> MavHeader {
    MavHeader {
        system_id: 245,
        component_id: 158,
        sequence: 0,
    }
}

const MISSION: RxExt = RxExt { mission_type: 0 };
const FENCE: RxExt = RxExt { mission_type: 1 };
const RALLY: RxExt = RxExt { mission_type: 2 };

/// Every reply of an upload, a download, a clear and a command is addressed to
/// the requester's system and component, as ArduPilot sends them
/// (`msg.sysid`, `msg.compid`), including the upload's retries.
#[test]
fn every_reply_is_addressed_to_the_requester() {
    let mut s = Sim::new();
    s.run(1.0);
    let who = requester();
    let (sys, comp) = (who.system_id as u8, who.component_id);
    let mut replies = s.send_wire(
        0,
        who,
        MISSION,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 4,
            target_system: 1,
            target_component: 1,
        }),
    );
    // A retry after a silent second is addressed too.
    s.run(1.5);
    let retry: Vec<_> = s
        .log
        .iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::MISSION_REQUEST_INT(r) => {
                Some((r.seq, r.target_system, r.target_component))
            }
            _ => None,
        })
        .collect();
    assert_eq!(retry, vec![(0, sys, comp)], "the retried request");
    for it in test_mission() {
        replies.extend(s.send_wire(0, who, MISSION, it));
    }
    replies.extend(s.send_wire(
        0,
        who,
        MISSION,
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
    ));
    for seq in 0..4 {
        replies.extend(s.send_wire(
            0,
            who,
            MISSION,
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
            }),
        ));
    }
    replies.extend(s.send_wire(
        0,
        who,
        MISSION,
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq: 1,
            target_system: 1,
            target_component: 1,
        }),
    ));
    replies.extend(s.send_wire(
        0,
        who,
        MISSION,
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::DEFAULT
        }),
    ));
    let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
    for (_, m, ext) in &replies {
        let (name, target) = match (m, ext) {
            (MavMessage::MISSION_REQUEST_INT(r), _) => {
                ("MISSION_REQUEST_INT", (r.target_system, r.target_component))
            }
            (MavMessage::MISSION_ACK(r), _) => {
                ("MISSION_ACK", (r.target_system, r.target_component))
            }
            (MavMessage::MISSION_COUNT(r), _) => {
                ("MISSION_COUNT", (r.target_system, r.target_component))
            }
            (MavMessage::MISSION_ITEM_INT(r), _) => {
                ("MISSION_ITEM_INT", (r.target_system, r.target_component))
            }
            (MavMessage::MISSION_ITEM(r), _) => {
                ("MISSION_ITEM", (r.target_system, r.target_component))
            }
            (
                MavMessage::COMMAND_ACK(_),
                Some(WireExt::CommandAck {
                    target_system,
                    target_component,
                    ..
                }),
            ) => ("COMMAND_ACK", (*target_system, *target_component)),
            (MavMessage::COMMAND_ACK(a), None) => panic!("COMMAND_ACK without its target: {a:?}"),
            _ => continue,
        };
        assert_eq!(target, (sys, comp), "{name} addressed to the requester");
        *kinds.entry(name).or_default() += 1;
    }
    assert_eq!(kinds.get("MISSION_REQUEST_INT"), Some(&4));
    assert_eq!(kinds.get("MISSION_ACK"), Some(&1));
    assert_eq!(kinds.get("MISSION_COUNT"), Some(&1));
    assert_eq!(kinds.get("MISSION_ITEM_INT"), Some(&4));
    assert_eq!(kinds.get("MISSION_ITEM"), Some(&1));
    assert_eq!(kinds.get("COMMAND_ACK"), Some(&1));
}

/// Items from someone other than the uploader are not taken into its upload.
#[test]
fn another_senders_items_do_not_join_an_upload() {
    let mut s = Sim::new();
    s.run(1.0);
    let items = test_mission();
    s.send_wire(
        0,
        requester(),
        MISSION,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 4,
            target_system: 1,
            target_component: 1,
        }),
    );
    let r = s.send_wire(0, gcs(), MISSION, items[0].clone());
    assert!(r.is_empty(), "{r:?}");
    for it in items {
        s.send_wire(0, requester(), MISSION, it);
    }
    assert_eq!(s.ap.mission().num_items(), 4);
}

fn unsupported_ack(r: &[(Dest, MavMessage, Option<WireExt>)], mission_type: u8) -> bool {
    matches!(r, [(Dest::Chan(0), MavMessage::MISSION_ACK(a), Some(WireExt::MissionType(t)))]
        if a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED && *t == mission_type
            && a.target_system == 245 && a.target_component == 158)
}

/// Fence and rally (mission_type 1, 2) are refused with MAV_MISSION_UNSUPPORTED
/// for that type, and never touch the flight plan: `fence clear` leaves the
/// mission, a fence upload does not replace it, a fence download does not
/// return it.
#[test]
fn fence_and_rally_are_refused_without_touching_the_mission() {
    let mut s = Sim::new();
    s.run(1.0);
    upload(&mut s, &test_mission());
    assert_eq!(s.ap.mission().num_items(), 4);
    let who = requester();
    for ext in [FENCE, RALLY] {
        let t = ext.mission_type;
        let r = s.send_wire(
            0,
            who,
            ext,
            MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA::default()),
        );
        assert!(unsupported_ack(&r, t), "clear type {t}: {r:?}");
        let r = s.send_wire(
            0,
            who,
            ext,
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 5,
                target_system: 1,
                target_component: 1,
            }),
        );
        assert!(unsupported_ack(&r, t), "upload type {t}: {r:?}");
        assert!(!s.ap.mission().upload_in_progress());
        let r = s.send_wire(
            0,
            who,
            ext,
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                seq: 0,
                command: MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                frame: MavFrame::MAV_FRAME_GLOBAL,
                param1: 4.0,
                target_system: 1,
                target_component: 1,
                ..MISSION_ITEM_INT_DATA::DEFAULT
            }),
        );
        assert!(unsupported_ack(&r, t), "item type {t}: {r:?}");
        let r = s.send_wire(
            0,
            who,
            ext,
            MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
        );
        assert!(unsupported_ack(&r, t), "download type {t}: {r:?}");
        let r = s.send_wire(
            0,
            who,
            ext,
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: 1,
                target_system: 1,
                target_component: 1,
            }),
        );
        assert!(unsupported_ack(&r, t), "item request type {t}: {r:?}");
    }
    assert_eq!(s.ap.mission().num_items(), 4, "the flight plan is intact");
    assert_eq!(s.ap.mission().refused_other_types(), 10);
    // The flight plan still answers under its own type.
    let r = s.send_wire(
        0,
        who,
        MISSION,
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
    );
    assert!(
        matches!(&r[..], [(_, MavMessage::MISSION_COUNT(c), None)] if c.count == 4),
        "{r:?}"
    );
}

fn sys_status(s: &Sim) -> SYS_STATUS_DATA {
    s.log
        .iter()
        .rev()
        .find_map(|(_, _, m)| match m {
            MavMessage::SYS_STATUS(st) => Some(st.clone()),
            _ => None,
        })
        .expect("SYS_STATUS streamed")
}

/// Without a fence, SYS_STATUS says so as ArduCopter does: geofence not
/// present, not enabled, healthy (a cleared health bit reads as a breach).
/// The position and altitude controllers are present always, enabled and
/// healthy only while they run (`GCS_Copter::update_vehicle_sensor_status_flags`).
#[test]
fn sys_status_reports_no_fence_and_the_controllers_in_use() {
    let mut s = Sim::new();
    s.run(2.0);
    let st = sys_status(&s);
    let fence = MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
    assert!(!st.onboard_control_sensors_present.contains(fence));
    assert!(!st.onboard_control_sensors_enabled.contains(fence));
    assert!(st.onboard_control_sensors_health.contains(fence));
    let pos = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL;
    let rate = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL;
    assert!(st.onboard_control_sensors_present.contains(pos));
    assert!(
        !st.onboard_control_sensors_enabled.intersects(pos),
        "disarmed"
    );
    assert!(!st.onboard_control_sensors_health.intersects(pos));
    assert!(st.onboard_control_sensors_enabled.contains(rate));

    assert_eq!(
        ack_result(&s.set_mode(4)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(ack_result(&s.arm()), Some(MavResult::MAV_RESULT_ACCEPTED));
    s.command(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0],
    );
    s.run(2.0);
    let st = sys_status(&s);
    assert!(
        st.onboard_control_sensors_enabled.contains(pos),
        "GUIDED takeoff"
    );
    assert!(st.onboard_control_sensors_health.contains(pos | fence));
}

/// A STATUSTEXT longer than 50 bytes goes out in 50-byte chunks under one
/// non-zero id, chunk_seq counting from 0, as ArduPilot's `send_textv`; a text
/// of exactly 100 bytes ends with an empty chunk; a short one has no id.
#[test]
fn long_statustext_is_sent_in_chunks() {
    let text: String = (0..120)
        .map(|i| char::from(b'a' + (i % 26) as u8))
        .collect();
    let mut out = Outbox::new();
    statustext(&mut out, MavSeverity::MAV_SEVERITY_INFO, &text);
    statustext(&mut out, MavSeverity::MAV_SEVERITY_INFO, &text[..100]);
    statustext(&mut out, MavSeverity::MAV_SEVERITY_INFO, "short");
    let sent: Vec<(String, Option<WireExt>)> = out
        .drain_for_wire()
        .into_iter()
        .map(|(d, m, ext)| {
            assert_eq!(d, Dest::AllChans);
            let MavMessage::STATUSTEXT(t) = m else {
                panic!("{m:?}")
            };
            (t.text.to_str().unwrap_or_default().to_string(), ext)
        })
        .collect();
    let chunk = |i: usize, e: &Option<WireExt>| match e {
        Some(WireExt::StatusText { id, chunk_seq }) if usize::from(*chunk_seq) == i => *id,
        other => panic!("chunk {i}: {other:?}"),
    };
    assert_eq!(sent.len(), 3 + 3 + 1);
    let id1 = chunk(0, &sent[0].1);
    assert_ne!(id1, 0);
    assert_eq!(chunk(1, &sent[1].1), id1);
    assert_eq!(chunk(2, &sent[2].1), id1);
    let joined: String = sent[..3].iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(joined, text);
    let id2 = chunk(0, &sent[3].1);
    assert_ne!(id2, id1, "each long text has its own id");
    assert_eq!((sent[4].0.len(), chunk(1, &sent[4].1)), (50, id2));
    assert_eq!((sent[5].0.as_str(), chunk(2, &sent[5].1)), ("", id2));
    assert_eq!(sent[6], ("short".to_string(), None));
}
