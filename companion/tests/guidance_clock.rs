//! The guidance's local frame anchor and its leader-time extrapolation bound.

use companion::guidance::{
    Guidance, GuidanceConfig, GuidanceMode, LeaderTrack, Offset, OwnState, Setpoint,
};
use nalgebra::Vector3;
use rf_model::geo::{GeoPoint, LocalFrame};

const ORIGIN: GeoPoint = GeoPoint {
    lat_deg: -35.363_261,
    lon_deg: 149.165_230,
    alt_m: 584.0,
};

fn at(ned: Vector3<f64>) -> GeoPoint {
    LocalFrame::new(ORIGIN).geo_of(&ned)
}

fn ned(sp: &Setpoint) -> Vector3<f64> {
    LocalFrame::new(ORIGIN).ned_of(&sp.pos)
}

fn own(pos: GeoPoint, t: f64) -> OwnState {
    OwnState {
        pos,
        vel_ned_mps: Vector3::zeros(),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
        time_s: t,
    }
}

fn leader(north_m: f64, sender_s: f64, receive_s: f64) -> LeaderTrack {
    LeaderTrack {
        pos: at(Vector3::new(north_m, 0.0, -10.0)),
        vel_ned_mps: Vector3::new(5.0, 0.0, 0.0),
        accel_ned_mss: None,
        yaw_deg: 0.0,
        sender_time_s: sender_s,
        receive_time_s: receive_s,
        beacon_power_dbm: 0.0,
    }
}

fn cfg() -> GuidanceConfig {
    GuidanceConfig {
        offset: Offset::new(-2.0, 2.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        link_latency_s: 0.0,
        min_separation_m: 0.0,
        ..GuidanceConfig::default()
    }
}

/// A follower whose companion started 3 s after its leader's reads the leader's
/// mission-clock stamps 3 s in the future: the age was −3 s, cut to −1 s, and the
/// leader put 5 m behind where it is. A stamp that disagrees with the receive
/// time by more than the bound now ages from the receive time.
#[test]
fn a_sender_clock_off_by_seconds_ages_the_leader_from_its_receipt() {
    for skew_s in [3.0, -3.0, 30.0] {
        let mut g = Guidance::new(cfg());
        g.set_origin(ORIGIN);
        // Received at 10.0 s (ours), stamped on a clock `skew` ahead; used 0.1 s later.
        g.on_atcc(&leader(50.0, 10.0 + skew_s, 10.0), 10.0);
        let sp = g
            .update(&own(at(Vector3::new(48.0, 2.0, -10.0)), 10.1), 10.1)
            .setpoint
            .expect("following");
        // The leader 0.1 s on at 5 m/s; the slot 2 m behind and 2 m to its right.
        let want = Vector3::new(50.5 - 2.0, 2.0, -10.0);
        assert!(
            (ned(&sp) - want).norm() < 0.02,
            "skew {skew_s} s: {} vs {want}",
            ned(&sp)
        );
        assert!(g.counters().leader_clock_refused >= 1, "skew {skew_s}");
    }
    // A right clock (the stamp 80 ms before the receipt) is used as it is.
    let mut g = Guidance::new(cfg());
    g.set_origin(ORIGIN);
    g.on_atcc(&leader(50.0, 9.92, 10.0), 10.0);
    let sp = g
        .update(&own(at(Vector3::new(48.0, 2.0, -10.0)), 10.1), 10.1)
        .setpoint
        .expect("following");
    let want = Vector3::new(50.0 + 5.0 * 0.18 - 2.0, 2.0, -10.0);
    assert!((ned(&sp) - want).norm() < 0.02, "{}", ned(&sp));
    assert_eq!(g.counters().leader_clock_refused, 0);
}

/// Anchored at (0°, 0°) by a first sample of zeros, the "local" frame's axes are
/// those of the Gulf of Guinea: the offset came out rotated and the follower high.
/// Anchored at the EKF origin, the slot is where it should be.
#[test]
fn the_frame_anchored_at_the_origin_puts_the_slot_right_and_zeros_did_not() {
    let follower = at(Vector3::new(48.0, 2.0, -10.0));
    let slot = Vector3::new(50.0 - 2.0, 2.0, -10.0);
    let run = |g: &mut Guidance| {
        g.on_atcc(&leader(50.0, 10.0, 10.0), 10.0);
        let sp = g.update(&own(follower, 10.0), 10.0).setpoint.expect("sp");
        ned(&sp)
    };
    let mut zeros = Guidance::new(cfg());
    // The frame is anchored by the first own state the guidance is given.
    zeros.on_doa(None, &own(GeoPoint::new(0.0, 0.0, 0.0), 9.0), 9.0);
    let off = (run(&mut zeros) - slot).norm();
    assert!(off > 0.5, "anchored at 0/0: {off} m off");

    let mut g = Guidance::new(cfg());
    g.set_origin(ORIGIN);
    assert_eq!(g.origin(), Some(ORIGIN));
    let p = run(&mut g);
    assert!((p - slot).norm() < 0.01, "{p} vs {slot}");
    // A zero sample after the anchor does not move it (the app never gives one;
    // the anchor holds whatever comes).
    g.on_doa(None, &own(GeoPoint::new(0.0, 0.0, 0.0), 10.5), 10.5);
    assert_eq!(g.origin(), Some(ORIGIN));
}
