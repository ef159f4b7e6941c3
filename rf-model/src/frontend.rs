//! The RF front-end protocol: array frames from the receiver to the companion, and
//! beacon settings and frame acknowledgements back. Small, versioned and
//! length-prefixed, so a stream over TCP (or a serial line) can be checked frame by
//! frame and resynchronised after garbage.
//!
//! Every frame, little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `b"SWRF"` |
//! | 1 | protocol version, [`VERSION`] |
//! | 1 | kind: 1 array frame, 2 beacon settings, 3 frame acknowledgement |
//! | 2 | reserved, 0 |
//! | 4 | payload length, bytes (≤ [`MAX_PAYLOAD`]) |
//! | n | payload |
//! | 4 | CRC-32 (IEEE) of everything before it |
//!
//! Payloads:
//! - **array frame**: `seq` u32, `time_us` u64 (receiver clock, µs),
//!   `sample_rate_hz` f64, `freq_hz` f64, `num_elements` u16, `num_snapshots` u32,
//!   `flags` u8 (bit 0: lockstep — the sender waits for this frame's acknowledgement),
//!   `autopilot_frames` u32, `radio_frames` u32 (see [`LinkCounts`]), then
//!   `num_elements × num_snapshots` samples `cf32_le` interleaved by sample (all
//!   elements of snapshot 0, then snapshot 1, …), as docs/conventions.md and SigMF.
//! - **beacon settings**: `tier` u8, `group` u8, `enabled` u8 (0 or 1), reserved u8,
//!   `power_dbm` f32 (transmit power).
//! - **frame acknowledgement**: `seq` u32 of the array frame answered,
//!   `autopilot_frames` u32, `radio_frames` u32 (see [`LinkCounts`]).
//!
//! Lockstep: a simulator that runs as fast as its participants allow must know that
//! every MAVLink frame the companion sent before acknowledging frame `seq` has
//! arrived before it steps on, and the companion must know that every MAVLink frame
//! the simulator sent before array frame `seq` has arrived before it processes it.
//! The MAVLink links are separate connections, so both sides carry cumulative
//! counts of MAVLink frames sent on them; the receiver of a count waits (with a
//! bounded timeout) until it has read as many. The counts are also the frame
//! boundaries: the simulator applies the frames an acknowledgement counts at that
//! frame's boundary and holds any later ones for the next, so what a companion
//! sends takes effect at the same simulated time however the bytes were timed. A
//! real receiver sends `flags` 0 and zero counts; the companion's counts are then
//! ignored.
//!
//! A decoder refuses a frame whose version, kind, length, checksum or contents are
//! wrong, counts it by reason in [`DecodeStats`], and goes on with the next magic.

use crate::{Cf32, IfcId, Snapshots};

/// Frame marker.
pub const MAGIC: [u8; 4] = *b"SWRF";
/// Protocol version this crate writes and reads.
pub const VERSION: u8 = 1;
/// Largest payload accepted, bytes (64 elements × 65536 snapshots of cf32).
pub const MAX_PAYLOAD: usize = 64 * 65536 * 8 + ARRAY_HEADER_LEN;
const HEADER_LEN: usize = 12;
const CRC_LEN: usize = 4;
const ARRAY_HEADER_LEN: usize = 4 + 8 + 8 + 8 + 2 + 4 + 1 + 4 + 4;
const ACK_LEN: usize = 4 + 4 + 4;
const BEACON_LEN: usize = 8;

/// One frame of array samples.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayFrame {
    /// Frame counter, for acknowledgements and loss detection.
    pub seq: u32,
    /// Time of the first snapshot on the receiver's clock, µs.
    pub time_us: u64,
    /// Complex sample rate, samples/s.
    pub sample_rate_hz: f64,
    /// Centre frequency, Hz.
    pub freq_hz: f64,
    /// The sender waits for this frame's acknowledgement (lockstep simulation).
    pub lockstep: bool,
    /// MAVLink frames the sender had written to the companion's autopilot and radio
    /// links before this frame (cumulative per connection; zero from real hardware).
    pub sent: LinkCounts,
    /// Elements × snapshots.
    pub samples: Snapshots,
}

