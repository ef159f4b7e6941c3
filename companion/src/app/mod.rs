//! `companion run`: the flight process. One tokio task runs a `select!` over the
//! autopilot link, the radio link, the RF front-end and a 10 ms wall-clock tick;
//! every handler is plain synchronous code on [`App`].
//!
//! - [`clock`]: the mission clock (frame time while array frames flow, else wall).
//! - [`vehicle`]: the vehicle's state from its autopilot; commands with retries.
//! - [`radio`]: signing policy and routing between the radio and the autopilot.
//! - [`params_proto`]: the MAVLink parameter protocol for component 191.
//! - [`navstate`]: when the autopilot's position is valid; the EKF origin.
//! - [`timebase`]: the ATCC's time base (UNIX time, per-sender offsets).
//! - [`takeoff`]: when setpoints may go out around a takeoff; the own takeoff.
//! - [`target_check`]: whether the autopilot took the setpoints sent.
//! - [`status`]: the status line and drop counters.
//! - [`telemetry`]: `--telemetry DIR` output.

pub mod clock;
pub mod navstate;
pub mod params_proto;
pub mod radio;
pub mod status;
pub mod takeoff;
pub mod target_check;
pub mod telemetry;
pub mod timebase;
pub mod vehicle;

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavResult, MavSeverity, MavState,
    MavType, STATUSTEXT_DATA,
};
use nalgebra::Vector3;
use rf_model::frontend::{ArrayFrame, BeaconSettings, LinkCounts};
use rf_model::geo::GeoPoint;
use rf_model::{ArrayGeometry, Direction, IfcId};
use tracing::{debug, error, info, warn};

use crate::atcc::{Atcc, AtccFlags, LeaderRelative};
use crate::config::{COMPANION_COMPID, Config, ConfigError};
use crate::df::{Criterion, DfConfig, DfPipeline, FrameResult, MusicConfig, SourceCount};
use crate::guidance::frames::{quaternion_of_euler, rotate_body_to_ned};
use crate::guidance::{
    AccelEstimator, DoaFix, FollowState, FsAction, Guidance, GuidanceConfig, GuidanceMode,
    GuidanceOutput, OwnState, SetpointFrame, setpoint_message, setpoint_message_local_ned,
};
use crate::link::{
    Inbound, LinkConfig, LinkEvent, MavLink, RfEvent, RfLink, SignatureCheck, Signer,
    SigningConfig, StreamStore, encode_v2,
};
use crate::params::Params;
use crate::roles::{beacon_wanted, leader_of};
use clock::{Every, MissionClock};
use navstate::NavState;
use params_proto::{ParamServer, Via};
use radio::{RefusalLog, SigningPolicy};
use status::{Drops, StatusInputs};
use takeoff::{Flight, Takeoff};
use target_check::TargetCheck;
use telemetry::{FrameRecord, LeaderRecord, SourceRecord, Telemetry};
use timebase::TimeBase;
use vehicle::{COPTER_LAND, COPTER_RTL, CommandOutcome, Commands, VehicleState};

/// Rate of the autopilot streams the companion asks for, Hz (the SITL frame rate).
pub const STREAM_RATE_HZ: f64 = 50.0;
/// Lockstep: longest wait for the MAVLink frames an array frame announces, wall.
pub const SYNC_TIMEOUT: Duration = Duration::from_secs(1);
/// A follower counts for BCN_ENABLE auto while its ATCC was heard this recently, s.
pub const FOLLOWER_WINDOW_S: f64 = 3.0;
/// How long a code's sender counts as its owner after its last ATCC, s.
const CODE_OWNER_WINDOW_S: f64 = 3.0;
/// The leader counts as seen on the array while a fix is this recent, s.
pub const SEEN_WINDOW_S: f64 = 1.0;
/// Autopilot replies (COMMAND_ACK, PARAM_VALUE, …) go back to the radio for this long
/// after a radio frame was routed to the autopilot, s.
pub const RADIO_GCS_WINDOW_S: f64 = 5.0;
/// "waiting for autopilot heartbeat" is logged this often, s.
pub const WAITING_LOG_INTERVAL_S: f64 = 5.0;
/// Link id of the radio's own signed frames; forwarded autopilot frames use the next.
const RADIO_LINK_ID: u8 = 0;
/// A link not connected this long after the start is reported (then every
/// [`WARN_REPEAT_S`]), s (mission clock).
pub const LINK_GRACE_S: f64 = 5.0;
/// A warning of the same kind is repeated at most this often, s.
pub const WARN_REPEAT_S: f64 = 10.0;

/// Why the companion could not start.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("parameters: {0}")]
    Params(String),
    #[error("direction finding: {0}")]
    Df(#[from] crate::df::DfError),
    #[error(transparent)]
    Telemetry(#[from] telemetry::TelemetryError),
    #[error("signing: {0}")]
    Signing(String),
}

/// The file beside the parameter file where the radio's incoming signing streams'
/// last timestamps are kept: `<params file>.signing`.
pub fn signing_streams_path(params_file: &std::path::Path) -> std::path::PathBuf {
    let mut p = params_file.as_os_str().to_owned();
    p.push(".signing");
    p.into()
}

/// Which MAVLink link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    Autopilot,
    Radio,
}

/// Role state derived from IFC_TG and FOLL_TG.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Role {
    pub own: IfcId,
    pub follow_override: Option<IfcId>,
    pub leader: Option<IfcId>,
}

/// The running companion.
pub struct App {
    cfg: Config,
    sysid: u8,
    started: Instant,
    ap: MavLink,
    radio: Option<MavLink>,
    rf: Option<RfLink>,
    params: Params,
    server: ParamServer,
    role: Role,
    guidance_base: GuidanceConfig,
    guidance: Guidance,
    vehicle: VehicleState,
    /// The own acceleration for the ATCC, from the autopilot's attitude and velocity.
    own_accel: AccelEstimator,
    commands: Commands,
    clock: MissionClock,
    geometry: ArrayGeometry,
    df: Option<DfPipeline>,
    df_key: Option<(Option<IfcId>, u64, u64)>,
    telemetry: Option<Telemetry>,
    pending: Option<(ArrayFrame, Instant, Instant)>,
    /// MAVLink frames received while the clock follows the array frames
    /// (lockstep, or before the first frame): handled at the next frame,
    /// autopilot link first, each link in its order, so what they cause does
    /// not depend on which link's bytes the select loop saw first.
    deferred: VecDeque<(LinkKind, Inbound)>,
    heartbeat_every: Every,
    atcc_every: Every,
    gpi_forward_every: Every,
    setpoint_every: Every,
    status_every: Every,
    drops_every: Every,
    last_output: Option<GuidanceOutput>,
    last_fix: Option<DoaFix>,
    leader_heard_s: Option<f64>,
    followers: HashMap<u8, f64>,
    /// Who radioed each code lately (system id → our clock), to tell whom a
    /// neighbour follows: its ATCC names a code, the formation tree needs a
    /// system id.
    code_owners: BTreeMap<IfcId, BTreeMap<u8, f64>>,
    beacon: Option<BeaconSettings>,
    setpoint_times: VecDeque<f64>,
    drops: Drops,
    refusals: RefusalLog,
    policy: SigningPolicy,
    forward_signer: Option<Signer>,
    radio_heard: HashMap<u8, f64>,
    radio_gcs_until_s: f64,
    waiting_logged_s: Option<f64>,
    /// Wall instant of the last "waiting" line during the start hold (mission
    /// time stands at 0 then).
    hold_logged: Option<Instant>,
    intervals_requested: bool,
    wrong_freq_warned: bool,
    frames_processed: u64,
    /// Position validity and the EKF origin.
    nav: NavState,
    /// UNIX time and the other senders' clock offsets.
    timebase: TimeBase,
    /// The takeoff rule and the own takeoff.
    takeoff: Takeoff,
    /// Whether the autopilot took the setpoints sent.
    target_check: TargetCheck,
    /// The leader's last ATCC said airborne.
    leader_airborne: bool,
    /// Last warnings, mission time: setpoint not taken, system id clash, links.
    target_warned_s: Option<f64>,
    clash_warned_s: Option<f64>,
    links_warned_s: Option<f64>,
    /// Wall instant of the last "frame time refused" warning.
    time_refused_warned: Option<Instant>,
    /// The leader's code bound to its system id.
    leader_binding: radio::LeaderBinding,
    spoof_warned_s: Option<f64>,
    /// Per-kind limits of warnings about per-frame input.
    warn_limit: crate::warn_limit::WarnLimiter,
}

