//! The mission protocol (MISSION_INT based) and AUTO mode.
//!
//! - Upload: MISSION_COUNT → MISSION_REQUEST_INT n → MISSION_ITEM_INT … →
//!   MISSION_ACK. A missing item is requested again every second; after eight
//!   seconds without progress the upload is cancelled (MISSION_ACK
//!   OPERATION_CANCELLED and a STATUSTEXT). MISSION_ITEM (float) is accepted too.
//! - Download: MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT n →
//!   MISSION_ITEM_INT. Legacy MISSION_REQUEST is answered with MISSION_ITEM after
//!   ArduPilot's warning.
//! - Item 0 is home, as in ArduPilot: whatever a GCS uploads as item 0 is
//!   replaced by home on download.
//! - AUTO flies NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH and
//!   DO_CHANGE_SPEED, in frames GLOBAL(_INT) and GLOBAL_RELATIVE_ALT(_INT)
//!   (MISSION for DO commands).

use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_DATA,
    MISSION_REQUEST_INT_DATA, MISSION_SET_CURRENT_DATA, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavSeverity,
};
use nalgebra::Vector3;

use super::geo::{GeoPoint, deg_e7, ned_from_geo};
use super::modes::{FlightMode, NavCtx, Rtl};
use super::wpnav::{Lander, Takeoff, Track};
use super::{Autopilot, Chan, Dest, Outbox, Peer, WireExt, statustext};
use crate::control::{ControlTarget, YawTarget};

/// Most items a mission may hold (home included).
pub const MAX_ITEMS: u16 = 700;
/// A missing upload item is requested again after this long, s.
const UPLOAD_RETRY_S: f64 = 1.0;
/// An upload with no progress for this long is cancelled, s.
const UPLOAD_TIMEOUT_S: f64 = 8.0;

/// One stored mission item (MISSION_ITEM_INT's fields; x/y in degE7 for the
/// global frames).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionItem {
    pub command: MavCmd,
    pub frame: MavFrame,
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
    pub autocontinue: bool,
}

/// The commands AUTO can fly; others are refused at upload.
fn supported(cmd: MavCmd) -> bool {
    matches!(
        cmd,
        MavCmd::MAV_CMD_NAV_WAYPOINT
            | MavCmd::MAV_CMD_NAV_TAKEOFF
            | MavCmd::MAV_CMD_NAV_LAND
            | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MavCmd::MAV_CMD_DO_CHANGE_SPEED
    )
}

fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

fn is_relative(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Checks one uploaded item; Err is the MISSION_ACK result.
fn validate(item: &MissionItem) -> Result<(), MavMissionResult> {
    if !supported(item.command) {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED);
    }
    let is_do = item.command == MavCmd::MAV_CMD_DO_CHANGE_SPEED;
    if !(is_global(item.frame) || is_do && item.frame == MavFrame::MAV_FRAME_MISSION) {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
    }
    if item.x.unsigned_abs() > 900_000_000 {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
    }
    if item.y.unsigned_abs() > 1_800_000_000 {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
    }
    // A DO command has no position: ArduPilot ignores its z, and MAVSDK
    // sends NaN there (DO_CHANGE_SPEED for a mission item's speed).
    if !is_do && !item.z.is_finite() {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7);
    }
    Ok(())
}

#[derive(Debug, Clone)]
struct Upload {
    chan: Chan,
    /// The uploader: every request and the closing ACK go to it.
    peer: Peer,
    count: u16,
    next: u16,
    items: Vec<MissionItem>,
    last_progress_s: f64,
    last_request_s: f64,
}

/// A step of AUTO.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AutoStep {
    /// The current item has not been started yet.
    Start,
    Takeoff(Takeoff),
    Waypoint {
        track: Track,
        radius_m: f64,
        hold_s: f64,
        /// When the vehicle arrived (hold time runs from here), s since boot.
        arrived_s: Option<f64>,
    },
    Land {
        approach: Option<Track>,
        lander: Option<Lander>,
    },
    Rtl(Rtl),
    /// Mission finished: hold here.
    Done(Vector3<f64>),
    /// Mission finished on the ground after a landing: wait for the disarm.
    Landed,
}

