//! A scenario file (config/scenarios/*.toml) through the bridge's parser and
//! checks (`sitl-bridge run --check`): no panic; an accepted scenario's vehicles
//! each follow at most one other vehicle and the leader chains end (no cycles).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sitl_bridge::scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // Relative airframe names resolve against config/airframes beside the file.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios/fuzz.toml");
    if let Ok(sc) = Scenario::from_toml_str(text, path) {
        let n = sc.vehicles.len();
        assert!(n >= 1);
        for i in 0..n {
            let mut v = i;
            let mut hops = 0;
            while let Some(l) = sc.vehicles[v].leader {
                assert!(l < n && l != v);
                v = l;
                hops += 1;
                assert!(hops <= n, "a leader cycle was accepted");
            }
        }
        let _ = sc.slots_frd_m();
    }
});
