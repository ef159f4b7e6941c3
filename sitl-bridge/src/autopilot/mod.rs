//! One ArduCopter-like autopilot per simulated vehicle: modes, commands, guided
//! setpoints, missions, parameters and message streams.
//!
//! Pure logic: no sockets and no clocks. Time comes in as an argument, MAVLink
//! comes in through one door ([`Autopilot::handle_msg`]) and goes out through an
//! [`Outbox`] that the caller (the network layer) delivers. [`Autopilot::update`]
//! runs at the control rate and returns the [`ControlTarget`] for the flight
//! controller.
//!
//! One file per service, each reached from the dispatcher in this file:
//! `heartbeat` (HEARTBEAT), `modes` (flight modes and their targets), `commands`
//! (COMMAND_LONG / COMMAND_INT), `guided` (SET_POSITION_TARGET_*), `mission`
//! (mission protocol and AUTO), `params` (parameter table and protocol),
//! `streams` (per-channel telemetry scheduling), `ftp` (MAVLink FTP for the
//! parameter file), `wpnav` (straight-line
//! waypoint tracks), `ekf` (the EKF origin and home, set from GPS some seconds
//! after boot, and the pre-arm report), `yaw` (ArduCopter's auto-yaw,
//! WP_YAW_BEHAVIOR).

// ArduCopter still speaks the superseded messages, commands and frames
// (SET_MODE, MISSION_ITEM, REQUEST_DATA_STREAM, BODY_NED, *_INT frames), and
// real ground stations send them.
#![allow(deprecated)]

mod circle;
mod commands;
mod ekf;
mod follow;
mod ftp;
pub mod geo;
mod guided;
mod heartbeat;
mod mission;
mod modes;
pub mod params;
mod smartrtl;
mod streams;
mod wpnav;
mod yaw;

#[cfg(test)]
mod tests;

use std::sync::atomic::{AtomicU16, Ordering};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity, STATUSTEXT_DATA};
use nalgebra::{UnitQuaternion, Vector3};

use crate::control::{ControlTarget, NavState};

pub use ekf::EKF_ORIGIN_DELAY_S;
pub use geo::GeoPoint;
pub use mission::{MissionItem, MissionState};
pub use modes::FlightMode;
pub use params::{ParamDef, ParamError, ParamKind, ParamTable};

/// Which port of the vehicle a message came in on, or goes out on.
pub type Chan = usize;
/// The vehicle's MAVLink ports (ArduPilot's SERIAL0 and SERIAL2 as SITL serves
/// them): the ground station's and the companion's.
pub const CHAN_GCS: Chan = 0;
pub const CHAN_COMPANION: Chan = 1;
/// MAVLink ports per vehicle.
pub const NUM_CHANS: usize = 2;

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    /// Only this channel (replies to a requester, per-channel streams).
    Chan(Chan),
    /// Every channel of the vehicle (heartbeat, STATUSTEXT, PARAM_VALUE after a set).
    AllChans,
}

/// Fields of an outgoing message that the typed dialect cannot hold: the
/// MAVLink 2 extension fields (the generated structs leave them out) and
/// COMMAND_ACK command ids that are not a `MavCmd`. The network layer puts them
/// on the wire (`net::frame::encode_v2_ext`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireExt {
    /// COMMAND_ACK: the command id as sent (ArduCopter answers the SET_MODE
    /// message with command 11, its message id) and the requester it is
    /// addressed to (extension fields target_system / target_component).
    CommandAck {
        command_id: u16,
        target_system: u8,
        target_component: u8,
    },
    /// Mission protocol messages: the extension field mission_type.
    MissionType(u8),
    /// STATUSTEXT: the extension fields id and chunk_seq of a text sent in
    /// several messages (id 0: a text that fits in one).
    StatusText { id: u16, chunk_seq: u8 },
}

/// What an incoming frame carried beyond its typed message (MAVLink 2
/// extension fields the generated structs leave out).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxExt {
    /// The mission protocol's mission_type (0 mission, 1 fence, 2 rally).
    pub mission_type: u8,
}

/// Messages the autopilot emits, in order. The sender is (sysid, component 1).
#[derive(Debug, Default, Clone)]
pub struct Outbox {
    msgs: Vec<(Dest, MavMessage)>,
    /// Wire fields of some queued messages: (index in `msgs`, fields).
    wire: Vec<(usize, WireExt)>,
}

