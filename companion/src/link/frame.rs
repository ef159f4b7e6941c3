//! MAVLink 1/2 framing: a resynchronising parser that counts and skips garbage, and
//! the MAVLink 2 encoder (optionally signed).

use std::sync::Arc;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

use super::signing::Signer;
pub use super::wire::{
    IFLAG_SIGNED, MAX_FRAME_LEN, SIGNATURE_LEN, STX_V1, STX_V2, V1_HEADER_LEN, V2_HEADER_LEN,
};

/// A frame with a valid checksum.
#[derive(Debug, Clone)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub msg_id: u32,
    /// Whether the MAVLink 2 signed flag is set.
    pub signed: bool,
    /// The frame's bytes, exactly as received.
    pub raw: Arc<[u8]>,
}

/// Why bytes that began like a frame were dropped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BadFrame {
    #[error("message id {msg_id}: checksum mismatch")]
    Crc { msg_id: u32 },
    #[error("message id {msg_id} is not in the ardupilotmega dialect")]
    UnknownId { msg_id: u32 },
    #[error("message id {msg_id}: checksum valid but the payload does not decode: {reason}")]
    Undecodable { msg_id: u32, reason: String },
    #[error("truncated frame: {have} of {need} bytes before the stream ended")]
    Truncated { have: usize, need: usize },
}

/// Counts kept by a [`Parser`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParseStats {
    /// Frames with a valid checksum.
    pub frames: u64,
    /// Bytes skipped looking for a start byte (garbage, false starts).
    pub skipped_bytes: u64,
    pub bad_crc: u64,
    pub unknown_id: u64,
    pub truncated: u64,
}

/// Incremental MAVLink 1/2 frame parser over a byte stream or datagrams.
///
/// On a start byte it waits for the length the header announces, then checks the
/// CRC with the message's CRC_EXTRA; on a mismatch it drops only the start byte and
/// looks again, so a real frame hidden behind a false start is still found.
/// MAVLink 2 frames with unknown incompatibility flags are not frames (skipped), as
/// the specification asks.
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
    pos: usize,
    stats: ParseStats,
}

impl Parser {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        // Compact lazily so parsing stays linear in the bytes received.
        if self.pos > 0 && self.pos >= self.buf.len() / 2 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    pub fn stats(&self) -> ParseStats {
        self.stats
    }

    /// Bytes buffered but not yet resolved into a frame or garbage.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The stream ended (disconnect, end of a datagram): a partial frame left is
    /// counted as truncated and discarded; stray bytes are counted as skipped.
    pub fn finish(&mut self) -> Option<BadFrame> {
        let rest = &self.buf[self.pos..];
        let out = match rest.first() {
            Some(&b) if b == STX_V2 || b == STX_V1 => {
                self.stats.truncated += 1;
                Some(BadFrame::Truncated {
                    have: rest.len(),
                    need: frame_len(rest).unwrap_or(rest.len() + 1),
                })
            }
            Some(_) => {
                self.stats.skipped_bytes += rest.len() as u64;
                None
            }
            None => None,
        };
        self.buf.clear();
        self.pos = 0;
        out
    }

    /// Gives up on an incomplete frame at the head of the buffer (the line went
    /// quiet before its announced length arrived: a false start in garbage, or a
    /// frame cut short): skips its start byte, so the bytes after it are searched
    /// again. True if there was one.
    pub fn abandon_partial(&mut self) -> bool {
        match self.buf.get(self.pos) {
            Some(&b) if b == STX_V2 || b == STX_V1 => {
                self.skip_start_byte();
                true
            }
            _ => false,
        }
    }

