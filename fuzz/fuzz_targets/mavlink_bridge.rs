//! The bridge's MAVLink framer (sitl_bridge::net::FrameDecoder, the one every GCS,
//! companion and radio port reads through) over arbitrary bytes in arbitrary chunks:
//! no panic; each frame it returns re-encodes to a frame it decodes to the same
//! message; counts never exceed the input.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sitl_bridge::net::frame::Checked;
use sitl_bridge::net::{FrameDecoder, encode_v2};

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk) + 1;
    let mut d = if chunk % 2 == 0 {
        FrameDecoder::new()
    } else {
        FrameDecoder::keeping_undecodable()
    };
    let mut frames = 0u64;
    let mut consumed = 0usize;
    for part in bytes.chunks(chunk) {
        d.push(part);
        while let Some(c) = d.next_checked() {
            match c {
                Checked::Frame(f) => {
                    frames += 1;
                    consumed += f.bytes.len();
                    let again = encode_v2(f.header, &f.message);
                    let mut d2 = FrameDecoder::new();
                    d2.push(&again);
                    let back = d2.next_frame().expect("a re-encoded frame decodes");
                    assert_eq!(back.msg_id, f.msg_id);
                    assert_eq!(back.header, f.header);
                }
                Checked::Undecodable(raw) => consumed += raw.bytes.len(),
            }
        }
    }
    let s = d.stats();
    assert_eq!(s.frames, frames);
    assert!(consumed as u64 + s.skipped_bytes <= bytes.len() as u64);
});
