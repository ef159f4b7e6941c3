//! The TCP side: one listener per vehicle port, each serving one client at a
//! time and the next client once the last one left (as ArduPilot SITL does);
//! optionally a UDP mirror of each GCS port (`serve --udp-out`).
//!
//! Sockets run on a small tokio runtime of their own; the world thread talks
//! to them through channels only: decoded frames and connection events come
//! out of [`Endpoints::try_recv`], encoded frames go in through
//! [`Endpoints::send`]. A port's send queue is bounded: when a client reads too
//! slowly (or none is connected) frames are dropped, as a full UART drops them
//! on a flight controller.

use std::io;
use std::net::{IpAddr, SocketAddr, TcpListener as StdListener, UdpSocket as StdUdpSocket};
use std::sync::Arc;
use std::sync::mpsc as std_mpsc;

use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{mpsc, watch};

use super::frame::{DecodeStats, Frame, FrameDecoder};
use super::serve::{Session, serve};
pub use crate::autopilot::{CHAN_COMPANION, CHAN_GCS, Chan, NUM_CHANS};

/// Port offsets from the vehicle's base (5760 + 10·i): SERIAL0 and SERIAL2.
pub const PORT_OFFSETS: [u16; NUM_CHANS] = [0, 2];
/// Port stride between vehicles, as ArduPilot's `-I` instance option.
pub const INSTANCE_STRIDE: u16 = 10;
/// The default base port (vehicle 0's GCS port).
pub const DEFAULT_BASE_PORT: u16 = 5760;
/// Frames queued per port before new ones are dropped.
const SEND_QUEUE: usize = 4096;

/// Where the ports listen.
#[derive(Debug, Clone, PartialEq)]
pub struct EndpointConfig {
    pub bind: IpAddr,
    /// Vehicle 0's GCS port; vehicle i uses base + 10·i and base + 10·i + 2.
    /// 0 lets the system choose every port (tests).
    pub base_port: u16,
    pub vehicles: usize,
}

/// The addresses one vehicle serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VehiclePorts {
    /// GCS side (SERIAL0), 5760 + 10·i by default.
    pub gcs: SocketAddr,
    /// Companion side (SERIAL2 / TELEM2), 5762 + 10·i by default.
    pub companion: SocketAddr,
}

impl VehiclePorts {
    pub fn chan(&self, chan: Chan) -> SocketAddr {
        if chan == CHAN_COMPANION {
            self.companion
        } else {
            self.gcs
        }
    }
}

/// Something that happened on a port.
#[derive(Debug)]
pub enum PortEvent {
    Connected {
        vehicle: usize,
        chan: Chan,
        peer: SocketAddr,
    },
    Frame {
        vehicle: usize,
        chan: Chan,
        frame: Box<Frame>,
    },
    /// `count` frames with a good checksum whose payload the dialect cannot
    /// decode arrived (dropped; the sender did write them, so lockstep
    /// counts them as read).
    Undecodable {
        vehicle: usize,
        chan: Chan,
        count: u64,
    },
    /// The client left; `stats` covers its whole connection.
    Disconnected {
        vehicle: usize,
        chan: Chan,
        peer: SocketAddr,
        stats: DecodeStats,
    },
}

/// Opening the ports failed.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error(
        "base port {base} leaves no room for {vehicles} vehicles: ports up to {last} are needed, 65535 is the highest"
    )]
    PortRange {
        base: u16,
        vehicles: usize,
        last: u64,
    },
    #[error("cannot listen on {addr} (vehicle {vehicle}, {side} port): {source}")]
    Bind {
        addr: SocketAddr,
        vehicle: usize,
        side: &'static str,
        source: io::Error,
    },
    #[error("cannot start the network runtime: {0}")]
    Runtime(io::Error),
    #[error("cannot open the UDP output to {dest} (vehicle {vehicle}): {source}")]
    UdpOut {
        dest: SocketAddr,
        vehicle: usize,
        source: io::Error,
    },
}

/// All listening ports of a world.
#[derive(Debug)]
pub struct Endpoints {
    ports: Vec<VehiclePorts>,
    senders: Vec<[mpsc::Sender<Arc<[u8]>>; NUM_CHANS]>,
    /// Per vehicle, the UDP mirror of its GCS port (see [`Endpoints::mirror_gcs_udp`]).
    udp_out: Vec<mpsc::Sender<Arc<[u8]>>>,
    events: std_mpsc::Receiver<PortEvent>,
    event_tx: std_mpsc::Sender<PortEvent>,
    shutdown_rx: watch::Receiver<bool>,
    shutdown: watch::Sender<bool>,
    runtime: Option<tokio::runtime::Runtime>,
}

fn side_name(chan: Chan) -> &'static str {
    if chan == CHAN_COMPANION {
        "companion"
    } else {
        "GCS"
    }
}

