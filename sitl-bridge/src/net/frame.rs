//! MAVLink framing on a byte stream: finding frames among arbitrary bytes,
//! checking them, decoding them, and encoding outgoing MAVLink 2 frames.
//!
//! The decoder never panics and never gives up on a stream: bytes that are not
//! part of a valid frame are skipped one at a time (so a frame marker inside
//! garbage cannot hide the real frame behind it) and counted in
//! [`DecodeStats`].

// The mission protocol's superseded MISSION_ITEM / MISSION_REQUEST carry
// mission_type too, and ground stations still send them.
#![allow(deprecated)]

use std::marker::PhantomData;

use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA,
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MavCmd, MavMessage, MavResult, STATUSTEXT_DATA,
};
use mavlink::{
    MAV_STX, MAV_STX_V2, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, MessageData,
};

use crate::autopilot::{RxExt, WireExt};

/// MAVLink 1 header length after the marker: len, seq, sys, comp, msgid.
const V1_HEADER_LEN: usize = 5;
/// MAVLink 2 header length after the marker: len, incompat, compat, seq, sys, comp,
/// msgid (3 bytes).
const V2_HEADER_LEN: usize = 9;
const CHECKSUM_LEN: usize = 2;
/// MAVLink 2 signature: link id, 6-byte timestamp, 6-byte signature.
const SIGNATURE_LEN: usize = 13;
/// The only incompatibility flag the MAVLink 2 standard defines (signed frame).
const IFLAG_SIGNED: u8 = 0x01;
/// Largest frame the decoder waits for (MAVLink 2, full payload, signed).
pub const MAX_FRAME_LEN: usize = 1 + V2_HEADER_LEN + 255 + CHECKSUM_LEN + SIGNATURE_LEN;

/// One valid MAVLink frame taken from a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub msg_id: u32,
    /// The frame exactly as received (marker to checksum or signature), for
    /// forwarding unchanged and for the telemetry log.
    pub bytes: Vec<u8>,
    pub message: MavMessage,
}

/// Counts of what the decoder rejected or skipped, since it was created.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames decoded and returned.
    pub frames: u64,
    /// Bytes skipped while looking for a frame marker, and markers that did not
    /// start a valid frame.
    pub skipped_bytes: u64,
    /// Candidate frames whose checksum did not match.
    pub bad_crc: u64,
    /// Candidate frames with a message id the dialect does not know (their
    /// checksum cannot be checked).
    pub unknown_id: u64,
    /// Candidate MAVLink 2 frames with incompatibility flags other than "signed".
    pub bad_flags: u64,
    /// Frames with a good checksum whose payload would not decode (e.g. an enum
    /// value out of range).
    pub bad_payload: u64,
}

impl DecodeStats {
    /// Every rejected candidate frame, whatever the reason.
    pub fn bad_frames(&self) -> u64 {
        self.bad_crc + self.unknown_id + self.bad_flags + self.bad_payload
    }
}

/// A frame with a good checksum whose payload the dialect cannot decode (an
/// enum value it does not know, e.g. COMMAND_ACK for command 11): what a
/// transparent link such as the radio medium still forwards.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub msg_id: u32,
    /// The frame exactly as received.
    pub bytes: Vec<u8>,
}

/// What [`FrameDecoder::next_checked`] finds.
#[derive(Debug, Clone, PartialEq)]
pub enum Checked {
    Frame(Box<Frame>),
    Undecodable(RawFrame),
}

/// Incremental decoder: feed it bytes as they arrive, take frames out.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// Start of the unparsed bytes in `buf`.
    start: usize,
    stats: DecodeStats,
    /// Return checksum-valid frames that do not decode instead of skipping
    /// them (see [`FrameDecoder::keeping_undecodable`]).
    keep_undecodable: bool,
}

enum Candidate {
    /// Not enough bytes yet to judge the candidate at `start`.
    Incomplete,
    /// The candidate at `start` is not a frame: skip its marker byte.
    Reject,
    Frame(Box<Frame>, usize),
    Undecodable(Box<RawFrame>, usize),
}

