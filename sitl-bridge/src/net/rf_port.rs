//! The RF front-end ports: one TCP listener per vehicle (5766 + 10·i by
//! default), one client (the vehicle's companion) at a time, the next one once
//! the last left. Array frames go out; beacon settings and frame
//! acknowledgements come in, each checked by `rf_model::frontend`'s decoder.
//!
//! Sockets run on a small tokio runtime of their own; the world thread talks
//! to them through channels only. A port's send queue holds a few frames: a
//! client that reads too slowly loses frames (counted), it does not stall the
//! world.

use std::io;
use std::net::{IpAddr, SocketAddr, TcpListener as StdListener};
use std::sync::Arc;
use std::sync::mpsc as std_mpsc;

use rf_model::frontend::{DecodeStats, Decoder, FrameError, Message};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};

use super::endpoint::INSTANCE_STRIDE;
use super::serve::{Session, serve};

/// Encoded array frames queued per port before new ones are dropped.
const SEND_QUEUE: usize = 4;

/// Something that happened on an RF port.
#[derive(Debug)]
pub enum RfEvent {
    Connected {
        vehicle: usize,
        peer: SocketAddr,
    },
    /// A valid message from the companion.
    Message {
        vehicle: usize,
        msg: Message,
    },
    /// A frame the decoder refused (already logged).
    Refused {
        vehicle: usize,
        error: FrameError,
    },
    /// The client left; `stats` covers its connection; `truncated` is true when
    /// it left in the middle of a frame.
    Disconnected {
        vehicle: usize,
        peer: SocketAddr,
        stats: DecodeStats,
        truncated: bool,
    },
}

/// Opening the RF ports failed.
#[derive(Debug, thiserror::Error)]
pub enum RfPortError {
    #[error(
        "RF base port {base} leaves no room for {vehicles} vehicles: ports up to {last} are needed, 65535 is the highest"
    )]
    PortRange {
        base: u16,
        vehicles: usize,
        last: u64,
    },
    #[error("cannot listen on {addr} (vehicle {vehicle}, RF port): {source}")]
    Bind {
        addr: SocketAddr,
        vehicle: usize,
        source: io::Error,
    },
    #[error("cannot start the RF network runtime: {0}")]
    Runtime(io::Error),
}

/// Every vehicle's RF port.
#[derive(Debug)]
pub struct RfPorts {
    addrs: Vec<SocketAddr>,
    senders: Vec<mpsc::Sender<Arc<[u8]>>>,
    events: std_mpsc::Receiver<RfEvent>,
    shutdown: watch::Sender<bool>,
    runtime: Option<tokio::runtime::Runtime>,
}

impl RfPorts {
    /// Binds vehicle i's port on `bind`, `base_port` + 10·i (0: system-chosen).
    pub fn bind(bind: IpAddr, base_port: u16, vehicles: usize) -> Result<Self, RfPortError> {
        if base_port != 0 && vehicles > 0 {
            let last = u64::from(base_port) + u64::from(INSTANCE_STRIDE) * (vehicles as u64 - 1);
            if last > u64::from(u16::MAX) {
                return Err(RfPortError::PortRange {
                    base: base_port,
                    vehicles,
                    last,
                });
            }
        }
        let mut listeners = Vec::with_capacity(vehicles);
        for vehicle in 0..vehicles {
            let port = if base_port == 0 {
                0
            } else {
                base_port + INSTANCE_STRIDE * vehicle as u16
            };
            let addr = SocketAddr::new(bind, port);
            let bind_err = |source| RfPortError::Bind {
                addr,
                vehicle,
                source,
            };
            let l = StdListener::bind(addr).map_err(bind_err)?;
            l.set_nonblocking(true).map_err(bind_err)?;
            let local = l.local_addr().map_err(bind_err)?;
            listeners.push((l, local));
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("sitl-rf")
            .enable_io()
            .build()
            .map_err(RfPortError::Runtime)?;
        let (event_tx, events) = std_mpsc::channel();
        let (shutdown, shutdown_rx) = watch::channel(false);
        let mut addrs = Vec::with_capacity(vehicles);
        let mut senders = Vec::with_capacity(vehicles);
        for (vehicle, (std_listener, addr)) in listeners.into_iter().enumerate() {
            let (tx, rx) = mpsc::channel(SEND_QUEUE);
            let _guard = runtime.enter();
            let listener =
                TcpListener::from_std(std_listener).map_err(|source| RfPortError::Bind {
                    addr,
                    vehicle,
                    source,
                })?;
            let port = Port {
                vehicle,
                events: event_tx.clone(),
                decoder: Decoder::new(),
            };
            runtime.spawn(serve(listener, rx, shutdown_rx.clone(), port));
            addrs.push(addr);
            senders.push(tx);
        }
        Ok(Self {
            addrs,
            senders,
            events,
            shutdown,
            runtime: Some(runtime),
        })
    }

    /// The bound address of each vehicle's port.
    pub fn addrs(&self) -> &[SocketAddr] {
        &self.addrs
    }

    /// Queues one encoded frame; false if dropped (queue full or port closed).
    pub fn send(&self, vehicle: usize, frame: Arc<[u8]>) -> bool {
        self.senders
            .get(vehicle)
            .is_some_and(|tx| tx.try_send(frame).is_ok())
    }

    pub fn try_recv(&self) -> Option<RfEvent> {
        self.events.try_recv().ok()
    }

    fn stop(&mut self) {
        let _ = self.shutdown.send(true);
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_secs(1));
        }
    }
}

impl Drop for RfPorts {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One vehicle's RF port (the accept and session loops are [`super::serve`]'s).
struct Port {
    vehicle: usize,
    events: std_mpsc::Sender<RfEvent>,
    decoder: Decoder,
}

impl Session for Port {
    fn connected(&mut self, peer: SocketAddr) {
        tracing::info!(vehicle = self.vehicle, %peer, "RF client connected");
        let _ = self.events.send(RfEvent::Connected {
            vehicle: self.vehicle,
            peer,
        });
        self.decoder = Decoder::new();
    }

    fn received(&mut self, peer: SocketAddr, bytes: &[u8]) {
        self.decoder.push(bytes);
        while let Some(result) = self.decoder.next_message() {
            let ev = match result {
                Ok(msg) => RfEvent::Message {
                    vehicle: self.vehicle,
                    msg,
                },
                Err(error) => {
                    tracing::warn!(
                        vehicle = self.vehicle,
                        %peer,
                        "RF port: refused a frame from the companion: {error}"
                    );
                    RfEvent::Refused {
                        vehicle: self.vehicle,
                        error,
                    }
                }
            };
            if self.events.send(ev).is_err() {
                break;
            }
        }
    }

    fn left(&mut self, peer: SocketAddr) {
        let stats = self.decoder.stats();
        let truncated = self.decoder.buffered() > 0;
        if truncated {
            tracing::warn!(
                vehicle = self.vehicle,
                %peer,
                bytes = self.decoder.buffered(),
                "RF port: the companion left in the middle of a frame"
            );
        }
        tracing::info!(
            vehicle = self.vehicle,
            %peer,
            frames = stats.frames,
            refused = stats.refused,
            skipped_bytes = stats.skipped_bytes,
            "RF client left"
        );
        let _ = self.events.send(RfEvent::Disconnected {
            vehicle: self.vehicle,
            peer,
            stats,
            truncated,
        });
    }

    fn accept_failed(&self, e: &io::Error) {
        tracing::warn!(vehicle = self.vehicle, "RF port: accept failed: {e}");
    }
}
