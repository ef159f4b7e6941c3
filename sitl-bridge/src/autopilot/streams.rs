//! Telemetry streams, scheduled per channel.
//!
//! Messages belong to ArduCopter's stream groups (REQUEST_DATA_STREAM sets a
//! group's rate on the requesting channel); MAV_CMD_SET_MESSAGE_INTERVAL
//! overrides one message on one channel (−1 off, 0 back to the group rate).
//! HEARTBEAT goes out at 1 Hz on every channel regardless.

use std::collections::HashMap;

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, BATTERY_STATUS_DATA, EKF_STATUS_REPORT_DATA,
    EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA,
    GpsFixType, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MESSAGE_INTERVAL_DATA,
    MISSION_CURRENT_DATA, MavBatteryFunction, MavBatteryType, MavDataStream, MavFrame,
    MavLandedState, MavMessage, MavResult, MavSysStatusSensor as Sensor, MavVtolState,
    POSITION_TARGET_GLOBAL_INT_DATA, POSITION_TARGET_LOCAL_NED_DATA, PositionTargetTypemask as Tm,
    REQUEST_DATA_STREAM_DATA, SIMSTATE_DATA, SYS_STATUS_DATA, SYSTEM_TIME_DATA, VFR_HUD_DATA,
};
use nalgebra::Vector3;

use super::geo::{deg_e7, geo_from_ned, ned_from_geo};
use super::{Autopilot, Chan, Dest, GpsFixKind, Outbox};

/// ArduCopter's stream groups, in REQUEST_DATA_STREAM numbering order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Group {
    RawSensors,
    ExtendedStatus,
    Position,
    Extra1,
    Extra2,
    Extra3,
}

const GROUPS: [Group; 6] = [
    Group::RawSensors,
    Group::ExtendedStatus,
    Group::Position,
    Group::Extra1,
    Group::Extra2,
    Group::Extra3,
];

impl Group {
    fn from_stream(s: MavDataStream) -> Option<Self> {
        Some(match s {
            MavDataStream::MAV_DATA_STREAM_RAW_SENSORS => Group::RawSensors,
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => Group::ExtendedStatus,
            MavDataStream::MAV_DATA_STREAM_POSITION => Group::Position,
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => Group::Extra1,
            MavDataStream::MAV_DATA_STREAM_EXTRA2 => Group::Extra2,
            MavDataStream::MAV_DATA_STREAM_EXTRA3 => Group::Extra3,
            _ => return None,
        })
    }

    fn index(self) -> usize {
        self as usize
    }

    /// The messages of the group that this autopilot emits (ArduPilot's
    /// `STREAM_*_msgs` tables in GCS_Common, restricted to what exists here;
    /// HOME_POSITION in EXTRA3 is an addition so a fresh GCS learns home without
    /// asking). POSITION_TARGET_LOCAL_NED is in no group, as in ArduPilot: it
    /// comes by SET_MESSAGE_INTERVAL or REQUEST_MESSAGE.
    fn messages(self) -> &'static [u32] {
        match self {
            Group::RawSensors => &[],
            Group::ExtendedStatus => &[
                SYS_STATUS_DATA::ID,
                MISSION_CURRENT_DATA::ID,
                GPS_RAW_INT_DATA::ID,
                POSITION_TARGET_GLOBAL_INT_DATA::ID,
                EXTENDED_SYS_STATE_DATA::ID,
            ],
            Group::Position => &[GLOBAL_POSITION_INT_DATA::ID, LOCAL_POSITION_NED_DATA::ID],
            Group::Extra1 => &[ATTITUDE_DATA::ID, SIMSTATE_DATA::ID],
            Group::Extra2 => &[VFR_HUD_DATA::ID],
            Group::Extra3 => &[
                SYSTEM_TIME_DATA::ID,
                BATTERY_STATUS_DATA::ID,
                EKF_STATUS_REPORT_DATA::ID,
                HOME_POSITION_DATA::ID,
            ],
        }
    }

    /// Default rate, Hz, on every channel (ArduPilot SITL's SRx_ defaults
    /// give a fresh GCS telemetry at once; these are in the same range).
    fn default_hz(self) -> f64 {
        match self {
            Group::RawSensors => 0.0,
            Group::ExtendedStatus => 2.0,
            Group::Position => 4.0,
            Group::Extra1 => 4.0,
            Group::Extra2 => 4.0,
            Group::Extra3 => 1.0,
        }
    }
}