    /// The next frame, a dropped one, or `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame, BadFrame>> {
        loop {
            let rest = &self.buf[self.pos..];
            let skip = rest
                .iter()
                .position(|&b| b == STX_V2 || b == STX_V1)
                .unwrap_or(rest.len());
            self.stats.skipped_bytes += skip as u64;
            self.pos += skip;
            let rest = &self.buf[self.pos..];
            if rest.is_empty() {
                return None;
            }
            if rest[0] == STX_V2 && rest.len() >= 3 && rest[2] & !IFLAG_SIGNED != 0 {
                self.skip_start_byte();
                continue;
            }
            let len = frame_len(rest)?;
            if rest.len() < len {
                return None;
            }
            let frame = &rest[..len];
            let (version, msg_id, header, crc_end) = if frame[0] == STX_V2 {
                let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
                let header = MavHeader {
                    sequence: frame[4],
                    system_id: frame[5] as u32,
                    component_id: frame[6],
                };
                (
                    MavlinkVersion::V2,
                    id,
                    header,
                    1 + V2_HEADER_LEN + frame[1] as usize,
                )
            } else {
                let header = MavHeader {
                    sequence: frame[2],
                    system_id: frame[3] as u32,
                    component_id: frame[4],
                };
                (
                    MavlinkVersion::V1,
                    frame[5] as u32,
                    header,
                    1 + V1_HEADER_LEN + frame[1] as usize,
                )
            };
            let found = u16::from_le_bytes([frame[crc_end], frame[crc_end + 1]]);
            let computed =
                mavlink::calculate_crc(&frame[1..crc_end], MavMessage::extra_crc(msg_id));
            if found != computed {
                self.skip_start_byte();
                // An id outside the dialect has no CRC_EXTRA, so its checksum cannot
                // match; say which it was.
                if MavMessage::default_message_from_id(msg_id).is_none() {
                    self.stats.unknown_id += 1;
                    return Some(Err(BadFrame::UnknownId { msg_id }));
                }
                self.stats.bad_crc += 1;
                return Some(Err(BadFrame::Crc { msg_id }));
            }
            let signed = version == MavlinkVersion::V2 && frame[2] & IFLAG_SIGNED != 0;
            let raw: Arc<[u8]> = Arc::from(frame);
            self.pos += len;
            self.stats.frames += 1;
            return Some(Ok(Frame {
                version,
                header,
                msg_id,
                signed,
                raw,
            }));
        }
    }

    fn skip_start_byte(&mut self) {
        self.pos += 1;
        self.stats.skipped_bytes += 1;
    }
}

/// Total length of the frame starting at `rest[0]`, once enough header is present.
fn frame_len(rest: &[u8]) -> Option<usize> {
    match rest.first()? {
        &STX_V2 => {
            let header = rest.get(..3)?;
            let sig = if header[2] & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            Some(1 + V2_HEADER_LEN + header[1] as usize + 2 + sig)
        }
        _ => Some(1 + V1_HEADER_LEN + *rest.get(1)? as usize + 2),
    }
}

impl Frame {
    /// The payload bytes (MAVLink 2 payloads may be truncated of trailing zeros).
    pub fn payload(&self) -> &[u8] {
        let (start, len) = match self.version {
            MavlinkVersion::V2 => (1 + V2_HEADER_LEN, self.raw[1] as usize),
            MavlinkVersion::V1 => (1 + V1_HEADER_LEN, self.raw[1] as usize),
        };
        &self.raw[start..start + len]
    }

    /// Decodes the message.
    pub fn decode(&self) -> Result<MavMessage, BadFrame> {
        MavMessage::parse(self.version, self.msg_id, self.payload()).map_err(|e| match e {
            mavlink::error::ParserError::UnknownMessage { id } => {
                BadFrame::UnknownId { msg_id: id }
            }
            other => BadFrame::Undecodable {
                msg_id: self.msg_id,
                reason: other.to_string(),
            },
        })
    }
}