/// The stored mission, the protocol state and AUTO's progress.
#[derive(Debug, Clone)]
pub struct MissionState {
    /// Items 1.. (item 0, home, is built on demand).
    items: Vec<MissionItem>,
    current: u16,
    upload: Option<Upload>,
    step: AutoStep,
    /// Where the last navigation target ended (start of the next track).
    last_dest_ned_m: Option<Vector3<f64>>,
    /// Channels already warned about legacy MISSION_REQUEST.
    warned_legacy: Vec<Chan>,
    /// Fence and rally messages refused (MAV_MISSION_UNSUPPORTED).
    refused_other_types: u64,
}

impl MissionState {
    pub(crate) fn new() -> Self {
        Self {
            items: Vec::new(),
            current: 0,
            upload: None,
            step: AutoStep::Start,
            last_dest_ned_m: None,
            warned_legacy: Vec::new(),
            refused_other_types: 0,
        }
    }

    /// Number of items including home (item 0).
    pub fn num_items(&self) -> u16 {
        self.items.len() as u16 + 1
    }

    /// Items 1.. (index i holds sequence number i + 1).
    pub fn items(&self) -> &[MissionItem] {
        &self.items
    }

    /// The current item's sequence number (0 when there is no mission).
    pub fn current(&self) -> u16 {
        self.current
    }

    fn item(&self, seq: u16) -> Option<&MissionItem> {
        seq.checked_sub(1)
            .and_then(|i| self.items.get(usize::from(i)))
    }

    pub(crate) fn current_is_takeoff(&self) -> bool {
        let seq = self.current.max(1);
        self.item(seq)
            .is_some_and(|i| i.command == MavCmd::MAV_CMD_NAV_TAKEOFF)
    }

    /// Geofence and rally messages refused as unsupported since boot.
    pub fn refused_other_types(&self) -> u64 {
        self.refused_other_types
    }

    pub fn upload_in_progress(&self) -> bool {
        self.upload.is_some()
    }
}

/// mission_type of the flight plan, the only store the bridge keeps.
const MISSION_TYPE_MISSION: u8 = 0;

fn ack(chan: Chan, peer: Peer, result: MavMissionResult, out: &mut Outbox) {
    ack_typed(chan, peer, MISSION_TYPE_MISSION, result, out);
}

/// MISSION_ACK for `mission_type` to `peer` (ArduPilot's
/// `send_mission_ack(msg, mission_type, result)`).
fn ack_typed(chan: Chan, peer: Peer, mission_type: u8, result: MavMissionResult, out: &mut Outbox) {
    let msg = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: peer.sysid,
        target_component: peer.compid,
        mavtype: result,
    });
    if mission_type == MISSION_TYPE_MISSION {
        out.push(Dest::Chan(chan), msg);
    } else {
        out.push_ext(Dest::Chan(chan), msg, WireExt::MissionType(mission_type));
    }
}

fn request(chan: Chan, peer: Peer, seq: u16, out: &mut Outbox) {
    out.push(
        Dest::Chan(chan),
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: peer.sysid,
            target_component: peer.compid,
        }),
    );
}

impl Autopilot {
    /// Item `seq` as stored, with item 0 generated from home.
    fn mission_item_or_home(&self, seq: u16) -> Option<MissionItem> {
        if seq == 0 {
            return Some(MissionItem {
                command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                frame: MavFrame::MAV_FRAME_GLOBAL_INT,
                params: [0.0; 4],
                x: deg_e7(self.home.lat_deg),
                y: deg_e7(self.home.lon_deg),
                z: self.home.alt_m as f32,
                autocontinue: true,
            });
        }
        self.mission.item(seq).copied()
    }

