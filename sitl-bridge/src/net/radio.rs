//! The radio medium: the swarm's radio network (an XBee network in the real
//! system) as one shared channel that the world thread steps.
//!
//! Every vehicle's radio modem is a TCP port (5768 + 10·i by default, one
//! client at a time: the companion's radio link, as the XBee's serial line
//! would be). The ground station is the other member: every frame it receives
//! goes out by UDP to 127.0.0.1:14550 from one local socket, and datagrams
//! that come back to that socket are the ground station's frames.
//!
//! A frame one member transmits is scheduled for every other member in range
//! (true distance ≤ the link's range, at the moment it is sent) at send time +
//! the link's latency, unless the link's loss draws it lost. Frames are
//! forwarded byte for byte, signature included, and so are frames with a good
//! checksum whose payload the dialect cannot decode. Time is the simulated time the
//! caller passes to [`RadioMedium::step`]: the medium has no clock of its own,
//! so a lockstep run repeats exactly.
//!
//! The sockets are non-blocking and are served by the world thread inside
//! `step`, so the medium knows exactly how many frames it has written to each
//! connection and read from it (the lockstep counters), without a queue in
//! between that could hold frames meant for a connection that is gone.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, HashMap, VecDeque};
use std::io::{self, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::Arc;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::endpoint::INSTANCE_STRIDE;
use super::frame::{Checked, DecodeStats, Frame, FrameDecoder, RawFrame};

/// Vehicle 0's radio modem port; vehicle i listens on this + 10·i.
pub const DEFAULT_RADIO_BASE_PORT: u16 = 5768;
/// Where the ground-station side sends (the port a stock GCS listens on).
pub const DEFAULT_GCS_UDP: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 14550);
/// Bytes waiting to be written to one client before further frames for it are
/// dropped (a modem whose serial line is not read overflows).
const MAX_BACKLOG_BYTES: usize = 256 * 1024;
/// Frames delivered to the ground station kept for [`RadioMedium::take_gcs_frames`]
/// before the oldest are dropped (when nobody takes them).
const MAX_GCS_FRAMES: usize = 4096;
/// Bytes read from one connection per poll, so one fast sender cannot hold up
/// the world thread.
const MAX_READ_PER_POLL: usize = 64 * 1024;
/// Largest UDP datagram taken from the ground station.
const MAX_DATAGRAM: usize = 65_536;

/// A member of the radio network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Member {
    /// Vehicle `i` (0-based) through its radio modem port.
    Vehicle(usize),
    /// The ground station, at home (the world's NED origin).
    Gcs,
}

impl std::fmt::Display for Member {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Member::Vehicle(i) => write!(f, "vehicle {i}"),
            Member::Gcs => f.write_str("the ground station"),
        }
    }
}

/// Different settings for the link between two members, both directions.
/// `None` keeps the medium's setting.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkOverride {
    pub a: Member,
    pub b: Member,
    /// Probability that a frame is lost, 0 ..= 1.
    pub loss: Option<f64>,
    /// Delay from sending to delivery, seconds (simulated time), 0 ..= 10.
    pub latency_s: Option<f64>,
    /// Largest distance at which frames are delivered, metres (> 0). For a
    /// link with the ground station, the distance from home; without an
    /// override the ground station hears everyone.
    pub range_m: Option<f64>,
}

/// How the radio medium is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct RadioConfig {
    /// Off: no ports are opened and nothing is delivered.
    pub enabled: bool,
    /// Address the modem ports listen on.
    pub bind: IpAddr,
    /// Vehicle 0's modem port; vehicle i uses base + 10·i. 0 lets the system
    /// choose every port (tests).
    pub base_port: u16,
    /// Where the ground-station side sends its frames by UDP; `None`: no UDP
    /// socket (the ground station is then only the bridge's hook).
    pub gcs_udp: Option<SocketAddr>,
    /// The local address of the ground-station UDP socket (port 0: any).
    pub gcs_bind: SocketAddr,
    /// Largest distance between two vehicles at which frames are delivered,
    /// metres (true positions), > 0.
    pub range_m: f64,
    /// Delay from sending to delivery, seconds of simulated time, 0 ..= 10.
    pub latency_s: f64,
    /// Probability that a frame is lost on a link, 0 ..= 1.
    pub loss: f64,
    /// Seeds the loss draws (one random stream per directed link).
    pub seed: u64,
    /// Per-link settings that differ from the above.
    pub links: Vec<LinkOverride>,
}

