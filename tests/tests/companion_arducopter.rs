//! `companion run` against a fake ArduCopter (4.7-like message sequences) and a fake
//! radio, over real sockets: zeros until the EKF has an origin, then valid
//! positions with GPS_GLOBAL_ORIGIN and SYSTEM_TIME; POSITION_TARGET_LOCAL_NED
//! reports that drop the acceleration. What the companion sends is checked as the
//! autopilot and the radio see it.

mod companion_common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use companion::atcc::{Atcc, AtccFlags};
use companion::guidance::frames::quaternion_of_euler;
use companion::link::{encode_v2, Parser};
use companion_common::dir;
use mavlink::dialects::ardupilotmega::{
    GpsFixType, MavAutopilot, MavFrame, MavLandedState, MavMessage, MavModeFlag, MavResult,
    MavState, MavType, MavVtolState, PositionTargetTypemask, ATTITUDE_DATA, COMMAND_ACK_DATA,
    EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA,
    HEARTBEAT_DATA, POSITION_TARGET_LOCAL_NED_DATA, SYSTEM_TIME_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use rf_model::geo::{GeoPoint, LocalFrame};
use rf_model::IfcId;
use swarm_e2e::workspace_bin;

const ORIGIN: GeoPoint = GeoPoint {
    lat_deg: -35.363_262,
    lon_deg: 149.165_237,
    alt_m: 584.09,
};
const UNIX0_S: f64 = 1_765_000_000.0;
/// The EKF has no origin (GLOBAL_POSITION_INT zeros) for this long, s.
const ZEROS_S: f64 = 3.0;
const RUN_S: f64 = 9.0;
const LEADER_SPEED: f64 = 5.0;

/// The leader's true north position at wall time `t` since the start, m.
fn leader_north(t: f64) -> f64 {
    20.0 + LEADER_SPEED * t
}

fn frame(msg: &MavMessage, sysid: u8, compid: u8, seq: &mut u8) -> Vec<u8> {
    let h = MavHeader {
        system_id: u32::from(sysid),
        component_id: compid,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    encode_v2(h, msg, None)
}

type Log = Arc<Mutex<Vec<(f64, MavMessage)>>>;

/// Reads frames from `s` into `log` (time since `t0`) until EOF.
fn reader(mut s: TcpStream, t0: Instant, log: Log) {
    std::thread::spawn(move || {
        let mut parser = Parser::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                break;
            }
            parser.push(&buf[..n]);
            while let Some(r) = parser.next_frame() {
                if let Ok(m) = r.and_then(|f| f.decode()) {
                    let t = t0.elapsed().as_secs_f64();
                    log.lock().unwrap_or_else(|p| p.into_inner()).push((t, m));
                }
            }
        }
    });
}

fn accept(l: &TcpListener, what: &str) -> TcpStream {
    l.set_nonblocking(false).expect("blocking");
    let (tx, rx) = std::sync::mpsc::channel();
    let l2 = l.try_clone().expect("clone listener");
    std::thread::spawn(move || {
        let _ = tx.send(l2.accept().map(|(s, _)| s));
    });
    rx.recv_timeout(Duration::from_secs(20))
        .unwrap_or_else(|_| panic!("the companion did not connect to the {what}"))
        .expect("accept")
}

