//! The autopilot alone for 100 vehicles: one simulated second at 400 Hz per
//! iteration (40 000 updates), each vehicle armed in GUIDED flying a velocity
//! setpoint, with the default streams on two channels. Criterion's throughput
//! line is autopilot updates per second.
//!
//! `cargo bench -p sitl-bridge --bench autopilot`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};
use sitl_bridge::autopilot::{
    Autopilot, BatteryReading, FlightMode, GeoPoint, GpsFixKind, GpsReport, Outbox, ParamTable,
    SensorInput, TruthState,
};
use sitl_bridge::control::NavState;
use std::hint::black_box;

const DT: f64 = 1.0 / 400.0;
const N: usize = 100;
const HOME: GeoPoint = GeoPoint {
    lat_deg: -35.363261,
    lon_deg: 149.165230,
    alt_m: 584.0,
};

fn nav(alt_m: f64) -> NavState {
    NavState {
        pos_ned_m: Vector3::new(0.0, 0.0, -alt_m),
        vel_ned_mps: Vector3::new(1.0, 0.0, 0.0),
        att: UnitQuaternion::identity(),
        rate_frd_radps: Vector3::zeros(),
        accel_ned_mss: Vector3::zeros(),
        landed: alt_m <= 0.0,
    }
}

fn input<'a>(t: f64, nav: &'a NavState, truth: &'a TruthState, landed: bool) -> SensorInput<'a> {
    SensorInput {
        time_s: t,
        nav,
        truth,
        gps: Some(GpsReport {
            fix: GpsFixKind::Fix3d,
            pos: HOME,
            vel_ned_mps: Vector3::zeros(),
            h_acc_m: 0.5,
            v_acc_m: 0.8,
            satellites: 12,
            time_unix_s: 1.8e9 + t,
        }),
        nav_ok: true,
        battery: BatteryReading::default(),
        landed,
        throttle: 0.4,
    }
}

fn cmd(command: MavCmd, p1: f32, p7: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command,
        param1: p1,
        param7: p7,
        target_system: 0,
        ..Default::default()
    })
}

fn bench_autopilot(c: &mut Criterion) {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let truth = TruthState {
        pos_ned_m: Vector3::new(0.0, 0.0, -10.0),
        vel_ned_mps: Vector3::zeros(),
        att: UnitQuaternion::identity(),
        rate_frd_radps: Vector3::zeros(),
        accel_frd_mss: Vector3::new(0.0, 0.0, -9.80665),
    };
    let ground = nav(0.0);
    let air = nav(10.0);
    let mut out = Outbox::new();
    let mut aps: Vec<Autopilot> = (0..N)
        .map(|i| {
            let mut ap = Autopilot::new(i as u8 + 1, HOME, 2, ParamTable::autopilot_only());
            // The EKF origin at the first fix: this bench times flight, not boot.
            ap.set_ekf_origin_delay(0.0);
            ap.update(&input(0.0, &ground, &truth, true), &mut out);
            // DO_SET_MODE: base mode CUSTOM_MODE_ENABLED (1), custom mode GUIDED (4).
            let guided = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                param1: 1.0,
                param2: 4.0,
                ..Default::default()
            });
            ap.handle_msg(0, &header, &guided, 0.0, &mut out);
            ap.handle_msg(
                0,
                &header,
                &cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
                0.0,
                &mut out,
            );
            ap.handle_msg(
                0,
                &header,
                &cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 10.0),
                0.0,
                &mut out,
            );
            ap.update(&input(DT, &air, &truth, false), &mut out);
            assert!(
                ap.is_armed() && ap.mode() == FlightMode::Guided,
                "bench vehicle flying"
            );
            ap
        })
        .collect();
    let setpoint = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        vx: 1.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(0b0000_1101_1100_0111),
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    });
    let mut t = DT;
    let mut g = c.benchmark_group("autopilot");
    g.throughput(Throughput::Elements((N * 400) as u64));
    g.bench_function("100 vehicles, 1 s at 400 Hz", |b| {
        b.iter(|| {
            for step in 0..400 {
                t += DT;
                for ap in aps.iter_mut() {
                    // A companion setpoint at 10 Hz.
                    if step % 40 == 0 {
                        ap.handle_msg(1, &header, &setpoint, t, &mut out);
                    }
                    black_box(ap.update(&input(t, &air, &truth, false), &mut out));
                }
                out.clear();
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench_autopilot);
criterion_main!(benches);