impl Default for RadioConfig {
    /// On, ports 5768 + 10·i on 127.0.0.1, the ground station on UDP
    /// 127.0.0.1:14550, 1000 m range, 20 ms latency, no loss, seed 1.
    fn default() -> Self {
        Self {
            enabled: true,
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
            base_port: DEFAULT_RADIO_BASE_PORT,
            gcs_udp: Some(DEFAULT_GCS_UDP),
            gcs_bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0),
            range_m: 1000.0,
            latency_s: 0.02,
            loss: 0.0,
            seed: 1,
            links: Vec::new(),
        }
    }
}

impl RadioConfig {
    /// The default settings with the medium switched off.
    pub fn disabled() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// The default settings on ports the system chooses and without the
    /// ground-station UDP socket: what tests running side by side need.
    pub fn ephemeral() -> Self {
        Self {
            base_port: 0,
            gcs_udp: None,
            ..Self::default()
        }
    }

    /// Checks every value against its accepted range.
    pub fn validate(&self, vehicles: usize) -> Result<(), RadioError> {
        check_range("range_m", self.range_m)?;
        check_latency("latency_s", self.latency_s)?;
        check_loss("loss", self.loss)?;
        for (i, l) in self.links.iter().enumerate() {
            for m in [l.a, l.b] {
                if let Member::Vehicle(v) = m
                    && v >= vehicles
                {
                    return Err(RadioError::LinkMember {
                        link: i,
                        vehicle: v,
                        vehicles,
                    });
                }
            }
            if l.a == l.b {
                return Err(RadioError::LinkToItself {
                    link: i,
                    member: l.a,
                });
            }
            if let Some(r) = l.range_m {
                check_range(&format!("links[{i}].range_m"), r)?;
            }
            if let Some(t) = l.latency_s {
                check_latency(&format!("links[{i}].latency_s"), t)?;
            }
            if let Some(p) = l.loss {
                check_loss(&format!("links[{i}].loss"), p)?;
            }
        }
        Ok(())
    }
}

fn check_range(key: &str, v: f64) -> Result<(), RadioError> {
    if v > 0.0 && !v.is_nan() {
        Ok(())
    } else {
        Err(RadioError::OutOfRange {
            key: key.to_string(),
            value: v,
            expected: "more than 0 m (inf: unlimited)",
        })
    }
}

fn check_latency(key: &str, v: f64) -> Result<(), RadioError> {
    if (0.0..=10.0).contains(&v) {
        Ok(())
    } else {
        Err(RadioError::OutOfRange {
            key: key.to_string(),
            value: v,
            expected: "0 ..= 10 s",
        })
    }
}

fn check_loss(key: &str, v: f64) -> Result<(), RadioError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(RadioError::OutOfRange {
            key: key.to_string(),
            value: v,
            expected: "a probability, 0 ..= 1",
        })
    }
}

/// The radio medium could not start.
#[derive(Debug, thiserror::Error)]
pub enum RadioError {
    #[error("radio {key} = {value} is out of range; expected {expected}")]
    OutOfRange {
        key: String,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "radio links[{link}] names vehicle {vehicle}, but there are {vehicles} vehicles (0 ..= {})",
        vehicles.saturating_sub(1)
    )]
    LinkMember {
        link: usize,
        vehicle: usize,
        vehicles: usize,
    },
    #[error("radio links[{link}] joins {member} to itself; expected two different members")]
    LinkToItself { link: usize, member: Member },
    #[error(
        "radio base port {base} leaves no room for {vehicles} vehicles: ports up to {last} are needed, 65535 is the highest"
    )]
    PortRange {
        base: u16,
        vehicles: usize,
        last: u64,
    },
    #[error("cannot listen on {addr} (vehicle {vehicle}'s radio modem port): {source}")]
    Bind {
        addr: SocketAddr,
        vehicle: usize,
        source: io::Error,
    },
    #[error("cannot open the ground-station UDP socket on {addr}: {source}")]
    GcsBind { addr: SocketAddr, source: io::Error },
}

