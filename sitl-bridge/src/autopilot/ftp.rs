//! MAVLink FTP (FILE_TRANSFER_PROTOCOL) for the one file a ground station asks an
//! ArduPilot for at connect: `@PARAM/param.pck`, every parameter in ArduPilot's
//! packed format. MAVProxy and QGroundControl try it first and fall back to
//! PARAM_REQUEST_LIST only after it goes unanswered (13 s in MAVProxy).
//!
//! As ArduPilot's `GCS_MAVLINK::ftp_worker` (libraries/GCS_MAVLink/GCS_FTP.cpp):
//! the reply carries the request's sequence number + 1, its session and opcode
//! (`req_opcode`), Ack (128) or Nack (129, data[0] = error code); OpenFileRO
//! answers with the file size; BurstReadFile streams consecutive Acks (offset
//! advancing, sequence + 1 each) and ends with a Nack EndOfFile at the end of
//! the file; TerminateSession and ResetSessions close the session. There is no
//! file system here: every other path is FileNotFound and every write-type
//! operation Fail, at once.
//!
//! The file (AP_Filesystem_Param.cpp, read with MAVProxy's `param_ftp.py`): a
//! header `u16 magic` (0x671b, 0x671c with defaults), `u16 num_params`, `u16
//! total_params`, then per parameter one byte `type | flags << 4` (type 1 INT8,
//! 2 INT16, 3 INT32, 4 FLOAT; flag 1: a default follows), one byte `common_len
//! | (name_len − 1) << 4` (`common_len` leading bytes shared with the previous
//! name, `name_len` new ones), the new name bytes, the value and, when flagged,
//! the default, all little-endian. `?withdefaults=1` asks for the defaults; a
//! default is sent where it differs from the value, as ArduPilot does.

use mavlink::dialects::ardupilotmega::{FILE_TRANSFER_PROTOCOL_DATA, MavMessage};

use super::params::{ParamKind, ParamTable};
use super::{Autopilot, Chan, Dest, Outbox, Peer};

const OP_TERMINATE_SESSION: u8 = 1;
const OP_RESET_SESSIONS: u8 = 2;
const OP_LIST_DIRECTORY: u8 = 3;
const OP_OPEN_FILE_RO: u8 = 4;
const OP_READ_FILE: u8 = 5;
const OP_BURST_READ_FILE: u8 = 15;
const OP_LIST_DIRECTORY_WITH_TIME: u8 = 16;
const OP_ACK: u8 = 128;
const OP_NACK: u8 = 129;

const ERR_FAIL: u8 = 1;
const ERR_INVALID_DATA_SIZE: u8 = 3;
const ERR_INVALID_SESSION: u8 = 4;
const ERR_EOF: u8 = 6;
const ERR_UNKNOWN_COMMAND: u8 = 7;
const ERR_FILE_NOT_FOUND: u8 = 10;

/// Header bytes before the data in the 251-byte payload.
const HDR_LEN: usize = 12;
/// Data bytes one message carries.
const MAX_DATA: usize = 251 - HDR_LEN;
/// Replies one BurstReadFile sends at most before the GCS asks again.
const BURST_PACKETS: usize = 100;

const PARAM_FILE: &[u8] = b"@PARAM/param.pck";
const MAGIC: u16 = 0x671b;
const MAGIC_WITH_DEFAULTS: u16 = 0x671c;

/// One FTP payload, decoded.
#[derive(Debug, Clone, PartialEq)]
struct Op {
    seq: u16,
    session: u8,
    opcode: u8,
    size: u8,
    req_opcode: u8,
    burst_complete: u8,
    offset: u32,
    data: Vec<u8>,
}

impl Op {
    fn parse(p: &[u8; 251]) -> Self {
        let size = p[4];
        let n = usize::from(size).min(MAX_DATA);
        Self {
            seq: u16::from_le_bytes([p[0], p[1]]),
            session: p[2],
            opcode: p[3],
            size,
            req_opcode: p[5],
            burst_complete: p[6],
            offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
            data: p[HDR_LEN..HDR_LEN + n].to_vec(),
        }
    }

    fn payload(&self) -> [u8; 251] {
        let mut p = [0u8; 251];
        p[..2].copy_from_slice(&self.seq.to_le_bytes());
        p[2] = self.session;
        p[3] = self.opcode;
        p[4] = self.size;
        p[5] = self.req_opcode;
        p[6] = self.burst_complete;
        p[8..12].copy_from_slice(&self.offset.to_le_bytes());
        let n = self.data.len().min(MAX_DATA);
        p[HDR_LEN..HDR_LEN + n].copy_from_slice(&self.data[..n]);
        p
    }
}

/// The open read session, if any (one at a time).
#[derive(Debug, Clone, Default)]
pub(crate) struct FtpState {
    session: Option<(u8, Vec<u8>)>,
    /// Requests answered with a Nack since boot.
    naks: u64,
}