impl FrameDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// A decoder whose [`FrameDecoder::next_checked`] also returns frames with
    /// a good checksum and an undecodable payload (still counted in
    /// `bad_payload`), whole, for links that forward bytes unchanged.
    pub fn keeping_undecodable() -> Self {
        Self {
            keep_undecodable: true,
            ..Self::default()
        }
    }

    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        // Compact before growing so the buffer stays about one frame long.
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete, valid frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            match self.next_checked()? {
                Checked::Frame(f) => return Some(*f),
                Checked::Undecodable(_) => {}
            }
        }
    }

    /// The next complete frame with a good checksum, decoded or (with
    /// [`FrameDecoder::keeping_undecodable`]) not, or `None` until more bytes
    /// arrive.
    pub fn next_checked(&mut self) -> Option<Checked> {
        loop {
            let pending = &self.buf[self.start..];
            let Some(offset) = pending
                .iter()
                .position(|&b| b == MAV_STX || b == MAV_STX_V2)
            else {
                self.stats.skipped_bytes += pending.len() as u64;
                self.buf.clear();
                self.start = 0;
                return None;
            };
            self.stats.skipped_bytes += offset as u64;
            self.start += offset;
            match self.candidate() {
                Candidate::Incomplete => return None,
                Candidate::Reject => {
                    self.stats.skipped_bytes += 1;
                    self.start += 1;
                }
                Candidate::Frame(frame, len) => {
                    self.start += len;
                    self.stats.frames += 1;
                    return Some(Checked::Frame(frame));
                }
                Candidate::Undecodable(raw, len) => {
                    self.start += len;
                    return Some(Checked::Undecodable(*raw));
                }
            }
        }
    }

    /// Judges the candidate frame whose marker is at `self.start`.
    fn candidate(&mut self) -> Candidate {
        let c = &self.buf[self.start..];
        let v2 = c[0] == MAV_STX_V2;
        let header_len = if v2 { V2_HEADER_LEN } else { V1_HEADER_LEN };
        if c.len() < 1 + header_len {
            return Candidate::Incomplete;
        }
        let payload_len = usize::from(c[1]);
        let mut signature_len = 0;
        if v2 {
            let incompat = c[2];
            if incompat & !IFLAG_SIGNED != 0 {
                self.stats.bad_flags += 1;
                return Candidate::Reject;
            }
            if incompat & IFLAG_SIGNED != 0 {
                signature_len = SIGNATURE_LEN;
            }
        }
        let crc_end = 1 + header_len + payload_len;
        let frame_len = crc_end + CHECKSUM_LEN + signature_len;
        if c.len() < frame_len {
            return Candidate::Incomplete;
        }
        let (seq, sys, comp, msg_id) = if v2 {
            let id = u32::from_le_bytes([c[7], c[8], c[9], 0]);
            (c[4], c[5], c[6], id)
        } else {
            (c[2], c[3], c[4], u32::from(c[5]))
        };
        // Unknown ids have no CRC_EXTRA to check against: the frame cannot be
        // trusted, as in ArduPilot's parser.
        if MavMessage::default_message_from_id(msg_id).is_none() {
            self.stats.unknown_id += 1;
            return Candidate::Reject;
        }
        let extra = MavMessage::extra_crc(msg_id);
        let expected = u16::from_le_bytes([c[crc_end], c[crc_end + 1]]);
        if mavlink::calculate_crc(&c[1..crc_end], extra) != expected {
            self.stats.bad_crc += 1;
            return Candidate::Reject;
        }
        let version = if v2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        let payload = &c[1 + header_len..crc_end];
        let header = MavHeader {
            system_id: u32::from(sys),
            component_id: comp,
            sequence: seq,
        };
        let message = match MavMessage::parse(version, msg_id, payload) {
            Ok(m) => m,
            Err(_) => {
                self.stats.bad_payload += 1;
                if self.keep_undecodable {
                    let raw = RawFrame {
                        version,
                        header,
                        msg_id,
                        bytes: c[..frame_len].to_vec(),
                    };
                    return Candidate::Undecodable(Box::new(raw), frame_len);
                }
                return Candidate::Reject;
            }
        };
        let frame = Frame {
            version,
            header,
            msg_id,
            bytes: c[..frame_len].to_vec(),
            message,
        };
        Candidate::Frame(Box::new(frame), frame_len)
    }
}