/// Cumulative counts of MAVLink frames written on a vehicle's two MAVLink links,
/// counted from when each connection opened, for lockstep ordering across
/// connections.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// On the autopilot link (the companion port, TELEM2).
    pub autopilot: u32,
    /// On the radio link.
    pub radio: u32,
}

/// What the companion asks of its own beacon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeaconSettings {
    /// The code transmitted.
    pub ifc: IfcId,
    /// Transmitting or silent.
    pub enabled: bool,
    /// Transmit power, dBm.
    pub power_dbm: f32,
}

/// One message of the protocol.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// Receiver → companion.
    Array(ArrayFrame),
    /// Companion → receiver.
    Beacon(BeaconSettings),
    /// Companion → receiver: array frame `seq` has been processed, after `sent`
    /// MAVLink frames were written on the companion's links.
    Ack { seq: u32, sent: LinkCounts },
}

/// Why a frame was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("protocol version {found}, expected {VERSION}")]
    Version { found: u8 },
    #[error("unknown frame kind {found}, expected 1 (array), 2 (beacon) or 3 (ack)")]
    Kind { found: u8 },
    #[error("payload of {found} bytes, expected at most {max}")]
    TooLong { found: usize, max: usize },
    #[error("checksum {found:#010x}, computed {computed:#010x}")]
    Crc { found: u32, computed: u32 },
    #[error("{what}: payload of {found} bytes, expected {expected}")]
    Length {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("{message}: {field} = {value}, expected {expected}")]
    Field {
        /// The message the field belongs to ("array frame", "beacon settings").
        message: &'static str,
        field: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("array frame: {field} = {value}, this receiver takes at most {max}")]
    Exceeds {
        field: &'static str,
        value: usize,
        max: usize,
    },
    #[error("array frame: sample at element {element}, snapshot {snapshot} is not finite")]
    NonFinite { element: usize, snapshot: usize },
}

/// Counts of what a decoder skipped or refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Messages decoded.
    pub frames: u64,
    /// Bytes skipped while looking for the magic.
    pub skipped_bytes: u64,
    /// Frames refused (any [`FrameError`]).
    pub refused: u64,
}

/// Encode one message as a frame.
pub fn encode(msg: &Message) -> Vec<u8> {
    let (kind, payload) = match msg {
        Message::Array(f) => {
            let (m, k) = f.samples.shape();
            let mut p = Vec::with_capacity(ARRAY_HEADER_LEN + m * k * 8);
            p.extend_from_slice(&f.seq.to_le_bytes());
            p.extend_from_slice(&f.time_us.to_le_bytes());
            p.extend_from_slice(&f.sample_rate_hz.to_le_bytes());
            p.extend_from_slice(&f.freq_hz.to_le_bytes());
            p.extend_from_slice(&(m as u16).to_le_bytes());
            p.extend_from_slice(&(k as u32).to_le_bytes());
            p.push(u8::from(f.lockstep));
            p.extend_from_slice(&f.sent.autopilot.to_le_bytes());
            p.extend_from_slice(&f.sent.radio.to_le_bytes());
            // Column-major storage is the interleaved-by-sample wire order.
            for s in f.samples.as_slice() {
                p.extend_from_slice(&s.re.to_le_bytes());
                p.extend_from_slice(&s.im.to_le_bytes());
            }
            (1u8, p)
        }
        Message::Beacon(b) => {
            let mut p = vec![b.ifc.tier, b.ifc.group, u8::from(b.enabled), 0];
            p.extend_from_slice(&b.power_dbm.to_le_bytes());
            (2, p)
        }
        Message::Ack { seq, sent } => {
            let mut p = Vec::with_capacity(ACK_LEN);
            p.extend_from_slice(&seq.to_le_bytes());
            p.extend_from_slice(&sent.autopilot.to_le_bytes());
            p.extend_from_slice(&sent.radio.to_le_bytes());
            (3, p)
        }
    };
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + CRC_LEN);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&[VERSION, kind, 0, 0]);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&payload);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// What a decoder accepts beyond the protocol's own ceiling: a receiver knows how
/// many channels its array has and how long its frames are, so a header declaring
/// more is refused from its first 46 bytes instead of being waited for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Most channels (elements) in an array frame, 1 ..= 65535.
    pub max_elements: usize,
    /// Most snapshots in an array frame.
    pub max_snapshots: usize,
}

