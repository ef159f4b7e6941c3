//! Client of the RF front-end (the array receiver): array frames in, beacon settings
//! and frame acknowledgements out, over `tcp:` (the SITL bridge) or `serial:`, in
//! the `rf_model::frontend` protocol. Reconnects like a MAVLink link and re-sends
//! the last beacon settings on every connection, so a restarted front-end transmits
//! the right code at once.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use rf_model::frontend::{
    ArrayFrame, BeaconSettings, DecodeStats, Decoder, FrameError, Limits, LinkCounts, Message,
    encode,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tracing::{debug, info, warn};

use super::Address;
use super::transport::{BACKOFF_MIN, Backoff, BoxRead, BoxWrite, open_stream};

/// Messages queued for the front-end before `send_*` refuses more.
const OUT_QUEUE: usize = 64;
/// Array frames buffered before the client stops reading.
const EVENT_QUEUE: usize = 16;

/// What the RF client reports.
#[derive(Debug, Clone)]
pub enum RfEvent {
    Connected {
        epoch: u32,
    },
    Disconnected {
        epoch: u32,
        reason: String,
    },
    Frame(ArrayFrame),
    /// A frame the decoder refused (counted in [`RfLink::stats`]); reading goes on.
    Refused(FrameError),
}

/// Counters of the RF client.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RfLinkStats {
    /// Decoder counts over all connections.
    pub decode: DecodeStats,
    /// Messages the front-end sent that only the companion sends (beacon, ack): ignored.
    pub unexpected: u64,
    /// Beacon settings and acks written.
    pub messages_out: u64,
    /// `send_*` calls refused: not connected or the queue full.
    pub dropped_out: u64,
    pub connects: u64,
    pub epoch: u32,
    pub connected: bool,
}

struct State {
    connected: bool,
    epoch: u32,
    beacon: Option<BeaconSettings>,
    stats: RfLinkStats,
}

struct RfShared {
    state: Mutex<State>,
}

impl RfShared {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The sending half of an [`RfLink`], for other tasks.
#[derive(Clone)]
pub struct RfSender {
    shared: Arc<RfShared>,
    tx: mpsc::Sender<(u32, Vec<u8>)>,
}

impl RfSender {
    /// Asks the front-end for this beacon. Remembered and re-sent on every
    /// (re)connect; true if also queued now (false when not connected or the queue
    /// is full).
    pub fn send_beacon(&self, settings: BeaconSettings) -> bool {
        let mut st = self.shared.lock();
        st.beacon = Some(settings);
        self.queue(&mut st, encode(&Message::Beacon(settings)))
    }

    /// Acknowledges array frame `seq`, after `sent` MAVLink frames were written on
    /// the autopilot and radio links. False when not connected or the queue is full.
    pub fn send_ack(&self, seq: u32, sent: LinkCounts) -> bool {
        let mut st = self.shared.lock();
        self.queue(&mut st, encode(&Message::Ack { seq, sent }))
    }

    pub fn stats(&self) -> DecodeStats {
        self.shared.lock().stats.decode
    }

    pub fn link_stats(&self) -> RfLinkStats {
        self.shared.lock().stats
    }

    fn queue(&self, st: &mut State, bytes: Vec<u8>) -> bool {
        if st.connected && self.tx.try_send((st.epoch, bytes)).is_ok() {
            return true;
        }
        st.stats.dropped_out += 1;
        false
    }
}

/// The RF front-end client with its own task.
pub struct RfLink {
    sender: RfSender,
    events: mpsc::Receiver<RfEvent>,
    task: JoinHandle<()>,
}

impl RfLink {
    /// Spawns the client on the current tokio runtime with the protocol's own
    /// limits; see [`RfLink::spawn_with`].
    pub fn spawn(address: Address) -> RfLink {
        Self::spawn_with(address, Limits::default())
    }

    /// Spawns the client on the current tokio runtime. `address` must be `tcp:` or
    /// `serial:` (a byte stream); with a UDP address the client logs an error and
    /// `recv` returns `None`. Array frames beyond `limits` (channels, snapshots)
    /// are refused from their header.
    pub fn spawn_with(address: Address, limits: Limits) -> RfLink {
        let shared = Arc::new(RfShared {
            state: Mutex::new(State {
                connected: false,
                epoch: 0,
                beacon: None,
                stats: RfLinkStats::default(),
            }),
        });
        let (tx, rx) = mpsc::channel(OUT_QUEUE);
        let (ev_tx, events) = mpsc::channel(EVENT_QUEUE);
        let task = tokio::spawn(run(address, limits, shared.clone(), rx, ev_tx));
        RfLink {
            sender: RfSender { shared, tx },
            events,
            task,
        }
    }

    /// The next event; `None` if the client's task ended.
    pub async fn recv(&mut self) -> Option<RfEvent> {
        self.events.recv().await
    }

    /// Whether events (a newer frame, most often) are already waiting: a
    /// companion slower than the frame rate then skips to the newest frame.
    pub fn has_queued(&self) -> bool {
        !self.events.is_empty()
    }

    /// See [`RfSender::send_beacon`].
    pub fn send_beacon(&self, settings: BeaconSettings) -> bool {
        self.sender.send_beacon(settings)
    }

    /// See [`RfSender::send_ack`].
    pub fn send_ack(&self, seq: u32, sent: LinkCounts) -> bool {
        self.sender.send_ack(seq, sent)
    }

