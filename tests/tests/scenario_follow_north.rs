//! The companion's acceptance case end to end in lockstep: the swarm leader flies
//! north at 5 m/s, its follower holds (−2, 2, 0) m on default (non-RTK) GPS, once with
//! DoA-aided guidance and once gps-only (`--baseline`). About 15 s of wall time on
//! 2 cores (60 s simulated, twice).

mod scenario_common;

use scenario_common::{num, run_ok, scenario, setpoint_rate_from_tlog, temp_dir};

#[test]
fn follower_holds_its_offset_and_doa_beats_gps_only() {
    let out = temp_dir("follow-north");
    let s = run_ok(&scenario("follow-north"), &out, 20760, &["--baseline"]);
    assert_eq!(
        s["vehicles"][1]["leader"], 0,
        "2.1 follows the swarm leader"
    );
    let rms = num(&s, &[], 1, "rms_offset_error_m");
    let base = num(&s, &["baseline"], 1, "rms_offset_error_m");
    // Issue 4: under 1 m RMS on the true state with standalone GPS; measured
    // 0.10 m against 0.52 m gps-only (seed 4). The array removes the independent
    // part of the two GPS errors, so the aided figure must be well below the
    // baseline, not merely under it.
    assert!(rms < 1.0, "RMS offset error {rms:.3} m");
    assert!(
        rms < 0.5 * base,
        "DoA-aided {rms:.3} m against gps-only {base:.3} m"
    );
    let sp = setpoint_rate_from_tlog(&out, 1, 20.0);
    assert!(sp >= 10.0, "{sp:.1} setpoints/s");
    let id = num(&s, &[], 1, "leader_id_rate");
    assert!(
        id > 0.99,
        "leader identified in {:.1} % of frames",
        100.0 * id
    );
    let _ = std::fs::remove_dir_all(&out);
}