/// Every message that can be streamed (the group members plus the ones only
/// sent when asked for).
const STREAMABLE: &[u32] = &[
    SYS_STATUS_DATA::ID,
    MISSION_CURRENT_DATA::ID,
    GPS_RAW_INT_DATA::ID,
    POSITION_TARGET_GLOBAL_INT_DATA::ID,
    POSITION_TARGET_LOCAL_NED_DATA::ID,
    EXTENDED_SYS_STATE_DATA::ID,
    GLOBAL_POSITION_INT_DATA::ID,
    LOCAL_POSITION_NED_DATA::ID,
    ATTITUDE_DATA::ID,
    SIMSTATE_DATA::ID,
    VFR_HUD_DATA::ID,
    SYSTEM_TIME_DATA::ID,
    BATTERY_STATUS_DATA::ID,
    EKF_STATUS_REPORT_DATA::ID,
    HOME_POSITION_DATA::ID,
];

fn group_of(id: u32) -> Option<Group> {
    GROUPS.into_iter().find(|g| g.messages().contains(&id))
}

/// A per-message override from SET_MESSAGE_INTERVAL.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Override {
    Off,
    Interval(f64),
}

const K: usize = STREAMABLE.len();

fn stream_index(id: u32) -> Option<usize> {
    STREAMABLE.iter().position(|&x| x == id)
}

#[derive(Debug, Clone)]
struct ChanStreams {
    group_hz: [f64; 6],
    overrides: HashMap<u32, Override>,
    /// Current interval of each STREAMABLE message, seconds (None = off),
    /// recomputed on every change so the control step does no lookups.
    interval_s: [Option<f64>; K],
    /// When each message is next due, s since boot (None = at once).
    next_due_s: [Option<f64>; K],
}

impl ChanStreams {
    fn new() -> Self {
        let mut group_hz = [0.0; 6];
        for g in GROUPS {
            group_hz[g.index()] = g.default_hz();
        }
        let mut c = Self {
            group_hz,
            overrides: HashMap::new(),
            interval_s: [None; K],
            next_due_s: [None; K],
        };
        c.recompute();
        c
    }

    fn interval_of(&self, id: u32) -> Option<f64> {
        match self.overrides.get(&id) {
            Some(Override::Off) => None,
            Some(Override::Interval(s)) => Some(*s),
            None => {
                let hz = group_of(id).map_or(0.0, |g| self.group_hz[g.index()]);
                (hz > 0.0).then(|| 1.0 / hz)
            }
        }
    }

    fn recompute(&mut self) {
        for (k, &id) in STREAMABLE.iter().enumerate() {
            let iv = self.interval_of(id);
            if iv != self.interval_s[k] {
                self.interval_s[k] = iv;
                self.next_due_s[k] = None;
            }
        }
    }

    fn interval_s(&self, id: u32) -> Option<f64> {
        stream_index(id).and_then(|k| self.interval_s[k])
    }
}

#[derive(Debug, Clone)]
pub(crate) struct Streams {
    chans: Vec<ChanStreams>,
    next_heartbeat_s: f64,
}

impl Streams {
    pub(crate) fn new(num_chans: usize) -> Self {
        Self {
            chans: (0..num_chans).map(|_| ChanStreams::new()).collect(),
            next_heartbeat_s: 0.0,
        }
    }
}

/// MAVLink's "unknown" markers.
const U16_UNKNOWN: u16 = u16::MAX;
const I16_UNKNOWN: i16 = i16::MAX;