#[test]
fn on_an_arducopter_like_autopilot_the_companion_waits_for_the_origin_and_flies_local_ned() {
    let d = dir("companion-arducopter");
    let ap_l = TcpListener::bind("127.0.0.1:0").expect("bind autopilot");
    let radio_l = TcpListener::bind("127.0.0.1:0").expect("bind radio");
    let ap_port = ap_l.local_addr().expect("addr").port();
    let radio_port = radio_l.local_addr().expect("addr").port();
    let log_path = d.join("companion.log");
    let child = std::process::Command::new(workspace_bin("companion", "companion"))
        .arg("run")
        .args(["--sysid", "1", "--ifc", "2.1", "--offset", "-2,2,0"])
        .args(["--autopilot", &format!("tcp:127.0.0.1:{ap_port}")])
        .args(["--radio", &format!("tcp:127.0.0.1:{radio_port}")])
        .args(["--rf", "none", "--guidance", "gps-only"])
        .arg("--params-file")
        .arg(d.join("companion.params.toml"))
        .current_dir(&d)
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log_path).expect("log"))
        .spawn()
        .expect("start companion");
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _guard = Kill(child);

    let mut ap = accept(&ap_l, "autopilot");
    let mut radio = accept(&radio_l, "radio");
    let t0 = Instant::now();
    let to_ap: Log = Arc::default();
    let on_radio: Log = Arc::default();
    reader(ap.try_clone().expect("clone"), t0, to_ap.clone());
    reader(radio.try_clone().expect("clone"), t0, on_radio.clone());

    let local = LocalFrame::new(ORIGIN);
    let own_ned = |t: f64| Vector3::new(leader_north(t) - 2.0, 2.0, -10.0);
    let (mut seq, mut rseq) = (0u8, 0u8);
    let acked = Arc::new(AtomicBool::new(false));
    let mut k = 0u64;
    while t0.elapsed().as_secs_f64() < RUN_S {
        let t = t0.elapsed().as_secs_f64();
        let valid = t >= ZEROS_S;
        let boot_ms = (t * 1e3) as u32 + 10_000;
        let mut out = Vec::new();
        if k % 10 == 0 {
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 4, // GUIDED
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
            out.push(MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                fix_type: if t < ZEROS_S / 2.0 {
                    GpsFixType::GPS_FIX_TYPE_NO_FIX
                } else {
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                },
                ..Default::default()
            }));
            out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
            }));
            if valid {
                // ArduPilot: GPS_GLOBAL_ORIGIN only once the EKF has one; SYSTEM_TIME
                // with UNIX time from GPS.
                out.push(MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: (ORIGIN.lat_deg * 1e7).round() as i32,
                    longitude: (ORIGIN.lon_deg * 1e7).round() as i32,
                    altitude: (ORIGIN.alt_m * 1e3).round() as i32,
                }));
                out.push(MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: ((UNIX0_S + t) * 1e6) as u64,
                    time_boot_ms: boot_ms,
                }));
            }
        }
        let p = local.geo_of(&own_ned(t));
        out.push(MavMessage::GLOBAL_POSITION_INT(if valid {
            GLOBAL_POSITION_INT_DATA {
                time_boot_ms: boot_ms,
                lat: (p.lat_deg * 1e7).round() as i32,
                lon: (p.lon_deg * 1e7).round() as i32,
                alt: (p.alt_m * 1e3).round() as i32,
                relative_alt: 10_000,
                vx: (LEADER_SPEED * 100.0) as i16,
                ..Default::default()
            }
        } else {
            GLOBAL_POSITION_INT_DATA {
                time_boot_ms: boot_ms,
                ..Default::default()
            }
        }));
        out.push(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: boot_ms,
            ..Default::default()
        }));
        // Acknowledge the companion's commands; report targets with the
        // acceleration dropped (what ArduCopter does with GLOBAL_INT setpoints).
        let received: Vec<(f64, MavMessage)> =
            to_ap.lock().unwrap_or_else(|p| p.into_inner()).clone();
        if let Some((_, MavMessage::COMMAND_LONG(c))) = received
            .iter()
            .rev()
            .find(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(_)))
        {
            out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result: MavResult::MAV_RESULT_ACCEPTED,
            }));
            acked.store(true, Ordering::Relaxed);
        }
        let last_sp = received
            .iter()
            .rev()
            .find(|(_, m)| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)));
        if let (0, Some((_, MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)))) = (k % 4, last_sp) {
            out.push(MavMessage::POSITION_TARGET_LOCAL_NED(
                POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: boot_ms,
                    x: s.x,
                    y: s.y,
                    z: s.z,
                    vx: s.vx,
                    vy: s.vy,
                    vz: s.vz,
                    type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..Default::default()
                },
            ));
        }
        for m in &out {
            if ap.write_all(&frame(m, 1, 1, &mut seq)).is_err() {
                break;
            }
        }
        // The leader (system 2, IFC 1.0) on the radio at 10 Hz, valid from the
        // start, stamped in UNIX time at its position's instant, accelerating
        // at 2 m/s² by its ATCC.
        if k % 5 == 0 {
            let ts = t - 0.03;
            let atcc = Atcc {
                sysid: 2,
                ifc: IfcId::SWARM_LEADER,
                follow: None,
                flags: AtccFlags {
                    unix_time: true,
                    airborne: true,
                    ..AtccFlags::default()
                },
                beacon_power_dbm: 0,
                pos: local.geo_of(&Vector3::new(leader_north(ts), 0.0, -10.0)),
                vel_ned_mps: Vector3::new(LEADER_SPEED, 0.0, 0.0),
                accel_ned_mss: Some(Vector3::new(2.0, 0.0, 0.0)),
                attitude_q: quaternion_of_euler(0.0, 0.0, 0.0),
                rates: [0.0; 3],
                pos_var: [0.0; 3],
                time_ms: ((UNIX0_S + ts) * 1e3).round() as u64,
            };
            let bytes = frame(
                &MavMessage::FOLLOW_TARGET(atcc.to_follow_target()),
                2,
                191,
                &mut rseq,
            );
            let _ = radio.write_all(&bytes);
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    let ap_log = to_ap.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let radio_log = on_radio.lock().unwrap_or_else(|p| p.into_inner()).clone();
    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
    assert!(
        acked.load(Ordering::Relaxed),
        "no command from the companion:\n{text}"
    );

    // 1. No ATCC at 0°, 0°, and none before the position is valid.
    let atccs: Vec<(f64, Atcc)> = radio_log
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::FOLLOW_TARGET(ft) => Some((*t, ft)),
            _ => None,
        })
        .map(|(t, ft)| {
            let a = Atcc::from_follow_target(1, ft)
                .unwrap_or_else(|e| panic!("the companion broadcast a bad ATCC at {t:.2} s: {e}"));
            (t, a)
        })
        .collect();
    assert!(atccs.len() > 20, "{} ATCCs:\n{text}", atccs.len());
    assert!(
        atccs.iter().all(|(t, _)| *t >= ZEROS_S - 0.05),
        "an ATCC before the position was valid: {:?}",
        atccs.first().map(|(t, _)| t)
    );
    // Its own ATCCs in UNIX time at the position's instant.
    let (t_last, last) = atccs.last().expect("ATCCs");
    assert!(
        last.flags.unix_time && last.flags.airborne,
        "{:?}",
        last.flags
    );
    let stamp_s = last.time_ms as f64 * 1e-3 - UNIX0_S;
    assert!(
        (t_last - stamp_s) > -0.05 && (t_last - stamp_s) < 0.3,
        "{t_last} vs {stamp_s}"
    );

    // 2. Setpoints: SET_POSITION_TARGET_LOCAL_NED from the EKF origin, none before
    // the origin, none GLOBAL_INT; at the leader's slot on the leader's clock.
    assert!(
        !ap_log
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_))),
        "GLOBAL_INT setpoints sent"
    );
    let sps: Vec<(
        f64,
        mavlink::dialects::ardupilotmega::SET_POSITION_TARGET_LOCAL_NED_DATA,
    )> = ap_log
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => Some((*t, s.clone())),
            _ => None,
        })
        .collect();
    assert!(sps.len() > 40, "{} setpoints:\n{text}", sps.len());
    assert!(
        sps.iter().all(|(t, _)| *t >= ZEROS_S - 0.05),
        "a setpoint before the origin"
    );
    let mut worst: f64 = 0.0;
    for (t, s) in sps.iter().filter(|(t, _)| *t > ZEROS_S + 1.0) {
        assert_eq!(s.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        // The slot: 2 m behind and 2 m right of the leader, 10 m up.
        let want = Vector3::new(leader_north(*t) - 2.0, 2.0, -10.0);
        let got = Vector3::new(f64::from(s.x), f64::from(s.y), f64::from(s.z));
        worst = worst.max((got - want).norm());
        // The leader's acceleration beyond the 1 m/s² deadband goes with it.
        assert!((f64::from(s.afx) - 1.0).abs() < 0.3, "afx {}", s.afx);
    }
    // A clock read wrong by seconds puts it ≥ 5 m off (1 s of extrapolation).
    assert!(
        worst < 0.6,
        "setpoints up to {worst:.2} m off the slot:\n{text}"
    );

    // The status line said what it waited for; the dropped acceleration was told.
    assert!(
        text.contains("waiting for a 3D GPS fix") || text.contains("GLOBAL_POSITION_INT is 0°, 0°"),
        "{text}"
    );
    assert!(text.contains("local frame anchored at"), "{text}");
    assert!(
        text.contains("autopilot dropped the setpoint's acceleration"),
        "{text}"
    );
    assert!(
        ap_log
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::STATUSTEXT(st)
            if st.text.to_str().is_ok_and(|s| s.contains("setpoint accel dropped")))),
        "no STATUSTEXT about the dropped acceleration"
    );
}
