//! Helpers shared by the fuzz targets: arbitrary bytes as a sequence of MAVLink
//! messages (and the seed corpora's encoding of real ones).
//!
//! A sequence is records `[selector, len, payload[len]]`. The selector picks a
//! message id from [`IDS`] (the messages the autopilot and the companion handle),
//! or, for selectors past the list, takes the next three bytes as any 24-bit id;
//! the payload is decoded as that message's MAVLink 2 payload (zero-extended as on
//! the wire). Records whose payload does not decode (an enum value out of range) are
//! skipped, as a receiver drops them.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavlinkVersion, Message};

/// Message names the selector indexes, in order.
pub const NAMES: &[&str] = &[
    "HEARTBEAT",
    "SET_MODE",
    "COMMAND_LONG",
    "COMMAND_INT",
    "COMMAND_ACK",
    "PARAM_SET",
    "PARAM_REQUEST_READ",
    "PARAM_REQUEST_LIST",
    "PARAM_VALUE",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "REQUEST_DATA_STREAM",
    "FILE_TRANSFER_PROTOCOL",
    "FOLLOW_TARGET",
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "GPS_RAW_INT",
    "SYSTEM_TIME",
    "TIMESYNC",
    "HOME_POSITION",
    "STATUSTEXT",
    "SETUP_SIGNING",
    "EXTENDED_SYS_STATE",
    "POSITION_TARGET_GLOBAL_INT",
    "MISSION_CURRENT",
];

/// The ids of [`NAMES`].
pub fn ids() -> Vec<u32> {
    NAMES
        .iter()
        .map(|n| MavMessage::message_id_from_name(n).expect("a message of the dialect"))
        .collect()
}

/// One decoded record: the sender's system and component ids and the message.
#[derive(Debug, Clone)]
pub struct Record {
    pub sysid: u8,
    pub compid: u8,
    pub msg: MavMessage,
}

/// Splits `data` into records (see the module documentation). Records are
/// `[selector, sender, len, payload]`: `sender` bit 7 set means the GCS (255/190),
/// else system id `sender & 0x7f` component 1.
pub fn messages(data: &[u8], ids: &[u32]) -> Vec<Record> {
    let mut out = Vec::new();
    let mut rest = data;
    while rest.len() >= 3 {
        let (sel, sender, len) = (rest[0] as usize, rest[1], rest[2] as usize);
        rest = &rest[3..];
        let id = match ids.get(sel) {
            Some(&id) => id,
            None => {
                if rest.len() < 3 {
                    break;
                }
                let id = u32::from_le_bytes([rest[0], rest[1], rest[2], 0]);
                rest = &rest[3..];
                id
            }
        };
        let len = len.min(rest.len());
        let (payload, tail) = rest.split_at(len);
        rest = tail;
        let (sysid, compid) = if sender & 0x80 != 0 {
            (255, 190)
        } else {
            (sender & 0x7f, 1)
        };
        if let Ok(msg) = MavMessage::parse(MavlinkVersion::V2, id, payload) {
            out.push(Record { sysid, compid, msg });
        }
    }
    out
}

/// The record encoding of `msg` from `sender` (see [`messages`]), for seed corpora.
pub fn record(msg: &MavMessage, sender: u8, ids: &[u32]) -> Vec<u8> {
    let sel = ids
        .iter()
        .position(|&i| i == msg.message_id())
        .expect("a message of NAMES");
    let mut payload = [0u8; 255];
    let n = msg.ser(MavlinkVersion::V2, &mut payload);
    let mut out = vec![sel as u8, sender, n as u8];
    out.extend_from_slice(&payload[..n]);
    out
}