/// Encodes one message as an unsigned MAVLink 2 frame.
pub fn encode_v2(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

/// Encodes a COMMAND_ACK as a MAVLink 2 frame with a raw command id, for ids the
/// typed `MavCmd` cannot hold (ArduCopter acknowledges the SET_MODE message with
/// command 11), addressed to nobody in particular (target 0/0).
pub fn encode_v2_command_ack(header: MavHeader, command_id: u16, result: MavResult) -> Vec<u8> {
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        result,
    });
    encode_v2_ext(
        header,
        &ack,
        Some(WireExt::CommandAck {
            command_id,
            target_system: 0,
            target_component: 0,
        }),
    )
}

/// Encodes one message as an unsigned MAVLink 2 frame with the fields the typed
/// dialect leaves out ([`WireExt`]: MAVLink 2 extension fields, a raw COMMAND_ACK
/// command id). Without `ext` this is [`encode_v2`].
pub fn encode_v2_ext(header: MavHeader, msg: &MavMessage, ext: Option<WireExt>) -> Vec<u8> {
    let Some(ext) = ext else {
        return encode_v2(header, msg);
    };
    // The base payload at full length (MAVLink 1 does not drop trailing zeros),
    // then the extension fields in the XML's order.
    let mut payload = vec![0u8; 255];
    let base_len = msg.ser(MavlinkVersion::V1, &mut payload);
    payload.truncate(base_len);
    match (msg, ext) {
        (
            MavMessage::COMMAND_ACK(_),
            WireExt::CommandAck {
                command_id,
                target_system,
                target_component,
            },
        ) => {
            payload[..2].copy_from_slice(&command_id.to_le_bytes());
            // progress (u8), result_param2 (i32), target_system, target_component.
            payload.extend_from_slice(&[0, 0, 0, 0, 0, target_system, target_component]);
            raw_v2::<COMMAND_ACK_DATA>(header, payload)
        }
        (MavMessage::STATUSTEXT(_), WireExt::StatusText { id, chunk_seq }) => {
            payload.extend_from_slice(&id.to_le_bytes());
            payload.push(chunk_seq);
            raw_v2::<STATUSTEXT_DATA>(header, payload)
        }
        (m, WireExt::MissionType(t)) => {
            payload.push(t);
            match m {
                MavMessage::MISSION_ACK(_) => raw_v2::<MISSION_ACK_DATA>(header, payload),
                MavMessage::MISSION_COUNT(_) => raw_v2::<MISSION_COUNT_DATA>(header, payload),
                MavMessage::MISSION_REQUEST_INT(_) => {
                    raw_v2::<MISSION_REQUEST_INT_DATA>(header, payload)
                }
                MavMessage::MISSION_REQUEST(_) => raw_v2::<MISSION_REQUEST_DATA>(header, payload),
                MavMessage::MISSION_ITEM_INT(_) => raw_v2::<MISSION_ITEM_INT_DATA>(header, payload),
                MavMessage::MISSION_ITEM(_) => raw_v2::<MISSION_ITEM_DATA>(header, payload),
                // No mission_type field: the typed message as it is.
                _ => encode_v2(header, msg),
            }
        }
        // An extension that does not belong to this message: the typed message.
        _ => encode_v2(header, msg),
    }
}

fn raw_v2<M: MessageData>(header: MavHeader, payload: Vec<u8>) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(
        header,
        &RawPayload::<M> {
            payload,
            kind: PhantomData,
        },
    );
    raw.raw_bytes().to_vec()
}

/// A payload already laid out as on the wire, sent under message `M`'s id and
/// CRC extra.
struct RawPayload<M> {
    payload: Vec<u8>,
    kind: PhantomData<M>,
}

impl<M: MessageData> MessageData for RawPayload<M> {
    type Message = M::Message;
    const ID: u32 = M::ID;
    const NAME: &'static str = M::NAME;
    const EXTRA_CRC: u8 = M::EXTRA_CRC;
    const ENCODED_LEN: usize = M::ENCODED_LEN;