impl Default for Limits {
    /// The protocol's ceiling: 64 channels × 65536 snapshots ([`MAX_PAYLOAD`]).
    fn default() -> Self {
        Limits {
            max_elements: 64,
            max_snapshots: 65536,
        }
    }
}

impl Limits {
    /// Largest array-frame payload these limits allow, bytes (never above
    /// [`MAX_PAYLOAD`]).
    pub fn max_payload(&self) -> usize {
        self.max_elements
            .saturating_mul(self.max_snapshots)
            .saturating_mul(8)
            .saturating_add(ARRAY_HEADER_LEN)
            .min(MAX_PAYLOAD)
    }
}

/// Incremental decoder: push bytes as they arrive, take messages out.
///
/// Work is linear in the bytes pushed: a refused frame advances a read position by
/// one byte (the next search for the magic starts there), and the buffer is
/// compacted only when the consumed part is large.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    /// Start of the bytes not yet consumed.
    pos: usize,
    limits: Limits,
    stats: DecodeStats,
}

impl Decoder {
    /// A decoder with the protocol's own limits ([`Limits::default`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// A decoder that refuses array frames beyond `limits`.
    pub fn with_limits(limits: Limits) -> Self {
        Decoder {
            limits,
            ..Self::default()
        }
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 && (self.pos >= self.buf.len() / 2 || self.pos >= 1 << 16) {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// What was decoded, skipped and refused so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Bytes received but not yet decoded (a frame still arriving, or the
    /// start of one a stream that ended cut short).
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next complete frame: `Some(Ok(msg))`, `Some(Err(why))` for a refused
    /// frame (already counted; decoding goes on after it), or `None` when more bytes
    /// are needed.
    pub fn next_message(&mut self) -> Option<Result<Message, FrameError>> {
        let start = find_magic(&self.buf[self.pos..]);
        self.stats.skipped_bytes += start as u64;
        self.pos += start;
        let b = &self.buf[self.pos..];
        if b.len() < HEADER_LEN {
            return None;
        }
        let version = b[4];
        let kind = b[5];
        let len = u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize;
        if let Err(e) = self.check_header(version, kind, len, &b[HEADER_LEN..]) {
            // The length cannot be trusted: step past the magic and resynchronise.
            return Some(Err(self.refuse(e)));
        }
        let total = HEADER_LEN + len + CRC_LEN;
        if b.len() < total {
            return None;
        }
        let found = u32::from_le_bytes([b[total - 4], b[total - 3], b[total - 2], b[total - 1]]);
        let computed = crc32fast::hash(&b[..HEADER_LEN + len]);
        if found != computed {
            // A corrupt length may point anywhere: resynchronise after the magic.
            return Some(Err(self.refuse(FrameError::Crc { found, computed })));
        }
        let result = parse_payload(kind, &b[HEADER_LEN..HEADER_LEN + len]);
        self.pos += total;
        match &result {
            Ok(_) => self.stats.frames += 1,
            Err(_) => self.stats.refused += 1,
        }
        Some(result)
    }

    /// Count a refusal of the frame at the read position and step one byte on.
    fn refuse(&mut self, e: FrameError) -> FrameError {
        self.pos += 1;
        self.stats.skipped_bytes += 1;
        self.stats.refused += 1;
        e
    }

    /// Whether a header (and, for an array frame, its first payload bytes when
    /// they are in) can start a valid frame: known version and kind, a length the
    /// kind allows, and for an array frame the length its channels × snapshots
    /// declare, within the limits.
    fn check_header(
        &self,
        version: u8,
        kind: u8,
        len: usize,
        payload: &[u8],
    ) -> Result<(), FrameError> {
        if version != VERSION {
            return Err(FrameError::Version { found: version });
        }
        let fixed = |what, expected| {
            if len == expected {
                Ok(())
            } else {
                Err(FrameError::Length {
                    what,
                    found: len,
                    expected,
                })
            }
        };
        match kind {
            1 => {
                if len < ARRAY_HEADER_LEN {
                    return Err(FrameError::Length {
                        what: "array frame",
                        found: len,
                        expected: ARRAY_HEADER_LEN,
                    });
                }
                if payload.len() < 34 {
                    // Channels and snapshots not in yet: the length alone.
                    let max = self.limits.max_payload();
                    if len > max {
                        return Err(FrameError::TooLong { found: len, max });
                    }
                    return Ok(());
                }
                let m = u16::from_le_bytes([payload[28], payload[29]]) as usize;
                let k = u32::from_le_bytes([payload[30], payload[31], payload[32], payload[33]])
                    as usize;
                let expected = m.saturating_mul(k).saturating_mul(8) + ARRAY_HEADER_LEN;
                if m > self.limits.max_elements {
                    return Err(FrameError::Exceeds {
                        field: "num_elements",
                        value: m,
                        max: self.limits.max_elements,
                    });
                }
                if k > self.limits.max_snapshots {
                    return Err(FrameError::Exceeds {
                        field: "num_snapshots",
                        value: k,
                        max: self.limits.max_snapshots,
                    });
                }
                let max = self.limits.max_payload();
                if expected > max {
                    return Err(FrameError::TooLong {
                        found: expected,
                        max,
                    });
                }
                fixed("array frame", expected)
            }
            2 => fixed("beacon settings", BEACON_LEN),
            3 => fixed("frame acknowledgement", ACK_LEN),
            _ => Err(FrameError::Kind { found: kind }),
        }
    }
}

/// Offset of the first possible magic (a trailing partial magic counts).
fn find_magic(buf: &[u8]) -> usize {
    (0..buf.len())
        .find(|&i| {
            let n = (buf.len() - i).min(4);
            buf[i..i + n] == MAGIC[..n]
        })
        .unwrap_or(buf.len())
}

fn parse_payload(kind: u8, p: &[u8]) -> Result<Message, FrameError> {
    let len_err = |what, expected| FrameError::Length {
        what,
        found: p.len(),
        expected,
    };
    let u32_at = |i: usize| u32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
    let f64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&p[i..i + 8]);
        f64::from_le_bytes(b)
    };
    match kind {
        1 => {
            if p.len() < ARRAY_HEADER_LEN {
                return Err(len_err("array frame", ARRAY_HEADER_LEN));
            }
            let seq = u32_at(0);
            let mut t = [0u8; 8];
            t.copy_from_slice(&p[4..12]);
            let time_us = u64::from_le_bytes(t);
            let sample_rate_hz = f64_at(12);
            let freq_hz = f64_at(20);
            let m = u16::from_le_bytes([p[28], p[29]]) as usize;
            let k = u32_at(30) as usize;
            let lockstep = match p[34] {
                0 => false,
                1 => true,
                v => {
                    return Err(FrameError::Field {
                        message: "array frame",
                        field: "flags",
                        value: v.to_string(),
                        expected: "0 or 1 (bit 0: lockstep)",
                    });
                }
            };
            let sent = LinkCounts {
                autopilot: u32_at(35),
                radio: u32_at(39),
            };
            let positive = |field, v: f64| {
                if v.is_finite() && v > 0.0 {
                    Ok(())
                } else {
                    Err(FrameError::Field {
                        message: "array frame",
                        field,
                        value: v.to_string(),
                        expected: "a positive finite number",
                    })
                }
            };
            positive("sample_rate_hz", sample_rate_hz)?;
            positive("freq_hz", freq_hz)?;
            if m == 0 {
                return Err(FrameError::Field {
                    message: "array frame",
                    field: "num_elements",
                    value: "0".into(),
                    expected: "at least 1",
                });
            }
            let expected = ARRAY_HEADER_LEN + m * k * 8;
            if p.len() != expected {
                return Err(len_err("array frame", expected));
            }
            let mut samples = Snapshots::zeros(m, k);
            for (i, (dst, b)) in samples
                .as_mut_slice()
                .iter_mut()
                .zip(p[ARRAY_HEADER_LEN..].chunks_exact(8))
                .enumerate()
            {
                let re = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                let im = f32::from_le_bytes([b[4], b[5], b[6], b[7]]);
                if !(re.is_finite() && im.is_finite()) {
                    return Err(FrameError::NonFinite {
                        element: i % m,
                        snapshot: i / m,
                    });
                }
                *dst = Cf32::new(re, im);
            }
            Ok(Message::Array(ArrayFrame {
                seq,
                time_us,
                sample_rate_hz,
                freq_hz,
                lockstep,
                sent,
                samples,
            }))
        }
        2 => {
            if p.len() != BEACON_LEN {
                return Err(len_err("beacon settings", BEACON_LEN));
            }
            let ifc = IfcId::new(p[0], p[1]).map_err(|_| FrameError::Field {
                message: "beacon settings",
                field: "tier.group",
                value: format!("{}.{}", p[0], p[1]),
                expected: "an IFC code of the family (see rf_model::ifc)",
            })?;
            let enabled = match p[2] {
                0 => false,
                1 => true,
                v => {
                    return Err(FrameError::Field {
                        message: "beacon settings",
                        field: "enabled",
                        value: v.to_string(),
                        expected: "0 or 1",
                    });
                }
            };
            let power_dbm = f32::from_le_bytes([p[4], p[5], p[6], p[7]]);
            if !(power_dbm.is_finite() && (-50.0..=40.0).contains(&power_dbm)) {
                return Err(FrameError::Field {
                    message: "beacon settings",
                    field: "power_dbm",
                    value: power_dbm.to_string(),
                    expected: "-50 ..= 40 dBm",
                });
            }
            Ok(Message::Beacon(BeaconSettings {
                ifc,
                enabled,
                power_dbm,
            }))
        }
        _ => {
            if p.len() != ACK_LEN {
                return Err(len_err("frame acknowledgement", ACK_LEN));
            }
            Ok(Message::Ack {
                seq: u32_at(0),
                sent: LinkCounts {
                    autopilot: u32_at(4),
                    radio: u32_at(8),
                },
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn array_frame(m: usize, k: usize) -> ArrayFrame {
        ArrayFrame {
            seq: 7,
            time_us: 1_234_567,
            sample_rate_hz: 2e6,
            freq_hz: 2.4e9,
            lockstep: true,
            sent: LinkCounts {
                autopilot: 3,
                radio: 5,
            },
            samples: Snapshots::from_fn(m, k, |i, j| Cf32::new(i as f32, j as f32 - 0.5)),
        }
    }

    fn ack(seq: u32) -> Message {
        Message::Ack {
            seq,
            sent: LinkCounts {
                autopilot: 12,
                radio: 1,
            },
        }
    }

    fn beacon() -> Message {
        Message::Beacon(BeaconSettings {
            ifc: IfcId::new(2, 1).expect("valid code"),
            enabled: true,
            power_dbm: 10.0,
        })
    }

    #[test]
    fn every_message_round_trips() {
        let msgs = [Message::Array(array_frame(16, 256)), beacon(), ack(42)];
        let mut d = Decoder::new();
        for m in &msgs {
            d.push(&encode(m));
        }
        for m in &msgs {
            assert_eq!(d.next_message(), Some(Ok(m.clone())));
        }
        assert_eq!(d.next_message(), None);
        assert_eq!(d.stats().frames, 3);
    }

    #[test]
    fn the_wire_order_is_interleaved_by_sample() {
        let bytes = encode(&Message::Array(array_frame(2, 2)));
        let s = &bytes[HEADER_LEN + ARRAY_HEADER_LEN..];
        let re =
            |i: usize| f32::from_le_bytes([s[8 * i], s[8 * i + 1], s[8 * i + 2], s[8 * i + 3]]);
        // element 0 snapshot 0, element 1 snapshot 0, element 0 snapshot 1, …
        assert_eq!([re(0), re(1), re(2), re(3)], [0.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn a_frame_split_anywhere_waits_for_the_rest() {
        let bytes = encode(&beacon());
        for cut in 0..bytes.len() {
            let mut d = Decoder::new();
            d.push(&bytes[..cut]);
            assert_eq!(d.next_message(), None, "cut at {cut}");
            d.push(&bytes[cut..]);
            assert_eq!(d.next_message(), Some(Ok(beacon())));
        }
    }

    #[test]
    fn corrupt_frames_are_refused_counted_and_the_next_one_is_found() {
        let good = encode(&ack(9));
        let mut bad_crc = encode(&beacon());
        bad_crc[HEADER_LEN] ^= 0x40;
        let mut bad_version = encode(&beacon());
        bad_version[4] = 9;
        let mut d = Decoder::new();
        d.push(b"garbage");
        d.push(&bad_crc);
        d.push(&bad_version);
        d.push(&good);
        let mut errors = Vec::new();
        let mut got = None;
        while let Some(r) = d.next_message() {
            match r {
                Ok(m) => got = Some(m),
                Err(e) => errors.push(e),
            }
        }
        assert_eq!(got, Some(ack(9)));
        assert!(matches!(errors[0], FrameError::Crc { .. }), "{errors:?}");
        assert!(
            errors.contains(&FrameError::Version { found: 9 }),
            "{errors:?}"
        );
        assert!(d.stats().refused >= 2);
        assert!(d.stats().skipped_bytes >= 7);
    }

    #[test]
    fn bad_contents_are_refused_with_the_field() {
        let mut f = array_frame(4, 8);
        f.samples[(2, 5)] = Cf32::new(f32::NAN, 0.0);
        let mut d = Decoder::new();
        d.push(&encode(&Message::Array(f)));
        assert_eq!(
            d.next_message(),
            Some(Err(FrameError::NonFinite {
                element: 2,
                snapshot: 5
            }))
        );

        let mut f = array_frame(4, 8);
        f.sample_rate_hz = 0.0;
        d.push(&encode(&Message::Array(f)));
        let e = d.next_message().expect("a frame").expect_err("refused");
        assert!(e.to_string().contains("sample_rate_hz"), "{e}");

        let m = Message::Beacon(BeaconSettings {
            ifc: IfcId::new(2, 1).expect("valid"),
            enabled: true,
            power_dbm: 99.0,
        });
        d.push(&encode(&m));
        let e = d.next_message().expect("a frame").expect_err("refused");
        assert!(e.to_string().contains("power_dbm"), "{e}");
        assert_eq!(d.stats().refused, 3);
    }

    #[test]
    fn a_bad_beacon_field_is_named_as_a_beacon_settings_field() {
        let mut bytes = encode(&beacon());
        bytes[HEADER_LEN + 2] = 2;
        // Re-seal the frame so only the field is wrong.
        let body = bytes.len() - CRC_LEN;
        let crc = crc32fast::hash(&bytes[..body]);
        bytes[body..].copy_from_slice(&crc.to_le_bytes());
        let mut d = Decoder::new();
        d.push(&bytes);
        let e = d.next_message().expect("a frame").expect_err("refused");
        assert_eq!(
            e.to_string(),
            "beacon settings: enabled = 2, expected 0 or 1"
        );
    }

    #[test]
    fn random_bytes_never_panic_and_real_frames_still_come_through() {
        // Seeded: 200 rounds of up to 300 random bytes, each followed by a real frame.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let good = encode(&ack(1));
        let mut d = Decoder::new();
        let mut found = 0;
        for _ in 0..200 {
            let n = rng.random_range(0..300);
            let mut junk: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            if rng.random_bool(0.3) {
                junk.extend_from_slice(&MAGIC); // a false start
            }
            d.push(&junk);
            d.push(&good);
            while let Some(r) = d.next_message() {
                if r == Ok(ack(1)) {
                    found += 1;
                }
            }
        }
        assert!(found >= 190, "found {found} of 200 real frames");
    }
}
