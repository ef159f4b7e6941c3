//! An airframe file (config/airframes/*.toml) as both readers take it: the bridge's
//! vehicle model with its controller overrides checked
//! (sitl_bridge::control::params::airframe_from_toml_str) and the RF array
//! (rf_model::parse_airframe_array, which the companion uses too). No panic; an
//! accepted array has finite element positions and a positive carrier.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = sitl_bridge::control::params::airframe_from_toml_str(text, "fuzz.toml");
    if let Ok(a) = rf_model::parse_airframe_array(text, "fuzz.toml") {
        assert!(a.freq_hz.is_finite() && a.freq_hz > 0.0);
        assert!(!a.elements.is_empty());
        assert!(
            a.elements
                .iter()
                .all(|e| e.pos_m.iter().all(|x| x.is_finite()))
        );
    }
});
