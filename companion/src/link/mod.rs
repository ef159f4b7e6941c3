//! The companion's links: the autopilot (TELEM2 serial, or TCP/UDP through the SITL
//! bridge or mavlink-router), the radio modem (an XBee's serial line, or TCP in SITL)
//! and the RF front-end ([`rf`]).
//!
//! A [`MavLink`] owns one MAVLink connection: it connects, reconnects after a drop
//! (backoff 0.5 s doubling to 5 s), parses frames with a resynchronising parser that
//! counts and skips garbage, checks MAVLink 2 signatures and signs what it sends.
//! Events come out of [`MavLink::recv`]; [`MavLink::send`] never blocks.
//!
//! - [`address`]: `tcp:` / `udpin:` / `udpout:` / `serial:` address strings.
//! - [`frame`]: MAVLink 1/2 parser and MAVLink 2 encoder.
//! - [`signing`]: keys, signer and verifier.
//! - [`wire`]: the wire constants both use.

pub mod address;
pub mod frame;
pub mod rf;
pub mod signing;
mod transport;
pub mod wire;

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

pub use address::{ADDRESS_FORMS, Address, AddressError};
pub use frame::{BadFrame, Frame, ParseStats, Parser, encode_v2};
pub use rf::{RfEvent, RfLink, RfLinkStats};
pub use signing::{
    SignatureCheck, Signer, SigningConfig, SigningKey, SigningKeyError, StreamStore, Verifier,
    signing_timestamp_now,
};

/// Frames queued for writing per link before `send` refuses more.
pub const OUT_QUEUE_FRAMES: usize = 512;
/// Events buffered before the link stops reading (back-pressure on the transport).
const EVENT_QUEUE: usize = 1024;

/// One MAVLink link's settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkConfig {
    /// For logs: "autopilot" or "radio".
    pub name: &'static str,
    pub address: Address,
    /// Source system of the frames `send` encodes (the vehicle's).
    pub sysid: u8,
    /// Source component of the frames `send` encodes (191, onboard computer).
    pub compid: u8,
    /// MAVLink 2 signing on this link, if any.
    pub signing: Option<SigningConfig>,
}

/// What a link reports.
// Frames are nearly every event: boxing them would add an allocation per frame to
// save space only in the rare connect/disconnect events.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// A connection opened (TCP connected, serial port open, UDP bound and — for
    /// `udpin` — the first peer heard). `epoch` counts connections from 1.
    Connected { epoch: u32 },
    /// The connection `epoch` ended; the link reconnects by itself.
    Disconnected { epoch: u32, reason: String },
    /// A frame with a valid checksum that decodes in the ardupilotmega dialect.
    Frame(Inbound),
}

/// A received frame.
#[derive(Debug, Clone)]
pub struct Inbound {
    pub header: MavHeader,
    pub msg: MavMessage,
    /// The frame's bytes as received (for routing unchanged with `send_raw`).
    pub raw: Arc<[u8]>,
    pub signature: SignatureCheck,
    /// The connection it arrived on.
    pub epoch: u32,
    /// Frames with a valid checksum read in this connection up to and including
    /// this one (undecodable ones included), for lockstep counts.
    pub read_this_epoch: u32,
}

/// Counters of one link (cumulative unless named `_this_epoch`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames delivered as [`LinkEvent::Frame`].
    pub frames_in: u64,
    /// Frames written to the OS (socket or serial port).
    pub frames_out: u64,
    /// Frames dropped on input: bad CRC, unknown message id, truncated, or a valid
    /// checksum over a payload the dialect cannot decode.
    pub bad_frames: u64,
    /// Of `bad_frames`: checksum mismatches (includes false starts in garbage).
    pub bad_crc: u64,
    /// Of `bad_frames`: message ids outside the dialect.
    pub unknown_id: u64,
    /// Of `bad_frames`: frames cut short by a disconnect or a datagram's end.
    pub truncated: u64,
    /// Of `bad_frames`: valid checksum, payload not decodable (e.g. an enum value
    /// the dialect does not define).
    pub undecodable: u64,
    /// Bytes skipped between frames (garbage, false start bytes).
    pub skipped_bytes: u64,
    /// Signed frames whose signature did not verify (wrong key, altered, replayed).
    pub signature_invalid: u64,
    /// Frames received without a signature.
    pub unsigned: u64,
    /// Frames `send`/`send_raw` refused: not connected, or the queue full.
    pub dropped_out: u64,
    /// Connections opened.
    pub connects: u64,
    /// Current (or last) connection, from 1; 0 before the first.
    pub epoch: u32,
    pub connected: bool,
    /// Frames accepted by `send`/`send_raw` in this connection: queued frames that
    /// will be written (lockstep counts; a frame queued in one connection is never
    /// written on the next).
    pub written_this_epoch: u32,
    /// Frames with a valid checksum read in this connection (including
    /// undecodable ones, so they match what the peer wrote).
    pub read_this_epoch: u32,
}