/// Encodes `msg` as a MAVLink 2 frame; signed (trailer filled) when a signer is given.
/// `header.system_id` must be at most 255 (MAVLink has 8-bit system ids).
pub fn encode_v2(header: MavHeader, msg: &MavMessage, signer: Option<&mut Signer>) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    match signer {
        Some(signer) => {
            raw.serialize_message_for_signing(header, msg);
            let mut out = raw.raw_bytes().to_vec();
            signer.sign(&mut out);
            out
        }
        None => {
            raw.serialize_message(header, msg);
            raw.raw_bytes().to_vec()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavType};

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        })
    }

    fn hdr(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: seq,
        }
    }

    fn all(p: &mut Parser) -> Vec<Result<Frame, BadFrame>> {
        std::iter::from_fn(|| p.next_frame()).collect()
    }

    #[test]
    fn frames_split_anywhere_come_out_whole() {
        let mut bytes = Vec::new();
        for seq in 0..5 {
            bytes.extend(encode_v2(hdr(seq), &heartbeat(), None));
        }
        for chunk in [1, 2, 3, 7, 64] {
            let mut p = Parser::new();
            let mut got = Vec::new();
            for c in bytes.chunks(chunk) {
                p.push(c);
                got.extend(all(&mut p));
            }
            let seqs: Vec<u8> = got
                .iter()
                .map(|f| f.as_ref().unwrap().header.sequence)
                .collect();
            assert_eq!(seqs, vec![0, 1, 2, 3, 4], "chunk {chunk}");
            assert_eq!(p.stats().skipped_bytes, 0);
            let f = got[0].as_ref().unwrap();
            assert!(matches!(f.decode(), Ok(MavMessage::HEARTBEAT(_))));
        }
    }

    #[test]
    fn garbage_and_false_starts_are_skipped_and_counted() {
        let frame = encode_v2(hdr(7), &heartbeat(), None);
        let mut bytes = b"hello".to_vec();
        bytes.extend(&frame);
        // A false MAVLink 1 start announcing 3 bytes of payload, then a frame.
        bytes.extend([STX_V1, 3, 0, 0, 0]);
        bytes.extend(&frame);
        // A corrupted copy (one payload byte flipped).
        let mut bad = frame.clone();
        bad[12] ^= 0x40;
        bytes.extend(&bad);
        bytes.extend(&frame);
        let mut p = Parser::new();
        p.push(&bytes);
        let got = all(&mut p);
        let good = got.iter().filter(|r| r.is_ok()).count();
        assert_eq!(good, 3);
        assert!(got.contains(&Err(BadFrame::Crc { msg_id: 0 })));
        assert!(p.stats().skipped_bytes >= 5 + 5 + bad.len() as u64);
        assert_eq!(p.stats().frames, 3);
        assert!(p.stats().bad_crc >= 2);
    }

    #[test]
    fn unknown_ids_and_truncation_are_counted() {
        // A MAVLink 2 frame of another dialect: id 0xABCDE, its own CRC_EXTRA.
        let mut f = vec![STX_V2, 2, 0, 0, 0, 1, 1, 0xDE, 0xBC, 0x0A, 9, 9];
        let crc = mavlink::calculate_crc(&f[1..], 42);
        f.extend(crc.to_le_bytes());
        let mut p = Parser::new();
        p.push(&f);
        assert_eq!(
            p.next_frame(),
            Some(Err(BadFrame::UnknownId { msg_id: 0xABCDE }))
        );
        assert_eq!(p.stats().unknown_id, 1);
        let frame = encode_v2(hdr(1), &heartbeat(), None);
        p.push(&frame[..frame.len() - 3]);
        assert_eq!(p.next_frame(), None);
        assert!(matches!(p.finish(), Some(BadFrame::Truncated { .. })));
        assert_eq!(p.stats().truncated, 1);
        // The parser is usable after finish().
        p.push(&frame);
        assert!(matches!(p.next_frame(), Some(Ok(_))));
    }

    #[test]
    fn mavlink1_frames_parse() {
        let mut raw = mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(hdr(3), &heartbeat());
        let mut p = Parser::new();
        p.push(raw.raw_bytes());
        let f = p.next_frame().unwrap().unwrap();
        assert_eq!(f.version, MavlinkVersion::V1);
        assert_eq!(f.header, hdr(3));
        assert!(matches!(f.decode(), Ok(MavMessage::HEARTBEAT(_))));
    }

    /// Seeded xorshift: the garbage is the same on every run.
    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn every_frame_survives_random_garbage_full_of_start_bytes() {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut bytes = Vec::new();
        let n = 300;
        for seq in 0..n {
            let len = (xorshift(&mut rng) % 64) as usize;
            for _ in 0..len {
                // One byte in four a start byte: many false starts.
                let r = xorshift(&mut rng);
                bytes.push(match r % 8 {
                    0 => STX_V2,
                    1 => STX_V1,
                    _ => (r >> 8) as u8,
                });
            }
            bytes.extend(encode_v2(hdr(seq as u8), &heartbeat(), None));
        }
        // Trailing quiet bytes (no start byte) settle a false start left waiting for
        // its announced length; a real link gets them from the next frames.
        bytes.extend([0u8; MAX_FRAME_LEN]);
        let mut p = Parser::new();
        let mut got = 0;
        for chunk in bytes.chunks(37) {
            p.push(chunk);
            got += all(&mut p).iter().filter(|r| r.is_ok()).count();
        }
        // A false start passes the 16-bit CRC by chance about once in 65536: none
        // does in this seeded stream, so every real frame comes out.
        assert_eq!(got, n);
        assert_eq!(p.stats().frames, n as u64);
        assert!(p.stats().bad_crc > 50, "{:?}", p.stats());
    }

    #[test]
    fn a_frame_behind_an_unfinished_false_start_is_found_when_abandoned() {
        // A false MAVLink 2 start announcing 200 bytes, then a real frame, then quiet.
        let mut bytes = vec![STX_V2, 200, 0];
        bytes.extend(encode_v2(hdr(3), &heartbeat(), None));
        let mut p = Parser::new();
        p.push(&bytes);
        assert!(p.next_frame().is_none(), "waiting for the announced length");
        assert!(p.abandon_partial());
        let f = p.next_frame().unwrap().unwrap();
        assert_eq!(f.header.sequence, 3);
        assert!(!p.abandon_partial());
        assert_eq!(p.stats().skipped_bytes, 3);
    }

    impl PartialEq for Frame {
        fn eq(&self, other: &Self) -> bool {
            self.raw == other.raw
        }
    }
}