impl Outbox {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, dest: Dest, msg: MavMessage) {
        self.msgs.push((dest, msg));
    }

    /// Queues a message with the wire fields the typed one cannot hold.
    pub fn push_ext(&mut self, dest: Dest, msg: MavMessage, ext: WireExt) {
        self.wire.push((self.msgs.len(), ext));
        self.msgs.push((dest, msg));
    }

    /// Takes every queued message, oldest first.
    pub fn drain(&mut self) -> std::vec::Drain<'_, (Dest, MavMessage)> {
        self.wire.clear();
        self.msgs.drain(..)
    }

    /// Takes every queued message, oldest first, each with its wire fields (see
    /// [`Outbox::push_ext`]).
    pub fn drain_for_wire(&mut self) -> Vec<(Dest, MavMessage, Option<WireExt>)> {
        let wire = std::mem::take(&mut self.wire);
        self.msgs
            .drain(..)
            .enumerate()
            .map(|(i, (dest, msg))| {
                let ext = wire.iter().find(|(j, _)| *j == i).map(|&(_, e)| e);
                (dest, msg, ext)
            })
            .collect()
    }

    /// The wire fields of the queued message at `index`, if it has any.
    pub fn wire_ext(&self, index: usize) -> Option<WireExt> {
        self.wire.iter().find(|(j, _)| *j == index).map(|&(_, e)| e)
    }

    pub fn iter(&self) -> std::slice::Iter<'_, (Dest, MavMessage)> {
        self.msgs.iter()
    }

    pub fn len(&self) -> usize {
        self.msgs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.msgs.is_empty()
    }

    pub fn clear(&mut self) {
        self.msgs.clear();
        self.wire.clear();
    }
}

/// Who sent a request: replies go back to this system and component, as
/// ArduPilot addresses them (`msg.sysid`, `msg.compid`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Peer {
    pub sysid: u8,
    pub compid: u8,
}

impl Peer {
    pub(crate) fn of(header: &MavHeader) -> Self {
        Self {
            sysid: u8::try_from(header.system_id).unwrap_or(0),
            compid: header.component_id,
        }
    }
}

/// GPS fix type as reported in GPS_RAW_INT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum GpsFixKind {
    #[default]
    NoFix,
    Fix2d,
    Fix3d,
    Dgps,
    RtkFloat,
    RtkFixed,
}

/// One GPS solution as the receiver reports it (what GPS_RAW_INT carries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsReport {
    pub fix: GpsFixKind,
    /// Reported position (WGS-84, altitude above mean sea level, metres).
    pub pos: GeoPoint,
    /// Velocity over ground, m/s, NED.
    pub vel_ned_mps: Vector3<f64>,
    /// Horizontal / vertical accuracy, metres (1 σ).
    pub h_acc_m: f64,
    pub v_acc_m: f64,
    pub satellites: u8,
    /// UTC time of the fix, seconds since the Unix epoch (for SYSTEM_TIME).
    pub time_unix_s: f64,
}

/// The true, error-free vehicle state, reported in SIMSTATE as ArduPilot SITL does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    /// Position, metres, local NED from home.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, m/s, NED.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude, body FRD → NED.
    pub att: UnitQuaternion<f64>,
    /// Body rates, rad/s, FRD.
    pub rate_frd_radps: Vector3<f64>,
    /// Specific force (what an accelerometer reads), m/s², body FRD.
    pub accel_frd_mss: Vector3<f64>,
}

/// Battery monitor reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryReading {
    /// Pack voltage, volts.
    pub voltage_v: f64,
    /// Current drawn, amperes.
    pub current_a: f64,
    /// Charge consumed since boot, mAh.
    pub consumed_mah: f64,
    /// Remaining capacity, percent 0–100.
    pub remaining_pct: f64,
}

impl Default for BatteryReading {
    /// A full 4S pack at rest.
    fn default() -> Self {
        Self {
            voltage_v: 16.8,
            current_a: 0.0,
            consumed_mah: 0.0,
            remaining_pct: 100.0,
        }
    }
}

