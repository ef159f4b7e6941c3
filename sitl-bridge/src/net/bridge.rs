//! The running bridge: the world on its own thread, paced by a clock, wired to
//! the TCP endpoints through the router, with a `.tlog` per vehicle.
//!
//! Each physics step the world thread:
//! 1. waits for the clock (real time, or the lockstep gate);
//! 2. takes every frame that arrived, logs it, routes it (forwarding it
//!    unchanged to the vehicle's other ports, handing it to the autopilot when
//!    addressed to it) and sends the autopilot's replies at once;
//! 3. steps the world and sends what the autopilots emitted.
//!
//! Outgoing frames are MAVLink 2 from (system i + 1, component 1), with a
//! sequence number per port as ArduPilot keeps one per channel.
//!
//! The RF feed ([`crate::rf`]): every 1/frame_hz of simulated time, after the
//! step, each vehicle whose companion is on its RF port gets an array frame.
//! Lockstep: the frame carries the MAVLink frames written to that companion
//! so far; the next step waits until the companion's acknowledgement came and
//! as many frames as it says it wrote have been read from its links (5 s
//! wall-clock timeout, then it goes on, counted and logged). In real time
//! nothing waits.
//!
//! A [`WorldHook`] (the scenario runner's ground-station script) runs on the
//! world thread after every step: it may change the world (faults, wind) and
//! queue frames in its [`HookIo`], which are routed before the next step as
//! if a GCS had sent them. It sees every frame the bridge sends on a
//! vehicle's GCS port, whether or not a GCS client is connected.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

use super::endpoint::{
    CHAN_COMPANION, CHAN_GCS, EndpointConfig, EndpointError, Endpoints, NUM_CHANS, PortEvent,
    VehiclePorts,
};
use super::frame::{Frame, encode_v2, encode_v2_ext};
use super::radio::{RadioConfig, RadioError, RadioMedium, RadioStats}; // radio:
use super::rf_feed::{RfError, RfFeed, RfStats};
use super::routing::Router;
use super::tlog::{TlogError, TlogWriter};
use crate::autopilot::{Dest, Outbox};
use crate::clock::{Clock, ClockMode, StepGate};
use crate::rf::RfConfig;
use crate::world::World;
use rf_model::frontend::LinkCounts;

/// The autopilot's component id (MAV_COMP_ID_AUTOPILOT1).
pub const AUTOPILOT_COMPID: u8 = 1;
/// How often the telemetry logs are flushed while running (wall clock).
const TLOG_FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// Lockstep: how long the world waits for a companion's acknowledgement of an
/// array frame (wall clock) before going on without it.
pub const ACK_TIMEOUT: Duration = Duration::from_secs(5);
/// Lockstep: how long one wait for network events lasts before the world
/// looks at the RF port and its stop flag again.
const ACK_POLL: Duration = Duration::from_micros(200);

/// System id the hook's ground-station frames carry (the usual GCS id).
pub const HOOK_GCS_SYSID: u8 = 255;
/// Component id the hook's ground-station frames carry (MAV_COMP_ID_MISSIONPLANNER).
pub const HOOK_GCS_COMPID: u8 = 190;

/// Runs on the world thread; lets a scenario script act at exact simulated times.
pub trait WorldHook: Send {
    /// After every physics step. May change the world (faults, wind, GPS glitches).
    fn after_step(&mut self, world: &mut World, io: &mut HookIo);
    /// A frame vehicle `vehicle`'s GCS port (chan 0) carried to its GCS (the
    /// autopilot's own messages and what it routed there, e.g. the companion's).
    fn on_gcs_frame(&mut self, _vehicle: usize, _header: &MavHeader, _msg: &MavMessage) {}
    /// A frame the radio medium delivered to the ground station.
    fn on_radio_frame(&mut self, _header: &MavHeader, _msg: &MavMessage) {}
}

/// What a [`WorldHook`] asks the bridge to do after a step: queues the bridge
/// empties before the next step.
#[derive(Debug, Default)]
pub struct HookIo {
    gcs: Vec<(usize, MavMessage)>,
    radio_raw: Vec<Vec<u8>>,
    radio_outage: Option<bool>,
    member_outages: Vec<(usize, bool)>, // scenario: leader-loss fault
}

impl HookIo {
    pub fn new() -> Self {
        Self::default()
    }

    /// As if a GCS (sysid 255, compid 190) sent `msg` on vehicle `vehicle`'s GCS port:
    /// routed like any frame (to the autopilot and/or the companion).
    pub fn send_gcs(&mut self, vehicle: usize, msg: MavMessage) {
        self.gcs.push((vehicle, msg));
    }

    /// As if the ground station sent `msg` over the radio (bytes given raw, so a
    /// script can sign them or corrupt them).
    pub fn send_radio_raw(&mut self, bytes: Vec<u8>) {
        self.radio_raw.push(bytes);
    }

    /// All radio frames lost while on.
    pub fn set_radio_outage(&mut self, on: bool) {
        self.radio_outage = Some(on);
    }

    /// Vehicle `vehicle`'s radio modem silent (nothing sent or heard) while
    /// on: a leader-loss fault. // scenario:
    pub fn set_member_radio_outage(&mut self, vehicle: usize, on: bool) {
        self.member_outages.push((vehicle, on));
    }

    /// The member outages asked for since the previous call, oldest first. // scenario:
    pub fn take_member_radio_outages(&mut self) -> Vec<(usize, bool)> {
        std::mem::take(&mut self.member_outages)
    }

    /// The queued GCS-port frames, oldest first (the bridge routes them).
    pub fn take_gcs(&mut self) -> Vec<(usize, MavMessage)> {
        std::mem::take(&mut self.gcs)
    }

    /// The queued raw radio frames from the ground station, oldest first (for
    /// the radio medium).
    pub fn take_radio_raw(&mut self) -> Vec<Vec<u8>> {
        std::mem::take(&mut self.radio_raw)
    }

    /// The last outage setting asked for since the previous call, if any.
    pub fn take_radio_outage(&mut self) -> Option<bool> {
        self.radio_outage.take()
    }