/// What the select loop woke up for.
enum Wake {
    Autopilot(Option<LinkEvent>),
    Radio(Option<LinkEvent>),
    Rf(Option<RfEvent>),
    Tick,
    Stop(&'static str),
}

async fn recv_link(link: &mut Option<MavLink>) -> Option<LinkEvent> {
    match link {
        Some(l) => l.recv().await,
        None => std::future::pending().await,
    }
}

async fn recv_rf(link: &mut Option<RfLink>) -> Option<RfEvent> {
    match link {
        Some(l) => l.recv().await,
        None => std::future::pending().await,
    }
}

/// The next delivery of a signal stream; never, when it could not be made.
#[cfg(unix)]
async fn recv_signal(s: &mut Option<tokio::signal::unix::Signal>) -> Option<()> {
    match s {
        Some(s) => s.recv().await,
        None => std::future::pending().await,
    }
}

/// Runs the companion until Ctrl-C or SIGTERM.
pub async fn run(cfg: Config) -> Result<(), AppError> {
    let mut app = App::start(cfg)?;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // The signal streams are made once: a `ctrl_c()` future made on every wake
    // registers a new listener each time, and a follower wakes thousands of times a
    // second on a big swarm's radio traffic.
    #[cfg(unix)]
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    #[cfg(unix)]
    let mut interrupt =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt()).ok();
    loop {
        #[cfg(unix)]
        let terminated = async {
            tokio::select! {
                Some(()) = recv_signal(&mut term) => "terminated",
                Some(()) = recv_signal(&mut interrupt) => "interrupted",
                else => std::future::pending::<&str>().await,
            }
        };
        #[cfg(not(unix))]
        let terminated = async {
            let _ = tokio::signal::ctrl_c().await;
            "interrupted"
        };
        let wake = tokio::select! {
            ev = app.ap.recv() => Wake::Autopilot(ev),
            ev = recv_link(&mut app.radio) => Wake::Radio(ev),
            ev = recv_rf(&mut app.rf) => Wake::Rf(ev),
            _ = tick.tick() => Wake::Tick,
            why = terminated => Wake::Stop(why),
        };
        match wake {
            Wake::Autopilot(Some(ev)) => app.on_link_event(LinkKind::Autopilot, ev),
            Wake::Radio(Some(ev)) => app.on_link_event(LinkKind::Radio, ev),
            Wake::Rf(Some(ev)) => app.on_rf_event(ev),
            // A link's task ended (it never should): stop listening to it.
            Wake::Autopilot(None) => {
                error!("autopilot link task ended; stopping");
                break;
            }
            Wake::Radio(None) => {
                error!("radio link task ended; going on without the radio");
                app.radio = None;
            }
            Wake::Rf(None) => {
                error!("RF link task ended; going on without the array");
                app.rf = None;
            }
            Wake::Tick => app.on_tick(),
            Wake::Stop(why) => {
                info!("{why}: stopping");
                break;
            }
        }
        app.process_pending_if_ready(Instant::now());
    }
    app.shutdown();
    Ok(())
}

impl App {
    /// Load parameters, open telemetry and spawn the links.
    pub fn start(cfg: Config) -> Result<App, AppError> {
        let sysid = cfg.sysid;
        let mut params = load_params(&cfg)?;
        for (name, value) in &cfg.params.values {
            params
                .set(name, *value)
                .map_err(|e| AppError::Params(format!("{name} = {value}: {e}")))?;
        }
        if let Some(v) = params.get("FOLL_SYSID")
            && let Some(e) = params_proto::own_sysid_as_leader("FOLL_SYSID", v, sysid)
        {
            return Err(AppError::Params(format!(
                "{e} (this companion is --sysid {sysid}; the leader's vehicle is FOLL_SYSID, from {} or the command line)",
                cfg.params_file.display()
            )));
        }
        let geometry = cfg.array()?;
        let telemetry = match &cfg.telemetry_dir {
            Some(d) => Some(Telemetry::create(d, cfg.spectrum_at_s)?),
            None => None,
        };
        let guidance_base = GuidanceConfig {
            link_latency_s: cfg.link_latency_s,
            carrier_hz: geometry.freq_hz,
            ..GuidanceConfig::default()
        };
        let gcfg = params.guidance_config(&guidance_base);
        let role = role_of(&params);
        let streams = match &cfg.signing_key {
            Some(_) => Some(
                StreamStore::load(&signing_streams_path(&cfg.params_file))
                    .map_err(AppError::Signing)?,
            ),
            None => None,
        };
        let signing = cfg.signing_key.clone().map(|key| SigningConfig {
            key,
            link_id: RADIO_LINK_ID,
            sign_outgoing: true,
            accept_unsigned: cfg.accept_unsigned_telemetry,
            streams,
        });
        let policy = SigningPolicy {
            keyed: signing.is_some(),
            accept_unsigned_telemetry: cfg.accept_unsigned_telemetry,
        };
        let forward_signer = signing
            .as_ref()
            .map(|s| Signer::new(s.key.clone(), RADIO_LINK_ID + 1));
        let ap = MavLink::spawn(LinkConfig {
            name: "autopilot",
            address: cfg.autopilot.clone(),
            sysid,
            compid: COMPANION_COMPID,
            signing: None,
        });
        let radio = cfg.radio.clone().map(|address| {
            MavLink::spawn(LinkConfig {
                name: "radio",
                address,
                sysid,
                compid: COMPANION_COMPID,
                signing: signing.clone(),
            })
        });
        let rf_limits = rf_model::frontend::Limits {
            max_elements: geometry.len(),
            max_snapshots: cfg.rf_max_snapshots,
        };
        let rf = cfg.rf.clone().map(|a| RfLink::spawn_with(a, rf_limits));
        info!(
            "companion {} (sysid {sysid}) follows {}; autopilot {}, radio {}, rf {}, guidance {}, parameters in {}",
            role.own,
            role.leader.map_or("nobody".to_string(), |l| l.to_string()),
            cfg.autopilot,
            cfg.radio
                .as_ref()
                .map_or("none".to_string(), |a| a.to_string()),
            cfg.rf
                .as_ref()
                .map_or("none".to_string(), |a| a.to_string()),
            mode_name(gcfg.mode),
            cfg.params_file.display()
        );
        let sp_rate = f64::from(params.setpoint_rate_hz());
        let atcc_rate = f64::from(params.atcc_rate_hz());
        let now = Instant::now();
        let mut app = App {
            sysid,
            started: now,
            ap,
            radio,
            rf,
            server: ParamServer::new(sysid, COMPANION_COMPID),
            params,
            role,
            guidance_base,
            guidance: Guidance::new(gcfg),
            vehicle: VehicleState::default(),
            own_accel: AccelEstimator::new(),
            commands: Commands::default(),
            // With an RF front-end the first frame may be a lockstep one: hold the
            // clock (and everything periodic) for it.
            clock: if cfg.rf.is_some() {
                MissionClock::awaiting_first_frame(now, cfg.rf_first_frame_wait)
            } else {
                MissionClock::new(now)
            },
            geometry,
            df: None,
            df_key: None,
            telemetry,
            pending: None,
            deferred: VecDeque::new(),
            heartbeat_every: Every::hz(1.0),
            atcc_every: Every::hz(atcc_rate),
            gpi_forward_every: Every::hz(cfg.radio_position_rate_hz),
            setpoint_every: Every::hz(sp_rate),
            status_every: Every::hz(1.0),
            drops_every: Every::new(10.0),
            last_output: None,
            last_fix: None,
            leader_heard_s: None,
            followers: HashMap::new(),
            code_owners: BTreeMap::new(),
            beacon: None,
            setpoint_times: VecDeque::new(),
            drops: Drops::default(),
            refusals: RefusalLog::default(),
            policy,
            forward_signer,
            radio_heard: HashMap::new(),
            radio_gcs_until_s: f64::NEG_INFINITY,
            waiting_logged_s: None,
            hold_logged: None,
            intervals_requested: false,
            wrong_freq_warned: false,
            frames_processed: 0,
            nav: NavState::default(),
            timebase: TimeBase::default(),
            takeoff: Takeoff::default(),
            target_check: TargetCheck::default(),
            leader_airborne: false,
            target_warned_s: None,
            clash_warned_s: None,
            links_warned_s: None,
            time_refused_warned: None,
            leader_binding: radio::LeaderBinding::default(),
            spoof_warned_s: None,
            warn_limit: crate::warn_limit::WarnLimiter::default(),
            cfg,
        };
        app.update_beacon(0.0);
        Ok(app)
    }

