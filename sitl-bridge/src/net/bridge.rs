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

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;

use super::endpoint::{
    EndpointConfig, EndpointError, Endpoints, NUM_CHANS, PortEvent, VehiclePorts,
};
use super::frame::{encode_v2, encode_v2_command_ack};
use super::routing::Router;
use super::tlog::{TlogError, TlogWriter};
use crate::autopilot::{Dest, Outbox};
use crate::clock::{Clock, ClockMode, StepGate};
use crate::world::World;

/// The autopilot's component id (MAV_COMP_ID_AUTOPILOT1).
pub const AUTOPILOT_COMPID: u8 = 1;
/// How often the telemetry logs are flushed while running (wall clock).
const TLOG_FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// How to run the bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub endpoints: EndpointConfig,
    pub clock: ClockMode,
    /// Where the `.tlog`s go (`vehicle1.tlog`, …); `None`: no telemetry logs.
    pub logs_dir: Option<PathBuf>,
    /// Stop after this much simulated time, seconds; `None`: run until stopped.
    pub duration_s: Option<f64>,
}

/// The bridge could not start or failed while running.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Endpoint(#[from] EndpointError),
    #[error(transparent)]
    Tlog(#[from] TlogError),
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
}

/// A running bridge.
#[derive(Debug)]
pub struct Bridge {
    ports: Vec<VehiclePorts>,
    stop: Arc<AtomicBool>,
    gate: Arc<StepGate>,
    thread: Option<JoinHandle<Result<BridgeSummary, BridgeError>>>,
}

impl Bridge {
    /// Opens the ports and the logs and starts the world thread.
    pub fn start(world: World, cfg: &BridgeConfig) -> Result<Self, BridgeError> {
        let endpoints = Endpoints::bind(&cfg.endpoints)?;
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
        let clock = Clock::new(cfg.clock, world.dt_s());
        let gate = clock.gate();
        let ports = endpoints.ports().to_vec();
        let stop = Arc::new(AtomicBool::new(false));
        let runner = Runner {
            routers: (0..world.num_vehicles())
                .map(|i| Router::new(world.sysid(i), AUTOPILOT_COMPID, NUM_CHANS))
                .collect(),
            seq: vec![[0; NUM_CHANS]; world.num_vehicles()],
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
            },
        };
        let thread = std::thread::Builder::new()
            .name("sitl-world".into())
            .spawn(move || runner.run())
            .map_err(BridgeError::Thread)?;
        Ok(Self {
            ports,
            stop,
            gate,
            thread: Some(thread),
        })
    }

    /// The bound addresses, by vehicle (useful with port 0).
    pub fn ports(&self) -> &[VehiclePorts] {
        &self.ports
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
    pub fn join(mut self) -> Result<BridgeSummary, BridgeError> {
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| BridgeError::Panicked)?,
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

struct Runner {
    world: World,
    endpoints: Endpoints,
    routers: Vec<Router>,
    /// Next sequence number per vehicle and port.
    seq: Vec<[u8; NUM_CHANS]>,
    outboxes: Vec<Outbox>,
    tlogs: Vec<TlogWriter>,
    clock: Clock,
    stop: Arc<AtomicBool>,
    duration_s: Option<f64>,
    summary: BridgeSummary,
}

impl Runner {
    fn run(mut self) -> Result<BridgeSummary, BridgeError> {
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
            while let Some(ev) = self.endpoints.try_recv() {
                self.handle_event(ev)?;
            }
            self.world.step(&mut self.outboxes);
            for v in 0..self.outboxes.len() {
                self.flush_outbox(v)?;
            }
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
            PortEvent::Connected { .. } => {}
            PortEvent::Disconnected { stats, .. } => {
                self.summary.bad_frames += stats.bad_frames();
            }
            PortEvent::Frame {
                vehicle,
                chan,
                frame,
            } => {
                self.summary.frames_in += 1;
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
                        self.queue(vehicle, c, Arc::clone(&bytes));
                    }
                }
                if decision.local {
                    self.world.handle_msg(
                        vehicle,
                        chan,
                        &frame.header,
                        &frame.message,
                        &mut self.outboxes[vehicle],
                    );
                    self.flush_outbox(vehicle)?;
                }
            }
        }
        Ok(())
    }

    fn queue(&mut self, vehicle: usize, chan: usize, bytes: Arc<[u8]>) {
        self.summary.frames_out += 1;
        if !self.endpoints.send(vehicle, chan, bytes) {
            self.summary.frames_dropped += 1;
        }
    }

    /// Encodes and sends what vehicle `v`'s autopilot emitted, logging each
    /// message once (as sent on the lowest port it went to).
    fn flush_outbox(&mut self, v: usize) -> Result<(), BridgeError> {
        if self.outboxes[v].is_empty() {
            return Ok(());
        }
        let sysid = u32::from(self.world.sysid(v));
        let t = self.time_unix_us();
        let msgs = self.outboxes[v].drain_for_wire();
        for (dest, msg, wire_ack_id) in msgs {
            let chans = match dest {
                Dest::Chan(c) if c < NUM_CHANS => c..c + 1,
                Dest::Chan(_) => continue,
                Dest::AllChans => 0..NUM_CHANS,
            };
            let mut logged = false;
            for c in chans {
                let seq = &mut self.seq[v][c];
                let header = MavHeader {
                    system_id: sysid,
                    component_id: AUTOPILOT_COMPID,
                    sequence: *seq,
                };
                *seq = seq.wrapping_add(1);
                let bytes = match (&msg, wire_ack_id) {
                    (MavMessage::COMMAND_ACK(ack), Some(id)) => {
                        encode_v2_command_ack(header, id, ack.result)
                    }
                    _ => encode_v2(header, &msg),
                };
                if !logged {
                    if let Some(log) = self.tlogs.get_mut(v) {
                        log.write_frame(t, &bytes)?;
                    }
                    logged = true;
                }
                self.queue(v, c, Arc::from(bytes));
            }
        }
        Ok(())
    }
}