    /// True when nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.gcs.is_empty()
            && self.radio_raw.is_empty()
            && self.radio_outage.is_none()
            && self.member_outages.is_empty() // scenario:
    }
}

/// How to run the bridge. Build it with [`BridgeConfig::new`] and struct
/// update syntax, so fields added later keep their defaults:
/// `BridgeConfig { duration_s: Some(10.0), ..BridgeConfig::new(endpoints, clock) }`.
pub struct BridgeConfig {
    pub endpoints: EndpointConfig,
    pub clock: ClockMode,
    /// Where the `.tlog`s go (`vehicle1.tlog`, …); `None`: no telemetry logs.
    pub logs_dir: Option<PathBuf>,
    /// Stop after this much simulated time, seconds; `None`: run until stopped.
    pub duration_s: Option<f64>,
    /// Runs on the world thread after every step. A config holding a hook
    /// must be given to [`Bridge::start`] by value (the hook moves into the
    /// world thread); [`Bridge::join_with_hook`] gives it back.
    pub hook: Option<Box<dyn WorldHook>>,
    /// The RF feed. Its ports listen on the endpoints' bind address; with the
    /// endpoints' `base_port` 0 every RF port is system-chosen too.
    pub rf: RfConfig,
    // radio: the radio medium; with the endpoints' base_port 0 its modem
    // radio: ports are system-chosen too.
    pub radio: RadioConfig,
    /// Also send every vehicle's GCS-port traffic to this UDP address and take
    /// what comes back as GCS-port input (MAVSDK's `udpin://0.0.0.0:14540`), as
    /// MAVProxy's `--out` gives ArduPilot SITL users; `None`: TCP only.
    pub gcs_udp_out: Option<std::net::SocketAddr>,
}

impl BridgeConfig {
    /// These endpoints and clock; no logs, no duration limit, no hook.
    pub fn new(endpoints: EndpointConfig, clock: ClockMode) -> Self {
        Self {
            endpoints,
            clock,
            logs_dir: None,
            duration_s: None,
            hook: None,
            rf: RfConfig::default(),
            radio: RadioConfig::default(), // radio:
            gcs_udp_out: None,
        }
    }
}

impl std::fmt::Debug for BridgeConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BridgeConfig")
            .field("endpoints", &self.endpoints)
            .field("clock", &self.clock)
            .field("logs_dir", &self.logs_dir)
            .field("duration_s", &self.duration_s)
            .field("hook", &self.hook.as_ref().map(|_| "WorldHook"))
            .field("rf", &self.rf)
            .field("radio", &self.radio) // radio:
            .field("gcs_udp_out", &self.gcs_udp_out)
            .finish()
    }
}

/// What [`Bridge::start`] accepts: a [`BridgeConfig`] by value (it may hold a
/// hook) or by reference (it must not).
pub trait IntoBridgeConfig {
    fn into_bridge_config(self) -> Result<BridgeConfig, BridgeError>;
}

impl IntoBridgeConfig for BridgeConfig {
    fn into_bridge_config(self) -> Result<BridgeConfig, BridgeError> {
        Ok(self)
    }
}

impl IntoBridgeConfig for &BridgeConfig {
    fn into_bridge_config(self) -> Result<BridgeConfig, BridgeError> {
        if self.hook.is_some() {
            return Err(BridgeError::HookByReference);
        }
        Ok(BridgeConfig {
            endpoints: self.endpoints.clone(),
            clock: self.clock,
            logs_dir: self.logs_dir.clone(),
            duration_s: self.duration_s,
            hook: None,
            rf: self.rf.clone(),
            radio: self.radio.clone(), // radio:
            gcs_udp_out: self.gcs_udp_out,
        })
    }
}

/// The bridge could not start or failed while running.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
    #[error(transparent)]
    Tlog(#[from] TlogError),
    #[error(transparent)]
    Rf(#[from] RfError),
    #[error(transparent)] // radio:
    Radio(#[from] RadioError), // radio:
    #[error("the world has {world} vehicles but {ports} were given ports")]
    VehicleCount { world: usize, ports: usize },
    #[error("cannot create the log directory {path}: {source}")]
    LogDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the world thread panicked")]
    Panicked,
    #[error("cannot start the world thread: {0}")]
    Thread(std::io::Error),
    #[error(
        "a bridge config holding a hook must be passed by value (Bridge::start(world, cfg)), not by reference"
    )]
    HookByReference,
}

/// What a finished run did.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeSummary {
    pub sim_time_s: f64,
    pub steps: u64,
    /// Valid frames received on all ports.
    pub frames_in: u64,
    /// Frames queued for sending (autopilot messages and forwarded frames).
    pub frames_out: u64,
    /// Frames dropped because no client was connected or a client read too
    /// slowly.
    pub frames_dropped: u64,
    /// Rejected candidate frames (bad checksum, unknown id, …) over all
    /// connections that have ended.
    pub bad_frames: u64,
    pub tlogs: Vec<PathBuf>,
    /// The RF feed's counts (frames out, refusals, lockstep timeouts).
    pub rf: RfStats,
    /// The radio medium's counts (deliveries, losses by cause, bad bytes).
    pub radio: RadioStats, // radio:
}

/// What the world thread hands back: the run's result and the hook.
type RunOutcome = (
    Result<BridgeSummary, BridgeError>,
    Option<Box<dyn WorldHook>>,
);

/// A running bridge.
#[derive(Debug)]
pub struct Bridge {
    ports: Vec<VehiclePorts>,
    rf_ports: Vec<SocketAddr>,
    radio_ports: Vec<SocketAddr>,  // radio:
    radio_gcs: Option<SocketAddr>, // radio:
    stop: Arc<AtomicBool>,
    gate: Arc<StepGate>,
    thread: Option<JoinHandle<RunOutcome>>,
}

