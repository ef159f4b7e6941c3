//! Opening transports and moving bytes: one reconnect loop per link, with a writer
//! task per stream connection so a slow write never stalls reading.

use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::mpsc;
use tracing::{debug, info, warn};

use super::frame::{BadFrame, Parser};
use super::signing::{SignatureCheck, Verifier};
use super::{Address, Inbound, LinkEvent, OutItem, Shared};

/// First reconnect delay, and the delay after a connection drops.
pub(crate) const BACKOFF_MIN: Duration = Duration::from_millis(500);
/// Longest delay between connection attempts.
pub(crate) const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// A partial frame left this long with no new bytes is given up (see
/// [`Parser::abandon_partial`]): a false start in line noise must not hold back the
/// real frames behind it until more traffic comes. Longer than a 280-byte frame
/// takes at 9600 baud.
const IDLE_ABANDON: Duration = Duration::from_millis(500);
/// A TCP connect that neither succeeds nor fails by then is abandoned and retried.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

pub(crate) type BoxRead = Pin<Box<dyn AsyncRead + Send>>;
pub(crate) type BoxWrite = Pin<Box<dyn AsyncWrite + Send>>;

/// The link's state carried across connections.
pub(crate) struct Io {
    pub shared: Arc<Shared>,
    pub out_rx: Arc<tokio::sync::Mutex<mpsc::Receiver<OutItem>>>,
    pub events: mpsc::Sender<LinkEvent>,
    pub parser: Parser,
    pub verifier: Option<Verifier>,
}

/// The receiver of events went away: the link has no one to report to.
pub(crate) struct Closed;

/// Doubling delay between attempts, reset after a success.
pub(crate) struct Backoff(Duration);

impl Backoff {
    pub fn new() -> Self {
        Backoff(BACKOFF_MIN)
    }
    pub fn reset(&mut self) {
        self.0 = BACKOFF_MIN;
    }
    /// The delay to wait now; the next one is twice as long, up to the maximum.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.0;
        self.0 = (self.0 * 2).min(BACKOFF_MAX);
        d
    }
}

/// Opens a byte-stream transport (TCP or serial).
pub(crate) async fn open_stream(address: &Address) -> io::Result<(BoxRead, BoxWrite)> {
    match address {
        Address::Tcp { host, port } => {
            let s =
                tokio::time::timeout(CONNECT_TIMEOUT, TcpStream::connect((host.as_str(), *port)))
                    .await
                    .map_err(|_| io::Error::new(io::ErrorKind::TimedOut, "connect timed out"))??;
            // Setpoints are small frames that must not wait for Nagle's algorithm.
            s.set_nodelay(true)?;
            let (r, w) = s.into_split();
            Ok((Box::pin(r), Box::pin(w)))
        }
        Address::Serial { path, baud } => {
            use tokio_serial::SerialPortBuilderExt;
            let port = tokio_serial::new(path.to_string_lossy(), *baud)
                .data_bits(tokio_serial::DataBits::Eight)
                .parity(tokio_serial::Parity::None)
                .stop_bits(tokio_serial::StopBits::One)
                .flow_control(tokio_serial::FlowControl::None)
                .open_native_async()
                .map_err(io::Error::other)?;
            let (r, w) = tokio::io::split(port);
            Ok((Box::pin(r), Box::pin(w)))
        }
        Address::UdpIn(_) | Address::UdpOut(_) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "UDP is not a byte stream",
        )),
    }
}

/// The link's task: connect, run, reconnect, until the event receiver is dropped.
pub(crate) async fn run(address: Address, mut io: Io) {
    let name = io.shared.name;
    let mut backoff = Backoff::new();
    loop {
        let result = match &address {
            Address::UdpIn(a) => run_udp(&address, *a, true, &mut io, &mut backoff).await,
            Address::UdpOut(a) => run_udp(&address, *a, false, &mut io, &mut backoff).await,
            _ => match open_stream(&address).await {
                Ok((r, w)) => {
                    backoff.reset();
                    run_stream(&address, r, w, &mut io).await
                }
                Err(e) => {
                    let d = backoff.next_delay();
                    warn!(link = name, %address, "cannot connect: {e}; retrying in {:.1} s", d.as_secs_f64());
                    tokio::time::sleep(d).await;
                    Ok(())
                }
            },
        };
        if result.is_err() {
            debug!(link = name, "event receiver dropped; link task ends");
            return;
        }
    }
}