    /// The role in force.
    pub fn role(&self) -> Role {
        self.role
    }

    // ------------------------------------------------------------ link events

    fn on_link_event(&mut self, kind: LinkKind, ev: LinkEvent) {
        let wall = Instant::now();
        if let LinkEvent::Frame(inb) = ev {
            if self.clock.follows_frames(wall) {
                self.deferred.push_back((kind, inb));
            } else {
                let now = self.clock.now_s(wall);
                self.on_link_frame(kind, inb, now);
            }
            return;
        }
        // A connection change ends what was received before it.
        let now = self.clock.now_s(wall);
        self.handle_deferred(now);
        match ev {
            LinkEvent::Connected { epoch } => {
                info!("{} link connected (connection {epoch})", link_name(kind));
                match kind {
                    LinkKind::Autopilot => {
                        // A new connection may be a restarted autopilot: ask again.
                        self.vehicle.on_disconnect();
                        self.nav.on_disconnect();
                        self.timebase.on_disconnect();
                        self.commands.clear();
                        self.intervals_requested = false;
                    }
                    // Heartbeats keep their 1 Hz schedule across links and
                    // reconnects (a reset here would double them on the other link).
                    LinkKind::Radio => {}
                }
            }
            LinkEvent::Disconnected { epoch, reason } => {
                warn!(
                    "{} link lost (connection {epoch}): {reason}; reconnecting",
                    link_name(kind)
                );
                if kind == LinkKind::Autopilot {
                    self.vehicle.on_disconnect();
                    self.nav.on_disconnect();
                    self.timebase.on_disconnect();
                    self.commands.clear();
                    self.intervals_requested = false;
                }
            }
            LinkEvent::Frame(_) => {}
        }
    }

    fn on_link_frame(&mut self, kind: LinkKind, inb: Inbound, now: f64) {
        match kind {
            LinkKind::Autopilot => self.on_autopilot_frame(inb, now),
            LinkKind::Radio => self.on_radio_frame(inb, now),
        }
    }

    /// Handles the deferred frames at mission time `now`: the autopilot link's,
    /// then the radio's, each in the order received.
    fn handle_deferred(&mut self, now: f64) {
        if self.deferred.is_empty() {
            return;
        }
        let (ap, radio): (Vec<_>, Vec<_>) = self
            .deferred
            .drain(..)
            .partition(|(k, _)| *k == LinkKind::Autopilot);
        for (kind, inb) in ap.into_iter().chain(radio) {
            self.on_link_frame(kind, inb, now);
        }
    }

    fn on_autopilot_frame(&mut self, inb: Inbound, now: f64) {
        let h = inb.header;
        let from_own_system = h.system_id == u32::from(self.sysid);
        if from_own_system && h.component_id != COMPANION_COMPID {
            let first = self.vehicle.on_message(h.component_id, &inb.msg, now);
            if let Some(o) = self.nav.on_message(&inb.msg, now) {
                self.anchor(o);
            }
            match &inb.msg {
                MavMessage::SYSTEM_TIME(st) => self.timebase.on_system_time(st),
                MavMessage::GLOBAL_POSITION_INT(p) if self.nav.position_valid(p) => {
                    self.timebase.on_own_position(p.time_boot_ms, now);
                }
                MavMessage::POSITION_TARGET_LOCAL_NED(r) => {
                    let m = self.target_check.on_local(r, now);
                    self.on_target_mismatch(m, "POSITION_TARGET_LOCAL_NED", now);
                }
                MavMessage::POSITION_TARGET_GLOBAL_INT(r) => {
                    if let Some(o) = self.nav.origin() {
                        let home = self.home_amsl_m();
                        let frame = rf_model::geo::LocalFrame::new(o.pos);
                        let m = self.target_check.on_global(r, &frame, home, now);
                        self.on_target_mismatch(m, "POSITION_TARGET_GLOBAL_INT", now);
                    }
                }
                MavMessage::COMMAND_ACK(ack) => self.takeoff.on_ack(ack, now),
                _ => {}
            }
            if let (MavMessage::GLOBAL_POSITION_INT(p), Some((a, _))) =
                (&inb.msg, &self.vehicle.attitude)
                && self.nav.position_valid(p)
            {
                let vel_ned_mps = Vector3::new(f64::from(p.vx), f64::from(p.vy), f64::from(p.vz));
                self.own_accel.update(
                    f64::from(p.time_boot_ms) * 1e-3,
                    vel_ned_mps / 100.0,
                    f64::from(a.roll),
                    f64::from(a.pitch),
                    f64::from(a.yaw),
                );
            }
            if first {
                info!(
                    "autopilot heartbeat from {}.{} ({}, {})",
                    h.system_id,
                    h.component_id,
                    self.vehicle.mode_name(),
                    if self.vehicle.armed() {
                        "armed"
                    } else {
                        "disarmed"
                    }
                );
                self.request_streams();
            }
        } else if let MavMessage::HEARTBEAT(hb) = &inb.msg
            && vehicle::is_autopilot_heartbeat(hb)
            && self.vehicle.heartbeat.is_none()
            && h.component_id == 1
            && let Some(n) = self.warn_limit.due("foreign heartbeat", Instant::now())
        {
            warn!(
                "autopilot heartbeat from system {} but this companion is --sysid {}; ignored{}",
                h.system_id,
                self.sysid,
                crate::warn_limit::held_back(n)
            );
        }
        match &inb.msg {
            MavMessage::COMMAND_ACK(ack) if from_own_system => {
                if let Some(outcome) = self.commands.on_ack(ack) {
                    report_command(&outcome);
                }
            }
            MavMessage::GPS_RAW_INT(g) if from_own_system => {
                self.guidance.on_gps_fix(g.fix_type as u8);
            }
            _ => {}
        }
        // Parameter protocol for component 191 (GCS via the autopilot's routing).
        if radio::for_companion(&inb.msg, self.sysid, COMPANION_COMPID)
            && self.handle_for_companion(&inb, Via::Autopilot, now)
        {
            return;
        }
        // Autopilot → radio: the vehicle's heartbeat (1 Hz) and position (ATCC rate)
        // for every GCS on the radio; replies to systems heard on the radio.
        if self.radio.is_none() || h.component_id == COMPANION_COMPID {
            return;
        }
        let forward = if from_own_system {
            match &inb.msg {
                MavMessage::HEARTBEAT(_) => true,
                MavMessage::GLOBAL_POSITION_INT(_) => {
                    self.cfg.radio_position_rate_hz > 0.0 && self.gpi_forward_every.due(now)
                }
                msg => match mavlink::Message::target_system_id(msg) {
                    Some(t) if t != self.sysid && t != 0 => self.radio_heard.contains_key(&t),
                    // Untargeted replies (COMMAND_ACK, PARAM_VALUE, MISSION_*) go back
                    // while a GCS on the radio is talking to the autopilot.
                    _ => {
                        now < self.radio_gcs_until_s
                            && matches!(
                                msg,
                                MavMessage::COMMAND_ACK(_)
                                    | MavMessage::PARAM_VALUE(_)
                                    | MavMessage::STATUSTEXT(_)
                                    | MavMessage::MISSION_ACK(_)
                                    | MavMessage::MISSION_COUNT(_)
                                    | MavMessage::MISSION_ITEM_INT(_)
                                    | MavMessage::MISSION_REQUEST_INT(_)
                            )
                    }
                },
            }
        } else {
            false
        };
        if forward {
            self.forward_to_radio(&inb);
        }
    }

    /// Send an autopilot frame on the radio: unchanged, or re-signed with the radio
    /// key (keeping the autopilot's header) so that everything on a keyed radio is
    /// signed.
    fn forward_to_radio(&mut self, inb: &Inbound) {
        let Some(radio) = &self.radio else { return };
        match self.forward_signer.as_mut() {
            Some(signer) => {
                let bytes = encode_v2(inb.header, &inb.msg, Some(signer));
                radio.send_raw(Arc::from(bytes));
            }
            None => {
                radio.send_raw(inb.raw.clone());
            }
        }
    }