impl Bridge {
    /// Opens the ports and the logs and starts the world thread. `cfg` is a
    /// [`BridgeConfig`] by value, or by reference when it holds no hook.
    pub fn start(world: World, cfg: impl IntoBridgeConfig) -> Result<Self, BridgeError> {
        let mut cfg = cfg.into_bridge_config()?;
        let mut endpoints = Endpoints::bind(&cfg.endpoints)?;
        if let Some(dest) = cfg.gcs_udp_out {
            endpoints.mirror_gcs_udp(dest)?;
        }
        if endpoints.ports().len() != world.num_vehicles() {
            return Err(BridgeError::VehicleCount {
                world: world.num_vehicles(),
                ports: endpoints.ports().len(),
            });
        }
        let tlogs = match &cfg.logs_dir {
            Some(dir) => open_tlogs(dir, world.num_vehicles())?,
            None => Vec::new(),
        };
        let rf = if cfg.rf.enabled {
            let mut rf_cfg = cfg.rf.clone();
            if cfg.endpoints.base_port == 0 {
                rf_cfg.base_port = 0;
            }
            Some(RfFeed::start(
                &rf_cfg,
                cfg.endpoints.bind,
                world.num_vehicles(),
            )?)
        } else {
            None
        };
        let rf_ports = rf.as_ref().map_or_else(Vec::new, |r| r.addrs().to_vec());
        let mut radio_cfg = cfg.radio.clone(); // radio:
        if cfg.endpoints.base_port == 0 {
            radio_cfg.base_port = 0; // radio: system-chosen, as the endpoints
        }
        let radio = RadioMedium::bind(&radio_cfg, world.num_vehicles())?; // radio:
        let (radio_ports, radio_gcs) = (radio.ports().to_vec(), radio.gcs_local_addr()); // radio:
        let clock = Clock::new(cfg.clock, world.dt_s());
        let gate = clock.gate();
        let ports = endpoints.ports().to_vec();
        let stop = Arc::new(AtomicBool::new(false));
        let runner = Runner {
            routers: (0..world.num_vehicles())
                .map(|i| Router::new(world.sysid(i), AUTOPILOT_COMPID, NUM_CHANS))
                .collect(),
            seq: vec![[0; NUM_CHANS]; world.num_vehicles()],
            hook: cfg.hook.take(),
            hook_io: HookIo::new(),
            hook_seq: vec![0; world.num_vehicles()],
            rf,
            companion: vec![LinkCount::default(); world.num_vehicles()],
            held: vec![VecDeque::new(); world.num_vehicles()],
            radio,                 // radio:
            radio_pos: Vec::new(), // radio:
            outboxes: vec![Outbox::new(); world.num_vehicles()],
            world,
            endpoints,
            tlogs,
            clock,
            stop: Arc::clone(&stop),
            duration_s: cfg.duration_s,
            summary: BridgeSummary {
                sim_time_s: 0.0,
                steps: 0,
                frames_in: 0,
                frames_out: 0,
                frames_dropped: 0,
                bad_frames: 0,
                tlogs: Vec::new(),
                rf: RfStats::default(),
                radio: RadioStats::default(), // radio:
            },
        };
        let thread = std::thread::Builder::new()
            .name("sitl-world".into())
            .spawn(move || runner.run())
            .map_err(BridgeError::Thread)?;
        Ok(Self {
            ports,
            rf_ports,
            radio_ports, // radio:
            radio_gcs,   // radio:
            stop,
            gate,
            thread: Some(thread),
        })
    }

    /// The bound addresses, by vehicle (useful with port 0).
    pub fn ports(&self) -> &[VehiclePorts] {
        &self.ports
    }

    /// Each vehicle's RF front-end address (empty with the RF feed off).
    pub fn rf_ports(&self) -> &[SocketAddr] {
        &self.rf_ports
    }

    // radio: each vehicle's radio modem address (empty with the radio off),
    // radio: and the ground-station UDP socket's local address.
    pub fn radio_ports(&self) -> &[SocketAddr] {
        &self.radio_ports
    }

    pub fn radio_gcs_local_addr(&self) -> Option<SocketAddr> {
        self.radio_gcs
    }

    /// The lockstep gate: participants joining it hold each step until they
    /// allow it (no effect under the real-time clock).
    pub fn gate(&self) -> Arc<StepGate> {
        Arc::clone(&self.gate)
    }

    /// Asks the world to stop after the current step.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// True once the world thread has ended (duration reached, stopped, or
    /// failed).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Waits for the world thread to end, flushes the logs, closes the ports.
    pub fn join(self) -> Result<BridgeSummary, BridgeError> {
        self.join_with_hook().map(|(summary, _)| summary)
    }

