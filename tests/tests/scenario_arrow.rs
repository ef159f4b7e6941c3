//! Paper §5.1 end to end in lockstep: `sitl-bridge run config/scenarios/arrow.toml
//! --baseline`, the summary checked against issue 5's bounds. About 40 s of wall time
//! on 2 cores (80 s simulated, twice).

mod scenario_common;

use scenario_common::{num, run_ok, scenario, setpoint_rate_from_tlog, temp_dir};

#[test]
fn arrow_followers_hold_their_offsets_under_a_metre_on_default_gps() {
    let out = temp_dir("arrow");
    let s = run_ok(&scenario("arrow"), &out, 15760, &["--baseline"]);
    for v in [1, 2] {
        let rms = num(&s, &[], v, "rms_offset_error_m");
        // Issue 5: under 1 m RMS on the default (non-RTK) GPS, true state.
        assert!(rms < 1.0, "vehicle {v}: RMS offset error {rms:.3} m");
        // The leader is identified by its code in nearly every frame.
        let id = num(&s, &[], v, "leader_id_rate");
        assert!(
            id > 0.9,
            "vehicle {v}: leader identified in {:.1} % of frames",
            100.0 * id
        );
        // Setpoints at 10 Hz or more reach the autopilot (counted in its .tlog).
        let sp = setpoint_rate_from_tlog(&out, v, 20.0);
        assert!(sp >= 10.0, "vehicle {v}: {sp:.1} setpoints/s");
        // Never closer to anyone than the airframe's rotor span (0.70 m).
        let sep = num(&s, &[], v, "min_separation_m");
        assert!(sep > 0.7, "vehicle {v}: came within {sep:.2} m");
        // The baseline sits beside it in the same form, with the ratio.
        let base = num(&s, &["baseline"], v, "rms_offset_error_m");
        assert!(base > 0.0, "baseline measured: {base}");
    }
    assert_eq!(s["baseline"]["guidance"], "gps-only");
    assert_eq!(
        s["ratio_to_baseline"].as_array().map(Vec::len),
        Some(2),
        "{s:#}"
    );
    for f in [
        "summary.md",
        "trajectories.png",
        "trajectories.svg",
        "offset_error.png",
        "tlogs/vehicle1.tlog",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let _ = std::fs::remove_dir_all(&out);
}
