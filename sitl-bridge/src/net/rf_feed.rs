//! The bridge's side of the RF feed, run on the world thread.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use rf_model::frontend::{self, ArrayFrame, BeaconSettings, LinkCounts, Message};

use super::rf_port::{RfEvent, RfPortError, RfPorts};
use crate::rf::config::{InterfererWaveform, RfConfig, RfConfigError};
use crate::rf::synth::{FrameSynth, Receiver, Transmitter, TxWaveform};
use crate::world::World;

/// The RF feed could not start.
#[derive(Debug, thiserror::Error)]
pub enum RfError {
    #[error(transparent)]
    Config(#[from] RfConfigError),
    #[error(transparent)]
    Port(#[from] RfPortError),
}

/// What the RF feed did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RfStats {
    /// Array frames queued to companions.
    pub frames_sent: u64,
    /// Array frames dropped because a companion read too slowly.
    pub frames_dropped: u64,
    /// Valid messages from companions (beacon settings, acknowledgements).
    pub messages_in: u64,
    /// Frames from companions refused by the decoder (bad version, kind,
    /// length, checksum or contents).
    pub refused: u64,
    /// Bytes from companions skipped while looking for a frame.
    pub skipped_bytes: u64,
    /// Connections that ended in the middle of a frame.
    pub truncated: u64,
    /// Valid frames that make no sense from a companion (an array frame, an
    /// acknowledgement of a frame not awaited).
    pub unexpected: u64,
    /// Lockstep waits for an acknowledgement that timed out.
    pub ack_timeouts: u64,
}

/// One vehicle's RF port state.
#[derive(Debug, Clone, Default)]
struct Slot {
    connected: Option<SocketAddr>,
    next_seq: u32,
    /// Lockstep: the frame whose acknowledgement is awaited, and the ack once
    /// it came.
    awaiting: Option<(u32, Option<LinkCounts>)>,
    /// A lockstep frame went out on this connection: the companion's beacon
    /// settings then take effect with its next acknowledgement, not when
    /// they happen to arrive.
    lockstep: bool,
    /// Beacon settings received since the last acknowledgement (lockstep).
    held_beacons: Vec<BeaconSettings>,
}

/// RF ports, the synthesiser and the frame schedule.
#[derive(Debug)]
pub struct RfFeed {
    ports: RfPorts,
    synth: FrameSynth,
    frame_period_s: f64,
    /// The next frame of the schedule: frame n is due at n·period, from n = 1
    /// (frames follow steps, and the first step ends after time 0).
    frames_due: u64,
    freq_hz: f64,
    sample_rate_hz: f64,
    slots: Vec<Slot>,
    /// Scratch: the transmitters of the current frame.
    txs: Vec<(usize, Transmitter)>,
    stats: RfStats,
}

impl RfFeed {
    /// Binds vehicle i's RF port on `bind`, `cfg.base_port` + 10·i.
    pub fn start(cfg: &RfConfig, bind: IpAddr, vehicles: usize) -> Result<Self, RfError> {
        let synth = FrameSynth::new(cfg)?;
        let ports = RfPorts::bind(bind, cfg.base_port, vehicles)?;
        Ok(Self {
            ports,
            synth,
            frame_period_s: 1.0 / cfg.frame_hz,
            frames_due: 1,
            freq_hz: cfg.array.freq_hz,
            sample_rate_hz: cfg.sample_rate_hz,
            slots: vec![Slot::default(); vehicles],
            txs: Vec::new(),
            stats: RfStats::default(),
        })
    }

    /// Vehicle i's RF port address.
    pub fn addrs(&self) -> &[SocketAddr] {
        self.ports.addrs()
    }

    pub fn stats(&self) -> RfStats {
        self.stats
    }

    /// Takes every event that arrived: beacon settings go into `world`,
    /// acknowledgements are noted. True if any event was taken.
    pub fn poll(&mut self, world: &mut World) -> bool {
        let mut any = false;
        while let Some(ev) = self.ports.try_recv() {
            any = true;
            self.handle(ev, world);
        }
        any
    }