    fn ser(&self, version: MavlinkVersion, payload: &mut [u8]) -> usize {
        let n = self.payload.len().min(payload.len());
        payload[..n].copy_from_slice(&self.payload[..n]);
        match version {
            // MAVLink 2 drops trailing zero bytes, keeping at least one.
            MavlinkVersion::V2 => payload[..n]
                .iter()
                .rposition(|&b| b != 0)
                .map_or(1, |i| i + 1),
            MavlinkVersion::V1 => n,
        }
    }

    fn deser(
        _version: MavlinkVersion,
        payload: &[u8],
    ) -> Result<Self, mavlink::error::ParserError> {
        Ok(Self {
            payload: payload.to_vec(),
            kind: PhantomData,
        })
    }
}

/// The byte `offset` of a frame's payload, 0 past its end (MAVLink 2 drops
/// trailing zeros; MAVLink 1 frames carry no extension fields).
fn payload_byte(frame: &Frame, offset: usize) -> u8 {
    let start = match frame.version {
        MavlinkVersion::V1 => 1 + V1_HEADER_LEN,
        MavlinkVersion::V2 => 1 + V2_HEADER_LEN,
    };
    let len = usize::from(frame.bytes.get(1).copied().unwrap_or(0));
    if offset >= len {
        return 0;
    }
    frame.bytes.get(start + offset).copied().unwrap_or(0)
}

impl Frame {
    /// The MAVLink 2 extension fields of this frame that the typed message
    /// leaves out and the autopilot reads: the mission protocol's mission_type.
    pub fn rx_ext(&self) -> RxExt {
        let base = match &self.message {
            MavMessage::MISSION_COUNT(_) => MISSION_COUNT_DATA::ENCODED_LEN,
            MavMessage::MISSION_REQUEST_LIST(_) => MISSION_REQUEST_LIST_DATA::ENCODED_LEN,
            MavMessage::MISSION_CLEAR_ALL(_) => MISSION_CLEAR_ALL_DATA::ENCODED_LEN,
            MavMessage::MISSION_ACK(_) => MISSION_ACK_DATA::ENCODED_LEN,
            MavMessage::MISSION_REQUEST_INT(_) => MISSION_REQUEST_INT_DATA::ENCODED_LEN,
            MavMessage::MISSION_REQUEST(_) => MISSION_REQUEST_DATA::ENCODED_LEN,
            MavMessage::MISSION_ITEM_INT(_) => MISSION_ITEM_INT_DATA::ENCODED_LEN,
            MavMessage::MISSION_ITEM(_) => MISSION_ITEM_DATA::ENCODED_LEN,
            _ => return RxExt::default(),
        };
        RxExt {
            mission_type: payload_byte(self, base),
        }
    }
}