/// Outgoing state changed only under one lock, so the sequence, the signing
/// timestamps and the queue order agree, and `written_this_epoch` matches the
/// frames queued for exactly that connection.
struct OutState {
    sequence: u8,
    signer: Option<Signer>,
    connected: bool,
    epoch: u32,
    written_this_epoch: u32,
}

#[derive(Default)]
struct Counters {
    frames_in: AtomicU64,
    frames_out: AtomicU64,
    bad_crc: AtomicU64,
    unknown_id: AtomicU64,
    truncated: AtomicU64,
    undecodable: AtomicU64,
    skipped_bytes: AtomicU64,
    signature_invalid: AtomicU64,
    unsigned: AtomicU64,
    dropped_out: AtomicU64,
    connects: AtomicU64,
    read_this_epoch: AtomicU32,
    /// `read_this_epoch` as of the last frame handed to the event queue (or
    /// dropped as undecodable): never counts a frame still on its way to the queue.
    read_queued: AtomicU32,
    /// Mirrors `OutState::epoch` for the writer's lock-free stale check.
    epoch: AtomicU32,
    connected: AtomicBool,
}

struct Shared {
    name: &'static str,
    sysid: u8,
    compid: u8,
    out: Mutex<OutState>,
    counters: Counters,
}

type OutItem = (u32, Arc<[u8]>);

impl Shared {
    fn lock_out(&self) -> std::sync::MutexGuard<'_, OutState> {
        // A panic while holding this lock cannot leave the counters inconsistent in a
        // way that matters more than losing the link: keep going with the data.
        self.out.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn begin_epoch(&self) -> u32 {
        let mut out = self.lock_out();
        out.epoch += 1;
        out.connected = true;
        out.written_this_epoch = 0;
        self.counters.read_this_epoch.store(0, Ordering::SeqCst);
        self.counters.read_queued.store(0, Ordering::SeqCst);
        self.counters.epoch.store(out.epoch, Ordering::SeqCst);
        self.counters.connected.store(true, Ordering::SeqCst);
        self.counters.connects.fetch_add(1, Ordering::Relaxed);
        out.epoch
    }

    fn end_epoch(&self) {
        let mut out = self.lock_out();
        out.connected = false;
        self.counters.connected.store(false, Ordering::SeqCst);
    }

    fn stats(&self) -> LinkStats {
        let c = &self.counters;
        let out = self.lock_out();
        let bad_crc = c.bad_crc.load(Ordering::Relaxed);
        let unknown_id = c.unknown_id.load(Ordering::Relaxed);
        let truncated = c.truncated.load(Ordering::Relaxed);
        let undecodable = c.undecodable.load(Ordering::Relaxed);
        LinkStats {
            frames_in: c.frames_in.load(Ordering::Relaxed),
            frames_out: c.frames_out.load(Ordering::Relaxed),
            bad_frames: bad_crc + unknown_id + truncated + undecodable,
            bad_crc,
            unknown_id,
            truncated,
            undecodable,
            skipped_bytes: c.skipped_bytes.load(Ordering::Relaxed),
            signature_invalid: c.signature_invalid.load(Ordering::Relaxed),
            unsigned: c.unsigned.load(Ordering::Relaxed),
            dropped_out: c.dropped_out.load(Ordering::Relaxed),
            connects: c.connects.load(Ordering::Relaxed),
            epoch: out.epoch,
            connected: out.connected,
            written_this_epoch: out.written_this_epoch,
            read_this_epoch: c.read_this_epoch.load(Ordering::SeqCst),
        }
    }
}

/// The sending half of a link: cheap to clone, usable from any task or thread.
#[derive(Clone)]
pub struct LinkSender {
    shared: Arc<Shared>,
    tx: mpsc::Sender<OutItem>,
}

impl LinkSender {
    /// Encodes `msg` as MAVLink 2 from the link's (sysid, compid) with the link's
    /// sequence, signed when configured, and queues it without blocking. False (and
    /// counted in `dropped_out`) when not connected or the queue is full.
    pub fn send(&self, msg: &MavMessage) -> bool {
        let mut out = self.shared.lock_out();
        if !out.connected {
            drop(out);
            self.refused();
            return false;
        }
        let header = MavHeader {
            system_id: self.shared.sysid as u32,
            component_id: self.shared.compid,
            sequence: out.sequence,
        };
        let bytes = encode_v2(header, msg, out.signer.as_mut());
        self.enqueue(&mut out, Arc::from(bytes), true)
    }