impl Endpoints {
    /// Binds every port now (so a port in use is reported at once) and starts
    /// serving them.
    pub fn bind(cfg: &EndpointConfig) -> Result<Self, EndpointError> {
        if cfg.base_port != 0 && cfg.vehicles > 0 {
            let last = u64::from(cfg.base_port)
                + u64::from(INSTANCE_STRIDE) * (cfg.vehicles as u64 - 1)
                + u64::from(PORT_OFFSETS[NUM_CHANS - 1]);
            if last > u64::from(u16::MAX) {
                return Err(EndpointError::PortRange {
                    base: cfg.base_port,
                    vehicles: cfg.vehicles,
                    last,
                });
            }
        }
        let mut listeners = Vec::with_capacity(cfg.vehicles);
        for v in 0..cfg.vehicles {
            let mut pair = Vec::with_capacity(NUM_CHANS);
            for (chan, off) in PORT_OFFSETS.iter().enumerate() {
                let port = if cfg.base_port == 0 {
                    0
                } else {
                    cfg.base_port + INSTANCE_STRIDE * v as u16 + off
                };
                let addr = SocketAddr::new(cfg.bind, port);
                let bind_err = |source| EndpointError::Bind {
                    addr,
                    vehicle: v,
                    side: side_name(chan),
                    source,
                };
                let l = StdListener::bind(addr).map_err(bind_err)?;
                l.set_nonblocking(true).map_err(bind_err)?;
                let local = l.local_addr().map_err(bind_err)?;
                pair.push((l, local));
            }
            listeners.push(pair);
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("sitl-net")
            .enable_io()
            .enable_time()
            .build()
            .map_err(EndpointError::Runtime)?;
        let (event_tx, events) = std_mpsc::channel();
        let (shutdown, shutdown_rx) = watch::channel(false);
        let mut ports = Vec::with_capacity(cfg.vehicles);
        let mut senders = Vec::with_capacity(cfg.vehicles);
        for (vehicle, pair) in listeners.into_iter().enumerate() {
            let addrs: Vec<SocketAddr> = pair.iter().map(|(_, a)| *a).collect();
            ports.push(VehiclePorts {
                gcs: addrs[CHAN_GCS],
                companion: addrs[CHAN_COMPANION],
            });
            let mut txs = Vec::with_capacity(NUM_CHANS);
            for (chan, (std_listener, addr)) in pair.into_iter().enumerate() {
                let (tx, rx) = mpsc::channel(SEND_QUEUE);
                txs.push(tx);
                let port = Port {
                    vehicle,
                    chan,
                    events: event_tx.clone(),
                    shutdown: shutdown_rx.clone(),
                };
                let _guard = runtime.enter();
                let listener =
                    TcpListener::from_std(std_listener).map_err(|source| EndpointError::Bind {
                        addr,
                        vehicle,
                        side: side_name(chan),
                        source,
                    })?;
                let client = TcpClient {
                    port,
                    decoder: FrameDecoder::new(),
                    undecodable: 0,
                };
                runtime.spawn(serve(listener, rx, shutdown_rx.clone(), client));
            }
            let [gcs, companion]: [mpsc::Sender<Arc<[u8]>>; NUM_CHANS] = txs
                .try_into()
                .map_err(|_| EndpointError::Runtime(io::Error::other("port count")))?;
            senders.push([gcs, companion]);
        }
        Ok(Self {
            ports,
            senders,
            udp_out: Vec::new(),
            events,
            event_tx,
            shutdown_rx,
            shutdown,
            runtime: Some(runtime),
        })
    }

    /// Mirrors every vehicle's GCS port to UDP `dest`, as MAVProxy's `--out`
    /// does for ArduPilot SITL: each vehicle sends what its GCS port sends, one
    /// frame per datagram, from a socket of its own (so a GCS there tells the
    /// vehicles apart and answers each), and what comes back to that socket is
    /// GCS-port input. For MAVSDK's default `udpin://0.0.0.0:14540`.
    pub fn mirror_gcs_udp(&mut self, dest: SocketAddr) -> Result<(), EndpointError> {
        let Some(runtime) = self.runtime.as_ref() else {
            return Ok(());
        };
        let local: SocketAddr = if dest.is_ipv4() {
            (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        for vehicle in 0..self.ports.len() {
            let err = |source| EndpointError::UdpOut {
                dest,
                vehicle,
                source,
            };
            let sock = StdUdpSocket::bind(local).map_err(err)?;
            sock.set_nonblocking(true).map_err(err)?;
            let _guard = runtime.enter();
            let sock = UdpSocket::from_std(sock).map_err(err)?;
            let (tx, rx) = mpsc::channel(SEND_QUEUE);
            self.udp_out.push(tx);
            let port = Port {
                vehicle,
                chan: CHAN_GCS,
                events: self.event_tx.clone(),
                shutdown: self.shutdown_rx.clone(),
            };
            runtime.spawn(port.run_udp(sock, dest, rx));
        }
        Ok(())
    }

    /// The bound addresses, by vehicle.
    pub fn ports(&self) -> &[VehiclePorts] {
        &self.ports
    }

    /// Queues one encoded frame for a port; false if it was dropped (queue full
    /// or port closed).
    pub fn send(&self, vehicle: usize, chan: Chan, frame: Arc<[u8]>) -> bool {
        if chan == CHAN_GCS
            && let Some(udp) = self.udp_out.get(vehicle)
        {
            // Best effort, as UDP itself: a full queue drops the frame.
            let _ = udp.try_send(Arc::clone(&frame));
        }
        self.senders
            .get(vehicle)
            .and_then(|s| s.get(chan))
            .is_some_and(|tx| tx.try_send(frame).is_ok())
    }

    /// The next port event, if any, without waiting.
    pub fn try_recv(&self) -> Option<PortEvent> {
        self.events.try_recv().ok()
    }

    /// The next port event, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Option<PortEvent> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Closes every port and client connection.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        let _ = self.shutdown.send(true);
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_secs(1));
        }
    }
}