/// What the autopilot senses this control step.
#[derive(Debug, Clone, Copy)]
pub struct SensorInput<'a> {
    /// Time since boot, seconds (the same clock as `now_s` in `handle_msg`).
    pub time_s: f64,
    /// Navigation estimate (what the EKF gives).
    pub nav: &'a NavState,
    /// True state, for SIMSTATE only.
    pub truth: &'a TruthState,
    /// A new GPS fix, if one arrived this step.
    pub gps: Option<GpsReport>,
    /// True when the navigation filter has a usable position solution.
    pub nav_ok: bool,
    pub battery: BatteryReading,
    /// Landing detector: the vehicle rests on the ground.
    pub landed: bool,
    /// Mean motor demand, 0–1 (VFR_HUD throttle).
    pub throttle: f64,
}

/// Bytes of text one STATUSTEXT carries.
const STATUSTEXT_LEN: usize = 50;
/// Most chunks a long text is sent in (ArduPilot's queue holds a few dozen).
const STATUSTEXT_MAX_CHUNKS: usize = 8;
/// The id of the last text sent in chunks; one counter per process, as
/// ArduPilot's `static uint16_t msgid` in `GCS::send_textv`.
static STATUSTEXT_ID: AtomicU16 = AtomicU16::new(0);

/// Queues a STATUSTEXT to every channel. A text longer than 50 bytes goes out as
/// ArduPilot sends it: 50-byte chunks under one non-zero id, chunk_seq 0, 1, …,
/// the last one shorter than 50 bytes (empty when the text fills the others
/// exactly), so a MAVLink 2 GCS joins them.
pub(crate) fn statustext(out: &mut Outbox, severity: MavSeverity, text: &str) {
    tracing::info!(target: "autopilot", "{text}");
    let mut rest = text;
    if rest.len() <= STATUSTEXT_LEN {
        out.push(
            Dest::AllChans,
            MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: rest.into(),
            }),
        );
        return;
    }
    let id = match STATUSTEXT_ID
        .fetch_add(1, Ordering::Relaxed)
        .wrapping_add(1)
    {
        0 => STATUSTEXT_ID
            .fetch_add(1, Ordering::Relaxed)
            .wrapping_add(1),
        id => id,
    };
    for chunk_seq in 0..STATUSTEXT_MAX_CHUNKS {
        let mut n = rest.len().min(STATUSTEXT_LEN);
        while !rest.is_char_boundary(n) {
            n -= 1;
        }
        let (piece, tail) = rest.split_at(n);
        out.push_ext(
            Dest::AllChans,
            MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: piece.into(),
            }),
            WireExt::StatusText {
                id,
                chunk_seq: chunk_seq as u8,
            },
        );
        rest = tail;
        if n < STATUSTEXT_LEN {
            break;
        }
    }
}

/// What the autopilot last saw from its sensors (used between updates, e.g. by
/// command handlers that need the current position).
#[derive(Debug, Clone, Copy)]
struct Sensed {
    nav: NavState,
    truth: TruthState,
    gps: Option<GpsReport>,
    /// Time of the last GPS report, s since boot.
    gps_time_s: f64,
    nav_ok: bool,
    battery: BatteryReading,
    landed: bool,
    throttle: f64,
}

impl Sensed {
    fn initial() -> Self {
        let nav = NavState {
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            rate_frd_radps: Vector3::zeros(),
            accel_ned_mss: Vector3::zeros(),
            landed: true,
        };
        Self {
            nav,
            truth: TruthState {
                pos_ned_m: Vector3::zeros(),
                vel_ned_mps: Vector3::zeros(),
                att: UnitQuaternion::identity(),
                rate_frd_radps: Vector3::zeros(),
                accel_frd_mss: Vector3::new(0.0, 0.0, -9.80665),
            },
            gps: None,
            gps_time_s: f64::NEG_INFINITY,
            nav_ok: false,
            battery: BatteryReading::default(),
            landed: true,
            throttle: 0.0,
        }
    }

    /// Heading, radians clockwise from north, in [−π, π].
    fn yaw_rad(&self) -> f64 {
        self.nav.att.euler_angles().2
    }
}