    /// Queues frame bytes unchanged (routing between links); same rules as `send`.
    pub fn send_raw(&self, raw: Arc<[u8]>) -> bool {
        let mut out = self.shared.lock_out();
        if !out.connected {
            drop(out);
            self.refused();
            return false;
        }
        self.enqueue(&mut out, raw, false)
    }

    pub fn stats(&self) -> LinkStats {
        self.shared.stats()
    }

    /// The link's name ("autopilot", "radio").
    pub fn name(&self) -> &'static str {
        self.shared.name
    }

    fn enqueue(&self, out: &mut OutState, bytes: Arc<[u8]>, own: bool) -> bool {
        match self.tx.try_send((out.epoch, bytes)) {
            Ok(()) => {
                if own {
                    out.sequence = out.sequence.wrapping_add(1);
                }
                out.written_this_epoch = out.written_this_epoch.wrapping_add(1);
                true
            }
            Err(_) => {
                self.refused();
                false
            }
        }
    }

    fn refused(&self) {
        self.shared
            .counters
            .dropped_out
            .fetch_add(1, Ordering::Relaxed);
    }
}

/// One MAVLink link with its own task(s).
pub struct MavLink {
    sender: LinkSender,
    events: mpsc::Receiver<LinkEvent>,
    task: JoinHandle<()>,
    /// (epoch, `read_this_epoch` of the last frame `recv` returned).
    returned: (u32, u32),
}

impl MavLink {
    /// Spawns the link's task(s) on the current tokio runtime: connects (TCP, serial,
    /// UDP), reconnects after a drop with backoff 0.5 s → 5 s, logs each (tracing).
    ///
    /// # Panics
    /// Outside a tokio runtime.
    pub fn spawn(cfg: LinkConfig) -> MavLink {
        let signer = cfg
            .signing
            .as_ref()
            .filter(|s| s.sign_outgoing)
            .map(|s| Signer::new(s.key.clone(), s.link_id));
        let verifier = cfg.signing.as_ref().map(|s| match &s.streams {
            Some(store) => Verifier::with_store(s.key.clone(), store.clone()),
            None => Verifier::new(s.key.clone()),
        });
        let shared = Arc::new(Shared {
            name: cfg.name,
            sysid: cfg.sysid,
            compid: cfg.compid,
            out: Mutex::new(OutState {
                sequence: 0,
                signer,
                connected: false,
                epoch: 0,
                written_this_epoch: 0,
            }),
            counters: Counters::default(),
        });
        let (tx, out_rx) = mpsc::channel(OUT_QUEUE_FRAMES);
        let (ev_tx, events) = mpsc::channel(EVENT_QUEUE);
        let task = tokio::spawn(transport::run(
            cfg.address,
            transport::Io {
                shared: shared.clone(),
                out_rx: Arc::new(tokio::sync::Mutex::new(out_rx)),
                events: ev_tx,
                parser: Parser::new(),
                verifier,
            },
        ));
        MavLink {
            sender: LinkSender { shared, tx },
            events,
            task,
            returned: (0, 0),
        }
    }

    /// The next event; `None` only if the link's task has ended.
    pub async fn recv(&mut self) -> Option<LinkEvent> {
        let ev = self.events.recv().await;
        match &ev {
            Some(LinkEvent::Connected { epoch }) => self.returned = (*epoch, 0),
            Some(LinkEvent::Frame(f)) => self.returned = (f.epoch, f.read_this_epoch),
            _ => {}
        }
        ev
    }

    /// For lockstep: how many of the frames the peer wrote in this connection this
    /// side has seen — every frame `recv` has returned, plus frames dropped as
    /// undecodable after them once no event is waiting. Unlike
    /// `stats().read_this_epoch` it never counts a frame still queued for `recv`,
    /// so "seen n frames" means "handled n frames" for a caller that handles each
    /// event before asking.
    pub fn read_handled_this_epoch(&self) -> u32 {
        let c = &self.sender.shared.counters;
        let epoch = c.epoch.load(Ordering::SeqCst);
        if self.returned.0 != epoch {
            return 0; // this connection's `Connected` not returned yet
        }
        if self.events.is_empty() {
            self.returned.1.max(c.read_queued.load(Ordering::SeqCst))
        } else {
            self.returned.1
        }
    }

    /// See [`LinkSender::send`].
    pub fn send(&self, msg: &MavMessage) -> bool {
        self.sender.send(msg)
    }

    /// See [`LinkSender::send_raw`].
    pub fn send_raw(&self, raw: Arc<[u8]>) -> bool {
        self.sender.send_raw(raw)
    }

    pub fn sender(&self) -> LinkSender {
        self.sender.clone()
    }

    pub fn stats(&self) -> LinkStats {
        self.sender.stats()
    }
}

impl Drop for MavLink {
    fn drop(&mut self) {
        self.task.abort();
    }
}