    /// As [`Bridge::join`], and gives back the hook the config held (the
    /// runner reads what it collected; downcast through your own type, e.g.
    /// keep the results in an `Arc<Mutex<..>>` shared with the hook).
    pub fn join_with_hook(
        mut self,
    ) -> Result<(BridgeSummary, Option<Box<dyn WorldHook>>), BridgeError> {
        match self.thread.take() {
            Some(t) => {
                let (result, hook) = t.join().map_err(|_| BridgeError::Panicked)?;
                result.map(|summary| (summary, hook))
            }
            None => Err(BridgeError::Panicked),
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.stop();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn open_tlogs(dir: &Path, vehicles: usize) -> Result<Vec<TlogWriter>, BridgeError> {
    std::fs::create_dir_all(dir).map_err(|source| BridgeError::LogDir {
        path: dir.to_path_buf(),
        source,
    })?;
    (0..vehicles)
        .map(|i| TlogWriter::create(dir.join(TlogWriter::vehicle_file_name(i))).map_err(Into::into))
        .collect()
}

/// MAVLink frames written to and read from one connection since it opened.
#[derive(Debug, Clone, Copy, Default)]
struct LinkCount {
    connected: bool,
    written: u32,
    read: u32,
    /// Read and handed to the router (read = applied + held).
    applied: u32,
}

struct Runner {
    world: World,
    endpoints: Endpoints,
    routers: Vec<Router>,
    /// Next sequence number per vehicle and port.
    seq: Vec<[u8; NUM_CHANS]>,
    hook: Option<Box<dyn WorldHook>>,
    hook_io: HookIo,
    /// Next sequence number of the hook's GCS frames, per vehicle.
    hook_seq: Vec<u8>,
    rf: Option<RfFeed>,
    radio: RadioMedium, // radio:
    // radio: true positions handed to the radio medium, world NED, metres.
    radio_pos: Vec<nalgebra::Vector3<f64>>,
    /// Per vehicle: MAVLink frames on the companion port's connection.
    companion: Vec<LinkCount>,
    /// Lockstep, per vehicle: frames read from the companion port and not yet
    /// routed, oldest first (`None`: one the dialect could not decode, which
    /// counts but routes nowhere). They are routed at array-frame boundaries,
    /// as many as the companion's acknowledgement counts.
    held: Vec<VecDeque<Option<Box<Frame>>>>,
    outboxes: Vec<Outbox>,
    tlogs: Vec<TlogWriter>,
    clock: Clock,
    stop: Arc<AtomicBool>,
    duration_s: Option<f64>,
    summary: BridgeSummary,
}

impl Runner {
    fn run(mut self) -> RunOutcome {
        let result = self.finish();
        (result, self.hook.take())
    }

    fn finish(&mut self) -> Result<BridgeSummary, BridgeError> {
        let result = self.run_loop();
        // Logs are flushed however the loop ended.
        let mut flushed = Ok(());
        for t in &mut self.tlogs {
            if let Err(e) = t.flush() {
                flushed = Err(e);
            }
        }
        // Late disconnect events still carry bad-frame counts.
        self.drain_events_after_stop();
        self.summary.sim_time_s = self.world.time_s();
        self.summary.steps = self.world.steps();
        self.summary.tlogs = self.tlogs.iter().map(|t| t.path().to_path_buf()).collect();
        if let Some(rf) = self.rf.as_mut() {
            rf.poll(&mut self.world);
            self.summary.rf = rf.stats();
        }
        self.summary.radio = self.radio.stats(); // radio:
        result?;
        flushed?;
        Ok(self.summary.clone())
    }

    fn run_loop(&mut self) -> Result<(), BridgeError> {
        let mut last_flush = Instant::now();
        loop {
            // Flushed about once a wall second, so a live reader sees the log
            // grow and a killed process loses at most a second of it.
            if last_flush.elapsed() >= TLOG_FLUSH_INTERVAL {
                for t in &mut self.tlogs {
                    t.flush()?;
                }
                last_flush = Instant::now();
            }
            if self.stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if let Some(d) = self.duration_s
                && self.world.time_s() >= d - 0.5 * self.world.dt_s()
            {
                return Ok(());
            }
            let step = self.world.steps() + 1;
            if !self.clock.wait_for_step(step, &self.stop) {
                return Ok(());
            }
            // RF connections first: they decide which companions are held to
            // frame boundaries.
            if let Some(rf) = self.rf.as_mut() {
                rf.poll(&mut self.world);
            }
            self.update_holds()?;
            while let Some(ev) = self.endpoints.try_recv() {
                self.handle_event(ev)?;
            }
            self.world.step(&mut self.outboxes);
            for v in 0..self.outboxes.len() {
                self.flush_outbox(v)?;
            }
            self.step_radio(); // radio:
            self.run_hook()?;
            self.emit_rf()?;
            self.clock.finish_step(step);
        }
    }

    fn drain_events_after_stop(&mut self) {
        while let Some(ev) = self.endpoints.try_recv() {
            if let PortEvent::Disconnected { stats, .. } = ev {
                self.summary.bad_frames += stats.bad_frames();
            }
        }
    }

    /// Log timestamps follow simulated time (so a lockstep or sped-up run
    /// replays at its simulated pace), from the world's start time.
    fn time_unix_us(&self) -> u64 {
        (self.world.time_unix_s() * 1e6).max(0.0) as u64
    }

    fn handle_event(&mut self, ev: PortEvent) -> Result<(), BridgeError> {
        match ev {
            PortEvent::Connected { vehicle, chan, .. } => {
                if chan == CHAN_COMPANION
                    && let Some(c) = self.companion.get_mut(vehicle)
                {
                    *c = LinkCount {
                        connected: true,
                        ..LinkCount::default()
                    };
                    self.held[vehicle].clear();
                }
            }
            PortEvent::Undecodable {
                vehicle,
                chan,
                count,
            } => {
                if chan == CHAN_COMPANION && vehicle < self.companion.len() {
                    let hold = self.holds(vehicle);
                    let c = &mut self.companion[vehicle];
                    c.read = c.read.wrapping_add(count as u32);
                    if hold {
                        self.held[vehicle].extend((0..count).map(|_| None));
                    } else {
                        c.applied = c.applied.wrapping_add(count as u32);
                    }
                }
            }
            PortEvent::Disconnected {
                vehicle,
                chan,
                stats,
                ..
            } => {
                self.summary.bad_frames += stats.bad_frames();
                if chan == CHAN_COMPANION && vehicle < self.companion.len() {
                    // What the companion sent before it left is still routed.
                    self.apply_held(vehicle, None)?;
                    self.companion[vehicle] = LinkCount::default();
                }
            }
            PortEvent::Frame {
                vehicle,
                chan,
                frame,
            } => {
                self.summary.frames_in += 1;
                if chan == CHAN_COMPANION && vehicle < self.companion.len() {
                    let hold = self.holds(vehicle);
                    let c = &mut self.companion[vehicle];
                    c.read = c.read.wrapping_add(1);
                    if hold {
                        self.held[vehicle].push_back(Some(frame));
                        return Ok(());
                    }
                    c.applied = c.applied.wrapping_add(1);
                }
                self.handle_frame(vehicle, chan, &frame)?;
            }
        }
        Ok(())
    }

    /// Lockstep: whether vehicle `v`'s companion frames wait for array-frame
    /// boundaries (its companion is on the RF port, so it acknowledges them).
    fn holds(&self, v: usize) -> bool {
        matches!(self.clock.mode(), ClockMode::Lockstep)
            && self.rf.as_ref().is_some_and(|rf| rf.is_connected(v))
    }

    /// Holds or stops holding each vehicle's companion frames (autopilot
    /// link and radio modem) as its RF connection comes and goes; a vehicle
    /// no longer held gets what was held routed now.
    fn update_holds(&mut self) -> Result<(), BridgeError> {
        let now_s = self.world.time_s();
        for v in 0..self.companion.len() {
            let hold = self.holds(v);
            self.radio.set_hold(v, hold, now_s); // radio:
            if !hold && !self.held[v].is_empty() {
                self.apply_held(v, None)?;
            }
        }
        Ok(())
    }

    /// Routes vehicle `v`'s held companion frames, up to `upto` frames applied
    /// since the connection opened (`None`: all of them), oldest first.
    fn apply_held(&mut self, v: usize, upto: Option<u32>) -> Result<(), BridgeError> {
        let applied = self.companion[v].applied;
        let n = upto.map_or(self.held[v].len(), |u| {
            (u.saturating_sub(applied) as usize).min(self.held[v].len())
        });
        for _ in 0..n {
            let Some(entry) = self.held[v].pop_front() else {
                break;
            };
            self.companion[v].applied = self.companion[v].applied.wrapping_add(1);
            if let Some(frame) = entry {
                self.handle_frame(v, CHAN_COMPANION, &frame)?;
            }
        }
        Ok(())
    }

    /// Lockstep, at an array-frame boundary: routes and transmits what each
    /// answered companion sent before its acknowledgement, exactly as many
    /// frames per link as it counts (`None`: it did not answer in time, so
    /// everything read goes), by vehicle order; later frames wait for the
    /// next boundary.
    fn apply_boundary(
        &mut self,
        mut answers: Vec<(usize, Option<LinkCounts>)>,
    ) -> Result<(), BridgeError> {
        answers.sort_by_key(|(v, _)| *v);
        let now_s = self.world.time_s();
        for (v, ack) in answers {
            if v >= self.companion.len() {
                continue;
            }
            self.apply_held(v, ack.map(|a| a.autopilot))?;
            self.radio.release(v, ack.map(|a| a.radio), now_s); // radio:
        }
        Ok(())
    }

    /// Logs, routes and (when addressed to it) hands to the autopilot one
    /// frame that came in on `vehicle`'s port `chan`.
    fn handle_frame(
        &mut self,
        vehicle: usize,
        chan: usize,
        frame: &Frame,
    ) -> Result<(), BridgeError> {
        let t = self.time_unix_us();
        if let Some(log) = self.tlogs.get_mut(vehicle) {
            log.write_frame(t, &frame.bytes)?;
        }
        let Some(router) = self.routers.get_mut(vehicle) else {
            return Ok(());
        };
        let decision = router.route(chan, &frame.header, &frame.message);
        if !decision.forward.is_empty() {
            let bytes: Arc<[u8]> = Arc::from(frame.bytes.as_slice());
            for c in decision.forward {
                if c == CHAN_GCS
                    && let Some(hook) = self.hook.as_mut()
                {
                    hook.on_gcs_frame(vehicle, &frame.header, &frame.message);
                }
                self.queue(vehicle, c, Arc::clone(&bytes));
            }
        }
        if decision.local {
            self.world.handle_msg_ext(
                vehicle,
                chan,
                &frame.header,
                &frame.message,
                frame.rx_ext(),
                &mut self.outboxes[vehicle],
            );
            self.flush_outbox(vehicle)?;
        }
        Ok(())
    }

    /// Runs the hook after a step and carries out what it queued.
    fn run_hook(&mut self) -> Result<(), BridgeError> {
        let Some(hook) = self.hook.as_mut() else {
            return Ok(());
        };
        hook.after_step(&mut self.world, &mut self.hook_io);
        if self.hook_io.is_empty() {
            return Ok(());
        }
        for (vehicle, msg) in self.hook_io.take_gcs() {
            let Some(seq) = self.hook_seq.get_mut(vehicle) else {
                tracing::warn!(
                    vehicle,
                    vehicles = self.world.num_vehicles(),
                    "the scenario hook sent a frame to a vehicle that does not exist; dropped"
                );
                continue;
            };
            let header = MavHeader {
                system_id: u32::from(HOOK_GCS_SYSID),
                component_id: HOOK_GCS_COMPID,
                sequence: *seq,
            };
            *seq = seq.wrapping_add(1);
            let frame = Frame {
                version: MavlinkVersion::V2,
                header,
                msg_id: msg.message_id(),
                bytes: encode_v2(header, &msg),
                message: msg,
            };
            self.handle_frame(vehicle, CHAN_GCS, &frame)?;
        }
        // radio: the radio medium takes these.
        let raw = self.hook_io.take_radio_raw();
        let outage = self.hook_io.take_radio_outage();
        self.hook_radio(raw, outage);
        for (v, on) in self.hook_io.take_member_radio_outages() {
            self.radio
                .set_member_outage(super::radio::Member::Vehicle(v), on); // scenario:
        }
        Ok(())
    }

    /// The ground station's radio frames and outage setting from the hook.
    fn hook_radio(&mut self, raw: Vec<Vec<u8>>, outage: Option<bool>) {
        // radio: sent now, delivered after the links' latency.
        if let Some(on) = outage {
            self.radio.set_outage(on); // radio:
        }
        let now_s = self.world.time_s(); // radio:
        for bytes in raw {
            self.radio.inject_from_gcs(now_s, &bytes); // radio:
        }
    }

    // radio: hands the medium the true positions, serves its sockets, and
    // radio: shows the hook what reached the ground station.
    fn step_radio(&mut self) {
        self.radio_pos.clear();
        let pos = self.world.vehicles().iter().map(|v| v.world_pos_ned_m());
        self.radio_pos.extend(pos);
        self.radio.step(self.world.time_s(), &self.radio_pos);
        self.radio_to_hook();
    }

    // radio: frames delivered to the ground station, to the hook.
    fn radio_to_hook(&mut self) {
        for f in self.radio.take_gcs_frames() {
            self.radio_frame_to_hook(&f.header, &f.message);
        }
    }

    /// Hands a frame the radio medium delivered to the ground station to the
    /// hook (for the radio medium to call).
    fn radio_frame_to_hook(&mut self, header: &MavHeader, msg: &MavMessage) {
        if let Some(hook) = self.hook.as_mut() {
            hook.on_radio_frame(header, msg);
        }
    }

    fn queue(&mut self, vehicle: usize, chan: usize, bytes: Arc<[u8]>) {
        self.summary.frames_out += 1;
        if !self.endpoints.send(vehicle, chan, bytes) {
            self.summary.frames_dropped += 1;
        } else if chan == CHAN_COMPANION
            && let Some(c) = self.companion.get_mut(vehicle)
            && c.connected
        {
            // Counted only once the connection is known, so the count never
            // exceeds what this client gets (frames queued just before the
            // news of a new client may reach it uncounted: harmless).
            c.written = c.written.wrapping_add(1);
        }
    }

    /// radio: MAVLink frames written to vehicle `v`'s radio modem connection
    /// since it opened (0 without a radio medium).
    fn radio_written(&self, v: usize) -> u32 {
        self.radio.frames_written(v) // radio:
    }

    /// radio: MAVLink frames read from vehicle `v`'s radio modem connection
    /// since it opened; `None` when there is no such connection (nothing to
    /// wait for).
    fn radio_read(&self, v: usize) -> Option<u32> {
        // radio:
        self.radio
            .is_connected(v)
            .then(|| self.radio.frames_read(v))
    }

    /// radio: takes what arrived on the radio medium's sockets while waiting.
    fn poll_radio(&mut self) {
        self.radio.poll(self.world.time_s()); // radio: at the same simulated time
        self.radio_to_hook(); // radio:
    }

    /// Sends the array frames due after this step and, in lockstep, waits
    /// for their acknowledgements.
    fn emit_rf(&mut self) -> Result<(), BridgeError> {
        let lockstep = matches!(self.clock.mode(), ClockMode::Lockstep);
        let counts: Vec<LinkCounts> = match &self.rf {
            Some(rf) if rf.due(self.world.time_s()) => (0..self.companion.len())
                .map(|v| LinkCounts {
                    autopilot: self.companion[v].written,
                    radio: self.radio_written(v),
                })
                .collect(),
            _ => return Ok(()),
        };
        if let Some(rf) = self.rf.as_mut() {
            rf.emit(&self.world, lockstep, |v| {
                counts.get(v).copied().unwrap_or_default()
            });
        }
        if lockstep {
            self.wait_for_acks()?;
        }
        Ok(())
    }

    /// True when vehicle `v`'s links have carried what its acknowledgement
    /// says the companion wrote (links that are not connected are not
    /// waited for).
    fn links_caught_up(&self, v: usize, ack: &LinkCounts) -> bool {
        let c = &self.companion[v];
        let autopilot = !c.connected || c.read >= ack.autopilot;
        let radio = self.radio_read(v).is_none_or(|r| r >= ack.radio);
        autopilot && radio
    }

    /// Lockstep: holds the world until every awaited companion has answered
    /// the last frame and its MAVLink frames are in, or [`ACK_TIMEOUT`].
    fn wait_for_acks(&mut self) -> Result<(), BridgeError> {
        let answers = self.collect_acks()?;
        self.apply_boundary(answers)
    }

    /// The waiting part of [`Runner::wait_for_acks`]: each awaited vehicle
    /// with its acknowledgement, or `None` when it timed out.
    fn collect_acks(&mut self) -> Result<Vec<(usize, Option<LinkCounts>)>, BridgeError> {
        let deadline = Instant::now() + ACK_TIMEOUT;
        let mut answers = Vec::new();
        loop {
            while let Some(ev) = self.endpoints.try_recv() {
                self.handle_event(ev)?;
            }
            self.poll_radio();
            let Some(rf) = self.rf.as_mut() else {
                return Ok(answers);
            };
            rf.poll(&mut self.world);
            let ready: Vec<(usize, LinkCounts)> = self.rf.as_ref().map_or_else(Vec::new, |rf| {
                rf.awaiting()
                    .filter_map(|(v, ack)| ack.map(|a| (v, a)))
                    .filter(|(v, a)| self.links_caught_up(*v, a))
                    .collect()
            });
            let Some(rf) = self.rf.as_mut() else {
                return Ok(answers);
            };
            for (v, ack) in ready {
                rf.release(v);
                answers.push((v, Some(ack)));
            }
            if rf.awaiting().next().is_none() || self.stop.load(Ordering::Relaxed) {
                return Ok(answers);
            }
            if Instant::now() >= deadline {
                let waiting: Vec<(usize, Option<LinkCounts>)> = rf.awaiting().collect();
                rf.time_out(&mut self.world);
                answers.extend(waiting.iter().map(|(v, _)| (*v, None)));
                for (v, ack) in waiting {
                    let c = self.companion[v];
                    tracing::warn!(
                        vehicle = v,
                        acknowledged = ack.is_some(),
                        autopilot_read = c.read,
                        autopilot_expected = ack.map(|a| a.autopilot),
                        radio_read = self.radio_read(v),
                        radio_expected = ack.map(|a| a.radio),
                        "lockstep: no complete answer to the array frame within {} s; going on",
                        ACK_TIMEOUT.as_secs()
                    );
                }
                return Ok(answers);
            }
            if let Some(ev) = self.endpoints.recv_timeout(ACK_POLL) {
                self.handle_event(ev)?;
            }
        }
    }

    /// Encodes and sends what vehicle `v`'s autopilot emitted. The `.tlog` holds
    /// the GCS port's copy only, the stream a ground station connected there
    /// sees (as MAVProxy's own log would): the companion port's copies carry
    /// their own sequence numbers under the same sender, and logging both made
    /// pymavlink count the other port's frames as lost ones.
    fn flush_outbox(&mut self, v: usize) -> Result<(), BridgeError> {
        if self.outboxes[v].is_empty() {
            return Ok(());
        }
        let sysid = u32::from(self.world.sysid(v));
        let t = self.time_unix_us();
        let msgs = self.outboxes[v].drain_for_wire();
        for (dest, msg, wire_ext) in msgs {
            let chans = match dest {
                Dest::Chan(c) if c < NUM_CHANS => c..c + 1,
                Dest::Chan(_) => continue,
                Dest::AllChans => 0..NUM_CHANS,
            };
            for c in chans {
                let seq = &mut self.seq[v][c];
                let header = MavHeader {
                    system_id: sysid,
                    component_id: AUTOPILOT_COMPID,
                    sequence: *seq,
                };
                *seq = seq.wrapping_add(1);
                let bytes = encode_v2_ext(header, &msg, wire_ext);
                if c == CHAN_GCS
                    && let Some(log) = self.tlogs.get_mut(v)
                {
                    log.write_frame(t, &bytes)?;
                }
                if c == CHAN_GCS
                    && let Some(hook) = self.hook.as_mut()
                {
                    hook.on_gcs_frame(v, &header, &msg);
                }
                self.queue(v, c, Arc::from(bytes));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavResult};

    use super::super::radio::RadioConfig;

    use crate::sim::Airframe;
    use crate::world::{CMAC_HOME, WorldConfig};

    fn airframe() -> Airframe {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/airframes/default.toml"
        );
        Airframe::from_file(path).expect("default airframe")
    }

    fn endpoints(vehicles: usize) -> EndpointConfig {
        EndpointConfig {
            bind: "127.0.0.1".parse().expect("address"),
            base_port: 0,
            vehicles,
        }
    }

    /// What the arming script saw, shared with the test.
    #[derive(Debug, Default)]
    struct Seen {
        /// (simulated time, sender, result) of every ARM COMMAND_ACK on the GCS port.
        acks: Vec<(f64, MavHeader, MavResult)>,
        /// Simulated time the autopilot first reported armed.
        armed_at_s: Option<f64>,
        sent_at_s: Option<f64>,
        now_s: f64,
    }

    /// Arms vehicle `vehicle` by COMMAND_LONG once simulated time reaches 1 s.
    struct ArmAtOneSecond {
        vehicle: usize,
        seen: Arc<Mutex<Seen>>,
    }

    impl WorldHook for ArmAtOneSecond {
        fn after_step(&mut self, world: &mut World, io: &mut HookIo) {
            let mut seen = self.seen.lock().expect("lock");
            seen.now_s = world.time_s();
            if seen.sent_at_s.is_none() && world.time_s() >= 1.0 {
                seen.sent_at_s = Some(world.time_s());
                io.send_gcs(
                    self.vehicle,
                    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                        param1: 1.0,
                        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                        target_system: world.sysid(self.vehicle),
                        target_component: AUTOPILOT_COMPID,
                        ..COMMAND_LONG_DATA::DEFAULT
                    }),
                );
            }
            let armed = world
                .vehicle(self.vehicle)
                .is_some_and(|v| v.autopilot().is_armed());
            if armed && seen.armed_at_s.is_none() {
                seen.armed_at_s = Some(world.time_s());
            }
        }

        fn on_gcs_frame(&mut self, vehicle: usize, header: &MavHeader, msg: &MavMessage) {
            if let MavMessage::COMMAND_ACK(ack) = msg
                && vehicle == self.vehicle
                && ack.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
            {
                let mut seen = self.seen.lock().expect("lock");
                let t = seen.now_s;
                seen.acks.push((t, *header, ack.result));
            }
        }
    }

    #[test]
    fn a_hook_arms_a_vehicle_at_one_second_and_sees_the_ack() {
        let world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        let seen = Arc::new(Mutex::new(Seen::default()));
        let cfg = BridgeConfig {
            duration_s: Some(2.0),
            hook: Some(Box::new(ArmAtOneSecond {
                vehicle: 1,
                seen: Arc::clone(&seen),
            })),
            ..BridgeConfig::new(endpoints(2), ClockMode::Lockstep)
        };
        let bridge = Bridge::start(world, cfg).expect("bridge starts");
        let (summary, hook) = bridge.join_with_hook().expect("clean run");
        assert_eq!(summary.steps, 800, "2 s at 400 Hz");
        assert!(hook.is_some(), "the hook comes back");
        let seen = seen.lock().expect("lock");
        // Sent in the step that reached 1 s, answered at once, from the
        // autopilot of system 2.
        let sent = seen.sent_at_s.expect("the command was sent");
        assert!((sent - 1.0).abs() < 1e-9, "sent at {sent}");
        assert_eq!(seen.acks.len(), 1, "{:?}", seen.acks);
        let (t, header, result) = seen.acks[0];
        assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
        assert!((t - sent).abs() < 1e-9, "ack at {t}, sent at {sent}");
        assert_eq!((header.system_id, header.component_id), (2, 1));
        // The hook looks again after the next step (2.5 ms later).
        let armed = seen.armed_at_s.expect("the vehicle armed");
        assert!((armed - sent - 0.0025).abs() < 1e-9, "armed at {armed}");
    }

    /// (link, the heartbeat's custom_mode, simulated time of the step).
    type Seen191 = Vec<(&'static str, u32, f64)>;

    /// Records, for every frame of the companion (component 191) the hook
    /// sees, the simulated time of the step the world was at.
    struct CompanionFrames {
        now_s: f64,
        seen: Arc<Mutex<Seen191>>,
    }

    impl WorldHook for CompanionFrames {
        fn after_step(&mut self, world: &mut World, _io: &mut HookIo) {
            self.now_s = world.time_s();
        }
        fn on_gcs_frame(&mut self, _vehicle: usize, header: &MavHeader, msg: &MavMessage) {
            if let (191, MavMessage::HEARTBEAT(hb)) = (header.component_id, msg) {
                let seen = &mut self.seen.lock().expect("lock");
                seen.push(("autopilot link", hb.custom_mode, self.now_s));
            }
        }
        fn on_radio_frame(&mut self, header: &MavHeader, msg: &MavMessage) {
            if let (191, MavMessage::HEARTBEAT(hb)) = (header.component_id, msg) {
                let seen = &mut self.seen.lock().expect("lock");
                seen.push(("radio", hb.custom_mode, self.now_s));
            }
        }
    }

    fn companion_heartbeat(n: u32) -> Vec<u8> {
        use mavlink::dialects::ardupilotmega::{
            HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType,
        };
        let header = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: n as u8,
        };
        encode_v2(
            header,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                // Tells the frames apart.
                custom_mode: n,
                mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }),
        )
    }

