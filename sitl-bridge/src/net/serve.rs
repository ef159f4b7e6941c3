//! One TCP port served to one client at a time, the next client once the last
//! one left (as ArduPilot SITL serves its ports): the accept loop and the
//! session loop every listening port of the bridge shares — the vehicles'
//! MAVLink ports ([`super::endpoint`]) and the RF front-end ports
//! ([`super::rf_port`]). What a port does with its client's bytes is its
//! [`Session`].
//!
//! Frames queued for the port while nobody is connected are dropped, as on an
//! unplugged serial port; a new client does not get what was queued before it
//! came. Queued frames are written in one go (up to [`WRITE_BATCH`] bytes).

use std::net::SocketAddr;
use std::sync::Arc;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};

/// Most bytes written to a client in one call.
pub const WRITE_BATCH: usize = 64 * 1024;
/// Read buffer per client, bytes.
const READ_BUF: usize = 8192;

/// What one port does with its clients.
pub trait Session: Send + 'static {
    /// A client connected (start its decoding afresh).
    fn connected(&mut self, peer: SocketAddr);
    /// Bytes client `peer` sent.
    fn received(&mut self, peer: SocketAddr, bytes: &[u8]);
    /// The client left, or its connection failed.
    fn left(&mut self, peer: SocketAddr);
    /// `listener.accept()` failed (the port goes on after a short pause).
    fn accept_failed(&self, error: &std::io::Error);
}

/// Serves `listener` until `shutdown` turns true or `outgoing` closes: one
/// client at a time, its bytes to `session`, the frames of `outgoing` to it.
pub async fn serve<S: Session>(
    listener: TcpListener,
    mut outgoing: mpsc::Receiver<Arc<[u8]>>,
    mut shutdown: watch::Receiver<bool>,
    mut session: S,
) {
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let more = one_client(stream, peer, &mut outgoing, &mut shutdown, &mut session).await;
                    if !more {
                        return;
                    }
                }
                Err(e) => {
                    session.accept_failed(&e);
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                }
            },
            // Nobody connected: what the port would send is lost.
            out = outgoing.recv() => if out.is_none() { return },
            _ = shutdown.changed() => return,
        }
    }
}

/// Serves one client; false when the port is to stop (shutdown, or nothing
/// more to send ever).
async fn one_client<S: Session>(
    stream: TcpStream,
    peer: SocketAddr,
    outgoing: &mut mpsc::Receiver<Arc<[u8]>>,
    shutdown: &mut watch::Receiver<bool>,
    session: &mut S,
) -> bool {
    let _ = stream.set_nodelay(true);
    // Frames queued before this client came are not its business.
    while outgoing.try_recv().is_ok() {}
    session.connected(peer);
    let (mut rd, mut wr) = stream.into_split();
    let mut buf = vec![0u8; READ_BUF];
    let mut out = Vec::with_capacity(READ_BUF);
    let more = loop {
        tokio::select! {
            n = rd.read(&mut buf) => match n {
                Ok(0) | Err(_) => break true,
                Ok(n) => session.received(peer, &buf[..n]),
            },
            frame = outgoing.recv() => match frame {
                Some(first) => {
                    out.clear();
                    out.extend_from_slice(&first);
                    while out.len() < WRITE_BATCH {
                        match outgoing.try_recv() {
                            Ok(f) => out.extend_from_slice(&f),
                            Err(_) => break,
                        }
                    }
                    if wr.write_all(&out).await.is_err() {
                        break true;
                    }
                }
                None => break false,
            },
            _ = shutdown.changed() => break false,
        }
    };
    session.left(peer);
    more
}