    /// The decoder's counts over all connections.
    pub fn stats(&self) -> DecodeStats {
        self.sender.stats()
    }

    pub fn link_stats(&self) -> RfLinkStats {
        self.sender.link_stats()
    }

    pub fn sender(&self) -> RfSender {
        self.sender.clone()
    }
}

impl Drop for RfLink {
    fn drop(&mut self) {
        self.task.abort();
    }
}

struct Closed;

async fn run(
    address: Address,
    limits: Limits,
    shared: Arc<RfShared>,
    mut rx: mpsc::Receiver<(u32, Vec<u8>)>,
    events: mpsc::Sender<RfEvent>,
) {
    if !address.is_stream() {
        tracing::error!(%address, "RF front-end address must be tcp: or serial:");
        return;
    }
    let mut backoff = Backoff::new();
    loop {
        match open_stream(&address).await {
            Ok((r, w)) => {
                backoff.reset();
                if connection(&address, limits, r, w, &shared, &mut rx, &events)
                    .await
                    .is_err()
                {
                    return;
                }
                tokio::time::sleep(BACKOFF_MIN).await;
            }
            Err(e) => {
                let d = backoff.next_delay();
                warn!(link = "rf", %address, "cannot connect: {e}; retrying in {:.1} s", d.as_secs_f64());
                tokio::time::sleep(d).await;
            }
        }
    }
}

async fn connection(
    address: &Address,
    limits: Limits,
    mut rd: BoxRead,
    mut wr: BoxWrite,
    shared: &RfShared,
    rx: &mut mpsc::Receiver<(u32, Vec<u8>)>,
    events: &mpsc::Sender<RfEvent>,
) -> Result<(), Closed> {
    let (epoch, beacon) = {
        let mut st = shared.lock();
        st.epoch += 1;
        st.connected = true;
        st.stats.connects += 1;
        st.stats.epoch = st.epoch;
        st.stats.connected = true;
        (st.epoch, st.beacon)
    };
    info!(link = "rf", %address, epoch, "connected");
    events
        .send(RfEvent::Connected { epoch })
        .await
        .map_err(|_| Closed)?;
    let base = shared.lock().stats.decode;
    let mut decoder = Decoder::with_limits(limits);
    // At most one "refused frame" warning a second, with the count held back.
    let mut warn_limit = crate::warn_limit::WarnLimiter::default();
    let mut buf = vec![0u8; 64 * 1024];
    let mut reason = None;
    if let Some(b) = beacon {
        match wr.write_all(&encode(&Message::Beacon(b))).await {
            Ok(()) => {
                shared.lock().stats.messages_out += 1;
                debug!(
                    link = "rf",
                    epoch, "beacon settings re-sent: {} {}", b.ifc, b.enabled
                );
            }
            Err(e) => reason = Some(format!("write error: {e}")),
        }
    }
    // Writes here are small and rare (50 acks/s); writing inline keeps one task.
    let reason = match reason {
        Some(r) => r,
        None => loop {
            tokio::select! {
                r = rd.read(&mut buf) => match r {
                    Ok(0) => break "closed by the peer".to_string(),
                    Ok(n) => {
                        decoder.push(&buf[..n]);
                        while let Some(m) = decoder.next_message() {
                            let ev = match m {
                                Ok(Message::Array(f)) => Some(RfEvent::Frame(f)),
                                Ok(other) => {
                                    shared.lock().stats.unexpected += 1;
                                    debug!(link = "rf", "ignored message from the front-end: {other:?}");
                                    None
                                }
                                Err(e) => {
                                    if let Some(n) = warn_limit.due("refused", std::time::Instant::now()) {
                                        warn!(link = "rf", %address, "refused frame: {e}{}", crate::warn_limit::held_back(n));
                                    }
                                    Some(RfEvent::Refused(e))
                                }
                            };
                            shared.lock().stats.decode = add(base, decoder.stats());
                            if let Some(ev) = ev {
                                events.send(ev).await.map_err(|_| Closed)?;
                            }
                        }
                        shared.lock().stats.decode = add(base, decoder.stats());
                    }
                    Err(e) => break format!("read error: {e}"),
                },
                item = rx.recv() => {
                    let Some((item_epoch, bytes)) = item else { break "queue closed".to_string() };
                    if item_epoch != epoch {
                        continue; // queued for an earlier connection
                    }
                    if let Err(e) = tokio::time::timeout(Duration::from_secs(5), wr.write_all(&bytes))
                        .await
                        .unwrap_or_else(|_| Err(std::io::Error::new(std::io::ErrorKind::TimedOut, "write timed out")))
                    {
                        break format!("write error: {e}");
                    }
                    shared.lock().stats.messages_out += 1;
                }
            }
        },
    };
    {
        let mut st = shared.lock();
        st.connected = false;
        st.stats.connected = false;
    }
    warn!(link = "rf", %address, epoch, "disconnected: {reason}");
    events
        .send(RfEvent::Disconnected { epoch, reason })
        .await
        .map_err(|_| Closed)
}

fn add(a: DecodeStats, b: DecodeStats) -> DecodeStats {
    DecodeStats {
        frames: a.frames + b.frames,
        skipped_bytes: a.skipped_bytes + b.skipped_bytes,
        refused: a.refused + b.refused,
    }
}