    /// The next array frame on `rf` (10 s at most).
    fn next_array_frame(
        rf: &mut std::net::TcpStream,
        d: &mut rf_model::frontend::Decoder,
    ) -> rf_model::frontend::ArrayFrame {
        use std::io::Read;
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut buf = vec![0u8; 65536];
        loop {
            if let Some(Ok(rf_model::frontend::Message::Array(f))) = d.next_message() {
                return f;
            }
            assert!(Instant::now() < deadline, "no array frame within 10 s");
            match rf.read(&mut buf) {
                Ok(0) => panic!("the RF port closed"),
                Ok(n) => d.push(&buf[..n]),
                Err(_) => {}
            }
        }
    }

    #[test]
    fn in_lockstep_companion_frames_beyond_the_ack_count_take_effect_at_the_next_frame() {
        use rf_model::frontend::{Message as RfMessage, encode};
        use std::io::Write;
        use std::net::TcpStream;

        let seen = Arc::new(Mutex::new(Vec::new()));
        let cfg = BridgeConfig {
            duration_s: Some(5.0),
            hook: Some(Box::new(CompanionFrames {
                now_s: 0.0,
                seen: Arc::clone(&seen),
            })),
            radio: RadioConfig::ephemeral(),
            ..BridgeConfig::new(endpoints(1), ClockMode::Lockstep)
        };
        let world = World::new(&WorldConfig::new(1, CMAC_HOME, airframe())).expect("world");
        let bridge = Bridge::start(world, cfg).expect("bridge starts");
        let connect = |a: SocketAddr| {
            let s = TcpStream::connect(a).expect("connect");
            s.set_read_timeout(Some(Duration::from_millis(20)))
                .expect("timeout");
            s
        };
        let mut rf = connect(bridge.rf_ports()[0]);
        let mut ap = connect(bridge.ports()[0].companion);
        let mut modem = connect(bridge.radio_ports()[0]);
        let mut d = rf_model::frontend::Decoder::new();
        let ack = |rf: &mut TcpStream, seq: u32, autopilot: u32, radio: u32| {
            let sent = LinkCounts { autopilot, radio };
            rf.write_all(&encode(&RfMessage::Ack { seq, sent }))
                .expect("ack");
        };
        let f = next_array_frame(&mut rf, &mut d);
        // Acknowledged with nothing written, then a frame on each link, as a
        // companion answering a MAVLink frame after its ack would send them.
        ack(&mut rf, f.seq, 0, 0);
        ap.write_all(&companion_heartbeat(1)).expect("send");
        modem.write_all(&companion_heartbeat(2)).expect("send");
        // Wall time for them to arrive while the world steps to the next frame.
        std::thread::sleep(Duration::from_millis(200));
        let g = next_array_frame(&mut rf, &mut d);
        ack(&mut rf, g.seq, 1, 1);
        let h = next_array_frame(&mut rf, &mut d);
        ack(&mut rf, h.seq, 1, 1);
        drop((rf, ap, modem));
        let summary = bridge.join().expect("clean run");
        assert_eq!(summary.rf.ack_timeouts, 0);

        let seen = seen.lock().expect("lock");
        let at = |link: &str| {
            seen.iter()
                .find(|(l, n, _)| *l == link && *n > 0)
                .map(|(_, _, t)| *t)
                .unwrap_or_else(|| panic!("no {link} heartbeat: {seen:?}"))
        };
        let g_s = g.time_us as f64 * 1e-6;
        // Routed at the boundary of frame g (the ack of g counts it), not at
        // the step it arrived in (just after frame f).
        let ap_s = at("autopilot link");
        assert!(
            (ap_s - g_s).abs() < 1e-9,
            "routed at {ap_s} s, frame g at {g_s} s"
        );
        // Transmitted at g's boundary, heard by the ground station 20 ms of
        // latency later: in the step reaching g + 20 ms, whose hook has not
        // run yet (one 2.5 ms step before).
        let radio_s = at("radio") + 0.0025;
        assert!(
            (radio_s - (g_s + 0.020)).abs() < 1e-9,
            "heard at {radio_s} s, frame g at {g_s} s"
        );
    }