/// The per-vehicle autopilot.
#[derive(Debug)]
pub struct Autopilot {
    sysid: u8,
    /// Anchor of the autopilot's internal NED frame: the spawn point, where the
    /// navigation estimate (`NavState::pos_ned_m`) is measured from. MAVLink's
    /// local frame is the EKF origin's, `ekf.offset_ned_m` away (see `ekf`).
    origin: GeoPoint,
    /// Home; until the EKF origin is set (and home with it) the spawn point,
    /// which nothing reports (`ekf.home_set`).
    home: GeoPoint,
    ekf: ekf::EkfState,
    auto_yaw: yaw::AutoYaw,
    num_chans: usize,
    /// Latest time seen (updates and messages), s since boot.
    now_s: f64,
    /// Time of the last `update`, for the control step length.
    last_update_s: Option<f64>,
    armed: bool,
    sensed: Sensed,
    params: ParamTable,
    /// Parameter values cached for the control step.
    cfg: modes::Config,
    modes: modes::ModeState,
    guided: guided::GuidedState,
    /// FOLLOW's lead vehicle (AP_Follow).
    follow: follow::FollowState,
    /// SMART_RTL's recorded path (AP_SmartRTL).
    srtl_path: smartrtl::SmartRtlPath,
    mission: mission::MissionState,
    ftp: ftp::FtpState,
    param_proto: params::ParamProtocol,
    streams: streams::Streams,
    /// The target handed to the controller at the last update (reported in
    /// POSITION_TARGET_*).
    last_target: ControlTarget,
    /// Messages that were ignored (e.g. setpoints outside GUIDED), for debugging.
    ignored_msgs: u64,
}

impl Autopilot {
    /// A disarmed autopilot in STABILIZE, home at `home`, serving `num_chans`
    /// channels. `params` is the merged parameter table (see
    /// [`ParamTable::new`]); SYSID_THISMAV is set to `sysid`.
    pub fn new(sysid: u8, home: GeoPoint, num_chans: usize, mut params: ParamTable) -> Self {
        // The value is in range by construction (u8 ⊂ [1, 255] except 0).
        let _ = params.set("SYSID_THISMAV", f64::from(sysid.max(1)));
        params.take_changes();
        let mut ap = Self {
            sysid,
            origin: home,
            home,
            ekf: ekf::EkfState::new(EKF_ORIGIN_DELAY_S),
            auto_yaw: yaw::AutoYaw::default(),
            num_chans,
            now_s: 0.0,
            last_update_s: None,
            armed: false,
            sensed: Sensed::initial(),
            params,
            cfg: modes::Config::default(),
            modes: modes::ModeState::new(),
            guided: guided::GuidedState::new(),
            follow: follow::FollowState::default(),
            srtl_path: smartrtl::SmartRtlPath::default(),
            mission: mission::MissionState::new(),
            ftp: ftp::FtpState::default(),
            param_proto: params::ParamProtocol::new(num_chans),
            streams: streams::Streams::new(num_chans),
            last_target: ControlTarget::Idle { armed: false },
            ignored_msgs: 0,
        };
        ap.refresh_config();
        ap
    }

    pub fn sysid(&self) -> u8 {
        self.sysid
    }

    pub fn home(&self) -> GeoPoint {
        self.home
    }

    pub fn is_armed(&self) -> bool {
        self.armed
    }

    pub fn mode(&self) -> FlightMode {
        self.modes.mode
    }

    pub fn params(&self) -> &ParamTable {
        &self.params
    }

    /// Parameters changed (by PARAM_SET) since the last call, with their new
    /// values, so the world can pass them to the controller and the simulation.
    pub fn take_param_changes(&mut self) -> Vec<(&'static str, f64)> {
        self.params.take_changes()
    }

    /// Position reports taken from FOLLOW's lead vehicle since boot.
    pub fn follow_reports(&self) -> u64 {
        self.follow.reports
    }

    /// True when FOLL_ENABLE is set: the autopilot wants the other vehicles'
    /// GLOBAL_POSITION_INT (see [`Autopilot::handle_msg`]).
    pub fn wants_other_positions(&self) -> bool {
        self.param("FOLL_ENABLE") >= 0.5
    }

    /// The loaded mission (item 0 is home).
    pub fn mission(&self) -> &MissionState {
        &self.mission
    }

    /// Messages ignored because they were not valid in the current state.
    pub fn ignored_msgs(&self) -> u64 {
        self.ignored_msgs
    }

    /// One door for MAVLink: every message addressed to this autopilot (target
    /// system = own or 0 broadcast) from channel `chan`, without extension
    /// fields (see [`Autopilot::handle_msg_ext`]).
    pub fn handle_msg(
        &mut self,
        chan: Chan,
        header: &MavHeader,
        msg: &MavMessage,
        now_s: f64,
        out: &mut Outbox,
    ) {
        self.handle_msg_ext(chan, header, msg, RxExt::default(), now_s, out);
    }