/// What the medium did since it was opened. Deliveries count once per frame
/// and receiver (a frame heard by three members is three deliveries).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RadioStats {
    /// Valid frames transmitted by members (vehicles and ground station).
    pub frames_sent: u64,
    /// Frames written to a receiver (a modem client or the ground station).
    pub delivered: u64,
    /// Deliveries not made: the receiver was out of range when it was sent.
    pub lost_range: u64,
    /// Deliveries not made: lost by the link's loss probability.
    pub lost_random: u64,
    /// Deliveries not made: an outage (all, or of one member) was on.
    pub lost_outage: u64,
    /// Deliveries not made: no client on the receiver's modem port when the
    /// frame arrived.
    pub no_client: u64,
    /// Deliveries not made: the receiver's client did not read its backlog.
    pub dropped_backlog: u64,
    /// Frames for the ground station the bridge did not take in time.
    pub gcs_frames_dropped: u64,
    /// UDP datagrams to the ground station that could not be sent.
    pub gcs_send_errors: u64,
    /// Bytes received that were not part of a valid frame.
    pub bad_bytes: u64,
    /// Rejected candidate frames (bad checksum, unknown id, bad flags).
    pub bad_frames: u64,
    /// Frames with a good checksum whose payload the dialect cannot decode
    /// (e.g. COMMAND_ACK for command 11): forwarded all the same, as a
    /// transparent modem would, but not shown to the hook.
    pub undecodable: u64,
    /// Modem clients accepted.
    pub connections: u64,
}

/// Settings of one directed link, resolved from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LinkParams {
    loss: f64,
    latency_ns: i64,
    range_m: f64,
}

/// One client on a modem port.
#[derive(Debug)]
struct Conn {
    stream: TcpStream,
    peer: SocketAddr,
    decoder: FrameDecoder,
    /// Bytes written into `out` but not yet into the socket.
    out: Vec<u8>,
    frames_read: u32,
    frames_written: u32,
    /// Lockstep: frames read but not yet transmitted (see [`RadioMedium::set_hold`]).
    held: VecDeque<Carried>,
    /// Frames read and transmitted (read = released + held).
    frames_released: u32,
    bytes_in: u64,
    frame_bytes_in: u64,
    /// Decoder counts already added to the medium's stats.
    skipped_seen: u64,
    bad_seen: u64,
}

impl Conn {
    fn new(stream: TcpStream, peer: SocketAddr) -> Self {
        Self {
            stream,
            peer,
            decoder: FrameDecoder::keeping_undecodable(),
            out: Vec::new(),
            frames_read: 0,
            frames_written: 0,
            held: VecDeque::new(),
            frames_released: 0,
            bytes_in: 0,
            frame_bytes_in: 0,
            skipped_seen: 0,
            bad_seen: 0,
        }
    }

    /// Writes what the socket takes now; false if the connection failed.
    fn flush(&mut self) -> bool {
        while !self.out.is_empty() {
            match self.stream.write(&self.out) {
                Ok(0) => return false,
                Ok(n) => {
                    self.out.drain(..n);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => return false,
            }
        }
        true
    }
}

/// A vehicle's modem port.
#[derive(Debug)]
struct ModemPort {
    listener: TcpListener,
    conn: Option<Conn>,
    /// Frames read are held for [`RadioMedium::release`] instead of sent.
    hold: bool,
}

/// The ground-station UDP socket.
#[derive(Debug)]
struct GcsSocket {
    socket: UdpSocket,
    peer: SocketAddr,
    local: SocketAddr,
}

/// What the medium carries: a decoded frame, or one it forwards undecoded.
#[derive(Debug)]
enum Carried {
    Frame(Arc<Frame>),
    Raw(RawFrame),
}

impl Carried {
    fn from_checked(c: Checked) -> Self {
        match c {
            Checked::Frame(f) => Carried::Frame(Arc::from(f)),
            Checked::Undecodable(r) => Carried::Raw(r),
        }
    }

    fn bytes(&self) -> &[u8] {
        match self {
            Carried::Frame(f) => &f.bytes,
            Carried::Raw(r) => &r.bytes,
        }
    }
}

/// Rejected candidates (frames forwarded undecoded are not among them).
fn rejected(s: &DecodeStats) -> u64 {
    s.bad_frames() - s.bad_payload
}

/// A frame on its way to one receiver.
#[derive(Debug)]
struct Pending {
    due_ns: i64,
    /// Transmission order, so frames due at the same time keep it.
    order: u64,
    to: Member,
    frame: Arc<Carried>,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.due_ns, self.order).cmp(&(other.due_ns, other.order))
    }
}