    fn on_radio_frame(&mut self, inb: Inbound, now: f64) {
        let sender = (inb.header.system_id as u8, inb.header.component_id);
        if sender.0 == self.sysid && sender.1 == COMPANION_COMPID {
            // Our own frame echoed — unless it is another vehicle's ATCC under our
            // system id (every ArduCopter SITL defaults to SYSID_THISMAV 1).
            if let MavMessage::FOLLOW_TARGET(ft) = &inb.msg
                && let Ok(a) = Atcc::from_follow_target(sender.0, ft)
                && a.ifc != self.role.own
            {
                self.drops.sysid_clash += 1;
                if self.clash_warned_s.is_none_or(|t| now - t >= WARN_REPEAT_S) {
                    self.clash_warned_s = Some(now);
                    let text = format!(
                        "radio: an ATCC of IFC {} comes from system {} — this vehicle's own id: two vehicles share SYSID_THISMAV {}; give each autopilot its own (ArduCopter SITL defaults to 1) and --sysid to match; its ATCCs are ignored",
                        a.ifc, sender.0, sender.0
                    );
                    warn!("{text}");
                    self.statustext(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Follow: sysid {} used twice", sender.0),
                    );
                }
            }
            return;
        }
        if let Some(why) = self.policy.check(&inb.msg, inb.signature) {
            self.drops.radio_refused += 1;
            if self.refusals.record(sender, why, now) {
                warn!(
                    "radio: refused {} {} from {}.{} (signing is on; warned once per sender per 10 s)",
                    why.describe(),
                    mavlink::Message::message_name(&inb.msg),
                    sender.0,
                    sender.1
                );
            }
            return;
        }
        if sender.0 != self.sysid {
            self.radio_heard.insert(sender.0, now);
        }
        if let MavMessage::FOLLOW_TARGET(ft) = &inb.msg {
            self.on_atcc(sender.0, ft, now);
            return;
        }
        if let MavMessage::LOCAL_POSITION_NED_COV(m) = &inb.msg {
            if sender.0 != self.sysid {
                match LeaderRelative::from_local_position_ned_cov(sender.0, m) {
                    Ok(rel) => self.guidance.on_neighbour_relative(sender.0, rel, now),
                    Err(e) => {
                        self.drops.relative_bad += 1;
                        debug!("radio: {e}");
                    }
                }
            }
            return;
        }
        let mut handled = false;
        if radio::for_companion(&inb.msg, self.sysid, COMPANION_COMPID) {
            handled = self.handle_for_companion(&inb, Via::Radio, now);
        }
        // On a keyed radio only validly signed frames reach the autopilot.
        let may_forward = !self.policy.keyed || inb.signature == SignatureCheck::Valid;
        if may_forward && radio::radio_to_autopilot(&inb.msg, self.sysid, COMPANION_COMPID) {
            if let MavMessage::COMMAND_LONG(c) = &inb.msg {
                self.takeoff.on_command(c, now);
            }
            self.ap.send_raw(inb.raw.clone());
            self.radio_gcs_until_s = now + RADIO_GCS_WINDOW_S;
        } else if !handled {
            debug!(
                "radio: {} from {}.{} not for us",
                mavlink::Message::message_name(&inb.msg),
                sender.0,
                sender.1
            );
        }
    }