    /// The mission protocol's door. Geofence and rally points (mission_type 1
    /// and 2) are not kept: every message for them is refused with
    /// MAV_MISSION_UNSUPPORTED for that type, as ArduPilot answers a type it has
    /// no store for, and no other store is touched.
    pub(super) fn handle_mission_msg(
        &mut self,
        chan: Chan,
        peer: Peer,
        msg: &MavMessage,
        mission_type: u8,
        out: &mut Outbox,
    ) {
        if mission_type != MISSION_TYPE_MISSION {
            match msg {
                // A GCS's ACK for a type we never sent: nothing to end.
                MavMessage::MISSION_ACK(_) => {}
                _ => {
                    self.mission.refused_other_types += 1;
                    ack_typed(
                        chan,
                        peer,
                        mission_type,
                        MavMissionResult::MAV_MISSION_UNSUPPORTED,
                        out,
                    );
                }
            }
            return;
        }
        match msg {
            MavMessage::MISSION_COUNT(m) => self.handle_mission_count(chan, peer, m, out),
            MavMessage::MISSION_ITEM_INT(m) => self.handle_mission_item_int(chan, peer, m, out),
            MavMessage::MISSION_ITEM(m) => self.handle_mission_item(chan, peer, m, out),
            MavMessage::MISSION_REQUEST_LIST(_) => {
                self.handle_mission_request_list(chan, peer, out)
            }
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.handle_mission_request_int(chan, peer, m, out)
            }
            MavMessage::MISSION_REQUEST(m) => self.handle_mission_request(chan, peer, m, out),
            MavMessage::MISSION_ACK(m) => self.handle_mission_ack(chan, m),
            MavMessage::MISSION_CLEAR_ALL(_) => self.handle_mission_clear_all(chan, peer, out),
            _ => {}
        }
    }

    fn handle_mission_count(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &MISSION_COUNT_DATA,
        out: &mut Outbox,
    ) {
        if let Some(up) = &self.mission.upload
            && up.chan != chan
        {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission upload already in progress",
            );
            ack(chan, peer, MavMissionResult::MAV_MISSION_DENIED, out);
            return;
        }
        if m.count > MAX_ITEMS {
            ack(chan, peer, MavMissionResult::MAV_MISSION_NO_SPACE, out);
            return;
        }
        if self.armed && self.modes.mode == FlightMode::Auto && m.count <= 1 {
            ack(chan, peer, MavMissionResult::MAV_MISSION_DENIED, out);
            return;
        }
        if m.count == 0 {
            self.replace_mission(Vec::new());
            ack(chan, peer, MavMissionResult::MAV_MISSION_ACCEPTED, out);
            return;
        }
        self.mission.upload = Some(Upload {
            chan,
            peer,
            count: m.count,
            next: 0,
            items: Vec::with_capacity(usize::from(m.count)),
            last_progress_s: self.now_s,
            last_request_s: self.now_s,
        });
        request(chan, peer, 0, out);
    }

    fn handle_mission_item_int(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &MISSION_ITEM_INT_DATA,
        out: &mut Outbox,
    ) {
        let item = MissionItem {
            command: m.command,
            frame: m.frame,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: m.x,
            y: m.y,
            z: m.z,
            autocontinue: m.autocontinue != 0,
        };
        self.receive_item(chan, peer, m.seq, item, out);
    }

    fn handle_mission_item(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &MISSION_ITEM_DATA,
        out: &mut Outbox,
    ) {
        let global = is_global(m.frame);
        let int = |v: f32, scale: f64| {
            let v = f64::from(v) * scale;
            v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        };
        let scale = if global { 1e7 } else { 1.0 };
        let frame = match m.frame {
            MavFrame::MAV_FRAME_GLOBAL => MavFrame::MAV_FRAME_GLOBAL_INT,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            f => f,
        };
        let item = MissionItem {
            command: m.command,
            frame,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: int(m.x, scale),
            y: int(m.y, scale),
            z: m.z,
            autocontinue: m.autocontinue != 0,
        };
        self.receive_item(chan, peer, m.seq, item, out);
    }

    fn receive_item(
        &mut self,
        chan: Chan,
        peer: Peer,
        seq: u16,
        item: MissionItem,
        out: &mut Outbox,
    ) {
        let now = self.now_s;
        let Some(up) = self.mission.upload.as_mut() else {
            // Not uploading: ArduPilot ignores stray items.
            self.ignored_msgs += 1;
            return;
        };
        if up.chan != chan || up.peer != peer {
            return;
        }
        if seq != up.next {
            // Out of order: ask again for the one we need.
            request(chan, peer, up.next, out);
            up.last_request_s = now;
            return;
        }
        if seq != 0
            && let Err(result) = validate(&item)
        {
            self.mission.upload = None;
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mission item {seq} refused: {result:?}"),
            );
            ack(chan, peer, result, out);
            return;
        }
        up.items.push(item);
        up.next += 1;
        up.last_progress_s = now;
        if up.next < up.count {
            let next = up.next;
            up.last_request_s = now;
            request(chan, peer, next, out);
            return;
        }
        let Some(up) = self.mission.upload.take() else {
            return;
        };
        // Item 0 is home; the uploaded one is dropped.
        self.replace_mission(up.items.into_iter().skip(1).collect());
        ack(chan, peer, MavMissionResult::MAV_MISSION_ACCEPTED, out);
        statustext(
            out,
            MavSeverity::MAV_SEVERITY_INFO,
            &format!("Flight plan received ({} items)", up.count),
        );
    }

    fn replace_mission(&mut self, items: Vec<MissionItem>) {
        let ms = &mut self.mission;
        ms.items = items;
        ms.current = if ms.items.is_empty() { 0 } else { 1 };
        ms.step = AutoStep::Start;
        ms.last_dest_ned_m = None;
    }

    /// Upload retries and timeout.
    pub(super) fn update_mission_protocol(&mut self, out: &mut Outbox) {
        let now = self.now_s;
        let Some(up) = self.mission.upload.as_mut() else {
            return;
        };
        if now - up.last_progress_s > UPLOAD_TIMEOUT_S {
            let (chan, peer) = (up.chan, up.peer);
            self.mission.upload = None;
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission upload timeout",
            );
            ack(
                chan,
                peer,
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                out,
            );
            return;
        }
        if now - up.last_request_s > UPLOAD_RETRY_S {
            up.last_request_s = now;
            request(up.chan, up.peer, up.next, out);
        }
    }

    fn handle_mission_request_list(&mut self, chan: Chan, peer: Peer, out: &mut Outbox) {
        out.push(
            Dest::Chan(chan),
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: self.mission.num_items(),
                target_system: peer.sysid,
                target_component: peer.compid,
            }),
        );
    }

    fn handle_mission_request_int(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &MISSION_REQUEST_INT_DATA,
        out: &mut Outbox,
    ) {
        let Some(it) = self.mission_item_or_home(m.seq) else {
            ack(
                chan,
                peer,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                out,
            );
            return;
        };
        out.push(
            Dest::Chan(chan),
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                param1: it.params[0],
                param2: it.params[1],
                param3: it.params[2],
                param4: it.params[3],
                x: it.x,
                y: it.y,
                z: it.z,
                seq: m.seq,
                command: it.command,
                target_system: peer.sysid,
                target_component: peer.compid,
                frame: it.frame,
                current: u8::from(m.seq == self.mission.current),
                autocontinue: u8::from(it.autocontinue),
            }),
        );
    }

    fn handle_mission_request(
        &mut self,
        chan: Chan,
        peer: Peer,
        m: &MISSION_REQUEST_DATA,
        out: &mut Outbox,
    ) {
        if !self.mission.warned_legacy.contains(&chan) {
            self.mission.warned_legacy.push(chan);
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "got MISSION_REQUEST; use MISSION_REQUEST_INT!",
            );
        }
        let Some(it) = self.mission_item_or_home(m.seq) else {
            ack(
                chan,
                peer,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                out,
            );
            return;
        };
        let global = is_global(it.frame);
        let deg = |v: i32| {
            if global {
                (f64::from(v) * 1e-7) as f32
            } else {
                v as f32
            }
        };
        let frame = match it.frame {
            MavFrame::MAV_FRAME_GLOBAL_INT => MavFrame::MAV_FRAME_GLOBAL,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            f => f,
        };
        out.push(
            Dest::Chan(chan),
            MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
                param1: it.params[0],
                param2: it.params[1],
                param3: it.params[2],
                param4: it.params[3],
                x: deg(it.x),
                y: deg(it.y),
                z: it.z,
                seq: m.seq,
                command: it.command,
                target_system: peer.sysid,
                target_component: peer.compid,
                frame,
                current: u8::from(m.seq == self.mission.current),
                autocontinue: u8::from(it.autocontinue),
            }),
        );
    }

    fn handle_mission_ack(&mut self, chan: Chan, _m: &MISSION_ACK_DATA) {
        // A GCS's ACK ends its download; an ACK during our upload from the same
        // channel cancels it.
        if self.mission.upload.as_ref().is_some_and(|u| u.chan == chan) {
            self.mission.upload = None;
        }
    }

    fn handle_mission_clear_all(&mut self, chan: Chan, peer: Peer, out: &mut Outbox) {
        if self.armed && self.modes.mode == FlightMode::Auto {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission clear refused in AUTO",
            );
            ack(chan, peer, MavMissionResult::MAV_MISSION_DENIED, out);
            return;
        }
        self.mission.upload = None;
        self.replace_mission(Vec::new());
        ack(chan, peer, MavMissionResult::MAV_MISSION_ACCEPTED, out);
    }

    pub(super) fn handle_mission_set_current(
        &mut self,
        m: &MISSION_SET_CURRENT_DATA,
        out: &mut Outbox,
    ) {
        self.mission_set_current(m.seq, out);
    }

    /// Makes `seq` the current item (restarting it if AUTO is flying); false if
    /// there is no such item.
    pub(crate) fn mission_set_current(&mut self, seq: u16, out: &mut Outbox) -> bool {
        if seq == 0 || self.mission.item(seq).is_none() {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mission item {seq} does not exist"),
            );
            return false;
        }
        self.mission.current = seq;
        self.mission.step = AutoStep::Start;
        out.push(Dest::AllChans, self.mission_current_msg());
        true
    }

    pub(crate) fn mission_current_msg(&self) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.mission.current,
        })
    }

    pub(crate) fn auto_enter(&mut self) {
        let ms = &mut self.mission;
        if ms.current == 0 && !ms.items.is_empty() {
            ms.current = 1;
        }
        ms.step = AutoStep::Start;
        ms.last_dest_ned_m = None;
    }

    pub(crate) fn auto_is_landing(&self) -> bool {
        match &self.mission.step {
            AutoStep::Land { lander, .. } => lander.is_some(),
            AutoStep::Rtl(r) => r.is_landing(),
            AutoStep::Landed => true,
            _ => false,
        }
    }

    /// AUTO's waypoint destination (ArduCopter's `ModeAuto::get_wp`: waypoint
    /// legs and a mission RTL).
    pub(crate) fn auto_wp_destination(&self) -> Option<Vector3<f64>> {
        match &self.mission.step {
            AutoStep::Waypoint { track, .. } => Some(track.dest()),
            AutoStep::Rtl(r) => r.wp_destination(),
            _ => None,
        }
    }

    pub(crate) fn auto_is_taking_off(&self) -> bool {
        matches!(self.mission.step, AutoStep::Takeoff(_))
    }

    /// The item's position in local NED; lat = lon = 0 means "here" and an
    /// altitude of 0 in a relative frame keeps the current altitude, as
    /// ArduPilot reads them.
    fn item_ned(&self, it: &MissionItem, ctx: &NavCtx) -> Vector3<f64> {
        let here = ctx.pos_ned_m;
        let mut p = if it.x == 0 && it.y == 0 {
            here
        } else {
            let g = GeoPoint {
                lat_deg: f64::from(it.x) * 1e-7,
                lon_deg: f64::from(it.y) * 1e-7,
                alt_m: self.origin.alt_m,
            };
            ned_from_geo(&self.origin, &g)
        };
        let z = f64::from(it.z);
        p.z = if is_relative(it.frame) {
            if z == 0.0 {
                here.z
            } else {
                -(self.home.alt_m - self.origin.alt_m) - z
            }
        } else {
            self.origin.alt_m - z
        };
        p
    }

    fn item_done(&mut self, seq: u16, out: &mut Outbox) {
        out.push(
            Dest::AllChans,
            MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
        );
        statustext(
            out,
            MavSeverity::MAV_SEVERITY_INFO,
            &format!("Reached command #{seq}"),
        );
        self.advance(out);
    }

    /// A landing item finished on the ground: if it ended the mission, stay
    /// in the landing state so the vehicle disarms at once, as ArduCopter does.
    fn landing_item_done(&mut self, seq: u16, out: &mut Outbox) {
        self.item_done(seq, out);
        if matches!(self.mission.step, AutoStep::Done(_)) {
            self.mission.step = AutoStep::Landed;
        }
    }

    fn advance(&mut self, out: &mut Outbox) {
        let ms = &mut self.mission;
        ms.step = AutoStep::Start;
        if ms.current < ms.num_items() - 1 {
            ms.current += 1;
            out.push(Dest::AllChans, self.mission_current_msg());
        } else {
            ms.step = AutoStep::Done(ms.last_dest_ned_m.unwrap_or(self.sensed.nav.pos_ned_m));
            statustext(out, MavSeverity::MAV_SEVERITY_INFO, "Mission complete");
        }
    }

    pub(super) fn run_auto(&mut self, ctx: &NavCtx, out: &mut Outbox) -> ControlTarget {
        let yaw = YawTarget::Hold;
        // DO commands complete at once; bound the loop by the mission length.
        for _ in 0..=self.mission.num_items() {
            let seq = self.mission.current;
            let from = self.mission.last_dest_ned_m.unwrap_or(ctx.pos_ned_m);
            match self.mission.step {
                AutoStep::Start => {
                    let Some(it) = self.mission.item(seq).copied() else {
                        self.mission.step = AutoStep::Done(ctx.stopping_point());
                        continue;
                    };
                    if ctx.landed && it.command != MavCmd::MAV_CMD_NAV_TAKEOFF {
                        return ControlTarget::Idle { armed: true };
                    }
                    self.mission.step = match it.command {
                        MavCmd::MAV_CMD_NAV_TAKEOFF => {
                            let alt_m =
                                f64::from(it.z).max(1.0) + (self.home.alt_m - self.origin.alt_m);
                            if -ctx.pos_ned_m.z >= alt_m && !ctx.landed {
                                // Already above: nothing to climb.
                                self.mission.last_dest_ned_m = Some(ctx.pos_ned_m);
                                self.item_done(seq, out);
                                continue;
                            }
                            AutoStep::Takeoff(Takeoff::new(&ctx.pos_ned_m, alt_m))
                        }
                        MavCmd::MAV_CMD_NAV_WAYPOINT => {
                            let dest = self.item_ned(&it, ctx);
                            let radius = if it.params[1] > 0.0 {
                                f64::from(it.params[1])
                            } else {
                                ctx.wp_radius_m
                            };
                            AutoStep::Waypoint {
                                track: Track::new(from, dest, ctx.vel_ned_mps),
                                radius_m: radius,
                                hold_s: f64::from(it.params[0]).max(0.0),
                                arrived_s: None,
                            }
                        }
                        MavCmd::MAV_CMD_NAV_LAND => {
                            let approach = (it.x != 0 || it.y != 0).then(|| {
                                let mut d = self.item_ned(&it, ctx);
                                d.z = ctx.pos_ned_m.z;
                                Track::new(from, d, ctx.vel_ned_mps)
                            });
                            AutoStep::Land {
                                approach,
                                lander: None,
                            }
                        }
                        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => AutoStep::Rtl(Rtl::start(ctx)),
                        MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                            let speed = f64::from(it.params[1]);
                            if speed > 0.0 {
                                match it.params[0] as i32 {
                                    2 => self.modes.speed_up_override_mps = Some(speed),
                                    3 => self.modes.speed_dn_override_mps = Some(speed),
                                    _ => self.modes.speed_xy_override_mps = Some(speed),
                                }
                            }
                            self.advance(out);
                            continue;
                        }
                        other => {
                            statustext(
                                out,
                                MavSeverity::MAV_SEVERITY_WARNING,
                                &format!("Skipping unsupported command {other:?}"),
                            );
                            self.advance(out);
                            continue;
                        }
                    };
                    // The step starts in the next iteration with a fresh ctx.
                    continue;
                }
                AutoStep::Takeoff(ref t) => {
                    let target = t.target(yaw);
                    if t.complete(&ctx.pos_ned_m, &ctx.vel_ned_mps, ctx.lim.speed_up_mps) {
                        self.mission.last_dest_ned_m = Some(t.dest());
                        self.item_done(seq, out);
                        continue;
                    }
                    return target;
                }
                AutoStep::Waypoint {
                    ref mut track,
                    radius_m,
                    hold_s,
                    ref mut arrived_s,
                } => {
                    track.step(ctx.dt, &ctx.lim, &ctx.pos_ned_m);
                    // WP_YAW_BEHAVIOR: ArduCopter's default faces the next waypoint.
                    let target = self.auto_yaw.apply(
                        track.target(yaw),
                        ctx.auto_yaw_mode(false),
                        ctx.lim.speed_xy_mps,
                        &ctx.vel_ned_mps,
                    );
                    let dest = track.dest();
                    if arrived_s.is_none()
                        && track.target_at_end()
                        && (dest - ctx.pos_ned_m).norm() <= radius_m
                    {
                        *arrived_s = Some(ctx.now_s);
                    }
                    if arrived_s.is_some_and(|t| ctx.now_s - t >= hold_s) {
                        self.mission.last_dest_ned_m = Some(dest);
                        self.item_done(seq, out);
                        continue;
                    }
                    return target;
                }
                AutoStep::Land {
                    ref mut approach,
                    ref mut lander,
                } => {
                    if let Some(t) = approach {
                        t.step(ctx.dt, &ctx.lim, &ctx.pos_ned_m);
                        if !(t.target_at_end()
                            && (t.dest() - ctx.pos_ned_m).norm() <= ctx.wp_radius_m)
                        {
                            return t.target(yaw);
                        }
                        let over = t.dest();
                        *approach = None;
                        *lander = Some(Lander::new(&over));
                    }
                    if ctx.landed {
                        self.landing_item_done(seq, out);
                        return ControlTarget::Idle { armed: true };
                    }
                    let l = lander.get_or_insert_with(|| Lander::new(&ctx.pos_ned_m));
                    return l.step(ctx.dt, &ctx.land, &ctx.pos_ned_m, yaw);
                }
                AutoStep::Rtl(ref mut r) => {
                    let target = self.auto_yaw.apply(
                        r.step(ctx),
                        ctx.auto_yaw_mode(true),
                        ctx.lim.speed_xy_mps,
                        &ctx.vel_ned_mps,
                    );
                    if r.is_landing() && ctx.landed {
                        self.landing_item_done(seq, out);
                        return ControlTarget::Idle { armed: true };
                    }
                    return target;
                }
                AutoStep::Landed => return ControlTarget::Idle { armed: true },
                AutoStep::Done(p) => {
                    if ctx.landed {
                        return ControlTarget::Idle { armed: true };
                    }
                    return NavCtx::hold(p, yaw);
                }
            }
        }
        NavCtx::hold(ctx.stopping_point(), yaw)
    }
}
