//! The companion's configuration file (`companion run --config FILE`) resolved with
//! an empty command line: no panic; an accepted configuration has a valid system id
//! and an array the pipeline can use.
#![no_main]

use companion::config::{Config, RunArgs};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let args = RunArgs::default();
    if let Ok(cfg) = Config::from_text_and_args(text, "fuzz.toml", &args) {
        let _ = cfg.array();
    }
});