    fn handle(&mut self, ev: RfEvent, world: &mut World) {
        match ev {
            RfEvent::Connected { vehicle, peer } => {
                if let Some(s) = self.slots.get_mut(vehicle) {
                    s.connected = Some(peer);
                    s.awaiting = None;
                    s.lockstep = false;
                    s.held_beacons.clear();
                }
            }
            RfEvent::Disconnected {
                vehicle,
                stats,
                truncated,
                ..
            } => {
                self.stats.skipped_bytes += stats.skipped_bytes;
                self.stats.truncated += u64::from(truncated);
                // What the companion sent before it left still counts.
                self.apply_held_beacons(vehicle, world);
                if let Some(s) = self.slots.get_mut(vehicle) {
                    s.connected = None;
                    s.awaiting = None;
                    s.lockstep = false;
                }
            }
            RfEvent::Refused { .. } => self.stats.refused += 1,
            RfEvent::Message { vehicle, msg } => match msg {
                Message::Beacon(b) => {
                    self.stats.messages_in += 1;
                    if self.synth.prepare_code(b.ifc).is_err() {
                        // The decoder checks the family; this cannot pass it.
                        self.stats.unexpected += 1;
                        return;
                    }
                    match self.slots.get_mut(vehicle) {
                        Some(s) if s.lockstep => s.held_beacons.push(b),
                        _ => apply_beacon(world, vehicle, b),
                    }
                }
                Message::Ack { seq, sent } => {
                    self.stats.messages_in += 1;
                    match self
                        .slots
                        .get_mut(vehicle)
                        .and_then(|s| s.awaiting.as_mut())
                    {
                        Some((want, got)) if *want == seq => {
                            *got = Some(sent);
                            // Sent before the ack: in effect from this frame boundary.
                            self.apply_held_beacons(vehicle, world);
                        }
                        // Acks outside lockstep are not awaited; only a wrong
                        // one in lockstep is a fault.
                        Some((want, _)) => {
                            self.stats.unexpected += 1;
                            tracing::warn!(
                                vehicle,
                                seq,
                                awaited = *want,
                                "RF port: acknowledgement of a frame not awaited"
                            );
                        }
                        None => {}
                    }
                }
                Message::Array(f) => {
                    self.stats.unexpected += 1;
                    tracing::warn!(
                        vehicle,
                        seq = f.seq,
                        "RF port: the companion sent an array frame; only beacon settings and acknowledgements are accepted"
                    );
                }
            },
        }
    }

    /// Applies vehicle `v`'s beacon settings held since its last acknowledgement.
    fn apply_held_beacons(&mut self, v: usize, world: &mut World) {
        if let Some(s) = self.slots.get_mut(v) {
            for b in s.held_beacons.drain(..) {
                apply_beacon(world, v, b);
            }
        }
    }

    /// Whether vehicle `v`'s companion is on its RF port.
    pub fn is_connected(&self, v: usize) -> bool {
        self.slots.get(v).is_some_and(|s| s.connected.is_some())
    }

    /// True when the schedule has a frame due at simulated time `time_s`.
    pub fn due(&self, time_s: f64) -> bool {
        time_s + 1e-9 >= self.frames_due as f64 * self.frame_period_s
    }