fn cdeg_0_36000(rad: f64) -> u16 {
    (rad.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000
}

fn clamp_i16(v: f64) -> i16 {
    v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn fix_type(k: GpsFixKind) -> GpsFixType {
    match k {
        GpsFixKind::NoFix => GpsFixType::GPS_FIX_TYPE_NO_FIX,
        GpsFixKind::Fix2d => GpsFixType::GPS_FIX_TYPE_2D_FIX,
        GpsFixKind::Fix3d => GpsFixType::GPS_FIX_TYPE_3D_FIX,
        GpsFixKind::Dgps => GpsFixType::GPS_FIX_TYPE_DGPS,
        GpsFixKind::RtkFloat => GpsFixType::GPS_FIX_TYPE_RTK_FLOAT,
        GpsFixKind::RtkFixed => GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
    }
}

impl Autopilot {
    pub(super) fn handle_request_data_stream(&mut self, chan: Chan, m: &REQUEST_DATA_STREAM_DATA) {
        let hz = if m.start_stop == 0 {
            0.0
        } else {
            f64::from(m.req_message_rate)
        };
        let cs = &mut self.streams.chans[chan];
        let groups: Vec<Group> = if m.req_stream_id == MavDataStream::MAV_DATA_STREAM_ALL {
            GROUPS.to_vec()
        } else {
            Group::from_stream(m.req_stream_id).into_iter().collect()
        };
        for g in groups {
            cs.group_hz[g.index()] = hz;
        }
        cs.recompute();
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL on one channel.
    pub(crate) fn set_message_interval(
        &mut self,
        chan: Chan,
        id: u32,
        interval_us: f32,
    ) -> MavResult {
        if !STREAMABLE.contains(&id) || !interval_us.is_finite() {
            return MavResult::MAV_RESULT_FAILED;
        }
        let cs = &mut self.streams.chans[chan];
        if interval_us == 0.0 {
            cs.overrides.remove(&id);
        } else if interval_us < 0.0 {
            cs.overrides.insert(id, Override::Off);
        } else {
            // ArduPilot streams at most at its main-loop rate; 1 ms floor here.
            let s = (f64::from(interval_us) * 1e-6).max(1e-3);
            cs.overrides.insert(id, Override::Interval(s));
        }
        cs.recompute();
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(crate) fn message_interval_msg(&self, chan: Chan, id: u32) -> Option<MavMessage> {
        let message_id = u16::try_from(id).ok()?;
        let interval_us = if STREAMABLE.contains(&id) {
            match self.streams.chans[chan].interval_s(id) {
                Some(s) => (s * 1e6).round() as i32,
                None => -1,
            }
        } else if id == HEARTBEAT_DATA::ID {
            1_000_000
        } else {
            0
        };
        Some(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id,
        }))
    }

    /// MAV_CMD_REQUEST_MESSAGE: the result and the message. As ArduPilot, a
    /// message it knows but cannot send yet (HOME_POSITION before home,
    /// GPS_GLOBAL_ORIGIN before the origin, LOCAL_POSITION_NED, a target when
    /// there is none) is ACCEPTED and nothing follows; an unknown one FAILED.
    pub(crate) fn request_message(&self, id: u32) -> (MavResult, Option<MavMessage>) {
        let msg = match id {
            HEARTBEAT_DATA::ID => Some(self.heartbeat_msg()),
            AUTOPILOT_VERSION_DATA::ID => Some(self.autopilot_version_msg()),
            GPS_GLOBAL_ORIGIN_DATA::ID => self.gps_global_origin_msg(),
            _ if STREAMABLE.contains(&id) => self.build(id),
            _ => return (MavResult::MAV_RESULT_FAILED, None),
        };
        (MavResult::MAV_RESULT_ACCEPTED, msg)
    }

    pub(super) fn update_streams(&mut self, out: &mut Outbox) {
        let now = self.now_s;
        if now >= self.streams.next_heartbeat_s {
            out.push(Dest::AllChans, self.heartbeat_msg());
            self.streams.next_heartbeat_s = next_due(self.streams.next_heartbeat_s, 1.0, now);
        }
        // Each message is built at most once per step, however many channels want it.
        let mut cache: [Option<Option<MavMessage>>; K] = std::array::from_fn(|_| None);
        for chan in 0..self.streams.chans.len() {
            for (k, &id) in STREAMABLE.iter().enumerate() {
                let cs = &self.streams.chans[chan];
                let Some(iv) = cs.interval_s[k] else {
                    continue;
                };
                let due = cs.next_due_s[k].unwrap_or(now);
                if now < due {
                    continue;
                }
                self.streams.chans[chan].next_due_s[k] = Some(next_due(due, iv, now));
                let msg = cache[k].get_or_insert_with(|| self.build(id));
                if let Some(m) = msg {
                    out.push(Dest::Chan(chan), m.clone());
                }
            }
        }
    }

    /// Builds one stream message from the current state.
    fn build(&self, id: u32) -> Option<MavMessage> {
        let s = &self.sensed;
        let t_ms = self.time_boot_ms();
        let nav = &s.nav;
        Some(match id {
            SYS_STATUS_DATA::ID => {
                let present = Sensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | Sensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | Sensor::MAV_SYS_STATUS_SENSOR_3D_MAG
                    | Sensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | Sensor::MAV_SYS_STATUS_SENSOR_GPS
                    | Sensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                    | Sensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | Sensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
                    | Sensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | Sensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                    | Sensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | Sensor::MAV_SYS_STATUS_AHRS
                    | Sensor::MAV_SYS_STATUS_SENSOR_BATTERY
                    | Sensor::MAV_SYS_STATUS_PREARM_CHECK;
                let mut health = present;
                if !self.gps_3d_ok() {
                    health.remove(Sensor::MAV_SYS_STATUS_SENSOR_GPS);
                }
                if !s.nav_ok {
                    health.remove(Sensor::MAV_SYS_STATUS_AHRS);
                }
                if !self.armed && !self.position_ok() {
                    health.remove(Sensor::MAV_SYS_STATUS_PREARM_CHECK);
                }
                // No fence is kept (fence uploads are refused), so the geofence is
                // neither present nor enabled, and healthy: ArduPilot sets the
                // health bit whenever `AC_Fence::sys_status_failed()` is false, which
                // it is without a fence. A GCS reads a cleared health bit as a
                // breach (MAVProxy says "fence breach").
                health |= Sensor::MAV_SYS_STATUS_GEOFENCE;
                // The position and altitude controllers are enabled and healthy
                // while they run, as `GCS_Copter::update_vehicle_sensor_status_flags`
                // (`pos_control->is_active_NE()` / `is_active_U()`).
                let mut enabled = present;
                if !self.position_control_active() {
                    let pos = Sensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                        | Sensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL;
                    enabled.remove(pos);
                    health.remove(pos);
                }
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: present,
                    onboard_control_sensors_enabled: enabled,
                    onboard_control_sensors_health: health,
                    load: 0,
                    voltage_battery: (s.battery.voltage_v * 1000.0).round().clamp(0.0, 65534.0)
                        as u16,
                    current_battery: clamp_i16(s.battery.current_a * 100.0),
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                    battery_remaining: s.battery.remaining_pct.round().clamp(0.0, 100.0) as i8,
                })
            }
            MISSION_CURRENT_DATA::ID => self.mission_current_msg(),
            GPS_RAW_INT_DATA::ID => {
                let Some(g) = s.gps else {
                    // AP_GPS::send_mavlink_gps_raw before the receiver reports:
                    // fix type NO_GPS, everything else zero or unknown.
                    return Some(MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                        time_usec: 0,
                        lat: 0,
                        lon: 0,
                        alt: 0,
                        eph: U16_UNKNOWN,
                        epv: U16_UNKNOWN,
                        vel: 0,
                        cog: 0,
                        fix_type: GpsFixType::GPS_FIX_TYPE_NO_GPS,
                        satellites_visible: 0,
                    }));
                };
                let vel = g.vel_ned_mps.xy();
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: (s.gps_time_s.max(0.0) * 1e6) as u64,
                    lat: deg_e7(g.pos.lat_deg),
                    lon: deg_e7(g.pos.lon_deg),
                    alt: (g.pos.alt_m * 1000.0).round() as i32,
                    // HDOP/VDOP × 100, taking 1 m of accuracy as a DOP of 1.
                    eph: (g.h_acc_m * 100.0).round().clamp(0.0, 65534.0) as u16,
                    epv: (g.v_acc_m * 100.0).round().clamp(0.0, 65534.0) as u16,
                    vel: (vel.norm() * 100.0).round().clamp(0.0, 65534.0) as u16,
                    cog: if vel.norm() > 0.1 {
                        cdeg_0_36000(vel.y.atan2(vel.x))
                    } else {
                        U16_UNKNOWN
                    },
                    fix_type: fix_type(g.fix),
                    satellites_visible: g.satellites,
                })
            }
            GLOBAL_POSITION_INT_DATA::ID => {
                // Before the EKF origin ArduCopter sends its zero-initialised
                // location (lat = lon = alt = 0) and the barometric height for
                // relative_alt (see `ekf`).
                let (lat, lon, alt_mm, rel_mm) = if self.ekf.origin.is_some() {
                    let p = geo_from_ned(&self.origin, &nav.pos_ned_m);
                    (
                        deg_e7(p.lat_deg),
                        deg_e7(p.lon_deg),
                        (p.alt_m * 1000.0).round() as i32,
                        ((p.alt_m - self.home.alt_m) * 1000.0).round() as i32,
                    )
                } else {
                    (0, 0, 0, (-nav.pos_ned_m.z * 1000.0).round() as i32)
                };
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t_ms,
                    lat,
                    lon,
                    alt: alt_mm,
                    relative_alt: rel_mm,
                    vx: clamp_i16(nav.vel_ned_mps.x * 100.0),
                    vy: clamp_i16(nav.vel_ned_mps.y * 100.0),
                    vz: clamp_i16(nav.vel_ned_mps.z * 100.0),
                    hdg: cdeg_0_36000(s.yaw_rad()),
                })
            }
            LOCAL_POSITION_NED_DATA::ID => {
                // NED from the EKF origin; not sent without one
                // (`GCS_MAVLINK::send_local_position`).
                self.ekf.origin?;
                let p = self.local_of_internal(&nav.pos_ned_m);
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: t_ms,
                    x: p.x as f32,
                    y: p.y as f32,
                    z: p.z as f32,
                    vx: nav.vel_ned_mps.x as f32,
                    vy: nav.vel_ned_mps.y as f32,
                    vz: nav.vel_ned_mps.z as f32,
                })
            }
            ATTITUDE_DATA::ID => {
                let (roll, pitch, yaw) = nav.att.euler_angles();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t_ms,
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: yaw as f32,
                    rollspeed: nav.rate_frd_radps.x as f32,
                    pitchspeed: nav.rate_frd_radps.y as f32,
                    yawspeed: nav.rate_frd_radps.z as f32,
                })
            }
            SIMSTATE_DATA::ID => {
                let t = &s.truth;
                let (roll, pitch, yaw) = t.att.euler_angles();
                let p = geo_from_ned(&self.origin, &t.pos_ned_m);
                MavMessage::SIMSTATE(SIMSTATE_DATA {
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: yaw as f32,
                    xacc: t.accel_frd_mss.x as f32,
                    yacc: t.accel_frd_mss.y as f32,
                    zacc: t.accel_frd_mss.z as f32,
                    xgyro: t.rate_frd_radps.x as f32,
                    ygyro: t.rate_frd_radps.y as f32,
                    zgyro: t.rate_frd_radps.z as f32,
                    lat: deg_e7(p.lat_deg),
                    lng: deg_e7(p.lon_deg),
                })
            }
            VFR_HUD_DATA::ID => {
                let gs = nav.vel_ned_mps.xy().norm() as f32;
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    // No airspeed sensor or wind estimate: airspeed = groundspeed.
                    airspeed: gs,
                    groundspeed: gs,
                    // ArduCopter: the AHRS location's altitude (0 before the origin).
                    alt: if self.ekf.origin.is_some() {
                        (self.origin.alt_m - nav.pos_ned_m.z) as f32
                    } else {
                        0.0
                    },
                    climb: -nav.vel_ned_mps.z as f32,
                    heading: (s.yaw_rad().to_degrees().rem_euclid(360.0).round() as i16) % 360,
                    throttle: (s.throttle.clamp(0.0, 1.0) * 100.0).round() as u16,
                })
            }
            SYSTEM_TIME_DATA::ID => {
                let unix_us = match s.gps {
                    Some(g) if g.time_unix_s > 0.0 => {
                        ((g.time_unix_s + (self.now_s - s.gps_time_s)) * 1e6) as u64
                    }
                    _ => 0,
                };
                MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: unix_us,
                    time_boot_ms: t_ms,
                })
            }
            BATTERY_STATUS_DATA::ID => {
                let mut voltages = [U16_UNKNOWN; 10];
                voltages[0] = (s.battery.voltage_v * 1000.0).round().clamp(0.0, 65534.0) as u16;
                MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                    current_consumed: s.battery.consumed_mah.round() as i32,
                    energy_consumed: -1,
                    temperature: I16_UNKNOWN,
                    voltages,
                    current_battery: clamp_i16(s.battery.current_a * 100.0),
                    id: 0,
                    battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                    mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                    battery_remaining: s.battery.remaining_pct.round().clamp(0.0, 100.0) as i8,
                })
            }
            HOME_POSITION_DATA::ID if self.ekf.home_set => self.home_position_msg(),
            HOME_POSITION_DATA::ID => return None,
            EKF_STATUS_REPORT_DATA::ID => self.ekf_status_msg(),
            EXTENDED_SYS_STATE_DATA::ID => {
                let landed_state = if !self.armed || s.landed && !self.is_taking_off() {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.is_taking_off() {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.is_landing() {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                };
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state,
                })
            }
            POSITION_TARGET_LOCAL_NED_DATA::ID => self.position_target_local_msg(t_ms)?,
            POSITION_TARGET_GLOBAL_INT_DATA::ID => self.position_target_global_msg(t_ms)?,
            _ => return None,
        })
    }

    /// HOME_POSITION: home, and its place in MAVLink's local frame (NED from
    /// the EKF origin). Only once home is set.
    pub(crate) fn home_position_msg(&self) -> MavMessage {
        let h = self.local_of_internal(&ned_from_geo(&self.origin, &self.home));
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: deg_e7(self.home.lat_deg),
            longitude: deg_e7(self.home.lon_deg),
            altitude: (self.home.alt_m * 1000.0).round() as i32,
            x: h.x as f32,
            y: h.y as f32,
            z: h.z as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: 0.0,
            approach_y: 0.0,
            approach_z: 0.0,
        })
    }

    /// POSITION_TARGET_LOCAL_NED as ArduCopter's `send_position_target_local_ned`:
    /// GUIDED only, the target GUIDED holds — position only for a position
    /// target; position, velocity and acceleration for a pos+vel(+accel) one
    /// (the acceleration it actually took: zero from a GLOBAL_INT pos+vel
    /// setpoint); velocity and acceleration; acceleration — with the unused
    /// groups' ignore bits set, yaw and yaw rate always ignored (sent as 0),
    /// MAV_FRAME_LOCAL_NED from the EKF origin.
    fn position_target_local_msg(&self, t_ms: u32) -> Option<MavMessage> {
        let r = self.guided_report()?;
        self.ekf.origin?;
        let z = Vector3::zeros();
        let mut mask =
            Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        if r.pos_ned_m.is_none() {
            mask |= IGN_POS;
        }
        if r.vel_ned_mps.is_none() {
            mask |= IGN_VEL;
        }
        if r.accel_ned_mss.is_none() {
            mask |= IGN_ACC;
        }
        let p = r.pos_ned_m.map_or(z, |p| self.local_of_internal(&p));
        let v = r.vel_ned_mps.unwrap_or(z);
        let a = r.accel_ned_mss.unwrap_or(z);
        Some(MavMessage::POSITION_TARGET_LOCAL_NED(
            POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: t_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
                afx: a.x as f32,
                afy: a.y as f32,
                afz: a.z as f32,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask: mask,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ))
    }

    /// POSITION_TARGET_GLOBAL_INT as ArduCopter's `send_position_target_global_int`:
    /// the mode's waypoint destination (`Mode::get_wp`: GUIDED position targets,
    /// AUTO waypoint legs, RTL), altitude above mean sea level in MAV_FRAME_GLOBAL,
    /// everything but the position ignored (type_mask 0xFDF8: the velocity,
    /// acceleration, yaw and yaw-rate bits and the top four); nothing for GUIDED
    /// velocity or pos+vel targets (read those from POSITION_TARGET_LOCAL_NED).
    fn position_target_global_msg(&self, t_ms: u32) -> Option<MavMessage> {
        let dest = self.wp_destination()?;
        self.ekf.origin?;
        let g = geo_from_ned(&self.origin, &dest);
        let mask = Tm::from_bits_retain(
            (IGN_VEL
                | IGN_ACC
                | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
                .bits()
                | 0xF000,
        );
        Some(MavMessage::POSITION_TARGET_GLOBAL_INT(
            POSITION_TARGET_GLOBAL_INT_DATA {
                time_boot_ms: t_ms,
                lat_int: deg_e7(g.lat_deg),
                lon_int: deg_e7(g.lon_deg),
                alt: g.alt_m as f32,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask: mask,
                coordinate_frame: MavFrame::MAV_FRAME_GLOBAL,
            },
        ))
    }
}

const IGN_POS: Tm = Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
    .union(Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE)
    .union(Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE);
const IGN_VEL: Tm = Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE
    .union(Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE)
    .union(Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE);
const IGN_ACC: Tm = Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
    .union(Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE)
    .union(Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE);

/// The next due time after sending at `now` a message due at `due`: keeps the
/// phase, but never bunches up sends after a stall.
fn next_due(due: f64, interval_s: f64, now: f64) -> f64 {
    let n = due + interval_s;
    if n <= now { now + interval_s } else { n }
}