/// The radio network of a world: modem ports, the ground-station socket and
/// the frames in flight. Stepped by the world thread.
#[derive(Debug)]
pub struct RadioMedium {
    enabled: bool,
    modems: Vec<ModemPort>,
    ports: Vec<SocketAddr>,
    gcs: Option<GcsSocket>,
    default_link: LinkParams,
    /// Ground-station links without an override hear everyone.
    default_gcs_link: LinkParams,
    /// Overrides by (lower, higher) member.
    links: HashMap<(Member, Member), LinkParams>,
    seed: u64,
    /// One random stream per directed link, created when first needed.
    rngs: HashMap<(Member, Member), ChaCha8Rng>,
    in_flight: BinaryHeap<Reverse<Pending>>,
    next_order: u64,
    /// Latest true positions, world NED, metres, by vehicle.
    positions_ned_m: Vec<Vector3<f64>>,
    outage: bool,
    member_outage: Vec<bool>,
    gcs_outage: bool,
    gcs_frames: VecDeque<Arc<Frame>>,
    stats: RadioStats,
    read_buf: Vec<u8>,
}

impl RadioMedium {
    /// Opens the modem ports of `vehicles` vehicles and the ground-station
    /// socket now (so a port in use is reported at once). A disabled config
    /// opens nothing.
    pub fn bind(cfg: &RadioConfig, vehicles: usize) -> Result<Self, RadioError> {
        cfg.validate(vehicles)?;
        let mut modems = Vec::new();
        let mut gcs = None;
        if cfg.enabled {
            if cfg.base_port != 0 && vehicles > 0 {
                let last =
                    u64::from(cfg.base_port) + u64::from(INSTANCE_STRIDE) * (vehicles as u64 - 1);
                if last > u64::from(u16::MAX) {
                    return Err(RadioError::PortRange {
                        base: cfg.base_port,
                        vehicles,
                        last,
                    });
                }
            }
            for v in 0..vehicles {
                let port = if cfg.base_port == 0 {
                    0
                } else {
                    cfg.base_port + INSTANCE_STRIDE * v as u16
                };
                let addr = SocketAddr::new(cfg.bind, port);
                let err = |source| RadioError::Bind {
                    addr,
                    vehicle: v,
                    source,
                };
                let listener = TcpListener::bind(addr).map_err(err)?;
                listener.set_nonblocking(true).map_err(err)?;
                modems.push(ModemPort {
                    listener,
                    conn: None,
                    hold: false,
                });
            }
            if let Some(peer) = cfg.gcs_udp {
                let err = |source| RadioError::GcsBind {
                    addr: cfg.gcs_bind,
                    source,
                };
                let socket = UdpSocket::bind(cfg.gcs_bind).map_err(err)?;
                socket.set_nonblocking(true).map_err(err)?;
                let local = socket.local_addr().map_err(err)?;
                gcs = Some(GcsSocket {
                    socket,
                    peer,
                    local,
                });
            }
        }
        let mut ports = Vec::with_capacity(modems.len());
        for (vehicle, m) in modems.iter().enumerate() {
            let addr = m.listener.local_addr().map_err(|source| RadioError::Bind {
                addr: SocketAddr::new(cfg.bind, 0),
                vehicle,
                source,
            })?;
            ports.push(addr);
        }
        let default_link = LinkParams {
            loss: cfg.loss,
            latency_ns: seconds_to_ns(cfg.latency_s),
            range_m: cfg.range_m,
        };
        let default_gcs_link = LinkParams {
            range_m: f64::INFINITY,
            ..default_link
        };
        let mut links = HashMap::new();
        for l in &cfg.links {
            let key = link_key(l.a, l.b);
            let base = links.get(&key).copied().unwrap_or(if key.1 == Member::Gcs {
                default_gcs_link
            } else {
                default_link
            });
            links.insert(
                key,
                LinkParams {
                    loss: l.loss.unwrap_or(base.loss),
                    latency_ns: l.latency_s.map_or(base.latency_ns, seconds_to_ns),
                    range_m: l.range_m.unwrap_or(base.range_m),
                },
            );
        }
        Ok(Self {
            enabled: cfg.enabled,
            modems,
            ports,
            gcs,
            default_link,
            default_gcs_link,
            links,
            seed: cfg.seed,
            rngs: HashMap::new(),
            in_flight: BinaryHeap::new(),
            next_order: 0,
            positions_ned_m: Vec::new(),
            outage: false,
            member_outage: vec![false; vehicles],
            gcs_outage: false,
            gcs_frames: VecDeque::new(),
            stats: RadioStats::default(),
            read_buf: vec![0; MAX_DATAGRAM],
        })
    }

