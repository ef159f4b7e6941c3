//! The companion's MAVLink framer (companion::link::Parser) over arbitrary bytes
//! delivered in arbitrary chunks: no panic; every frame it returns has a valid
//! length and decodes or is refused with a reason; counts never exceed the input.
#![no_main]

use companion::link::Parser;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // First byte: chunk size for delivery (1 ..= 256), as a TCP stream splits.
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk) + 1;
    let mut p = Parser::new();
    let mut frames = 0u64;
    for part in bytes.chunks(chunk) {
        p.push(part);
        while let Some(r) = p.next_frame() {
            if let Ok(f) = r {
                frames += 1;
                // MAVLink 1 is 8 bytes at least, MAVLink 2 12; both at most 280.
                assert!((8..=280).contains(&f.raw.len()), "{}", f.raw.len());
                assert_eq!(f.raw.len(), 8 + f.payload().len() + if f.raw[0] == 0xFD { 4 + if f.signed { 13 } else { 0 } } else { 0 });
                let _ = f.decode();
            }
        }
        if p.pending() > 4096 {
            p.abandon_partial();
        }
    }
    let _ = p.finish();
    let s = p.stats();
    assert_eq!(s.frames, frames);
    assert!(s.skipped_bytes <= bytes.len() as u64);
});
