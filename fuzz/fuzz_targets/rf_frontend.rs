//! The RF front-end stream decoder (rf_model::frontend::Decoder, the companion's
//! RF port) over arbitrary bytes in arbitrary chunks: no panic, the buffer stays
//! bounded, and every message it returns encodes back to bytes that decode to it.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rf_model::frontend::{Decoder, Limits, encode};

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk) + 1;
    // Small limits, so declared sizes beyond them are exercised cheaply.
    let limits = Limits {
        max_elements: 16,
        max_snapshots: 64,
    };
    let mut d = Decoder::with_limits(limits);
    for part in bytes.chunks(chunk) {
        d.push(part);
        while let Some(r) = d.next_message() {
            if let Ok(m) = r {
                let mut d2 = Decoder::with_limits(limits);
                d2.push(&encode(&m));
                // Samples are finite (refused otherwise), so equality is exact.
                let back = d2.next_message().expect("a frame").expect("valid");
                assert_eq!(m, back);
            }
        }
        assert!(d.buffered() <= limits.max_payload() + 64 + chunk);
    }
});
