//! Paper §5.2 end to end in lockstep: F1 follows the leader 0.5 m behind, F2
//! follows F1, on RTK GPS. About 20 s of wall time on 2 cores.

mod scenario_common;

use scenario_common::{num, run_ok, scenario, setpoint_rate_from_tlog, temp_dir};

/// Issue 5: with RTK GPS the 0.5 m chain holds under 0.15 m RMS, both tiers
/// (measured 0.089 m and 0.120 m). From F2 its leader F1 and the swarm leader lie
/// in one direction (63° below): F2's fix on F1 must stay on F1's code, not on the
/// pair (measured 2.8° RMS DoA error, one in a thousand fixes at the mirrored
/// elevation; before the code-aided mirror check it was 38.8°).
#[test]
fn straight_follow_chain_holds_under_0_15_m_with_f2_following_f1() {
    let out = temp_dir("straight-follow");
    let s = run_ok(&scenario("straight-follow"), &out, 17760, &[]);
    assert_eq!(s["vehicles"][1]["leader"], 0, "F1 follows the leader");
    assert_eq!(s["vehicles"][2]["leader"], 1, "F2 follows F1");
    for v in [1, 2] {
        let rms = num(&s, &[], v, "rms_offset_error_m");
        assert!(rms < 0.15, "vehicle {v}: RMS offset error {rms:.3} m");
        let doa = num(&s, &[], v, "doa_err_deg");
        assert!(doa < 10.0, "vehicle {v}: DoA error {doa:.1}° RMS");
        let sep = num(&s, &[], v, "min_separation_m");
        assert!(
            sep > 0.7,
            "vehicle {v}: came within {sep:.2} m (rotor span 0.70 m)"
        );
        let sp = setpoint_rate_from_tlog(&out, v, 20.0);
        assert!(sp >= 10.0, "vehicle {v}: {sp:.1} setpoints/s");
    }
    let _ = std::fs::remove_dir_all(&out);
}