/// Aborts a task when dropped (so aborting the link's task ends its writer too).
struct AbortOnDrop(tokio::task::JoinHandle<io::Result<()>>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

async fn run_stream(
    address: &Address,
    mut rd: BoxRead,
    wr: BoxWrite,
    io: &mut Io,
) -> Result<(), Closed> {
    let name = io.shared.name;
    let epoch = io.shared.begin_epoch();
    info!(link = name, %address, epoch, "connected");
    send_event(io, LinkEvent::Connected { epoch }).await?;
    let mut writer = AbortOnDrop(tokio::spawn(write_loop(
        wr,
        io.out_rx.clone(),
        io.shared.clone(),
    )));
    let mut buf = vec![0u8; 16 * 1024];
    let reason = loop {
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) => break "closed by the peer".to_string(),
                Ok(n) => {
                    io.parser.push(&buf[..n]);
                    drain_frames(io, epoch).await?;
                }
                Err(e) => break format!("read error: {e}"),
            },
            _ = tokio::time::sleep(IDLE_ABANDON), if io.parser.pending() > 0 => {
                abandon_partials(io, epoch).await?;
            }
            w = &mut writer.0 => break match w {
                Ok(Ok(())) => "writer ended".to_string(),
                Ok(Err(e)) => format!("write error: {e}"),
                Err(e) => format!("writer failed: {e}"),
            },
        }
    };
    writer.0.abort();
    // Wait for the writer to release the queue before the next connection takes it.
    let _ = (&mut writer.0).await;
    finish_parser(io);
    io.shared.end_epoch();
    warn!(link = name, %address, epoch, "disconnected: {reason}");
    send_event(io, LinkEvent::Disconnected { epoch, reason }).await?;
    tokio::time::sleep(BACKOFF_MIN).await;
    Ok(())
}

async fn write_loop(
    mut wr: BoxWrite,
    out_rx: Arc<tokio::sync::Mutex<mpsc::Receiver<OutItem>>>,
    shared: Arc<Shared>,
) -> io::Result<()> {
    let mut rx = out_rx.lock().await;
    while let Some((epoch, bytes)) = rx.recv().await {
        if epoch != shared.counters.epoch.load(Ordering::SeqCst) {
            continue; // queued for an earlier connection
        }
        wr.write_all(&bytes).await?;
        shared.counters.frames_out.fetch_add(1, Ordering::Relaxed);
    }
    Ok(())
}