    #[test]
    fn the_hook_sees_heartbeats_without_a_gcs_client_and_a_config_by_reference_is_refused() {
        struct CountHeartbeats(Arc<Mutex<Vec<usize>>>);
        impl WorldHook for CountHeartbeats {
            fn after_step(&mut self, _world: &mut World, _io: &mut HookIo) {}
            fn on_gcs_frame(&mut self, vehicle: usize, _h: &MavHeader, msg: &MavMessage) {
                if matches!(msg, MavMessage::HEARTBEAT(_)) {
                    self.0.lock().expect("lock").push(vehicle);
                }
            }
        }
        let beats = Arc::new(Mutex::new(Vec::new()));
        let cfg = BridgeConfig {
            duration_s: Some(3.0),
            hook: Some(Box::new(CountHeartbeats(Arc::clone(&beats)))),
            ..BridgeConfig::new(endpoints(2), ClockMode::Lockstep)
        };
        let world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        let e = Bridge::start(world, &cfg).expect_err("a hook cannot be shared");
        assert!(e.to_string().contains("by value"), "{e}");

        let world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        Bridge::start(world, cfg)
            .expect("bridge starts")
            .join()
            .expect("clean run");
        // 1 Hz heartbeats from each vehicle over 3 s: 3 each (±1 for the edges).
        let beats = beats.lock().expect("lock");
        for v in 0..2 {
            let n = beats.iter().filter(|&&b| b == v).count();
            assert!((2..=4).contains(&n), "vehicle {v}: {n} heartbeats");
        }
    }
}
