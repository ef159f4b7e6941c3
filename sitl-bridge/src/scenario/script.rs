//! The ground station's script, run on the world thread as a [`WorldHook`]
//! at exact simulated times: take-off of every vehicle, the swarm leader's
//! mission (uploaded by the MAVLink mission protocol, flown in AUTO), the
//! scenario's events, moving interferers, and the truth sampling the metrics
//! are computed from.
//!
//! Everything it does depends on simulated time and the world's state only,
//! so a lockstep run repeats exactly.

use std::sync::{Arc, Mutex};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMessage,
    MavMissionResult, MavParamType, PARAM_SET_DATA,
};
use nalgebra::Vector3;
use rf_model::frontend::BeaconSettings;
use rf_model::geo::{GeoPoint, LocalFrame};
use rf_model::ifc::IfcId;

use super::metrics::{Exclusion, Expectation, RoleChange, Trace, TruthSample};
use super::spec::{
    Action, InterfererPlace, InterfererSignal, MissionMode, Scenario, Via, leader_code,
};
use crate::autopilot::FlightMode;
use crate::net::bridge::{HOOK_GCS_COMPID, HOOK_GCS_SYSID, HookIo, WorldHook};
use crate::net::frame::encode_v2;
use crate::rf::{Interferer, InterfererWaveform};
use crate::world::World;

/// The companion's component id.
const COMPANION_COMPID: u8 = 191;
/// Script commands are repeated this often until the vehicle obeys, s.
const RETRY_S: f64 = 1.0;
/// Vehicles are told to take off from this sim time (GPS fixes first), s.
const STARTUP_S: f64 = 3.0;

/// What a vehicle's start-up has reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Guided,
    Arm,
    Takeoff,
    Airborne,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Upload {
    NotStarted,
    Sending,
    Accepted,
    Flying,
}

/// A vehicle's role as the script believes it (changed by its PARAM_SETs).
#[derive(Debug, Clone, PartialEq)]
struct Role {
    ifc: IfcId,
    follow: Option<IfcId>,
    offset: Option<Vector3<f64>>,
}

/// What the script collected, shared with the runner.
#[derive(Debug, Default)]
pub struct ScriptLog {
    pub trace: Trace,
    /// One line per script action, with its sim time (for the run log).
    pub actions: Vec<String>,
    /// Mission upload outcome, if one was flown.
    pub mission_accepted: bool,
}

/// The scenario's ground-station script.
pub struct Script {
    sc: Scenario,
    frame: LocalFrame,
    log: Arc<Mutex<ScriptLog>>,
    phase: Vec<Phase>,
    last_cmd_s: Vec<f64>,
    roles: Vec<Role>,
    leader: Option<usize>,
    upload: Upload,
    upload_items: Vec<MISSION_ITEM_INT_DATA>,
    /// Item requests seen by on_gcs_frame, answered in the next after_step.
    pending_requests: Vec<u16>,
    mission_ack: Option<MavMissionResult>,
    upload_last_s: f64,
    next_event: usize,
    /// Radio outages and leader losses to end: (sim time, what).
    endings: Vec<(f64, Ending)>,
    next_sample_s: f64,
    sample_dt_s: f64,
    /// Moving interferers' places are refreshed each step.
    moving_interferers: bool,
    guided_velocity_wp: usize,
    /// Vehicles whose beacon is forced off (leader loss), with the setting
    /// their companion last asked for, restored at the end.
    muted: Vec<(usize, Option<BeaconSettings>)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ending {
    RadioOutage,
    LeaderLoss(usize),
}

impl Script {
    /// The script for `sc`; what it records lands in `log`.
    pub fn new(sc: &Scenario, log: Arc<Mutex<ScriptLog>>) -> Self {
        let n = sc.vehicles.len();
        let roles: Vec<Role> = sc
            .vehicles
            .iter()
            .map(|v| Role {
                ifc: v.ifc,
                follow: v.follow_override,
                offset: v.offset,
            })
            .collect();
        let frame = LocalFrame::new(GeoPoint::new(
            sc.home.lat_deg,
            sc.home.lon_deg,
            sc.home.alt_m,
        ));
        let mut s = Self {
            sc: sc.clone(),
            frame,
            log,
            phase: vec![Phase::Guided; n],
            last_cmd_s: vec![f64::NEG_INFINITY; n],
            roles,
            leader: sc.swarm_leader(),
            upload: Upload::NotStarted,
            upload_items: Vec::new(),
            pending_requests: Vec::new(),
            mission_ack: None,
            upload_last_s: f64::NEG_INFINITY,
            next_event: 0,
            endings: Vec::new(),
            next_sample_s: 0.0,
            sample_dt_s: 1.0 / sc.sample_hz,
            moving_interferers: sc
                .interferers
                .iter()
                .any(|i| matches!(i.place, InterfererPlace::Relative { moving: true, .. })),
            guided_velocity_wp: 0,
            muted: Vec::new(),
        };
        let initial = s.expectations();
        if let Ok(mut log) = s.log.lock() {
            log.trace.initial = initial;
            log.trace.slot_accel_mss = s.sc.slot_accel_mss;
            log.trace.ifc = s.roles.iter().map(|r| r.ifc.to_string()).collect();
        }
        s.upload_items = s.mission_items();
        s
    }

