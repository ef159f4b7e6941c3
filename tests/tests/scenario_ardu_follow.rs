//! The flight of the real-autopilot issue on ArduCopter's terms, end to end in
//! lockstep: `sitl-bridge run config/scenarios/ardu-follow.toml --baseline`. The
//! leader is flown 30 m north and back by AUTO and turns 180° at the far waypoint
//! (WP_YAW_BEHAVIOR 2), the EKF origins come 7.5 s and 9.5 s after boot, the
//! companions start 3 s apart, ArduCopter's default parameters. The issue's
//! bounds: the follower within 0.5 m RMS and 1.5 m at worst of its slot, never
//! closer than 1.5 m to its leader. About 10 s of wall time.

mod scenario_common;

use scenario_common::{num, run_ok, scenario, setpoint_rate_from_tlog, temp_dir};

#[test]
fn ardu_follow_holds_the_slot_round_the_leaders_turn() {
    let out = temp_dir("ardu-follow");
    let s = run_ok(&scenario("ardu-follow"), &out, 15960, &["--baseline"]);
    let rms = num(&s, &[], 1, "rms_offset_error_m");
    let max = num(&s, &[], 1, "max_offset_error_m");
    assert!(rms <= 0.5, "RMS offset error {rms:.3} m");
    assert!(max <= 1.5, "max offset error {max:.3} m");
    let closest = s["separation"]["closest"]["distance_m"]
        .as_f64()
        .unwrap_or_else(|| panic!("no closest pass in {s:#}"));
    assert!(closest >= 1.5, "closest pass {closest:.2} m");
    assert_eq!(s["separation"]["near_miss_pairs"], 0, "{s:#}");
    // No worse than flying on the leader's radioed GPS alone (within 5 %).
    let base = num(&s, &["baseline"], 1, "rms_offset_error_m");
    assert!(
        rms <= 1.05 * base,
        "DoA {rms:.3} m against gps-only {base:.3} m"
    );
    // The setpoints are LOCAL_NED ones and the report counts them.
    let sp = setpoint_rate_from_tlog(&out, 1, 20.0);
    let reported = num(&s, &[], 1, "setpoint_rate_hz");
    assert!(sp >= 10.0, "{sp:.1} setpoints/s in the tlog");
    assert!(
        (reported - sp).abs() < 0.25 * sp,
        "report {reported:.1} Hz, tlog {sp:.1} Hz"
    );
    let _ = std::fs::remove_dir_all(&out);
}