    /// A frame addressed to component 191; true when it was ours to handle.
    fn handle_for_companion(&mut self, inb: &Inbound, via: Via, now: f64) -> bool {
        let replies = self.server.handle(&inb.msg, &mut self.params, via);
        let Some(replies) = replies else {
            if let MavMessage::COMMAND_LONG(c) = &inb.msg
                && c.target_component == COMPANION_COMPID
            {
                // Nothing is commanded on the companion by COMMAND_LONG (yet): say so.
                let ack =
                    MavMessage::COMMAND_ACK(mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_UNSUPPORTED,
                    });
                self.send_on(via, &ack);
                return true;
            }
            return false;
        };
        for (dest, msg) in replies.messages {
            match dest {
                params_proto::Dest::Back => self.send_on(via, &msg),
                params_proto::Dest::All => {
                    self.ap.send(&msg);
                    if let Some(r) = &self.radio {
                        r.send(&msg);
                    }
                }
            }
        }
        if let Some(change) = replies.changed {
            info!(
                "parameter {} = {} (by {} via {})",
                change.0,
                change.1,
                inb.header.system_id,
                via.name()
            );
            self.apply_params(now);
            if let Err(e) = self.params.save(&self.cfg.params_file) {
                warn!(
                    "cannot persist parameters to {}: {e}",
                    self.cfg.params_file.display()
                );
            }
        }
        if let Some(why) = replies.refused
            && let Some(n) = self.warn_limit.due("parameter set refused", Instant::now())
        {
            warn!(
                "parameter set refused (from {} via {}): {why}{}",
                inb.header.system_id,
                via.name(),
                crate::warn_limit::held_back(n)
            );
        }
        true
    }

    fn send_on(&self, via: Via, msg: &MavMessage) {
        match via {
            Via::Autopilot => {
                self.ap.send(msg);
            }
            Via::Radio => {
                if let Some(r) = &self.radio {
                    r.send(msg);
                }
            }
        }
    }

    fn on_atcc(
        &mut self,
        sysid: u8,
        ft: &mavlink::dialects::ardupilotmega::FOLLOW_TARGET_DATA,
        now: f64,
    ) {
        let atcc = match Atcc::from_follow_target(sysid, ft) {
            Ok(a) => a,
            Err(e) => {
                self.drops.atcc_bad += 1;
                debug!("radio: ATCC from {sysid} refused: {e}");
                return;
            }
        };
        self.code_owners
            .entry(atcc.ifc)
            .or_default()
            .insert(sysid, now);
        // Whom it follows, as a system id (the formation tree's link).
        let follows_sysid = atcc.follow.and_then(|c| self.code_owner(c, now));
        let follows_us = atcc.follow == Some(self.role.own);
        if follows_us {
            self.followers.insert(sysid, now);
        }
        let (sender_s, _) =
            self.timebase
                .sender_time_s(sysid, atcc.time_ms, atcc.flags.unix_time, now);
        let is_leader = match self.leader_binding.check(
            atcc.ifc,
            sysid,
            self.role.leader,
            self.params.leader_sysid(),
        ) {
            Ok(l) => l,
            Err(owner) => {
                self.drops.leader_spoof = self.leader_binding.spoofs;
                if self.spoof_warned_s.is_none_or(|t| now - t >= WARN_REPEAT_S) {
                    self.spoof_warned_s = Some(now);
                    warn!(
                        "radio: refused an ATCC claiming the leader's code {} from system {sysid}: the leader is system {owner} (FOLL_SYSID, or the first heard); {} refused so far",
                        atcc.ifc, self.leader_binding.spoofs
                    );
                }
                return;
            }
        };
        if is_leader && sysid != self.sysid {
            let mut track = atcc.leader_track(now);
            track.sender_time_s = sender_s;
            self.guidance.on_atcc(&track, now);
            self.guidance.on_leader_ids(sysid, follows_sysid);
            self.leader_heard_s = Some(now);
            self.leader_airborne = atcc.flags.airborne;
        } else if follows_us {
            self.guidance
                .on_follower(sysid, atcc.pos, atcc.vel_ned_mps, now);
        } else if atcc.follow.is_some() && atcc.follow == self.role.leader {
            self.guidance
                .on_sibling(sysid, atcc.pos, atcc.vel_ned_mps, now);
        } else {
            self.guidance
                .on_neighbour(sysid, atcc.pos, atcc.vel_ned_mps, follows_sysid, now);
        }
    }

    /// The one system that radioed `code` within the last CODE_OWNER_WINDOW_S;
    /// none when nobody or several did (followers of one group share a code).
    fn code_owner(&mut self, code: IfcId, now: f64) -> Option<u8> {
        let owners = self.code_owners.get_mut(&code)?;
        owners.retain(|_, t| now - *t <= CODE_OWNER_WINDOW_S);
        let mut live = owners.keys();
        match (live.next(), live.next()) {
            (Some(&id), None) => Some(id),
            _ => None,
        }
    }

    // ------------------------------------------------------------ RF events

    fn on_rf_event(&mut self, ev: RfEvent) {
        match ev {
            RfEvent::Connected { epoch } => {
                info!("RF front-end connected (connection {epoch})");
            }
            RfEvent::Disconnected { epoch, reason } => {
                warn!("RF front-end lost (connection {epoch}): {reason}; reconnecting");
                self.pending = None;
                self.clock.on_frames_lost(Instant::now());
            }
            RfEvent::Refused(e) => {
                self.drops.rf_refused += 1;
                debug!("RF frame refused: {e}");
            }
            RfEvent::Frame(frame) => {
                let wall = Instant::now();
                if let Some((old, decoded, _)) = self.pending.take() {
                    if old.lockstep {
                        // Every lockstep frame is processed and acknowledged.
                        self.process_frame(old, decoded);
                    } else {
                        // A free-running frame superseded before it was processed:
                        // direction finding is behind the front-end.
                        self.skip_stale_frame(&old);
                    }
                }
                self.pending = Some((frame, wall, wall + SYNC_TIMEOUT));
            }
        }
    }

    /// Process the waiting frame once the MAVLink frames it announces have arrived
    /// (lockstep), or at once without lockstep, or after [`SYNC_TIMEOUT`].
    fn process_pending_if_ready(&mut self, wall: Instant) {
        let Some((frame, _, deadline)) = &self.pending else {
            return;
        };
        // Counts of frames handled (returned by recv), not merely read off the socket.
        let ap_read = self.ap.read_handled_this_epoch();
        let radio_read = self
            .radio
            .as_ref()
            .map_or(0, |r| r.read_handled_this_epoch());
        let ready = !frame.lockstep
            || (ap_read >= frame.sent.autopilot
                && (self.radio.is_none() || radio_read >= frame.sent.radio));
        if !ready && wall < *deadline {
            return;
        }
        // Free-running frames come at the front-end's pace whatever ours is: when
        // a newer one is already queued this one is stale, and processing every
        // frame of a backlog would fly on ever older directions (a companion
        // slower than the frame rate lagged its leader by seconds). The queued
        // event supersedes it (see on_rf_event).
        if !frame.lockstep && self.rf.as_ref().is_some_and(|r| r.has_queued()) {
            return;
        }
        if !ready {
            self.drops.sync_timeouts += 1;
            if let Some(n) = self.warn_limit.due("lockstep sync timeout", wall) {
                warn!(
                    "lockstep frame {}: {} of {} autopilot and {} of {} radio frames after 1 s; processing anyway{}",
                    frame.seq,
                    ap_read,
                    frame.sent.autopilot,
                    radio_read,
                    frame.sent.radio,
                    crate::warn_limit::held_back(n)
                );
            }
        }
        if let Some((frame, decoded, _)) = self.pending.take() {
            self.process_frame(frame, decoded);
        }
    }

    /// Counts a free-running frame dropped for a newer one (warned about at most
    /// once per warning interval, with the running count).
    fn skip_stale_frame(&mut self, frame: &ArrayFrame) {
        self.drops.rf_stale_skipped += 1;
        if let Some(n) = self.warn_limit.due("stale array frame", Instant::now()) {
            warn!(
                "array frame {} skipped: a newer one was waiting (direction finding is slower than the front-end's frame rate); {} skipped so far{}",
                frame.seq,
                self.drops.rf_stale_skipped,
                crate::warn_limit::held_back(n)
            );
        }
    }

    fn ensure_df(&mut self, frame: &ArrayFrame) -> Option<&mut DfPipeline> {
        let spc = frame.sample_rate_hz / self.cfg.chip_rate_hz;
        let key = (self.role.leader, spc.to_bits(), frame.freq_hz.to_bits());
        if self.df_key != Some(key) || self.df.is_none() {
            if (frame.freq_hz - self.geometry.freq_hz).abs() > 1.0 {
                if !self.wrong_freq_warned {
                    warn!(
                        "array frames at {:.6} GHz but the airframe's array is for {:.6} GHz; steering at the frames' frequency",
                        frame.freq_hz / 1e9,
                        self.geometry.freq_hz / 1e9
                    );
                    self.wrong_freq_warned = true;
                }
                self.geometry.freq_hz = frame.freq_hz;
            }
            let d = &self.cfg.df;
            let cfg = DfConfig {
                sources: d
                    .sources
                    .map_or(SourceCount::Auto(Criterion::Mdl), SourceCount::Fixed),
                music: MusicConfig {
                    el_min_deg: d.el_min_deg,
                    el_max_deg: d.el_max_deg,
                    ..MusicConfig::default()
                },
                loading_rel: d.loading_rel,
                forward_backward: d.forward_backward,
                expected_ifc: self.role.leader,
                samples_per_chip: spc.max(1.0),
                false_alarm_prob: d.false_alarm_prob,
                code_aided: d.code_aided,
                ..DfConfig::default()
            };
            match DfPipeline::new(&self.geometry, cfg) {
                Ok(p) => {
                    self.df = Some(p);
                    self.df_key = Some(key);
                }
                Err(e) => {
                    self.drops.df_refused += 1;
                    warn!("direction finding cannot start: {e}");
                    self.df = None;
                    return None;
                }
            }
        }
        self.df.as_mut()
    }

    fn process_frame(&mut self, frame: ArrayFrame, decoded: Instant) {
        let frame_s = frame.time_us as f64 / 1e6;
        if let Err(e) = self.clock.on_frame(frame_s, decoded, frame.lockstep) {
            self.refuse_frame_time(&frame, e);
            return;
        }
        let now = self.clock.now_s(decoded);
        // What arrived since the last frame, at this frame's time (and, in
        // lockstep, answered before this frame's acknowledgement).
        self.handle_deferred(now);
        let result: Option<FrameResult> = if frame.samples.nrows() != self.geometry.len() {
            self.drops.df_refused += 1;
            debug!(
                "array frame {} has {} channels, the array {}",
                frame.seq,
                frame.samples.nrows(),
                self.geometry.len()
            );
            None
        } else {
            match self.ensure_df(&frame) {
                Some(df) => match df.process(&frame.samples) {
                    Ok(r) => Some(r),
                    Err(e) => {
                        self.drops.df_refused += 1;
                        debug!("array frame {}: {e}", frame.seq);
                        None
                    }
                },
                None => None,
            }
        };
        let own = self.own_state(now);
        let fix = result.as_ref().and_then(|r| DoaFix::from_frame(r, now));
        if let Some(own) = &own {
            self.guidance.on_doa(fix, own, now);
        }
        if fix.is_some() {
            self.last_fix = fix;
        }
        let sent_setpoint = self.periodic(now);
        let latency_us = decoded.elapsed().as_micros() as u64;
        self.frames_processed += 1;
        if self.telemetry.is_some() {
            self.write_telemetry(
                &frame,
                result.as_ref(),
                own.as_ref(),
                now,
                latency_us,
                sent_setpoint,
            );
        }
        self.ack_lockstep(&frame);
    }

    /// Acknowledges a lockstep frame with the MAVLink frames written since the
    /// connection began, so the simulator can go on.
    fn ack_lockstep(&self, frame: &ArrayFrame) {
        if frame.lockstep
            && let Some(rf) = &self.rf
        {
            let sent = LinkCounts {
                autopilot: self.ap.stats().written_this_epoch,
                radio: self
                    .radio
                    .as_ref()
                    .map_or(0, |r| r.stats().written_this_epoch),
            };
            rf.send_ack(frame.seq, sent);
        }
    }

    /// An array frame whose time cannot be right: counted (drops line: "rf frame
    /// times refused"), warned about at most once per [`WARN_REPEAT_S`] of wall
    /// time, not processed, but acknowledged in lockstep so the simulator goes on.
    fn refuse_frame_time(&mut self, frame: &ArrayFrame, e: clock::FrameTimeRefused) {
        self.drops.rf_time_refused += 1;
        let wall = Instant::now();
        if self
            .time_refused_warned
            .is_none_or(|t| wall.saturating_duration_since(t).as_secs_f64() >= WARN_REPEAT_S)
        {
            self.time_refused_warned = Some(wall);
            warn!(
                "RF frame {}: {e} ({} refused so far)",
                frame.seq, self.drops.rf_time_refused
            );
        }
        self.ack_lockstep(frame);
    }

    fn write_telemetry(
        &mut self,
        frame: &ArrayFrame,
        result: Option<&FrameResult>,
        own: Option<&OwnState>,
        now: f64,
        latency_us: u64,
        setpoint: bool,
    ) {
        let sources: Vec<SourceRecord> = result.map_or_else(Vec::new, |r| {
            r.sources
                .iter()
                .map(|s| SourceRecord {
                    az_deg: s.dir.az_deg,
                    el_deg: s.dir.el_deg,
                    power_dbm: s.power_dbm,
                })
                .collect()
        });
        let leader = result.and_then(|r| r.leader.as_ref()).map(|l| {
            let ned = own.map(|o| {
                Direction::from_vector(&rotate_body_to_ned(
                    &l.dir.unit_vector(),
                    o.roll_rad,
                    o.pitch_rad,
                    o.yaw_rad,
                ))
            });
            LeaderRecord {
                az_deg: l.dir.az_deg,
                el_deg: l.dir.el_deg,
                az_ned_deg: ned.map(|d| d.az_deg),
                el_ned_deg: ned.map(|d| d.el_deg),
                ifc: l.ifc.to_string(),
                sinr_db: l.sinr_db,
                correlation: l.correlation,
                estimator: l.estimator,
                az_std_deg: l.az_std_deg,
                el_std_deg: l.el_std_deg,
                // Without an own state this frame's fix never reached the guidance.
                range_m: own.and(self.guidance.fix_range_m()),
            }
        });
        let rec = FrameRecord {
            t_s: frame.time_us as f64 / 1e6,
            seq: frame.seq,
            latency_us,
            num_sources: sources.len(),
            sources: sources.clone(),
            leader,
            expected_ifc: self.role.leader.map(|l| l.to_string()),
            state: self.last_output.map_or("idle", |o| o.state.name()),
            guidance: mode_name(self.params.guidance_mode()),
            fusion: self.last_output.map(|o| o.rel_source.name()),
            setpoint,
            separation: self.last_output.and_then(|o| o.separation),
            ifc: self.role.own.to_string(),
        };
        let spectrum = match (result, self.telemetry.as_ref()) {
            (Some(r), Some(t)) if t.wants_spectrum(rec.t_s) => r
                .leader
                .as_ref()
                .zip(r.leader_weights.as_ref())
                .zip(self.df.as_ref())
                .map(|((l, w), df)| {
                    telemetry::spectrum_record(
                        df.geometry(),
                        df.covariance(),
                        r.detected_sources,
                        rec.t_s,
                        sources,
                        l.source_index,
                        w,
                    )
                }),
            _ => None,
        };
        let _ = now;
        let Some(t) = self.telemetry.as_mut() else {
            return;
        };
        if let Err(e) = t.frame(&rec) {
            warn!("{e}; telemetry off");
            self.telemetry = None;
            return;
        }
        match spectrum {
            Some(Ok(s)) => {
                if let Err(e) = t.spectrum(&s) {
                    warn!("{e}");
                }
            }
            Some(Err(e)) => warn!("{e}"),
            None => {}
        }
    }

    // ------------------------------------------------------------ timers

    fn on_tick(&mut self) {
        let wall = Instant::now();
        if !self.clock.follows_frames(wall) && !self.deferred.is_empty() {
            // The start hold ran out, or the lockstep simulator left.
            let now = self.clock.now_s(wall);
            self.handle_deferred(now);
        }
        if self.clock.in_start_hold(wall)
            && self.vehicle.heartbeat.is_none()
            && self.hold_logged.is_none_or(|t| {
                wall.saturating_duration_since(t) >= Duration::from_secs_f64(WAITING_LOG_INTERVAL_S)
            })
        {
            // Only a log line: nothing is sent before the first frame.
            info!(
                "waiting for autopilot heartbeat on {} (periodic messages wait for the first array frame, {} s at most)",
                self.cfg.autopilot,
                self.cfg.rf_first_frame_wait.as_secs_f64()
            );
            self.hold_logged = Some(wall);
        }
        // While frames flow, periodic work is driven by frame time (lockstep).
        if !self.clock.frames_flowing(wall) {
            let now = self.clock.now_s(wall);
            let own = self.own_state(now);
            if let Some(own) = &own
                && self.params.guidance_mode() == GuidanceMode::Doa
                && self.rf.is_none()
            {
                // No array at all: tell guidance each tick so leader loss is timed.
                self.guidance.on_doa(None, own, now);
            }
            self.periodic(now);
        }
    }

    /// Everything periodic at mission time `now`; true when a setpoint was sent.
    fn periodic(&mut self, now: f64) -> bool {
        let (send, failed) = self.commands.poll(now);
        for m in send {
            self.ap.send(&m);
        }
        for f in failed {
            report_command(&f);
        }
        if self.heartbeat_every.due(now) {
            let hb = own_heartbeat();
            self.ap.send(&hb);
            if let Some(r) = &self.radio {
                r.send(&hb);
            }
            if self.vehicle.heartbeat.is_none()
                && self
                    .waiting_logged_s
                    .is_none_or(|t| now - t >= WAITING_LOG_INTERVAL_S)
            {
                info!("waiting for autopilot heartbeat on {}", self.cfg.autopilot);
                self.waiting_logged_s = Some(now);
            }
        }
        for (dest, msg) in self.server.poll_with(&self.params) {
            self.send_on(dest, &msg);
        }
        if let Some(o) = self.nav.poll(now) {
            warn!(
                "no GPS_GLOBAL_ORIGIN from the autopilot after {} s of valid positions; falling back",
                navstate::ORIGIN_WAIT_S
            );
            self.anchor(o);
        }
        self.auto_takeoff(now);
        if now >= LINK_GRACE_S
            && self
                .links_warned_s
                .is_none_or(|t| now - t >= 3.0 * WARN_REPEAT_S)
        {
            let missing = self.missing_links();
            if !missing.is_empty() {
                warn!("{}", missing.join("; "));
                self.links_warned_s = Some(now);
            }
        }
        self.followers.retain(|_, t| now - *t <= FOLLOWER_WINDOW_S);
        self.update_beacon(now);
        if self.atcc_every.due(now) {
            self.send_atcc(now);
        }
        let mut sent = false;
        if let Some(own) = self.own_state(now) {
            let out = self.guidance.update(&own, now);
            if let Some(action) = out.action {
                self.command_failsafe(action);
            }
            if self.last_output.is_none_or(|o| o.state != out.state) {
                info!("follow state: {}", out.state.name());
            }
            self.last_output = Some(out);
            if self.setpoint_every.due(now) {
                sent = self.send_setpoint(&out, now);
            }
        } else {
            // Nothing computed from an invalid or stale position is kept.
            self.last_output = None;
        }
        self.setpoint_times.retain(|t| now - t < 1.0);
        if self.status_every.due(now) {
            self.log_status(now);
            if let Some(t) = self.telemetry.as_mut() {
                t.flush();
            }
        }
        if self.drops_every.due(now) {
            self.collect_link_drops();
            if self.drops.any() {
                info!("{}", self.drops.line());
            }
        }
        sent
    }

    /// What keeps setpoints from going out at `now`, if anything.
    fn blocked_reason(&mut self, now: f64) -> Option<String> {
        if self.vehicle.heartbeat.is_none() {
            return Some("no autopilot heartbeat".into());
        }
        if self.role.leader.is_none() {
            return Some("no leader".into());
        }
        let last = self.vehicle.position.as_ref().map(|(p, _)| p);
        if let Some(w) = self.nav.waiting_for(last, now) {
            return Some(format!("waiting for {w}"));
        }
        let flight = self.flight();
        let safe = self.params.takeoff_alt_m();
        if let Err(h) = self.takeoff.gate(&flight, safe, now) {
            return Some(h.describe());
        }
        if !self.vehicle.guided() {
            return Some("not in GUIDED".into());
        }
        None
    }

    /// The vehicle for the takeoff rule.
    fn flight(&self) -> Flight {
        let height_m = self
            .vehicle
            .position
            .as_ref()
            .filter(|(p, _)| self.nav.position_valid(p))
            .map(|(p, _)| f64::from(p.relative_alt) / 1000.0);
        Flight {
            armed: self.vehicle.armed(),
            guided: self.vehicle.guided(),
            landed: self.vehicle.landed,
            height_m,
        }
    }

    /// Home's altitude AMSL from the last valid position (alt − relative_alt), m.
    fn home_amsl_m(&self) -> Option<f64> {
        self.vehicle
            .position
            .as_ref()
            .filter(|(p, _)| self.nav.position_valid(p))
            .map(|(p, _)| f64::from(p.alt - p.relative_alt) / 1000.0)
    }

    /// The local frame's origin was set or moved: guidance follows.
    fn anchor(&mut self, o: navstate::Origin) {
        info!(
            "local frame anchored at {:.7}, {:.7}, {:.2} m AMSL: {}; {} from there",
            o.pos.lat_deg,
            o.pos.lon_deg,
            o.pos.alt_m,
            o.source.describe(),
            self.params.setpoint_frame().name()
        );
        self.guidance.set_origin(o.pos);
    }

    /// A report that the autopilot did not take the setpoint: counted, logged and
    /// told on STATUSTEXT (at most every [`WARN_REPEAT_S`]).
    fn on_target_mismatch(&mut self, m: Option<target_check::Mismatch>, report: &str, now: f64) {
        let Some(m) = m else { return };
        self.drops.target_accel_dropped = self.target_check.accel_dropped;
        self.drops.target_position_off = self.target_check.position_off;
        if self
            .target_warned_s
            .is_some_and(|t| now - t < WARN_REPEAT_S)
        {
            return;
        }
        self.target_warned_s = Some(now);
        let frame = self.params.setpoint_frame();
        let hint = match (m, frame) {
            (target_check::Mismatch::AccelDropped { .. }, SetpointFrame::GlobalInt) => {
                " (ArduCopter flies SET_POSITION_TARGET_GLOBAL_INT without its acceleration; FOLL_SP_FRAME 0 sends LOCAL_NED)"
            }
            (target_check::Mismatch::PositionOff { .. }, SetpointFrame::LocalNed) => {
                " (is the local origin the autopilot's EKF origin?)"
            }
            _ => "",
        };
        warn!(
            "{}{hint}; {} of {} reports so far",
            m.describe(report),
            self.target_check.accel_dropped + self.target_check.position_off,
            self.target_check.reports
        );
        let short = match m {
            target_check::Mismatch::AccelDropped { .. } => "Follow: setpoint accel dropped",
            target_check::Mismatch::PositionOff { .. } => "Follow: setpoint pos not taken",
        };
        self.statustext(MavSeverity::MAV_SEVERITY_WARNING, short);
    }

    fn send_setpoint(&mut self, out: &GuidanceOutput, now: f64) -> bool {
        if self.blocked_reason(now).is_some() {
            return false;
        }
        let Some(mut sp) = out.setpoint else {
            return false;
        };
        let Some(origin) = self.guidance.origin() else {
            return false;
        };
        // Never below the safe height above home (a leader still low, or landing).
        let safe = self.params.takeoff_alt_m();
        if let Some(home) = self.home_amsl_m()
            && sp.pos.alt_m < home + safe
        {
            sp.pos.alt_m = home + safe;
            sp.vel_ned_mps.z = sp.vel_ned_mps.z.min(0.0);
            sp.accel_ned_mss.z = sp.accel_ned_mss.z.min(0.0);
            self.drops.setpoint_floored += 1;
        }
        let target_comp = self.vehicle.heartbeat.map_or(1, |h| h.compid);
        let time_boot_ms = (now * 1000.0) as u32;
        let frame = rf_model::geo::LocalFrame::new(origin);
        let msg = match self.params.setpoint_frame() {
            SetpointFrame::LocalNed => {
                setpoint_message_local_ned(&sp, &frame, self.sysid, target_comp, time_boot_ms)
                    .map(MavMessage::SET_POSITION_TARGET_LOCAL_NED)
            }
            SetpointFrame::GlobalInt => {
                setpoint_message(&sp, self.sysid, target_comp, time_boot_ms)
                    .map(MavMessage::SET_POSITION_TARGET_GLOBAL_INT)
            }
        };
        match msg {
            Some(m) => {
                self.ap.send(&m);
                self.setpoint_times.push_back(now);
                self.target_check.on_sent(target_check::Sent {
                    at_s: now,
                    pos_ned_m: frame.ned_of(&sp.pos),
                    accel_ned_mss: sp.accel_ned_mss,
                });
                true
            }
            None => {
                self.drops.setpoint_nonfinite += 1;
                false
            }
        }
    }

    /// FOLL_AUTO_TKOFF: the own takeoff once the leader is up.
    fn auto_takeoff(&mut self, now: f64) {
        let enabled = self.params.auto_takeoff();
        if !enabled || self.role.leader.is_none() {
            return;
        }
        let timeout = self.params.follow_timeout_s();
        let leader_up =
            self.leader_airborne && self.leader_heard_s.is_some_and(|t| now - t <= timeout);
        let offset_down = self.params.offset().z_m;
        let wanted = match (self.guidance.leader(), self.home_amsl_m()) {
            (Some(l), Some(home)) => Some(l.pos.alt_m - offset_down - home),
            _ => None,
        };
        let safe = self.params.takeoff_alt_m();
        let flight = self.flight();
        if let Some(alt) = self
            .takeoff
            .auto(enabled, &flight, leader_up, wanted, safe, now)
        {
            info!("leader airborne: taking off to {alt:.1} m (FOLL_AUTO_TKOFF)");
            let target = self.vehicle.heartbeat.map_or(1, |h| h.compid);
            self.commands.submit(
                "takeoff",
                vehicle::command_long(
                    self.sysid,
                    target,
                    mavlink::dialects::ardupilotmega::MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt as f32],
                ),
            );
            self.statustext(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Follow: takeoff to {alt:.1} m"),
            );
        }
    }

    /// Links that are not connected, each with its address (and a word on the
    /// SITL default when it was not given).
    fn missing_links(&self) -> Vec<String> {
        let mut out = Vec::new();
        let sitl = |given: bool| {
            if given {
                ""
            } else {
                " (sitl-bridge's default; give the address)"
            }
        };
        if !self.ap.stats().connected {
            out.push(format!(
                "autopilot {} not connected{}",
                self.cfg.autopilot,
                sitl(self.cfg.autopilot_given)
            ));
        }
        if let (Some(r), Some(a)) = (&self.radio, &self.cfg.radio)
            && !r.stats().connected
        {
            out.push(format!(
                "radio {a} not connected{}",
                sitl(self.cfg.radio_given)
            ));
        }
        if let (Some(r), Some(a)) = (&self.rf, &self.cfg.rf)
            && !r.link_stats().connected
        {
            out.push(format!(
                "RF front-end {a} not connected{}",
                sitl(self.cfg.rf_given)
            ));
        }
        out
    }

    fn command_failsafe(&mut self, action: FsAction) {
        let target = self.vehicle.heartbeat.map_or(1, |h| h.compid);
        let (mode, name) = match action {
            FsAction::Rtl => (COPTER_RTL, "RTL"),
            FsAction::Land => (COPTER_LAND, "LAND"),
            FsAction::Hold => return,
        };
        warn!("leader lost: failsafe {name}");
        self.commands.submit(
            format!("failsafe {name}"),
            vehicle::set_mode(self.sysid, target, mode),
        );
        self.statustext(
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Follow: leader lost, {name}"),
        );
    }

    fn statustext(&self, severity: MavSeverity, text: &str) {
        let msg = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: text.into(),
        });
        self.ap.send(&msg);
        if let Some(r) = &self.radio {
            r.send(&msg);
        }
    }

    fn request_streams(&mut self) {
        if self.intervals_requested {
            return;
        }
        self.intervals_requested = true;
        let target = self.vehicle.heartbeat.map_or(1, |h| h.compid);
        for (what, id, rate) in [
            ("GLOBAL_POSITION_INT interval", 33u32, STREAM_RATE_HZ),
            ("ATTITUDE interval", 30, STREAM_RATE_HZ),
            ("EXTENDED_SYS_STATE interval", 245, 5.0),
            ("HOME_POSITION interval", 242, 1.0),
            // The EKF origin: ArduPilot sends it only once it has one.
            ("GPS_GLOBAL_ORIGIN interval", 49, 1.0),
            ("GPS_RAW_INT interval", 24, 2.0),
            ("EKF_STATUS_REPORT interval", 193, 2.0),
            ("SYSTEM_TIME interval", 2, 1.0),
            // What the autopilot flies, to check it took the setpoints.
            ("POSITION_TARGET_LOCAL_NED interval", 85, 5.0),
            ("POSITION_TARGET_GLOBAL_INT interval", 87, 2.0),
        ] {
            self.commands.submit(
                what,
                vehicle::set_message_interval(self.sysid, target, id, rate),
            );
        }
        // And at once, where the autopilot has them.
        for (what, id) in [
            ("GPS_GLOBAL_ORIGIN request", 49u32),
            ("HOME_POSITION request", 242),
        ] {
            self.commands
                .submit(what, vehicle::request_message(self.sysid, target, id));
        }
    }

    /// The own state for guidance: only a valid position, and only once the local
    /// frame is anchored.
    fn own_state(&self, now: f64) -> Option<OwnState> {
        let (p, a) = self.vehicle.fresh(now)?;
        if !self.nav.position_valid(p) || self.guidance.origin().is_none() {
            return None;
        }
        Some(OwnState {
            pos: GeoPoint::new(
                f64::from(p.lat) / 1e7,
                f64::from(p.lon) / 1e7,
                f64::from(p.alt) / 1000.0,
            ),
            vel_ned_mps: Vector3::new(
                f64::from(p.vx) / 100.0,
                f64::from(p.vy) / 100.0,
                f64::from(p.vz) / 100.0,
            ),
            roll_rad: f64::from(a.roll),
            pitch_rad: f64::from(a.pitch),
            yaw_rad: f64::from(a.yaw),
            time_s: now,
        })
    }

    fn send_atcc(&mut self, now: f64) {
        let Some(radio) = &self.radio else { return };
        let Some((p, a)) = self.vehicle.fresh(now) else {
            return;
        };
        // Never a position the autopilot does not have (zeros before the EKF origin).
        if !self.nav.position_valid(p) {
            return;
        }
        let taken_s = self.vehicle.position.as_ref().map_or(now, |(_, t)| *t);
        let (time_ms, unix_time) = self.timebase.stamp_ms(p.time_boot_ms, taken_s);
        let out = self.last_output;
        let state = out.map(|o| o.state);
        let atcc = Atcc {
            sysid: self.sysid,
            ifc: self.role.own,
            follow: self.role.leader,
            flags: AtccFlags {
                beacon_on: self.beacon.is_some_and(|b| b.enabled),
                gps_only: self.params.guidance_mode() == GuidanceMode::GpsOnly,
                leader_seen: self
                    .last_fix
                    .is_some_and(|f| now - f.time_s <= SEEN_WINDOW_S),
                following: state == Some(FollowState::Follow),
                holding: state == Some(FollowState::Hold),
                failsafe: matches!(state, Some(FollowState::Failsafe(_))),
                unix_time,
                airborne: self.vehicle.armed() && self.vehicle.airborne(),
            },
            beacon_power_dbm: self.params.beacon_power_dbm().round() as i8,
            pos: GeoPoint::new(
                f64::from(p.lat) / 1e7,
                f64::from(p.lon) / 1e7,
                f64::from(p.alt) / 1000.0,
            ),
            vel_ned_mps: Vector3::new(
                f64::from(p.vx) / 100.0,
                f64::from(p.vy) / 100.0,
                f64::from(p.vz) / 100.0,
            ),
            accel_ned_mss: self.own_accel.accel_ned_mss(),
            attitude_q: quaternion_of_euler(
                f64::from(a.roll),
                f64::from(a.pitch),
                f64::from(a.yaw),
            ),
            rates: [a.rollspeed, a.pitchspeed, a.yawspeed],
            pos_var: [0.0; 3],
            time_ms,
        };
        radio.send(&MavMessage::FOLLOW_TARGET(atcc.to_follow_target()));
        // Our position from the leader as the array measures it, for our
        // siblings' and our leader's separation guards (atcc::LeaderRelative).
        if let Some(rel) = self.guidance.leader_relative(now) {
            let rel = LeaderRelative { time_ms, ..rel };
            radio.send(&MavMessage::LOCAL_POSITION_NED_COV(
                rel.to_local_position_ned_cov(),
            ));
        }
    }

    fn update_beacon(&mut self, _now: f64) {
        let mode = self.params.beacon_mode();
        let settings = BeaconSettings {
            ifc: self.role.own,
            enabled: beacon_wanted(mode, self.role.own, self.followers.len()),
            power_dbm: self.params.beacon_power_dbm(),
        };
        if self.beacon != Some(settings) {
            info!(
                "beacon {} {} at {} dBm",
                settings.ifc,
                if settings.enabled { "on" } else { "off" },
                settings.power_dbm
            );
            if let Some(rf) = &self.rf {
                rf.send_beacon(settings);
            }
            self.beacon = Some(settings);
        }
    }

    /// Parameters changed: role, guidance, rates and beacon follow at once.
    fn apply_params(&mut self, now: f64) {
        let role = role_of(&self.params);
        if role != self.role {
            info!(
                "role {} (was {}), following {}",
                role.own,
                self.role.own,
                role.leader.map_or("nobody".to_string(), |l| l.to_string())
            );
            if role.leader != self.role.leader {
                self.guidance.reset_leader();
                self.leader_heard_s = None;
                self.last_fix = None;
            }
            if role.own != self.role.own {
                self.followers.clear();
            }
            self.role = role;
        }
        self.guidance
            .set_config(self.params.guidance_config(&self.guidance_base));
        self.setpoint_every
            .set_hz(f64::from(self.params.setpoint_rate_hz()));
        let atcc = f64::from(self.params.atcc_rate_hz());
        self.atcc_every.set_hz(atcc);
        self.update_beacon(now);
    }

    fn collect_link_drops(&mut self) {
        self.drops.autopilot_bad = self.ap.stats().bad_frames;
        self.drops.radio_bad = self.radio.as_ref().map_or(0, |r| r.stats().bad_frames);
    }

    fn log_status(&mut self, now: f64) {
        let seen = self
            .last_fix
            .filter(|f| now - f.time_s <= SEEN_WINDOW_S)
            .map(|f| (f.dir.az_deg, f.dir.el_deg, f.sinr_db));
        let timeout = self.params.follow_timeout_s();
        let blocked = self.blocked_reason(now);
        let mut links = self.missing_links();
        if self.vehicle.heartbeat.is_none() && self.ap.stats().connected {
            links.insert(
                0,
                format!("waiting for autopilot heartbeat on {}", self.cfg.autopilot),
            );
        }
        let inputs = StatusInputs {
            leader: self.role.leader.map(|l| l.to_string()),
            seen,
            heard: self.leader_heard_s.is_some_and(|t| now - t <= timeout),
            // Only while following on a valid own position and the leader's.
            offset_err_m: self
                .last_output
                .filter(|o| o.state == FollowState::Follow)
                .map(|o| o.est_offset_error_m),
            setpoint_hz: self.setpoint_times.len() as f64,
            state: self.last_output.map_or("idle", |o| o.state.name()),
            blocked,
            autopilot: (!links.is_empty()).then(|| links.join(" | ")),
        };
        info!("{}", status::status_line(&inputs));
    }

    fn shutdown(&mut self) {
        if let Some(t) = self.telemetry.as_mut() {
            t.flush();
        }
        info!(
            "stopped after {:.1} s ({} array frames processed)",
            self.started.elapsed().as_secs_f64(),
            self.frames_processed
        );
    }
}