/// UDP: `udpin` binds `addr` and answers the last peer heard (connected once one is
/// heard); `udpout` binds an ephemeral port and sends to `addr` (connected at once),
/// reading replies from anyone. Returns after a socket error (to rebind).
async fn run_udp(
    address: &Address,
    addr: SocketAddr,
    listen: bool,
    io: &mut Io,
    backoff: &mut Backoff,
) -> Result<(), Closed> {
    let name = io.shared.name;
    let bind: SocketAddr = if listen {
        addr
    } else if addr.is_ipv4() {
        SocketAddr::from(([0, 0, 0, 0], 0))
    } else {
        SocketAddr::from((std::net::Ipv6Addr::UNSPECIFIED, 0))
    };
    let socket = match UdpSocket::bind(bind).await {
        Ok(s) => s,
        Err(e) => {
            let d = backoff.next_delay();
            warn!(link = name, %address, "cannot bind {bind}: {e}; retrying in {:.1} s", d.as_secs_f64());
            tokio::time::sleep(d).await;
            return Ok(());
        }
    };
    backoff.reset();
    if let Ok(local) = socket.local_addr() {
        info!(link = name, %address, %local, "UDP socket bound");
    }
    let mut peer: Option<SocketAddr> = None;
    let mut epoch = 0;
    if !listen {
        peer = Some(addr);
        epoch = io.shared.begin_epoch();
        info!(link = name, %address, epoch, "sending to {addr}");
        send_event(io, LinkEvent::Connected { epoch }).await?;
    }
    let out_rx = io.out_rx.clone();
    let mut rx = out_rx.lock().await;
    let mut buf = vec![0u8; 65536];
    let mut recv_errors = 0u32;
    let reason = loop {
        tokio::select! {
            r = socket.recv_from(&mut buf) => match r {
                Ok((n, from)) => {
                    recv_errors = 0;
                    if listen && peer != Some(from) {
                        match peer {
                            None => {
                                epoch = io.shared.begin_epoch();
                                info!(link = name, %address, epoch, "first peer {from}");
                                peer = Some(from);
                                send_event(io, LinkEvent::Connected { epoch }).await?;
                            }
                            Some(old) => {
                                info!(link = name, %address, "peer changed from {old} to {from}");
                                peer = Some(from);
                            }
                        }
                    }
                    io.parser.push(&buf[..n]);
                    drain_frames(io, epoch).await?;
                    // A frame never spans datagrams: what is left is truncated.
                    finish_parser(io);
                }
                // ICMP errors (port unreachable while the peer is not up yet) are
                // reported on later receives: not a reason to drop the link.
                Err(e) => {
                    recv_errors += 1;
                    debug!(link = name, %address, "receive error (ignored): {e}");
                    if recv_errors > 100 {
                        break format!("receive failing: {e}");
                    }
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            },
            item = rx.recv() => {
                let Some((item_epoch, bytes)) = item else { break "queue closed".to_string() };
                let Some(to) = peer else { continue };
                if item_epoch != epoch {
                    continue;
                }
                match socket.send_to(&bytes, to).await {
                    Ok(_) => {
                        io.shared.counters.frames_out.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => debug!(link = name, %address, "send to {to} failed: {e}"),
                }
            }
        }
    };
    drop(rx);
    if peer.is_some() {
        io.shared.end_epoch();
        warn!(link = name, %address, epoch, "disconnected: {reason}");
        send_event(io, LinkEvent::Disconnected { epoch, reason }).await?;
    }
    tokio::time::sleep(BACKOFF_MIN).await;
    Ok(())
}

async fn send_event(io: &Io, ev: LinkEvent) -> Result<(), Closed> {
    io.events.send(ev).await.map_err(|_| Closed)
}

fn count_bad(io: &Io, bad: &BadFrame) {
    let c = &io.shared.counters;
    match bad {
        BadFrame::Crc { .. } => c.bad_crc.fetch_add(1, Ordering::Relaxed),
        BadFrame::UnknownId { .. } => c.unknown_id.fetch_add(1, Ordering::Relaxed),
        BadFrame::Truncated { .. } => c.truncated.fetch_add(1, Ordering::Relaxed),
        BadFrame::Undecodable { .. } => c.undecodable.fetch_add(1, Ordering::Relaxed),
    };
    debug!(link = io.shared.name, "dropped frame: {bad}");
}

/// The line went quiet with a partial frame buffered: search past it.
async fn abandon_partials(io: &mut Io, epoch: u32) -> Result<(), Closed> {
    let mut abandoned = 0;
    while io.parser.abandon_partial() {
        abandoned += 1;
        drain_frames(io, epoch).await?;
    }
    // What is left is not a frame start: count it as skipped.
    finish_parser(io);
    if abandoned > 0 {
        debug!(
            link = io.shared.name,
            abandoned, "line idle: partial frames given up"
        );
    }
    Ok(())
}

fn finish_parser(io: &mut Io) {
    if let Some(bad) = io.parser.finish() {
        count_bad(io, &bad);
    }
    io.shared
        .counters
        .skipped_bytes
        .store(io.parser.stats().skipped_bytes, Ordering::Relaxed);
}

/// Delivers every complete frame buffered in the parser.
async fn drain_frames(io: &mut Io, epoch: u32) -> Result<(), Closed> {
    while let Some(r) = io.parser.next_frame() {
        let frame = match r {
            Ok(f) => f,
            Err(bad) => {
                count_bad(io, &bad);
                continue;
            }
        };
        let c = &io.shared.counters;
        let read = c
            .read_this_epoch
            .fetch_add(1, Ordering::SeqCst)
            .wrapping_add(1);
        let msg = match frame.decode() {
            Ok(m) => m,
            Err(bad) => {
                count_bad(io, &bad);
                c.read_queued.store(read, Ordering::SeqCst);
                continue;
            }
        };
        if !frame.signed {
            c.unsigned.fetch_add(1, Ordering::Relaxed);
        }
        let signature = match (&mut io.verifier, frame.signed) {
            (Some(v), true) => v.check(&frame.raw),
            _ => SignatureCheck::Unsigned,
        };
        if signature == SignatureCheck::Invalid {
            c.signature_invalid.fetch_add(1, Ordering::Relaxed);
        }
        c.frames_in.fetch_add(1, Ordering::Relaxed);
        let ev = LinkEvent::Frame(Inbound {
            header: frame.header,
            msg,
            raw: frame.raw,
            signature,
            epoch,
            read_this_epoch: read,
        });
        send_event(io, ev).await?;
        io.shared.counters.read_queued.store(read, Ordering::SeqCst);
    }
    io.shared
        .counters
        .skipped_bytes
        .store(io.parser.stats().skipped_bytes, Ordering::Relaxed);
    Ok(())
}