    /// Whether the medium carries anything.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// The modem ports' bound addresses, by vehicle (empty when disabled).
    pub fn ports(&self) -> &[SocketAddr] {
        &self.ports
    }

    /// The ground-station UDP socket's local address, if it has one.
    pub fn gcs_local_addr(&self) -> Option<SocketAddr> {
        self.gcs.as_ref().map(|g| g.local)
    }

    /// Where the ground-station frames are sent, if anywhere.
    pub fn gcs_peer_addr(&self) -> Option<SocketAddr> {
        self.gcs.as_ref().map(|g| g.peer)
    }

    /// Takes the vehicles' true positions (world NED, metres, by vehicle) and
    /// serves the sockets at simulated time `now_s` (see [`RadioMedium::poll`]).
    pub fn step(&mut self, now_s: f64, positions_ned_m: &[Vector3<f64>]) {
        self.positions_ned_m.clear();
        self.positions_ned_m.extend_from_slice(positions_ned_m);
        self.poll(now_s);
    }

    /// Serves the sockets at simulated time `now_s` with the positions of the
    /// last step: accepts clients, reads what members sent and transmits it,
    /// writes the deliveries that are due. Calling it again at the same time
    /// is harmless (a lockstep wait loop does, to read what it waits for).
    pub fn poll(&mut self, now_s: f64) {
        if !self.enabled {
            return;
        }
        let now_ns = seconds_to_ns(now_s);
        self.accept_clients();
        for v in 0..self.modems.len() {
            self.read_modem(v, now_ns);
        }
        self.read_gcs(now_ns);
        self.deliver_due(now_ns);
        for v in 0..self.modems.len() {
            let failed = self.modems[v].conn.as_mut().is_some_and(|c| !c.flush());
            if failed {
                self.close(v, "write failed");
            }
        }
    }

    /// As if the ground station transmitted `bytes` (one or more raw frames;
    /// anything that is not a valid frame is counted and skipped) at `now_s`.
    pub fn inject_from_gcs(&mut self, now_s: f64, bytes: &[u8]) {
        if !self.enabled {
            return;
        }
        let now_ns = seconds_to_ns(now_s);
        for frame in self.frames_of_datagram(bytes) {
            self.transmit(Member::Gcs, frame, now_ns);
        }
    }

    /// While on, every frame transmitted is lost (counted in `lost_outage`).
    pub fn set_outage(&mut self, on: bool) {
        self.outage = on;
    }

    /// While on, every frame `member` transmits or would receive is lost (a
    /// vehicle whose radio failed, or the ground station switched off).
    pub fn set_member_outage(&mut self, member: Member, on: bool) {
        match member {
            Member::Gcs => self.gcs_outage = on,
            Member::Vehicle(v) => {
                if let Some(m) = self.member_outage.get_mut(v) {
                    *m = on;
                }
            }
        }
    }

    /// The frames delivered to the ground station since the last call, oldest
    /// first (the bridge hands them to its hook). At most 4096 are kept.
    pub fn take_gcs_frames(&mut self) -> Vec<Arc<Frame>> {
        self.gcs_frames.drain(..).collect()
    }

    /// Whether vehicle `vehicle`'s modem port has a client.
    pub fn is_connected(&self, vehicle: usize) -> bool {
        self.modems.get(vehicle).is_some_and(|m| m.conn.is_some())
    }

    /// Frames written to vehicle `vehicle`'s current client since it
    /// connected (0 without one).
    pub fn frames_written(&self, vehicle: usize) -> u32 {
        self.conn(vehicle).map_or(0, |c| c.frames_written)
    }

    /// Lockstep: while on, the frames read from vehicle `vehicle`'s client
    /// are held, not transmitted, until [`RadioMedium::release`] lets them go
    /// at a frame boundary; so the simulated time a frame is sent at does not
    /// depend on when its bytes happened to arrive. Turning it off transmits
    /// what is held at `now_s`.
    pub fn set_hold(&mut self, vehicle: usize, on: bool, now_s: f64) {
        let Some(m) = self.modems.get_mut(vehicle) else {
            return;
        };
        let was = std::mem::replace(&mut m.hold, on);
        if was && !on {
            self.release(vehicle, None, now_s);
        }
    }

    /// Transmits, at `now_s`, the held frames of vehicle `vehicle` up to
    /// `upto` frames released since its client connected (`None`: all of
    /// them), oldest first. Frames beyond `upto` stay held.
    pub fn release(&mut self, vehicle: usize, upto: Option<u32>, now_s: f64) {
        self.release_at(vehicle, upto, seconds_to_ns(now_s));
    }