    /// Each vehicle's expected leader and offset under the current roles.
    fn expectations(&self) -> Vec<Option<Expectation>> {
        self.roles
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let code = r.follow.or_else(|| leader_code(r.ifc))?;
                let offset = r.offset?;
                let leaders: Vec<usize> = self
                    .roles
                    .iter()
                    .enumerate()
                    .filter(|(j, o)| *j != i && o.ifc == code)
                    .map(|(j, _)| j)
                    .collect();
                match leaders.as_slice() {
                    [l] => Some(Expectation {
                        leader: *l,
                        offset_frd_m: offset,
                        leader_ifc: code.to_string(),
                    }),
                    _ => None,
                }
            })
            .collect()
    }

    pub(crate) fn note(&self, t: f64, what: String) {
        tracing::debug!("t = {t:.2} s: {what}");
        if let Ok(mut log) = self.log.lock() {
            log.actions.push(format!("{t:.3} {what}"));
        }
    }

    fn command(sysid: u8, command: MavCmd, p: [f32; 7]) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: sysid,
            target_component: 1,
            confirmation: 0,
        })
    }

    fn set_mode(sysid: u8, custom_mode: u32) -> MavMessage {
        // MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1.
        Self::command(
            sysid,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, custom_mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    /// The leader's mission: home placeholder, speed, the waypoints
    /// (GLOBAL_RELATIVE_ALT_INT: altitude above the leader's home).
    fn mission_items(&self) -> Vec<MISSION_ITEM_INT_DATA> {
        let (Some(m), Some(l)) = (&self.sc.mission, self.leader) else {
            return Vec::new();
        };
        let sysid = (l + 1) as u8;
        let home = self.frame.geo_of(&self.sc.vehicles[l].spawn_ned_m);
        let item =
            |seq: u16, command: MavCmd, frame: MavFrame, p: [f32; 4], g: &GeoPoint, z: f32| {
                MISSION_ITEM_INT_DATA {
                    param1: p[0],
                    param2: p[1],
                    param3: p[2],
                    param4: p[3],
                    x: (g.lat_deg * 1e7).round() as i32,
                    y: (g.lon_deg * 1e7).round() as i32,
                    z,
                    seq,
                    command,
                    target_system: sysid,
                    target_component: 1,
                    frame,
                    current: 0,
                    autocontinue: 1,
                }
            };
        let mut items = vec![
            item(
                0,
                MavCmd::MAV_CMD_NAV_WAYPOINT,
                MavFrame::MAV_FRAME_GLOBAL,
                [0.0; 4],
                &home,
                home.alt_m as f32,
            ),
            item(
                1,
                MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                MavFrame::MAV_FRAME_MISSION,
                [1.0, m.speed_mps as f32, -1.0, 0.0],
                &GeoPoint::new(0.0, 0.0, 0.0),
                0.0,
            ),
        ];
        for (k, w) in m.waypoints_ned_m.iter().enumerate() {
            let g = self.frame.geo_of(&Vector3::new(w.x, w.y, 0.0));
            items.push(item(
                (k + 2) as u16,
                MavCmd::MAV_CMD_NAV_WAYPOINT,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                [0.0; 4],
                &g,
                (-w.z) as f32,
            ));
        }
        items
    }

    /// Take-off state machine of vehicle `i`.
    fn startup(&mut self, world: &World, io: &mut HookIo, i: usize, t: f64) {
        let Some(v) = world.vehicle(i) else { return };
        let ap = v.autopilot();
        let sysid = world.sysid(i);
        let alt = self.sc.altitude_m(i);
        let due = t - self.last_cmd_s[i] >= RETRY_S;
        match self.phase[i] {
            Phase::Guided => {
                if ap.mode() == FlightMode::Guided {
                    self.phase[i] = Phase::Arm;
                    self.last_cmd_s[i] = f64::NEG_INFINITY;
                } else if due {
                    io.send_gcs(i, Self::set_mode(sysid, 4));
                    self.last_cmd_s[i] = t;
                }
            }
            Phase::Arm => {
                if ap.is_armed() {
                    self.phase[i] = Phase::Takeoff;
                    self.last_cmd_s[i] = f64::NEG_INFINITY;
                } else if due {
                    io.send_gcs(
                        i,
                        Self::command(
                            sysid,
                            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                        ),
                    );
                    self.last_cmd_s[i] = t;
                }
            }
            Phase::Takeoff => {
                if -v.pos_ned_m().z > 0.5 {
                    self.phase[i] = Phase::Airborne;
                    self.note(t, format!("vehicle {i} airborne, climbing to {alt:.1} m"));
                } else if !ap.is_armed() {
                    // Disarmed on the ground again (ArduCopter's auto-disarm).
                    self.phase[i] = Phase::Guided;
                } else if t - self.last_cmd_s[i] >= 2.0 * RETRY_S {
                    io.send_gcs(
                        i,
                        Self::command(
                            sysid,
                            MavCmd::MAV_CMD_NAV_TAKEOFF,
                            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt as f32],
                        ),
                    );
                    self.last_cmd_s[i] = t;
                }
            }
            Phase::Airborne => {}
        }
    }

    fn mission(&mut self, world: &World, io: &mut HookIo, t: f64) {
        let (Some(m), Some(l)) = (self.sc.mission.clone(), self.leader) else {
            return;
        };
        if t < m.start_s || self.phase[l] != Phase::Airborne {
            return;
        }
        let sysid = world.sysid(l);
        if m.mode == MissionMode::GuidedVelocity {
            self.guided_velocity(world, io, l, &m, t);
            return;
        }
        match self.upload {
            Upload::NotStarted => {
                io.send_gcs(
                    l,
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: self.upload_items.len() as u16,
                        target_system: sysid,
                        target_component: 1,
                    }),
                );
                self.upload = Upload::Sending;
                self.upload_last_s = t;
                self.note(
                    t,
                    format!(
                        "mission upload to vehicle {l}: {} items",
                        self.upload_items.len()
                    ),
                );
            }
            Upload::Sending => {
                for seq in std::mem::take(&mut self.pending_requests) {
                    if let Some(item) = self.upload_items.get(usize::from(seq)) {
                        io.send_gcs(l, MavMessage::MISSION_ITEM_INT(item.clone()));
                        self.upload_last_s = t;
                    }
                }
                match self.mission_ack.take() {
                    Some(MavMissionResult::MAV_MISSION_ACCEPTED) => {
                        self.upload = Upload::Accepted;
                        self.note(t, "mission accepted".into());
                        if let Ok(mut log) = self.log.lock() {
                            log.mission_accepted = true;
                        }
                    }
                    Some(other) => {
                        self.note(t, format!("mission refused ({other:?}); uploading again"));
                        self.upload = Upload::NotStarted;
                    }
                    None if t - self.upload_last_s > 5.0 => {
                        self.note(t, "mission upload stalled; starting again".into());
                        self.upload = Upload::NotStarted;
                    }
                    None => {}
                }
            }
            Upload::Accepted => {
                let ap = world.vehicle(l).map(|v| v.autopilot().mode());
                if ap == Some(FlightMode::Auto) {
                    self.upload = Upload::Flying;
                    self.note(t, format!("vehicle {l} flying its mission in AUTO"));
                } else if t - self.last_cmd_s[l] >= RETRY_S {
                    io.send_gcs(l, Self::set_mode(sysid, 3));
                    self.last_cmd_s[l] = t;
                }
            }
            Upload::Flying => {}
        }
    }

    /// The leader flown by GUIDED velocity setpoints towards each waypoint
    /// in turn (10 Hz).
    fn guided_velocity(
        &mut self,
        world: &World,
        io: &mut HookIo,
        l: usize,
        m: &super::spec::MissionSpec,
        t: f64,
    ) {
        if t - self.last_cmd_s[l] < 0.1 {
            return;
        }
        self.last_cmd_s[l] = t;
        let Some(v) = world.vehicle(l) else { return };
        let pos = v.world_pos_ned_m();
        let Some(wp) = m.waypoints_ned_m.get(self.guided_velocity_wp) else {
            return;
        };
        let d = wp - pos;
        if d.norm() < 1.0 {
            self.guided_velocity_wp += 1;
            self.note(
                t,
                format!("vehicle {l} reached waypoint {}", self.guided_velocity_wp),
            );
            return;
        }
        let vel = d.normalize() * m.speed_mps.min(d.norm());
        let yaw = vel.y.atan2(vel.x) as f32;
        io.send_gcs(
            l,
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(mavlink::dialects::ardupilotmega::SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: (t * 1000.0) as u32,
                target_system: world.sysid(l),
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                // Velocity and yaw only: position, acceleration and yaw rate ignored.
                type_mask: mavlink::dialects::ardupilotmega::PositionTargetTypemask::from_bits_truncate(
                    0b0000_1001_1100_0111,
                ),
                vx: vel.x as f32,
                vy: vel.y as f32,
                vz: vel.z as f32,
                yaw,
                ..Default::default()
            }),
        );
    }

    fn apply_event(&mut self, world: &mut World, io: &mut HookIo, action: &Action, t: f64) {
        match action {
            Action::ParamSet {
                vehicle,
                name,
                value,
                via,
            } => {
                let sysid = world.sysid(*vehicle);
                let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: *value as f32,
                    target_system: sysid,
                    target_component: COMPANION_COMPID,
                    param_id: name.as_str().into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                });
                match via {
                    Via::Gcs => io.send_gcs(*vehicle, msg),
                    Via::Radio => {
                        let header = MavHeader {
                            system_id: u32::from(HOOK_GCS_SYSID),
                            component_id: HOOK_GCS_COMPID,
                            sequence: 0,
                        };
                        io.send_radio_raw(encode_v2(header, &msg));
                    }
                }
                self.note(
                    t,
                    format!("PARAM_SET {name} = {value} on vehicle {vehicle} via {via:?}"),
                );
                self.role_param(*vehicle, name, *value, t);
            }
            Action::RadioOutage { duration_s } => {
                io.set_radio_outage(true);
                self.endings.push((t + duration_s, Ending::RadioOutage));
                self.note(t, format!("radio outage for {duration_s} s"));
            }
            Action::LeaderLoss {
                vehicle,
                duration_s,
            } => {
                self.muted.push((*vehicle, world.beacon(*vehicle)));
                self.force_muted(world);
                io.set_member_radio_outage(*vehicle, true);
                self.endings
                    .push((t + duration_s, Ending::LeaderLoss(*vehicle)));
                self.exclude_followers_of(*vehicle, t, t + duration_s + self.sc.resettle_s);
                self.note(
                    t,
                    format!("vehicle {vehicle} silent (beacon and radio) for {duration_s} s"),
                );
            }
            Action::GpsGlitch {
                vehicle,
                offset_ned_m,
                duration_s,
            } => {
                if let Some(v) = world.vehicle_mut(*vehicle) {
                    v.gps_glitch(*offset_ned_m, t, *duration_s);
                }
                self.note(
                    t,
                    format!(
                        "GPS glitch on vehicle {vehicle}: {offset_ned_m:?} m for {duration_s} s"
                    ),
                );
            }
            // Already in the world's wind (the scenario put it there).
            Action::Gust {
                duration_s,
                peak_ned_mps,
            } => {
                self.note(t, format!("gust {peak_ned_mps:?} m/s over {duration_s} s"));
            }
            Action::Mode { vehicle, mode } => {
                io.send_gcs(
                    *vehicle,
                    Self::set_mode(world.sysid(*vehicle), mode.custom_mode()),
                );
                self.note(t, format!("vehicle {vehicle} to {mode:?}"));
            }
        }
    }

    /// Followers of `leader` (by the current roles) are not judged in a window.
    fn exclude_followers_of(&mut self, leader: usize, from_s: f64, to_s: f64) {
        let ex = self.expectations();
        if let Ok(mut log) = self.log.lock() {
            for (v, e) in ex.iter().enumerate() {
                if e.as_ref().is_some_and(|e| e.leader == leader) {
                    log.trace.exclusions.push(Exclusion {
                        vehicle: v,
                        from_s,
                        to_s,
                    });
                }
            }
        }
    }

    /// A role parameter changes whom the script expects to follow whom.
    fn role_param(&mut self, vehicle: usize, name: &str, value: f64, t: f64) {
        let before = self.expectations();
        let tg = |v: f64| -> Option<IfcId> {
            let v = v.round() as i64;
            IfcId::new(u8::try_from(v / 100).ok()?, u8::try_from(v % 100).ok()?).ok()
        };
        let Some(r) = self.roles.get_mut(vehicle) else {
            return;
        };
        match name {
            "IFC_TG" => {
                if let Some(id) = tg(value) {
                    r.ifc = id;
                }
            }
            "FOLL_TG" => {
                r.follow = if value.round() == 0.0 {
                    None
                } else {
                    tg(value)
                }
            }
            "FOLL_OFS_X" => r.offset.get_or_insert_with(Vector3::zeros).x = value,
            "FOLL_OFS_Y" => r.offset.get_or_insert_with(Vector3::zeros).y = value,
            "FOLL_OFS_Z" => r.offset.get_or_insert_with(Vector3::zeros).z = value,
            _ => return,
        }
        let after = self.expectations();
        let resettle = self.sc.resettle_s;
        if let Ok(mut log) = self.log.lock() {
            for (v, (b, a)) in before.iter().zip(&after).enumerate() {
                if b != a {
                    log.trace.changes.push(RoleChange {
                        t_s: t,
                        vehicle: v,
                        expect: a.clone(),
                    });
                    log.trace.exclusions.push(Exclusion {
                        vehicle: v,
                        from_s: t,
                        to_s: t + resettle,
                    });
                }
            }
            if let Some(ifc) = log.trace.ifc.get_mut(vehicle) {
                *ifc = self.roles[vehicle].ifc.to_string();
            }
        }
    }

    /// Keeps muted beacons off: a setting the companion sent meanwhile is
    /// kept for the end of the loss, the world's copy forced silent.
    fn force_muted(&mut self, world: &mut World) {
        for (v, saved) in &mut self.muted {
            let now = world.beacon(*v);
            if now.is_some_and(|b| b.enabled) {
                *saved = now;
            }
            if let Some(b) = now.or(*saved) {
                world.set_beacon(
                    *v,
                    Some(BeaconSettings {
                        enabled: false,
                        ..b
                    }),
                );
            }
        }
    }

    /// Places interferers that move with the formation.
    fn place_interferers(&self, world: &mut World) {
        let Some(l) = self.leader else { return };
        let Some(v) = world.vehicle(l) else { return };
        let pos = v.world_pos_ned_m();
        let yaw = v.sim().truth().att.euler_angles().2;
        let list: Vec<Interferer> = (0..self.sc.interferers.len())
            .map(|k| interferer(&self.sc, k, &pos, yaw))
            .collect();
        world.clear_interferers();
        for i in list {
            if let Err(e) = world.add_interferer(i) {
                tracing::warn!("interferer not placed: {e}");
            }
        }
    }

    fn sample(&self, world: &World, t: f64) {
        let vs = world.vehicles();
        let s = TruthSample {
            t_s: t,
            pos_ned_m: vs.iter().map(|v| v.world_pos_ned_m()).collect(),
            yaw_rad: vs
                .iter()
                .map(|v| v.sim().truth().att.euler_angles().2)
                .collect(),
        };
        if let Ok(mut log) = self.log.lock() {
            log.trace.samples.push(s);
        }
    }
}

