//! Swarm scale end to end in lockstep: `sitl-bridge run config/scenarios/groups.toml`,
//! 21 vehicles (the swarm leader, 4 group leaders 10 m apart, 4 followers per group
//! 2 m apart, scale.toml's lattice), each vehicle with its own companion. What a user
//! of a large swarm notices first: nobody touches. Every pair of vehicles stays at
//! least the scenario's `min_separation_m` (1.5 m) apart in truth over the whole
//! flight (takeoff, cruise and the leader's stop included), every follower finds its
//! leader by its code and holds its slot.

mod scenario_common;

use scenario_common::{num, run_ok, scenario, temp_dir};

#[test]
fn twenty_one_vehicles_keep_every_pair_apart_and_hold_their_slots() {
    let out = temp_dir("groups");
    let s = run_ok(&scenario("groups"), &out, 18760, &[]);
    let vehicles = s["vehicles"].as_array().expect("vehicles").len();
    assert_eq!(vehicles, 21, "{s:#}");

    let sep = &s["separation"];
    let closest = sep["closest"]["distance_m"]
        .as_f64()
        .unwrap_or_else(|| panic!("separation.closest.distance_m in {sep:#}"));
    assert!(
        closest >= 1.5,
        "closest pass {closest:.2} m below min_separation_m 1.5 m: {sep:#}"
    );
    assert_eq!(
        sep["near_misses"].as_array().map(Vec::len),
        Some(0),
        "no near misses: {sep:#}"
    );

    for v in 1..vehicles {
        let id = num(&s, &[], v, "leader_id_rate");
        assert!(
            id >= 0.99,
            "vehicle {v}: leader identified in {:.1} % of frames",
            100.0 * id
        );
        let doa = num(&s, &[], v, "doa_err_deg");
        assert!(doa <= 2.0, "vehicle {v}: DoA error {doa:.2}° RMS");
        let rms = num(&s, &[], v, "rms_offset_error_m");
        assert!(rms <= 0.6, "vehicle {v}: RMS offset error {rms:.3} m");
    }
    let _ = std::fs::remove_dir_all(&out);
}
