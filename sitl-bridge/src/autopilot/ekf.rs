//! The EKF origin and home, as ArduCopter gets them from its GPS, and the
//! periodic pre-arm report.
//!
//! ArduCopter's EKF3 starts in constant-position mode: it has an attitude and a
//! barometric height but no horizontal position, and no origin. Once the GPS
//! checks have passed for long enough (`NavEKF3_core::calcGpsGoodToAlign`, then
//! `readGpsData` sets the origin from the GPS fix) it sets the origin, and
//! `Copter::update_home_from_EKF` sets home to the current location while
//! disarmed. The issue this models measured the origin about 7.5 s after boot on
//! ArduCopter 4.7.0-dev SITL with default parameters ([`EKF_ORIGIN_DELAY_S`]).
//! Until then, as ArduCopter:
//!
//! - GLOBAL_POSITION_INT carries lat = lon = alt = 0 (`GCS_MAVLINK::
//!   send_global_position_int` ignores `ahrs.get_location`'s failure and sends the
//!   zero-initialised location) and `relative_alt` from the barometer
//!   (`AP_AHRS::get_relative_position_D_home` without home), ≈ 0 on the ground;
//! - LOCAL_POSITION_NED, HOME_POSITION and GPS_GLOBAL_ORIGIN are not sent (their
//!   senders return without an origin or home); MAV_CMD_REQUEST_MESSAGE for them
//!   is accepted and sends nothing;
//! - position_ok() is false: arming in a mode that needs a position is refused
//!   with "PreArm: Need Position Estimate", MAV_CMD_DO_SET_HOME fails;
//! - EKF_STATUS_REPORT shows constant-position mode.
//!
//! When the origin is set: STATUSTEXT "EKF3 IMU0 origin set", GPS_GLOBAL_ORIGIN
//! and HOME_POSITION to every channel (`AP_AHRS::set_home` sends MSG_HOME and
//! MSG_ORIGIN), and from then on MAVLink's local frame (LOCAL_POSITION_NED,
//! SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, POSITION_TARGET_LOCAL_NED,
//! HOME_POSITION's x/y/z) is NED from the origin.

use mavlink::dialects::ardupilotmega::{
    EKF_STATUS_REPORT_DATA, EkfStatusFlags as Ef, GPS_GLOBAL_ORIGIN_DATA, MavMessage, MavSeverity,
};
use nalgebra::Vector3;

use super::geo::{GeoPoint, deg_e7, geo_from_ned};
use super::{Autopilot, Dest, Outbox, statustext};

/// ArduCopter 4.7.0-dev SITL, default parameters: the EKF origin (and home) is
/// set this long after boot, seconds.
pub const EKF_ORIGIN_DELAY_S: f64 = 7.5;

/// ArduPilot's AP_Arming: pre-arm failures are shown 4 s after boot (its
/// `report_immediately`), then every PREARM_DISPLAY_PERIOD = 30 s while disarmed.
const PREARM_FIRST_S: f64 = 4.0;
const PREARM_PERIOD_S: f64 = 30.0;

#[derive(Debug, Clone, Copy)]
pub(crate) struct EkfState {
    /// Boot time after which the origin may be set (with a 3-D GPS fix), s.
    pub delay_s: f64,
    /// The EKF origin, once set.
    pub origin: Option<GeoPoint>,
    /// The origin in the internal frame (NED from the spawn point), metres;
    /// MAVLink local NED = internal − this.
    pub offset_ned_m: Vector3<f64>,
    /// Home has been set (from the EKF at the origin, or by DO_SET_HOME).
    pub home_set: bool,
    /// Next periodic pre-arm report, s since boot.
    next_prearm_s: f64,
}

impl EkfState {
    pub(crate) fn new(delay_s: f64) -> Self {
        Self {
            delay_s,
            origin: None,
            offset_ned_m: Vector3::zeros(),
            home_set: false,
            next_prearm_s: PREARM_FIRST_S,
        }
    }
}