/// `@PARAM/param.pck` of `table`, with the defaults when asked for.
pub(crate) fn param_pck(table: &ParamTable, with_defaults: bool) -> Vec<u8> {
    let mut order: Vec<usize> = (0..table.len()).collect();
    order.sort_by_key(|&i| table.defs()[i].name);
    let n = table.len() as u16;
    let magic = if with_defaults {
        MAGIC_WITH_DEFAULTS
    } else {
        MAGIC
    };
    let mut out = Vec::with_capacity(6 + 24 * table.len());
    out.extend_from_slice(&magic.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    let mut last: &[u8] = &[];
    for i in order {
        let Some((d, value)) = table.by_index(i) else {
            continue;
        };
        let name = d.name.as_bytes();
        // At most 15 shared bytes, and at least one new one.
        let common = name
            .iter()
            .zip(last)
            .take_while(|(a, b)| a == b)
            .count()
            .min(15)
            .min(name.len() - 1);
        let new = &name[common..];
        let ptype: u8 = match d.kind {
            ParamKind::Int8 => 1,
            ParamKind::Int16 => 2,
            ParamKind::Int32 => 3,
            ParamKind::Real32 => 4,
        };
        let has_default = with_defaults && d.default != value;
        out.push(ptype | (u8::from(has_default) << 4));
        out.push(common as u8 | (((new.len() - 1) as u8) << 4));
        out.extend_from_slice(new);
        let mut put = |v: f64| match d.kind {
            ParamKind::Int8 => out.push(v as i8 as u8),
            ParamKind::Int16 => out.extend_from_slice(&(v as i16).to_le_bytes()),
            ParamKind::Int32 => out.extend_from_slice(&(v as i32).to_le_bytes()),
            ParamKind::Real32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
        };
        put(value);
        if has_default {
            put(d.default);
        }
        last = name;
    }
    out
}

impl Autopilot {
    pub(super) fn handle_file_transfer(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &FILE_TRANSFER_PROTOCOL_DATA,
        out: &mut Outbox,
    ) {
        let req = Op::parse(&m.payload);
        let mut reply = Op {
            seq: req.seq.wrapping_add(1),
            session: req.session,
            opcode: OP_ACK,
            size: 0,
            req_opcode: req.opcode,
            burst_complete: 0,
            offset: req.offset,
            data: Vec::new(),
        };
        let nak = |reply: &mut Op, code: u8| {
            reply.opcode = OP_NACK;
            reply.size = 1;
            reply.data = vec![code];
        };
        match req.opcode {
            OP_OPEN_FILE_RO => {
                let path = &req.data[..req
                    .data
                    .iter()
                    .position(|&b| b == 0)
                    .unwrap_or(req.data.len())];
                let (file, query) = match path.iter().position(|&b| b == b'?') {
                    Some(q) => (&path[..q], &path[q + 1..]),
                    None => (path, &[][..]),
                };
                if path.is_empty() || path.len() != usize::from(req.size) {
                    nak(&mut reply, ERR_INVALID_DATA_SIZE);
                } else if file != PARAM_FILE {
                    nak(&mut reply, ERR_FILE_NOT_FOUND);
                } else {
                    let with_defaults = query
                        .split(|&b| b == b'&')
                        .any(|kv| kv == b"withdefaults=1");
                    let content = param_pck(&self.params, with_defaults);
                    reply.size = 4;
                    reply.data = (content.len() as u32).to_le_bytes().to_vec();
                    // A new open replaces a session left open.
                    self.ftp.session = Some((req.session, content));
                }
            }
            OP_READ_FILE | OP_BURST_READ_FILE => {
                let Some((session, content)) = &self.ftp.session else {
                    nak(&mut reply, ERR_FILE_NOT_FOUND);
                    return self.ftp_send(chan, peer, reply, out);
                };
                if *session != req.session {
                    nak(&mut reply, ERR_INVALID_SESSION);
                    return self.ftp_send(chan, peer, reply, out);
                }
                let max = match usize::from(req.size) {
                    0 => MAX_DATA,
                    n => n.min(MAX_DATA),
                };
                let packets = if req.opcode == OP_BURST_READ_FILE {
                    BURST_PACKETS
                } else {
                    1
                };
                let content = content.clone();
                let mut offset = req.offset as usize;
                for i in 0..packets {
                    let end = (offset + max).min(content.len());
                    if offset >= content.len() {
                        // The burst (or a read past the end) ends with EOF.
                        nak(&mut reply, ERR_EOF);
                        reply.offset = offset as u32;
                        return self.ftp_send(chan, peer, reply, out);
                    }
                    reply.opcode = OP_ACK;
                    reply.offset = offset as u32;
                    reply.data = content[offset..end].to_vec();
                    reply.size = reply.data.len() as u8;
                    reply.burst_complete =
                        u8::from(req.opcode == OP_BURST_READ_FILE && i == packets - 1);
                    self.ftp_send(chan, peer, reply.clone(), out);
                    reply.seq = reply.seq.wrapping_add(1);
                    offset = end;
                    if req.opcode == OP_READ_FILE {
                        return;
                    }
                }
                return;
            }
            OP_TERMINATE_SESSION => {
                if self
                    .ftp
                    .session
                    .as_ref()
                    .is_some_and(|(s, _)| *s == req.session)
                {
                    self.ftp.session = None;
                } else {
                    nak(&mut reply, ERR_INVALID_SESSION);
                }
            }
            OP_RESET_SESSIONS => self.ftp.session = None,
            // No directories to list; the parameter file is opened by name.
            OP_LIST_DIRECTORY | OP_LIST_DIRECTORY_WITH_TIME => nak(&mut reply, ERR_FILE_NOT_FOUND),
            // Writes, removes, CRCs, renames: no file system to do them on.
            6..=14 => nak(&mut reply, ERR_FAIL),
            _ => nak(&mut reply, ERR_UNKNOWN_COMMAND),
        }
        self.ftp_send(chan, peer, reply, out);
    }

    fn ftp_send(&mut self, chan: Chan, peer: Peer, reply: Op, out: &mut Outbox) {
        if reply.opcode == OP_NACK {
            self.ftp.naks += 1;
        }
        out.push(
            Dest::Chan(chan),
            MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: peer.sysid,
                target_component: peer.compid,
                payload: reply.payload(),
            }),
        );
    }

    /// MAVLink FTP requests refused (Nack) since boot.
    pub fn ftp_naks(&self) -> u64 {
        self.ftp.naks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::GeoPoint;
    use mavlink::MavHeader;

    /// Reads a param.pck back as MAVProxy's `param_ftp.ftp_param_decode` does:
    /// (name, value, default).
    fn decode(data: &[u8]) -> (u16, Vec<(String, f64, f64)>) {
        let magic = u16::from_le_bytes([data[0], data[1]]);
        let with_defaults = magic == MAGIC_WITH_DEFAULTS;
        assert!(magic == MAGIC || with_defaults, "magic {magic:#x}");
        let total = u16::from_le_bytes([data[4], data[5]]);
        let mut rest = &data[6..];
        let mut last = Vec::<u8>::new();
        let mut out = Vec::new();
        while !rest.is_empty() {
            let (ptype, flags) = (rest[0] & 0x0f, rest[0] >> 4);
            let name_len = usize::from(rest[1] >> 4) + 1;
            let common = usize::from(rest[1] & 0x0f);
            let mut name = last[..common].to_vec();
            name.extend_from_slice(&rest[2..2 + name_len]);
            rest = &rest[2 + name_len..];
            let width = match ptype {
                1 => 1,
                2 => 2,
                3 | 4 => 4,
                t => panic!("bad type {t}"),
            };
            let read = |b: &[u8]| -> f64 {
                match ptype {
                    1 => f64::from(b[0] as i8),
                    2 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    3 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    _ => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                }
            };
            let value = read(rest);
            rest = &rest[width..];
            let default = if with_defaults && flags & 1 != 0 {
                let d = read(rest);
                rest = &rest[width..];
                d
            } else {
                value
            };
            out.push((String::from_utf8(name.clone()).unwrap(), value, default));
            last = name;
        }
        (total, out)
    }

    fn ap() -> Autopilot {
        let home = GeoPoint {
            lat_deg: -35.363262,
            lon_deg: 149.165237,
            alt_m: 584.0,
        };
        Autopilot::new(1, home, 2, ParamTable::autopilot_only())
    }

    fn requester() -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        }
    }

    fn ftp(ap: &mut Autopilot, op: Op) -> Vec<Op> {
        let mut out = Outbox::new();
        let msg = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload: op.payload(),
        });
        ap.handle_msg(0, &requester(), &msg, 1.0, &mut out);
        out.drain()
            .map(|(d, m)| {
                assert_eq!(d, Dest::Chan(0));
                let MavMessage::FILE_TRANSFER_PROTOCOL(f) = m else {
                    panic!("{m:?}")
                };
                assert_eq!((f.target_system, f.target_component), (255, 190));
                Op::parse(&f.payload)
            })
            .collect()
    }

    fn req(seq: u16, opcode: u8, size: u8, offset: u32, data: &[u8]) -> Op {
        Op {
            seq,
            session: 0,
            opcode,
            size,
            req_opcode: 0,
            burst_complete: 0,
            offset,
            data: data.to_vec(),
        }
    }

    /// The packed file holds every parameter once with its value, and the
    /// default where it differs.
    #[test]
    fn param_pck_holds_every_parameter() {
        let mut a = ap();
        a.params.set("WPNAV_SPEED", 750.0).unwrap();
        for with_defaults in [false, true] {
            let (total, got) = decode(&param_pck(&a.params, with_defaults));
            assert_eq!(usize::from(total), a.params.len());
            assert_eq!(got.len(), a.params.len());
            for (name, value, default) in &got {
                let want = a.params.get(name).expect("a known name");
                assert!((value - want).abs() < 1e-3, "{name}: {value} vs {want}");
                let i = a.params.index_of(name).unwrap();
                let def = a.params.defs()[i].default;
                if with_defaults {
                    assert!((default - def).abs() < 1e-3, "{name} default {default}");
                }
            }
            let speed = got.iter().find(|(n, _, _)| n == "WPNAV_SPEED").unwrap();
            assert_eq!(speed.1, 750.0);
        }
    }

    /// MAVProxy's sequence: open, burst read, EOF, terminate; sequence numbers
    /// and offsets as ArduPilot's; the data joined is the file.
    #[test]
    fn open_burst_read_and_terminate() {
        let mut a = ap();
        let path = b"@PARAM/param.pck?withdefaults=1";
        let r = ftp(&mut a, req(7, OP_OPEN_FILE_RO, path.len() as u8, 0, path));
        assert_eq!(r.len(), 1);
        assert_eq!(
            (r[0].seq, r[0].opcode, r[0].req_opcode, r[0].size),
            (8, OP_ACK, OP_OPEN_FILE_RO, 4)
        );
        let size = u32::from_le_bytes(r[0].data[..4].try_into().unwrap()) as usize;
        let want = param_pck(&a.params, true);
        assert_eq!(size, want.len());

        let r = ftp(&mut a, req(9, OP_BURST_READ_FILE, MAX_DATA as u8, 0, &[]));
        let packets = want.len().div_ceil(MAX_DATA);
        assert_eq!(r.len(), packets + 1, "data, then EOF");
        let mut joined = Vec::new();
        for (i, op) in r[..packets].iter().enumerate() {
            assert_eq!((op.opcode, op.req_opcode), (OP_ACK, OP_BURST_READ_FILE));
            assert_eq!(op.seq, 10 + i as u16);
            assert_eq!(op.offset as usize, i * MAX_DATA);
            assert_eq!(usize::from(op.size), op.data.len());
            joined.extend_from_slice(&op.data);
        }
        assert_eq!(joined, want);
        let eof = &r[packets];
        assert_eq!((eof.opcode, eof.data.as_slice()), (OP_NACK, &[ERR_EOF][..]));
        assert_eq!(eof.offset as usize, want.len());

        // A read of a middle part.
        let r = ftp(&mut a, req(40, OP_READ_FILE, 10, 5, &[]));
        assert_eq!((r.len(), r[0].opcode), (1, OP_ACK));
        assert_eq!(r[0].data, want[5..15]);

        let r = ftp(&mut a, req(41, OP_TERMINATE_SESSION, 0, 0, &[]));
        assert_eq!((r[0].opcode, r[0].seq), (OP_ACK, 42));
        let r = ftp(&mut a, req(43, OP_BURST_READ_FILE, 0, 0, &[]));
        assert_eq!(
            (r[0].opcode, r[0].data.as_slice()),
            (OP_NACK, &[ERR_FILE_NOT_FOUND][..])
        );
    }

    /// Anything but the parameter file is refused at once.
    #[test]
    fn other_requests_are_refused_at_once() {
        let mut a = ap();
        let nak = |r: &[Op]| match r {
            [op] if op.opcode == OP_NACK => op.data[0],
            other => panic!("{other:?}"),
        };
        let path = b"@SYS/uarts.txt";
        assert_eq!(
            nak(&ftp(
                &mut a,
                req(1, OP_OPEN_FILE_RO, path.len() as u8, 0, path)
            )),
            ERR_FILE_NOT_FOUND
        );
        assert_eq!(
            nak(&ftp(&mut a, req(2, OP_LIST_DIRECTORY, 1, 0, b"/"))),
            ERR_FILE_NOT_FOUND
        );
        assert_eq!(
            nak(&ftp(&mut a, req(3, 7, 0, 0, &[]))),
            ERR_FAIL,
            "WriteFile"
        );
        assert_eq!(
            nak(&ftp(&mut a, req(4, 99, 0, 0, &[]))),
            ERR_UNKNOWN_COMMAND
        );
        // A size that does not match the name (NUL-terminated before `size`).
        let r = ftp(&mut a, req(5, OP_OPEN_FILE_RO, 20, 0, PARAM_FILE));
        assert_eq!(nak(&r), ERR_INVALID_DATA_SIZE);
        assert_eq!(a.ftp_naks(), 5);
    }
}