    /// [`Autopilot::handle_msg`] with the extension fields the frame carried.
    pub fn handle_msg_ext(
        &mut self,
        chan: Chan,
        header: &MavHeader,
        msg: &MavMessage,
        ext: RxExt,
        now_s: f64,
        out: &mut Outbox,
    ) {
        use mavlink::Message;
        if let Some(ts) = msg.target_system_id()
            && ts != 0
            && ts != self.sysid
        {
            return;
        }
        if let Some(tc) = msg.target_component_id()
            && tc != 0
            && tc != 1
            && !matches!(msg, MavMessage::SET_MODE(_))
        {
            return;
        }
        if chan >= self.num_chans {
            return;
        }
        self.now_s = self.now_s.max(now_s);
        match msg {
            MavMessage::HEARTBEAT(_) => {}
            MavMessage::SET_MODE(m) => self.handle_set_mode(chan, header, m, out),
            MavMessage::COMMAND_LONG(m) => self.handle_command_long(chan, header, m, out),
            MavMessage::COMMAND_INT(m) => self.handle_command_int(chan, header, m, out),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                self.handle_set_position_target_local(m)
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
                self.handle_set_position_target_global(m)
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_ACK(_)
            | MavMessage::MISSION_CLEAR_ALL(_) => {
                self.handle_mission_msg(chan, Peer::of(header), msg, ext.mission_type, out)
            }
            MavMessage::MISSION_SET_CURRENT(m) => self.handle_mission_set_current(m, out),
            MavMessage::PARAM_REQUEST_LIST(_) => self.handle_param_request_list(chan),
            MavMessage::PARAM_REQUEST_READ(m) => self.handle_param_request_read(chan, m, out),
            MavMessage::PARAM_SET(m) => self.handle_param_set(m, out),
            MavMessage::REQUEST_DATA_STREAM(m) => self.handle_request_data_stream(chan, m),
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => {
                self.handle_file_transfer(chan, Peer::of(header), m, out)
            }
            MavMessage::GLOBAL_POSITION_INT(m) => self.follow_handle_global_position(header, m),
            MavMessage::FOLLOW_TARGET(m) => self.follow_handle_follow_target(header, m),
            _ => {}
        }
    }

    /// Called at the control rate: advances modes, missions and timeouts, emits
    /// the stream messages due, and returns what the flight controller should do.
    pub fn update(&mut self, input: &SensorInput, out: &mut Outbox) -> ControlTarget {
        // Messages handled since the last update do not shorten the step.
        let dt = self
            .last_update_s
            .map_or(0.0, |t| (input.time_s - t).clamp(0.0, 1.0));
        self.last_update_s = Some(input.time_s);
        self.now_s = self.now_s.max(input.time_s);
        self.absorb(input);
        self.update_ekf_origin(out);
        self.update_prearm_report(out);
        self.update_mission_protocol(out);
        let target = self.run_mode(dt, out);
        self.last_target = target;
        self.record_smart_rtl_path(out);
        self.update_landing_disarm(out);
        self.update_param_stream(out);
        self.update_streams(out);
        target
    }

    fn absorb(&mut self, input: &SensorInput) {
        let s = &mut self.sensed;
        s.nav = *input.nav;
        s.truth = *input.truth;
        if let Some(g) = input.gps {
            s.gps = Some(g);
            s.gps_time_s = input.time_s;
        }
        s.nav_ok = input.nav_ok;
        s.battery = input.battery;
        s.landed = input.landed;
        s.throttle = input.throttle;
    }

    /// A GPS with at least a 3-D fix reported within the last second.
    fn gps_3d_ok(&self) -> bool {
        self.now_s - self.sensed.gps_time_s <= 1.0
            && self.sensed.gps.is_some_and(|g| g.fix >= GpsFixKind::Fix3d)
    }

    /// The navigation solution is usable for position control (ArduCopter's
    /// `position_ok()`): the EKF has an origin and a GPS-aided solution.
    fn position_ok(&self) -> bool {
        self.ekf.origin.is_some() && self.sensed.nav_ok && self.gps_3d_ok()
    }

    /// Time since boot, milliseconds, as MAVLink's `time_boot_ms`.
    fn time_boot_ms(&self) -> u32 {
        (self.now_s.max(0.0) * 1000.0) as u32
    }

    fn param(&self, name: &str) -> f64 {
        params::value_or_default(&self.params, name)
    }
}
