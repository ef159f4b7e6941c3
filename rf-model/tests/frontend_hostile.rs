//! The RF front-end decoder against hostile streams (issue 12 §1): a header that
//! cannot be valid, a frame cut short, thousands of stacked headers, a corrupted
//! payload. Each is refused and counted, and the good frames that follow decode as
//! soon as their own bytes are in, without waiting for bytes a lying length asked for.

use rf_model::frontend::{
    ArrayFrame, Decoder, FrameError, Limits, LinkCounts, MAGIC, Message, VERSION, encode,
};
use rf_model::{Cf32, Snapshots};

/// A 16-element, 256-snapshot frame, as the SITL bridge sends at 50 Hz.
fn frame(seq: u32) -> Message {
    Message::Array(ArrayFrame {
        seq,
        time_us: 20_000 * u64::from(seq),
        sample_rate_hz: 2e6,
        freq_hz: 2.4e9,
        lockstep: false,
        sent: LinkCounts::default(),
        samples: Snapshots::from_fn(16, 256, |i, j| Cf32::new(i as f32, j as f32)),
    })
}

fn header(kind: u8, len: u32) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(&[VERSION, kind, 0, 0]);
    h.extend_from_slice(&len.to_le_bytes());
    h
}

/// Everything the decoder gives for the bytes pushed so far: good seqs and errors.
fn drain(d: &mut Decoder) -> (Vec<u32>, Vec<FrameError>) {
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    while let Some(r) = d.next_message() {
        match r {
            Ok(Message::Array(f)) => good.push(f.seq),
            Ok(other) => panic!("unexpected {other:?}"),
            Err(e) => bad.push(e),
        }
    }
    (good, bad)
}

fn good_frames(d: &mut Decoder, seqs: std::ops::Range<u32>) {
    for s in seqs {
        d.push(&encode(&frame(s)));
    }
}

#[test]
fn a_header_with_a_huge_length_is_refused_and_the_next_frames_decode_at_once() {
    // 20 MB declared (under the protocol's 32 MiB ceiling) with an array header
    // whose channels × snapshots do not match it.
    let mut d = Decoder::new();
    d.push(&header(1, 20_000_000));
    good_frames(&mut d, 1..4);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1, 2, 3], "refused: {bad:?}");
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(
        matches!(
            bad[0],
            FrameError::Length { .. } | FrameError::TooLong { .. } | FrameError::Exceeds { .. }
        ),
        "{bad:?}"
    );
    assert_eq!(d.stats().refused, 1);
    assert_eq!(d.buffered(), 0);
}

#[test]
fn a_consistent_header_beyond_the_configured_maximum_is_refused() {
    // 64 channels × 65536 snapshots is what the protocol can carry, but this
    // receiver was told to expect 16 channels and at most 4096 snapshots.
    let mut d = Decoder::with_limits(Limits {
        max_elements: 16,
        max_snapshots: 4096,
    });
    let (m, k) = (64u16, 65536u32);
    let len = 43 + u32::from(m) * k * 8;
    let mut h = header(1, len);
    let mut array_header = vec![0u8; 43];
    array_header[28..30].copy_from_slice(&m.to_le_bytes());
    array_header[30..34].copy_from_slice(&k.to_le_bytes());
    h.extend_from_slice(&array_header);
    d.push(&h);
    good_frames(&mut d, 1..3);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1, 2], "refused: {bad:?}");
    // The length is within the protocol's ceiling; the channel count is not this
    // receiver's.
    assert_eq!(
        bad[0].to_string(),
        "array frame: num_elements = 64, this receiver takes at most 16"
    );
}

#[test]
fn a_frame_cut_after_7_bytes_costs_only_itself() {
    let mut d = Decoder::new();
    d.push(&encode(&frame(0))[..7]);
    good_frames(&mut d, 1..4);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1, 2, 3], "refused: {bad:?}");
    assert_eq!(d.stats().refused, 1, "{bad:?}");
    assert_eq!(d.buffered(), 0);
}

#[test]
fn twenty_thousand_stacked_headers_are_each_refused_and_frames_follow() {
    // Each header claims a 16 × 256 array frame; the next header is its "payload".
    let len = 43 + 16 * 256 * 8;
    let mut d = Decoder::new();
    for _ in 0..20_000 {
        d.push(&header(1, len));
    }
    good_frames(&mut d, 1..4);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1, 2, 3]);
    assert_eq!(bad.len(), 20_000);
    assert_eq!(d.stats().refused, 20_000);
    assert_eq!(d.buffered(), 0);
}

#[test]
fn a_flipped_payload_byte_is_a_checksum_refusal_and_the_next_frame_decodes() {
    let mut bad_frame = encode(&frame(0));
    bad_frame[12 + 43 + 100] ^= 0x01;
    let mut d = Decoder::new();
    d.push(&bad_frame);
    good_frames(&mut d, 1..3);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1, 2]);
    assert_eq!(bad.len(), 1);
    assert!(matches!(bad[0], FrameError::Crc { .. }), "{bad:?}");
}

#[test]
fn unknown_versions_and_kinds_are_refused_from_the_header_alone() {
    let mut d = Decoder::new();
    let mut v = header(1, 43 + 16 * 256 * 8);
    v[4] = VERSION + 1;
    d.push(&v);
    d.push(&header(9, 8));
    // Beacon and ack lengths are fixed.
    d.push(&header(2, 9));
    d.push(&header(3, 100));
    good_frames(&mut d, 1..2);
    let (good, bad) = drain(&mut d);
    assert_eq!(good, vec![1]);
    assert!(matches!(bad[0], FrameError::Version { .. }), "{bad:?}");
    assert!(matches!(bad[1], FrameError::Kind { found: 9 }), "{bad:?}");
    assert!(matches!(bad[2], FrameError::Length { .. }), "{bad:?}");
    assert!(matches!(bad[3], FrameError::Length { .. }), "{bad:?}");
    assert_eq!(bad.len(), 4);
}
