//! Two vehicles, two companions, the leader flown north at 5 m/s from its GCS port:
//! the follower's companion streams setpoints at ≥ 10 Hz and holds the offset; when
//! the leader goes silent (beacon off, companion killed) it holds, then RTLs.

mod companion_common;

use std::time::{Duration, Instant};

use companion_common::*;
use mavlink::dialects::ardupilotmega::{
    MavFrame, MavMessage, PositionTargetTypemask as Tm, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use rf_model::geo::{ned_from_geo, GeoPoint};

fn velocity_north(sysid: u8, v_mps: f32) -> MavMessage {
    let mask = Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        vx: v_mps,
        type_mask: mask,
        target_system: sysid,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// Latest GLOBAL_POSITION_INT of `sysid` at or before `at`: (position, heading rad).
fn position_at(rx: &[Rx], sysid: u8, at: Instant) -> Option<(GeoPoint, f64)> {
    rx.iter()
        .filter(|r| {
            r.header.system_id == u32::from(sysid) && r.header.component_id == 1 && r.at <= at
        })
        .filter_map(|r| match &r.msg {
            MavMessage::GLOBAL_POSITION_INT(p) => Some((
                GeoPoint::new(
                    f64::from(p.lat) / 1e7,
                    f64::from(p.lon) / 1e7,
                    f64::from(p.alt) / 1e3,
                ),
                f64::from(p.hdg) / 100.0,
            )),
            _ => None,
        })
        .next_back()
        .map(|(g, hdg_deg)| (g, hdg_deg.to_radians()))
}

#[test]
fn the_follower_streams_setpoints_holds_the_offset_then_holds_and_rtls_on_leader_loss() {
    let d = dir("companion-follow");
    let ports = Ports { base: 16100 };
    let _bridge = start_bridge("bridge", &d, ports, 2, &[]);
    let cfg = d.join("follower.toml");
    std::fs::write(
        &cfg,
        "[follow]\ntimeout_s = 2\nfs_timeout_s = 4\nfs_action = \"rtl\"\n",
    )
    .expect("config");
    let mut leader = start_companion(&d, ports, 0, &["--ifc", "1.0"]);
    let follower = start_companion(
        &d,
        ports,
        1,
        &[
            "--ifc",
            "2.1",
            "--offset",
            "-2,2,0",
            "--config",
            cfg.to_str().unwrap_or(""),
        ],
    );
    let mut gcs0 = Gcs::connect(ports.gcs(0));
    let mut gcs1 = Gcs::connect(ports.gcs(1));
    gcs0.guided_takeoff(1, 10.0);
    gcs1.guided_takeoff(2, 10.0);
    // Both at altitude before the leader leaves, as a pilot would fly it: the
    // follower's companion sends no setpoints while its autopilot is still taking
    // off, and catching up 10 m under the separation guard's braking would eat the
    // window judged below (the RMS then depended on how fast the machine was).
    for (gcs, sysid) in [(&mut gcs0, 1u8), (&mut gcs1, 2)] {
        let up = gcs.inbox.wait_for(Instant::now(), Duration::from_secs(30), |r| {
            r.header.system_id == u32::from(sysid)
                && r.header.component_id == 1
                && matches!(&r.msg, MavMessage::GLOBAL_POSITION_INT(p) if p.relative_alt > 9_500)
        });
        assert!(up.is_some(), "vehicle {sysid} did not reach 9.5 m");
    }
    std::thread::sleep(Duration::from_secs(1));

    // Fly the leader north at 5 m/s for 20 s (velocity targets time out: send at 10 Hz).
    let t_fly = Instant::now();
    while t_fly.elapsed() < Duration::from_secs(20) {
        gcs0.send(&velocity_north(1, 5.0));
        std::thread::sleep(Duration::from_millis(100));
    }
    let t_end = Instant::now();

    // Setpoints from the follower's companion to its autopilot over the last 10 s:
    // SET_POSITION_TARGET_LOCAL_NED by default (ArduCopter flies its acceleration),
    // never GLOBAL_INT.
    let tlog = read_tlog(&d.join("vehicle2.tlog"));
    assert!(
        !tlog.iter().any(|(_, h, m)| h.component_id == 191
            && matches!(m, MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_))),
        "GLOBAL_INT setpoints without FOLL_SP_FRAME 1"
    );
    let sp_times: Vec<u64> = tlog
        .iter()
        .filter(|(_, h, m)| {
            h.system_id == 2
                && h.component_id == 191
                && matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)
                    if s.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED)
        })
        .map(|(t, _, _)| *t)
        .collect();
    let last = *sp_times.last().unwrap_or_else(|| {
        panic!(
            "no setpoints in vehicle2.tlog; log:\n{}",
            follower.log_text()
        )
    });
    let n = sp_times.iter().filter(|&&t| t + 10_000_000 > last).count();
    let rate_hz = n as f64 / 10.0;
    assert!(
        rate_hz >= 10.0,
        "setpoints at {rate_hz:.1} Hz; log:\n{}",
        follower.log_text()
    );

    // Offset error on the autopilots' own position estimates, last 10 s at 10 Hz:
    // follower vs leader + R(leader heading)·(−2, 2, 0).
    let rx: Vec<Rx> = gcs0
        .inbox
        .all()
        .into_iter()
        .chain(gcs1.inbox.all())
        .collect();
    let mut sq = Vec::new();
    for k in 0..100 {
        let at = t_end - Duration::from_millis(100 * k);
        let (Some((l, yaw)), Some((f, _))) = (position_at(&rx, 1, at), position_at(&rx, 2, at))
        else {
            continue;
        };
        let rel = ned_from_geo(&l, &f);
        let (s, c) = yaw.sin_cos();
        let want = [-2.0 * c - 2.0 * s, -2.0 * s + 2.0 * c, 0.0];
        sq.push((rel.x - want[0]).powi(2) + (rel.y - want[1]).powi(2) + (rel.z - want[2]).powi(2));
    }
    let rms = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
    println!("setpoints {rate_hz:.1} Hz; offset error RMS on the autopilots' estimates {rms:.2} m over {} samples", sq.len());
    // Loose bound: the estimates carry both vehicles' GPS errors (the true-state
    // metric is the scenario report's).
    assert!(
        sq.len() > 50 && rms < 3.0,
        "RMS {rms:.2} m over {} samples; log:\n{}",
        sq.len(),
        follower.log_text()
    );

    // Leader loss: its beacon off, then its companion gone (no more ATCC).
    gcs0.param_set(1, "BCN_ENABLE", 0.0);
    std::thread::sleep(Duration::from_millis(500));
    leader.terminate();
    let t_loss = Instant::now();
    let rtl = gcs1.inbox.wait_for(t_loss, Duration::from_secs(20), |r| {
        r.header.system_id == 2
            && r.header.component_id == 1
            && matches!(&r.msg, MavMessage::HEARTBEAT(h) if h.custom_mode == 6)
    });
    let log = follower.log_text();
    assert!(rtl.is_some(), "the follower is not in RTL; log:\n{log}");
    let held = log
        .find("follow state: hold")
        .expect("a hold before the failsafe");
    let failsafe = log
        .find("leader lost: failsafe RTL")
        .expect("the failsafe RTL");
    assert!(held < failsafe, "{log}");
    // Hold after FOLL_TIMEOUT (2 s), RTL FOLL_FS_TIMEOUT (4 s) later: not before 5 s.
    let dt = rtl.map(|r| r.at - t_loss).unwrap_or_default();
    assert!(
        dt >= Duration::from_secs(5),
        "RTL {dt:?} after the leader went silent"
    );
}