impl Autopilot {
    /// Sets when the EKF origin may be set, seconds after boot (≥ 0; 0 = at the
    /// first 3-D fix). Only before the origin is set.
    pub fn set_ekf_origin_delay(&mut self, delay_s: f64) {
        if self.ekf.origin.is_none() && delay_s.is_finite() {
            self.ekf.delay_s = delay_s.max(0.0);
        }
    }

    /// The EKF origin, once set.
    pub fn ekf_origin(&self) -> Option<GeoPoint> {
        self.ekf.origin
    }

    /// Internal NED (from the spawn point) → MAVLink local NED (from the origin).
    pub(crate) fn local_of_internal(&self, p: &Vector3<f64>) -> Vector3<f64> {
        p - self.ekf.offset_ned_m
    }

    /// MAVLink local NED → internal NED; None without an origin.
    pub(crate) fn internal_of_local(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.ekf.origin.map(|_| p + self.ekf.offset_ned_m)
    }

    pub(super) fn update_ekf_origin(&mut self, out: &mut Outbox) {
        if self.ekf.origin.is_some() || self.now_s < self.ekf.delay_s || !self.gps_3d_ok() {
            return;
        }
        if !self.sensed.nav_ok {
            return;
        }
        let here_ned = self.sensed.nav.pos_ned_m;
        let here = geo_from_ned(&self.origin, &here_ned);
        self.ekf.origin = Some(here);
        self.ekf.offset_ned_m = here_ned;
        statustext(out, MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 origin set");
        if let Some(m) = self.gps_global_origin_msg() {
            out.push(Dest::AllChans, m);
        }
        if !self.armed && !self.ekf.home_set {
            self.home = here;
            self.ekf.home_set = true;
            self.refresh_config();
            out.push(Dest::AllChans, self.home_position_msg());
        }
    }

    /// ArduPilot's periodic pre-arm report: the first failing check as
    /// STATUSTEXT, 4 s after boot and every 30 s while disarmed.
    pub(super) fn update_prearm_report(&mut self, out: &mut Outbox) {
        if self.armed || self.now_s < self.ekf.next_prearm_s {
            return;
        }
        self.ekf.next_prearm_s = self.now_s + PREARM_PERIOD_S;
        if let Err(text) = self.arming_check(false) {
            statustext(out, MavSeverity::MAV_SEVERITY_CRITICAL, &text);
        }
    }

    pub(crate) fn gps_global_origin_msg(&self) -> Option<MavMessage> {
        let o = self.ekf.origin?;
        Some(MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: deg_e7(o.lat_deg),
            longitude: deg_e7(o.lon_deg),
            altitude: (o.alt_m * 1000.0).round() as i32,
        }))
    }

    /// EKF_STATUS_REPORT: constant-position mode (attitude, vertical velocity
    /// and height only) until the origin is set, then the flags of a healthy
    /// GPS-aided EKF3 (831 in ArduCopter SITL). Variances are test ratios, 0..1.
    pub(crate) fn ekf_status_msg(&self) -> MavMessage {
        let gps_aided = self.position_ok();
        let flags = if gps_aided {
            Ef::EKF_ATTITUDE
                | Ef::EKF_VELOCITY_HORIZ
                | Ef::EKF_VELOCITY_VERT
                | Ef::EKF_POS_HORIZ_REL
                | Ef::EKF_POS_HORIZ_ABS
                | Ef::EKF_POS_VERT_ABS
                | Ef::EKF_PRED_POS_HORIZ_REL
                | Ef::EKF_PRED_POS_HORIZ_ABS
        } else {
            Ef::EKF_ATTITUDE | Ef::EKF_VELOCITY_VERT | Ef::EKF_POS_VERT_ABS | Ef::EKF_CONST_POS_MODE
        };
        let ratio = if gps_aided { 0.05 } else { 0.0 };
        MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
            velocity_variance: ratio,
            pos_horiz_variance: ratio,
            pos_vert_variance: ratio,
            compass_variance: ratio,
            terrain_alt_variance: 0.0,
            flags,
        })
    }
}