    /// Makes and queues one frame for every vehicle whose companion is
    /// connected. `sent(v)` gives the MAVLink frames written to vehicle v's
    /// companion so far; with `lockstep`, each frame sent is then awaited.
    pub fn emit(&mut self, world: &World, lockstep: bool, sent: impl Fn(usize) -> LinkCounts) {
        self.frames_due += 1;
        // Catch up without a burst if the schedule fell behind (frame rate
        // above the physics rate).
        while self.due(world.time_s()) {
            self.frames_due += 1;
        }
        if self.slots.iter().all(|s| s.connected.is_none()) {
            return;
        }
        self.txs.clear();
        for (j, v) in world.vehicles().iter().enumerate() {
            if let Some(b) = world.beacon(j)
                && b.enabled
            {
                self.txs.push((
                    j,
                    Transmitter {
                        pos_ned_m: v.world_pos_ned_m(),
                        power_dbm: f64::from(b.power_dbm),
                        waveform: TxWaveform::Ifc(b.ifc),
                    },
                ));
            }
        }
        for intf in world.interferers() {
            let waveform = match intf.waveform {
                InterfererWaveform::Ifc(id) => TxWaveform::Ifc(id),
                InterfererWaveform::Tone => TxWaveform::Tone {
                    freq_offset_hz: 0.0,
                },
                InterfererWaveform::ToneAt { freq_offset_hz } => {
                    TxWaveform::Tone { freq_offset_hz }
                }
            };
            self.txs.push((
                usize::MAX,
                Transmitter {
                    pos_ned_m: intf.pos_ned_m,
                    power_dbm: intf.power_dbm,
                    waveform,
                },
            ));
        }
        let time_us = (world.time_s() * 1e6).round() as u64;
        let mut others: Vec<Transmitter> = Vec::with_capacity(self.txs.len());
        for i in 0..self.slots.len() {
            if self.slots[i].connected.is_none() {
                continue;
            }
            let Some(v) = world.vehicle(i) else {
                continue;
            };
            others.clear();
            others.extend(self.txs.iter().filter(|(j, _)| *j != i).map(|(_, t)| *t));
            let rx = Receiver {
                pos_ned_m: v.world_pos_ned_m(),
                att: v.sim().truth().att,
            };
            let seq = self.slots[i].next_seq;
            let (samples, _) = self.synth.frame(i, seq, &rx, &others);
            let frame = ArrayFrame {
                seq,
                time_us,
                sample_rate_hz: self.sample_rate_hz,
                freq_hz: self.freq_hz,
                lockstep,
                sent: sent(i),
                samples,
            };
            let bytes: Arc<[u8]> = Arc::from(frontend::encode(&Message::Array(frame)));
            let slot = &mut self.slots[i];
            slot.next_seq = seq.wrapping_add(1);
            if self.ports.send(i, bytes) {
                self.stats.frames_sent += 1;
                slot.awaiting = lockstep.then_some((seq, None));
                slot.lockstep |= lockstep;
            } else {
                self.stats.frames_dropped += 1;
            }
        }
    }

    /// Vehicles whose acknowledgement is awaited: (vehicle, the ack if it came).
    pub fn awaiting(&self) -> impl Iterator<Item = (usize, Option<LinkCounts>)> + '_ {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.awaiting.map(|(_, ack)| (i, ack)))
    }

    /// Stops waiting for vehicle `v` (its ack and counts are in).
    pub fn release(&mut self, v: usize) {
        if let Some(s) = self.slots.get_mut(v) {
            s.awaiting = None;
        }
    }

    /// Gives up waiting for every vehicle still awaited (their beacon
    /// settings received so far take effect); returns them.
    pub fn time_out(&mut self, world: &mut World) -> Vec<usize> {
        let mut late = Vec::new();
        for (i, s) in self.slots.iter_mut().enumerate() {
            if s.awaiting.take().is_some() {
                late.push(i);
            }
        }
        for &v in &late {
            self.apply_held_beacons(v, world);
        }
        self.stats.ack_timeouts += late.len() as u64;
        late
    }
}

fn apply_beacon(world: &mut World, vehicle: usize, b: BeaconSettings) {
    if world.beacon(vehicle) != Some(b) {
        tracing::info!(
            vehicle,
            ifc = %b.ifc,
            enabled = b.enabled,
            power_dbm = b.power_dbm,
            "beacon set"
        );
    }
    world.set_beacon(vehicle, Some(b));
}