    fn release_at(&mut self, vehicle: usize, upto: Option<u32>, now_ns: i64) {
        let mut frames = Vec::new();
        if let Some(conn) = self.modems.get_mut(vehicle).and_then(|m| m.conn.as_mut()) {
            let n = upto.map_or(conn.held.len(), |u| {
                (u.saturating_sub(conn.frames_released) as usize).min(conn.held.len())
            });
            frames.extend(conn.held.drain(..n));
            conn.frames_released = conn.frames_released.wrapping_add(n as u32);
        }
        for f in frames {
            self.transmit(Member::Vehicle(vehicle), f, now_ns);
        }
    }

    /// Frames with a good checksum (decoded or not) read from vehicle
    /// `vehicle`'s current client since it connected (0 without one).
    pub fn frames_read(&self, vehicle: usize) -> u32 {
        self.conn(vehicle).map_or(0, |c| c.frames_read)
    }

    pub fn stats(&self) -> RadioStats {
        self.stats
    }

    fn conn(&self, vehicle: usize) -> Option<&Conn> {
        self.modems.get(vehicle).and_then(|m| m.conn.as_ref())
    }

    /// A port without a client takes the next one waiting; a second client
    /// waits in the listen backlog until the first has left.
    fn accept_clients(&mut self) {
        for (vehicle, m) in self.modems.iter_mut().enumerate() {
            if m.conn.is_some() {
                continue;
            }
            match m.listener.accept() {
                Ok((stream, peer)) => {
                    if let Err(e) = stream.set_nonblocking(true) {
                        tracing::warn!(vehicle, %peer, "radio client refused: {e}");
                        continue;
                    }
                    let _ = stream.set_nodelay(true);
                    tracing::info!(vehicle, %peer, "radio client connected");
                    self.stats.connections += 1;
                    m.conn = Some(Conn::new(stream, peer));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => tracing::warn!(vehicle, "radio accept failed: {e}"),
            }
        }
    }

    /// Reads what vehicle `v`'s client sent and transmits its frames.
    fn read_modem(&mut self, v: usize, now_ns: i64) {
        let mut frames = Vec::new();
        let mut gone = None;
        {
            let hold = self.modems[v].hold;
            let Some(conn) = self.modems[v].conn.as_mut() else {
                return;
            };
            let mut taken = 0;
            while taken < MAX_READ_PER_POLL {
                match conn.stream.read(&mut self.read_buf) {
                    Ok(0) => {
                        gone = Some("client left");
                        break;
                    }
                    Ok(n) => {
                        taken += n;
                        conn.bytes_in += n as u64;
                        conn.decoder.push(&self.read_buf[..n]);
                        while let Some(c) = conn.decoder.next_checked() {
                            let c = Carried::from_checked(c);
                            conn.frames_read = conn.frames_read.wrapping_add(1);
                            conn.frame_bytes_in += c.bytes().len() as u64;
                            if hold {
                                conn.held.push_back(c);
                            } else {
                                conn.frames_released = conn.frames_released.wrapping_add(1);
                                frames.push(c);
                            }
                        }
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(_) => {
                        gone = Some("read failed");
                        break;
                    }
                }
            }
            let s = conn.decoder.stats();
            self.stats.bad_bytes += s.skipped_bytes - conn.skipped_seen;
            self.stats.bad_frames += rejected(&s) - conn.bad_seen;
            conn.skipped_seen = s.skipped_bytes;
            conn.bad_seen = rejected(&s);
        }
        for f in frames {
            self.transmit(Member::Vehicle(v), f, now_ns);
        }
        if let Some(why) = gone {
            // What the client sent before it left is still on the air.
            self.release_at(v, None, now_ns);
            self.close(v, why);
        }
    }

    fn close(&mut self, v: usize, why: &str) {
        if let Some(conn) = self.modems[v].conn.take() {
            // A frame cut off by the disconnect was never judged: its bytes
            // are bad too.
            let tail = conn
                .bytes_in
                .saturating_sub(conn.frame_bytes_in + conn.skipped_seen);
            self.stats.bad_bytes += tail;
            tracing::info!(
                vehicle = v,
                peer = %conn.peer,
                frames_read = conn.frames_read,
                frames_written = conn.frames_written,
                "radio client gone: {why}"
            );
        }
    }

    /// Takes the ground station's datagrams.
    fn read_gcs(&mut self, now_ns: i64) {
        loop {
            let Some(gcs) = self.gcs.as_ref() else {
                return;
            };
            match gcs.socket.recv_from(&mut self.read_buf) {
                Ok((n, _from)) => {
                    let datagram = self.read_buf[..n].to_vec();
                    for frame in self.frames_of_datagram(&datagram) {
                        self.transmit(Member::Gcs, frame, now_ns);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // ICMP errors from an earlier send (nobody on 14550) surface
                // here on some systems; they say nothing about input.
                Err(e) => {
                    tracing::debug!("ground-station socket: {e}");
                    return;
                }
            }
        }
    }

    /// The valid frames of one datagram (or injected buffer); a datagram is
    /// judged on its own, so a truncated frame cannot swallow the next one.
    fn frames_of_datagram(&mut self, bytes: &[u8]) -> Vec<Carried> {
        let mut d = FrameDecoder::keeping_undecodable();
        d.push(bytes);
        let frames: Vec<Carried> = std::iter::from_fn(|| d.next_checked())
            .map(Carried::from_checked)
            .collect();
        let good: usize = frames.iter().map(|f| f.bytes().len()).sum();
        self.stats.bad_bytes += (bytes.len() - good) as u64;
        self.stats.bad_frames += rejected(&d.stats());
        frames
    }

    fn params(&self, from: Member, to: Member) -> LinkParams {
        let key = link_key(from, to);
        match self.links.get(&key) {
            Some(p) => *p,
            None if key.1 == Member::Gcs => self.default_gcs_link,
            None => self.default_link,
        }
    }

    fn position(&self, m: Member) -> Option<Vector3<f64>> {
        match m {
            Member::Gcs => Some(Vector3::zeros()),
            Member::Vehicle(v) => self.positions_ned_m.get(v).copied(),
        }
    }

    fn in_outage(&self, m: Member) -> bool {
        match m {
            Member::Gcs => self.gcs_outage,
            Member::Vehicle(v) => self.member_outage.get(v).copied().unwrap_or(false),
        }
    }

    /// Schedules `frame`, sent by `from` at `now_ns`, for every other member.
    fn transmit(&mut self, from: Member, frame: Carried, now_ns: i64) {
        self.stats.frames_sent += 1;
        if let Carried::Raw(_) = frame {
            self.stats.undecodable += 1;
        }
        let frame = Arc::new(frame);
        let receivers = (0..self.modems.len())
            .map(Member::Vehicle)
            .chain(std::iter::once(Member::Gcs))
            .filter(|&m| m != from);
        let receivers: Vec<Member> = receivers.collect();
        for to in receivers {
            if self.outage || self.in_outage(from) || self.in_outage(to) {
                self.stats.lost_outage += 1;
                continue;
            }
            let p = self.params(from, to);
            if p.range_m.is_finite() {
                // A vehicle whose position is unknown is out of everyone's
                // range.
                let in_range = match (self.position(from), self.position(to)) {
                    (Some(a), Some(b)) => (a - b).norm() <= p.range_m,
                    _ => false,
                };
                if !in_range {
                    self.stats.lost_range += 1;
                    continue;
                }
            }
            if p.loss > 0.0 {
                let seed = self.seed;
                let rng = self
                    .rngs
                    .entry((from, to))
                    .or_insert_with(|| link_rng(seed, from, to));
                if rng.random::<f64>() < p.loss {
                    self.stats.lost_random += 1;
                    continue;
                }
            }
            self.in_flight.push(Reverse(Pending {
                due_ns: now_ns.saturating_add(p.latency_ns),
                order: self.next_order,
                to,
                frame: Arc::clone(&frame),
            }));
            self.next_order += 1;
        }
    }

    fn deliver_due(&mut self, now_ns: i64) {
        while self
            .in_flight
            .peek()
            .is_some_and(|Reverse(p)| p.due_ns <= now_ns)
        {
            let Some(Reverse(p)) = self.in_flight.pop() else {
                return;
            };
            match p.to {
                Member::Vehicle(v) => self.deliver_to_modem(v, &p.frame),
                Member::Gcs => self.deliver_to_gcs(&p.frame),
            }
        }
    }

    fn deliver_to_modem(&mut self, v: usize, frame: &Carried) {
        let Some(conn) = self.modems.get_mut(v).and_then(|m| m.conn.as_mut()) else {
            self.stats.no_client += 1;
            return;
        };
        let bytes = frame.bytes();
        if conn.out.len() + bytes.len() > MAX_BACKLOG_BYTES {
            self.stats.dropped_backlog += 1;
            return;
        }
        conn.out.extend_from_slice(bytes);
        conn.frames_written = conn.frames_written.wrapping_add(1);
        self.stats.delivered += 1;
    }

    fn deliver_to_gcs(&mut self, frame: &Carried) {
        self.stats.delivered += 1;
        if let Some(gcs) = &self.gcs
            && gcs.socket.send_to(frame.bytes(), gcs.peer).is_err()
        {
            self.stats.gcs_send_errors += 1;
        }
        let Carried::Frame(frame) = frame else {
            return;
        };
        let frame = Arc::clone(frame);
        if self.gcs_frames.len() >= MAX_GCS_FRAMES {
            self.gcs_frames.pop_front();
            self.stats.gcs_frames_dropped += 1;
        }
        self.gcs_frames.push_back(frame);
    }
}

/// Links are symmetric: keyed by their members in order.
fn link_key(a: Member, b: Member) -> (Member, Member) {
    if a <= b { (a, b) } else { (b, a) }
}

/// The loss draws of one directed link: the same seed gives the same losses on
/// that link whatever the other links carry.
fn link_rng(seed: u64, from: Member, to: Member) -> ChaCha8Rng {
    let index = |m: Member| match m {
        Member::Vehicle(v) => v as u64,
        Member::Gcs => u64::from(u32::MAX),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream((index(from) << 32) | index(to));
    rng
}

/// Simulated seconds to whole nanoseconds, so deliveries order exactly.
fn seconds_to_ns(s: f64) -> i64 {
    (s * 1e9).round() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_values_out_of_range_are_refused_with_the_key() {
        let bad = RadioConfig {
            loss: 1.5,
            ..RadioConfig::ephemeral()
        };
        let e = bad.validate(2).expect_err("loss 1.5");
        assert_eq!(
            e.to_string(),
            "radio loss = 1.5 is out of range; expected a probability, 0 ..= 1"
        );
        let bad = RadioConfig {
            links: vec![LinkOverride {
                a: Member::Vehicle(0),
                b: Member::Vehicle(3),
                loss: None,
                latency_s: Some(0.1),
                range_m: None,
            }],
            ..RadioConfig::ephemeral()
        };
        let e = bad.validate(2).expect_err("vehicle 3 of 2");
        assert_eq!(
            e.to_string(),
            "radio links[0] names vehicle 3, but there are 2 vehicles (0 ..= 1)"
        );
        let bad = RadioConfig {
            latency_s: f64::NAN,
            ..RadioConfig::ephemeral()
        };
        assert!(bad.validate(1).is_err(), "NaN latency");
        let bad = RadioConfig {
            range_m: 0.0,
            ..RadioConfig::ephemeral()
        };
        assert!(
            bad.validate(1)
                .expect_err("zero range")
                .to_string()
                .contains("range_m = 0")
        );
    }

    #[test]
    fn overrides_apply_both_ways_and_the_gcs_hears_everyone_by_default() {
        let cfg = RadioConfig {
            enabled: false,
            links: vec![LinkOverride {
                a: Member::Vehicle(1),
                b: Member::Vehicle(0),
                loss: Some(0.25),
                latency_s: None,
                range_m: Some(50.0),
            }],
            ..RadioConfig::ephemeral()
        };
        let m = RadioMedium::bind(&cfg, 3).expect("binds");
        let p01 = m.params(Member::Vehicle(0), Member::Vehicle(1));
        let p10 = m.params(Member::Vehicle(1), Member::Vehicle(0));
        assert_eq!(p01, p10);
        assert_eq!(p01.loss, 0.25);
        assert_eq!(p01.range_m, 50.0);
        assert_eq!(p01.latency_ns, 20_000_000);
        assert_eq!(
            m.params(Member::Vehicle(0), Member::Vehicle(2)).range_m,
            1000.0
        );
        assert!(
            m.params(Member::Gcs, Member::Vehicle(2))
                .range_m
                .is_infinite()
        );
    }

    #[test]
    fn the_base_port_must_leave_room_for_every_vehicle() {
        let cfg = RadioConfig {
            base_port: 65_530,
            ..RadioConfig::ephemeral()
        };
        let e = RadioMedium::bind(&cfg, 2).expect_err("65540 needed");
        assert!(e.to_string().contains("ports up to 65540"), "{e}");
    }
}