impl Drop for Endpoints {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One listening port's task.
struct Port {
    vehicle: usize,
    chan: Chan,
    events: std_mpsc::Sender<PortEvent>,
    shutdown: watch::Receiver<bool>,
}

impl Port {
    /// The UDP mirror of a GCS port: sends every queued frame to `dest` and
    /// hands what arrives on the socket to the world as GCS-port frames.
    async fn run_udp(
        mut self,
        sock: UdpSocket,
        dest: SocketAddr,
        mut rx: mpsc::Receiver<Arc<[u8]>>,
    ) {
        let mut decoder = FrameDecoder::new();
        let mut buf = vec![0u8; 2048];
        let mut undecodable = 0;
        loop {
            tokio::select! {
                // An error (e.g. ICMP port unreachable while nobody listens at
                // `dest`) is no frame.
                got = sock.recv_from(&mut buf) => if let Ok((n, _from)) = got
                    && !self.forward(&mut decoder, &buf[..n], &mut undecodable)
                {
                    return;
                },
                msg = rx.recv() => match msg {
                    // Nobody listening is not an error: the datagram is lost.
                    Some(frame) => { let _ = sock.send_to(&frame, dest).await; }
                    None => return,
                },
                _ = self.shutdown.changed() => return,
            }
        }
    }

    /// Decodes received `bytes` and hands every frame to the world, then reports
    /// frames that framed but did not decode since the last report
    /// (`undecodable`: the count reported so far). False once the world is gone.
    fn forward(&self, decoder: &mut FrameDecoder, bytes: &[u8], undecodable: &mut u64) -> bool {
        decoder.push(bytes);
        while let Some(frame) = decoder.next_frame() {
            let ev = PortEvent::Frame {
                vehicle: self.vehicle,
                chan: self.chan,
                frame: Box::new(frame),
            };
            if self.events.send(ev).is_err() {
                return false;
            }
        }
        let bad = decoder.stats().bad_payload;
        if bad > *undecodable {
            let _ = self.events.send(PortEvent::Undecodable {
                vehicle: self.vehicle,
                chan: self.chan,
                count: bad - *undecodable,
            });
            *undecodable = bad;
        }
        true
    }
}

/// One TCP client of a port (the accept and session loops are [`super::serve`]'s).
struct TcpClient {
    port: Port,
    decoder: FrameDecoder,
    undecodable: u64,
}

impl Session for TcpClient {
    fn connected(&mut self, peer: SocketAddr) {
        let p = &self.port;
        tracing::info!(vehicle = p.vehicle, chan = p.chan, %peer, "client connected");
        let _ = p.events.send(PortEvent::Connected {
            vehicle: p.vehicle,
            chan: p.chan,
            peer,
        });
        self.decoder = FrameDecoder::new();
        self.undecodable = 0;
    }

    fn received(&mut self, _peer: SocketAddr, bytes: &[u8]) {
        self.port
            .forward(&mut self.decoder, bytes, &mut self.undecodable);
    }

    fn left(&mut self, peer: SocketAddr) {
        let p = &self.port;
        let stats = self.decoder.stats();
        tracing::info!(
            vehicle = p.vehicle,
            chan = p.chan,
            %peer,
            frames = stats.frames,
            bad_frames = stats.bad_frames(),
            "client left"
        );
        let _ = p.events.send(PortEvent::Disconnected {
            vehicle: p.vehicle,
            chan: p.chan,
            peer,
            stats,
        });
    }

    fn accept_failed(&self, e: &io::Error) {
        tracing::warn!(
            vehicle = self.port.vehicle,
            chan = self.port.chan,
            "accept failed: {e}"
        );
    }
}
