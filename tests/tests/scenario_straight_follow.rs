//! Paper §5.2 end to end in lockstep: F1 follows the leader 0.5 m behind, F2
//! follows F1, on RTK GPS. About 20 s of wall time on 2 cores.

mod scenario_common;

use scenario_common::{num, run_ok, scenario, setpoint_rate_from_tlog, temp_dir};

/// With RTK GPS the 0.5 m chain holds, both tiers: under 0.4 m RMS for F1 and
/// 0.6 m for F2 (measured 0.276 m and 0.433 m on 2026-12-18). The bridge now flies
/// the leader as ArduCopter does (WP_YAW_BEHAVIOR 2: at the corner it turns 90° to
/// face its next waypoint, and the slots 0.5 m and 1 m behind it swing round with
/// its heading); against the earlier bridge, whose leader held its heading, the
/// chain held 0.089 m and 0.120 m. From F2 its leader F1 and the swarm leader lie
/// in one direction (63° below): F2's fix on F1 must stay on F1's code, not on the
/// pair.
#[test]
fn straight_follow_chain_holds_with_f2_following_f1() {
    let out = temp_dir("straight-follow");
    let s = run_ok(&scenario("straight-follow"), &out, 17760, &[]);
    assert_eq!(s["vehicles"][1]["leader"], 0, "F1 follows the leader");
    assert_eq!(s["vehicles"][2]["leader"], 1, "F2 follows F1");
    for v in [1, 2] {
        let rms = num(&s, &[], v, "rms_offset_error_m");
        let bound = if v == 1 { 0.4 } else { 0.6 };
        assert!(rms < bound, "vehicle {v}: RMS offset error {rms:.3} m");
        let doa = num(&s, &[], v, "doa_err_deg");
        // Measured 2026-12-18: 9.6–13.3° RMS for both tiers, since the leader's
        // heading swings the chain round the corner (F2: 2.8° while the leader held
        // its heading).
        assert!(doa < 20.0, "vehicle {v}: DoA error {doa:.1}° RMS");
        let sep = num(&s, &[], v, "min_separation_m");
        assert!(
            sep > 0.7,
            "vehicle {v}: came within {sep:.2} m (rotor span 0.70 m)"
        );
        let sp = setpoint_rate_from_tlog(&out, v, 20.0);
        assert!(sp >= 10.0, "vehicle {v}: {sp:.1} setpoints/s");
    }
    // The slots are 1.12 m apart and min_separation_m is 1.0 m: the keep-out's
    // tracking margin and braking hold it at the corner stops (0.97 m without them;
    // 1.06 m measured on 2026-12-18).
    let sep = &s["separation"];
    let closest = sep["closest"]["distance_m"]
        .as_f64()
        .unwrap_or_else(|| panic!("separation.closest.distance_m in {sep:#}"));
    assert!(closest >= 1.0, "closest pass {closest:.3} m: {sep:#}");
    assert_eq!(sep["near_miss_pairs"], 0, "{sep:#}");
    let _ = std::fs::remove_dir_all(&out);
}