fn link_name(kind: LinkKind) -> &'static str {
    match kind {
        LinkKind::Autopilot => "autopilot",
        LinkKind::Radio => "radio",
    }
}

fn mode_name(m: GuidanceMode) -> &'static str {
    match m {
        GuidanceMode::Doa => "doa",
        GuidanceMode::GpsOnly => "gps-only",
    }
}

fn own_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn report_command(outcome: &CommandOutcome) {
    match outcome {
        CommandOutcome::Acked { what, result, .. } if *result == MavResult::MAV_RESULT_ACCEPTED => {
            debug!("{what}: accepted");
        }
        CommandOutcome::Acked { what, result, .. } => {
            warn!("{what}: refused by the autopilot ({result:?})")
        }
        CommandOutcome::TimedOut { what, .. } => warn!("{what}: no COMMAND_ACK after 3 retries"),
    }
}

fn role_of(params: &Params) -> Role {
    let own = params.own_ifc();
    let follow_override = params.follow_override();
    Role {
        own,
        follow_override,
        leader: leader_of(own, follow_override),
    }
}

fn load_params(cfg: &Config) -> Result<Params, AppError> {
    if cfg.params_file.exists() {
        let p = Params::load(&cfg.params_file).map_err(|e| AppError::Params(e.to_string()))?;
        info!("parameters loaded from {}", cfg.params_file.display());
        Ok(p)
    } else {
        Ok(Params::default())
    }
}