/// Interferer `k` of the scenario with the swarm leader at `pos`, heading `yaw`.
pub fn interferer(
    sc: &Scenario,
    k: usize,
    leader_pos_ned_m: &Vector3<f64>,
    leader_yaw_rad: f64,
) -> Interferer {
    let spec = &sc.interferers[k];
    Interferer {
        pos_ned_m: sc.interferer_pos_ned_m(k, leader_pos_ned_m, leader_yaw_rad),
        waveform: match spec.signal {
            InterfererSignal::Ifc(id) => InterfererWaveform::Ifc(id),
            InterfererSignal::Tone => InterfererWaveform::Tone,
        },
        power_dbm: spec.power_dbm,
    }
}

/// The interferers at the start: the swarm leader at its spawn point, at its
/// take-off altitude, heading as the world's home.
pub fn initial_interferers(sc: &Scenario) -> Vec<Interferer> {
    let l = sc.swarm_leader().unwrap_or(0);
    let mut pos = sc.vehicles[l].spawn_ned_m;
    pos.z = -sc.takeoff_alt_m;
    let yaw = sc.home.yaw_deg.to_radians();
    (0..sc.interferers.len())
        .map(|k| interferer(sc, k, &pos, yaw))
        .collect()
}

impl WorldHook for Script {
    fn after_step(&mut self, world: &mut World, io: &mut HookIo) {
        let t = world.time_s();
        if t + 1e-9 >= self.next_sample_s {
            self.sample(world, t);
            self.next_sample_s += self.sample_dt_s;
        }
        if self.moving_interferers && self.phase.iter().all(|p| *p == Phase::Airborne) {
            self.place_interferers(world);
        }
        if t >= STARTUP_S {
            for i in 0..self.phase.len() {
                if self.phase[i] != Phase::Airborne {
                    self.startup(world, io, i, t);
                }
            }
        }
        self.mission(world, io, t);
        if !self.muted.is_empty() {
            self.force_muted(world);
        }
        while let Some(e) = self.sc.events.get(self.next_event).cloned() {
            if e.at_s > t {
                break;
            }
            self.next_event += 1;
            self.apply_event(world, io, &e.action, t);
        }
        let mut k = 0;
        while k < self.endings.len() {
            if self.endings[k].0 <= t {
                let (_, what) = self.endings.swap_remove(k);
                match what {
                    Ending::RadioOutage => {
                        io.set_radio_outage(false);
                        self.note(t, "radio back".into());
                    }
                    Ending::LeaderLoss(v) => {
                        if let Some(k) = self.muted.iter().position(|(m, _)| *m == v) {
                            let (_, saved) = self.muted.swap_remove(k);
                            world.set_beacon(v, saved);
                        }
                        io.set_member_radio_outage(v, false);
                        self.note(t, format!("vehicle {v} transmitting again"));
                    }
                }
            } else {
                k += 1;
            }
        }
    }

    fn on_gcs_frame(&mut self, vehicle: usize, header: &MavHeader, msg: &MavMessage) {
        if Some(vehicle) != self.leader || header.component_id != 1 {
            return;
        }
        match msg {
            // ArduPilot addresses these to the GCS (255) or to nobody (0).
            MavMessage::MISSION_REQUEST_INT(r) if matches!(r.target_system, 0 | HOOK_GCS_SYSID) => {
                self.pending_requests.push(r.seq);
            }
            MavMessage::MISSION_ACK(a)
                if matches!(a.target_system, 0 | HOOK_GCS_SYSID)
                    && self.upload == Upload::Sending =>
            {
                self.mission_ack = Some(a.mavtype);
            }
            _ => {}
        }
    }
}