/// Encodes one message as a MAVLink 1 frame (for tests of MAVLink 1 input).
pub fn encode_v1(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = mavlink::MAVLinkV1MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType, PARAM_SET_DATA,
    };
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn param_set() -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 3.5,
            target_system: 1,
            target_component: 1,
            param_id: "WPNAV_SPEED".into(),
            param_type: mavlink::dialects::ardupilotmega::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    fn hdr(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        }
    }

    fn decode_all(d: &mut FrameDecoder) -> Vec<Frame> {
        std::iter::from_fn(|| d.next_frame()).collect()
    }

    #[test]
    fn round_trip_v2_and_v1() {
        let mut d = FrameDecoder::new();
        d.push(&encode_v2(hdr(7), &heartbeat()));
        d.push(&encode_v1(hdr(8), &param_set()));
        let frames = decode_all(&mut d);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].version, MavlinkVersion::V2);
        assert_eq!(frames[0].header, hdr(7));
        assert_eq!(frames[0].message, heartbeat());
        assert_eq!(frames[1].version, MavlinkVersion::V1);
        assert_eq!(frames[1].message, param_set());
        assert_eq!(d.stats().bad_frames(), 0);
    }

    #[test]
    fn frames_split_across_pushes_are_reassembled() {
        let bytes = encode_v2(hdr(1), &param_set());
        let mut d = FrameDecoder::new();
        for b in &bytes[..bytes.len() - 1] {
            d.push(std::slice::from_ref(b));
            assert!(d.next_frame().is_none());
        }
        d.push(&bytes[bytes.len() - 1..]);
        assert_eq!(d.next_frame().map(|f| f.message), Some(param_set()));
    }

    #[test]
    fn garbage_between_frames_is_skipped_and_counted() {
        let mut d = FrameDecoder::new();
        d.push(b"hello");
        d.push(&encode_v2(hdr(1), &heartbeat()));
        // A stray marker with a plausible header, then a frame.
        d.push(&[0xFD, 3, 0, 0, 1, 1, 1, 0, 0, 0, 1, 2, 3, 0xAA, 0xBB, 0x00]);
        d.push(&encode_v2(hdr(2), &param_set()));
        let mut corrupted = encode_v2(hdr(3), &heartbeat());
        let n = corrupted.len();
        corrupted[n - 3] ^= 0x55; // payload byte: the checksum no longer matches
        d.push(&corrupted);
        d.push(&encode_v2(hdr(4), &heartbeat()));
        let frames = decode_all(&mut d);
        let seqs: Vec<u8> = frames.iter().map(|f| f.header.sequence).collect();
        assert_eq!(seqs, vec![1, 2, 4]);
        let s = d.stats();
        assert!(s.bad_crc >= 2, "stray marker and corrupted frame: {s:?}");
        assert!(s.skipped_bytes >= 5, "{s:?}");
    }

    #[test]
    fn unknown_message_id_is_counted() {
        let mut bytes = encode_v2(hdr(1), &heartbeat());
        // Message id 0xFFFFFF is not in the dialect.
        bytes[7] = 0xFF;
        bytes[8] = 0xFF;
        bytes[9] = 0xFF;
        let mut d = FrameDecoder::new();
        d.push(&bytes);
        d.push(&encode_v2(hdr(2), &heartbeat()));
        let frames = decode_all(&mut d);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].header.sequence, 2);
        assert_eq!(d.stats().unknown_id, 1);
    }

    /// Random bytes with real frames mixed in: nothing panics, every frame that
    /// was not overwritten comes out, and the buffer stays bounded. Fixed seed;
    /// the check on recovered frames is exact because frames are never cut.
    #[test]
    fn random_bytes_never_panic_and_frames_survive() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_f00d);
        let mut d = FrameDecoder::new();
        let mut sent = 0u64;
        let mut got = 0u64;
        for round in 0..2000u32 {
            let n = rng.random_range(0..300usize);
            let mut junk: Vec<u8> = (0..n).map(|_| rng.random::<u8>()).collect();
            // Make markers common so the candidate checks get exercised.
            for b in junk.iter_mut() {
                if rng.random_bool(0.05) {
                    *b = if rng.random_bool(0.5) {
                        MAV_STX
                    } else {
                        MAV_STX_V2
                    };
                }
            }
            d.push(&junk);
            got += decode_all(&mut d).len() as u64;
            if round % 3 == 0 {
                // Junk may have left an incomplete candidate that swallows part
                // of this frame; that costs at most this frame.
                d.push(&encode_v2(hdr((round % 256) as u8), &heartbeat()));
                sent += 1;
            }
            got += decode_all(&mut d).len() as u64;
            assert!(
                d.buf.len() <= MAX_FRAME_LEN + 600,
                "buffer grows: {}",
                d.buf.len()
            );
        }
        // Random junk rarely forms a valid frame (16-bit CRC), and a frame is
        // lost only when a junk marker's declared length reaches into it.
        assert!(got >= sent * 8 / 10, "recovered {got} of {sent} frames");
        assert!(got <= sent + 5, "junk decoded as frames: {got} of {sent}");
        assert!(d.stats().bad_frames() > 0);
    }

    /// The payload of a MAVLink 2 frame (after the 10-byte header).
    fn payload_of(bytes: &[u8]) -> &[u8] {
        &bytes[10..10 + usize::from(bytes[1])]
    }

    #[test]
    fn extension_fields_go_on_the_wire_and_come_back() {
        use mavlink::dialects::ardupilotmega::{MavMissionResult, MavSeverity};
        let h = hdr(3);
        // COMMAND_ACK: command, result, progress, result_param2, target sys/comp.
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_ACCEPTED,
        });
        let ext = WireExt::CommandAck {
            command_id: 400,
            target_system: 245,
            target_component: 158,
        };
        let bytes = encode_v2_ext(h, &ack, Some(ext));
        assert_eq!(
            payload_of(&bytes),
            &[0x90, 0x01, 0, 0, 0, 0, 0, 0, 245, 158]
        );
        let mut d = FrameDecoder::new();
        d.push(&bytes);
        let f = d.next_frame().expect("a valid COMMAND_ACK frame");
        assert_eq!(f.message, ack, "the checksum covers the extension");

        // MISSION_ACK with mission_type 1 (fence): the decoder reads it back.
        let mack = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: 245,
            target_component: 158,
            mavtype: MavMissionResult::MAV_MISSION_UNSUPPORTED,
        });
        let bytes = encode_v2_ext(h, &mack, Some(WireExt::MissionType(1)));
        assert_eq!(payload_of(&bytes), &[245, 158, 3, 1]);
        d.push(&bytes);
        let f = d.next_frame().expect("a valid MISSION_ACK frame");
        assert_eq!(f.message, mack);
        assert_eq!(f.rx_ext(), RxExt { mission_type: 1 });
        // Without the extension (trailing zero dropped) the type is the mission.
        d.push(&encode_v2(h, &mack));
        assert_eq!(d.next_frame().map(|f| f.rx_ext()), Some(RxExt::default()));
        // MAVLink 1 frames carry no extensions.
        d.push(&encode_v1(h, &mack));
        assert_eq!(d.next_frame().map(|f| f.rx_ext()), Some(RxExt::default()));

        // STATUSTEXT: severity, text[50], id (u16), chunk_seq.
        let st = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_INFO,
            text: "abc".into(),
        });
        let bytes = encode_v2_ext(
            h,
            &st,
            Some(WireExt::StatusText {
                id: 0x0102,
                chunk_seq: 3,
            }),
        );
        let p = payload_of(&bytes);
        assert_eq!(p.len(), 54);
        assert_eq!(&p[1..4], b"abc");
        assert_eq!(&p[51..], &[0x02, 0x01, 3]);
        d.push(&bytes);
        assert_eq!(d.next_frame().map(|f| f.message), Some(st.clone()));
        // No extension: exactly the typed encoding.
        assert_eq!(encode_v2_ext(h, &st, None), encode_v2(h, &st));
    }

    #[test]
    fn raw_command_ack_carries_an_id_the_typed_enum_cannot() {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 9,
        };
        let bytes = encode_v2_command_ack(header, 11, MavResult::MAV_RESULT_ACCEPTED);
        // Payload truncated to its last non-zero byte: just the 0x0b of command 11.
        assert_eq!(bytes[1], 1, "payload length");
        assert_eq!(&bytes[7..10], &[77, 0, 0], "message id COMMAND_ACK");
        assert_eq!(bytes[10], 11);
        // A checksum-checking reader takes the frame as COMMAND_ACK; the typed
        // decoder refuses command 11 as a payload it cannot decode, and skips it.
        let mut d = FrameDecoder::new();
        d.push(&bytes);
        assert!(d.next_frame().is_none());
        assert_eq!(d.stats().bad_payload, 1, "good checksum, undecodable enum");
        assert_eq!(d.stats().bad_crc, 0);

        // A transparent link's decoder hands it over whole, and goes on.
        let mut d = FrameDecoder::keeping_undecodable();
        d.push(&bytes);
        d.push(&encode_v2(hdr(4), &heartbeat()));
        match d.next_checked() {
            Some(Checked::Undecodable(raw)) => {
                assert_eq!(raw.bytes, bytes);
                assert_eq!((raw.msg_id, raw.header), (77, header));
            }
            other => panic!("expected the undecodable ACK, got {other:?}"),
        }
        assert!(matches!(d.next_checked(), Some(Checked::Frame(f)) if f.header.sequence == 4));
        assert_eq!((d.stats().bad_payload, d.stats().skipped_bytes), (1, 0));

        let denied = encode_v2_command_ack(header, 11, MavResult::MAV_RESULT_DENIED);
        assert_eq!(denied[1], 3, "command and a non-zero result");
        assert_eq!(denied[12], MavResult::MAV_RESULT_DENIED as u8);
    }
}
