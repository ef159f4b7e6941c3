//! The setpoint as SET_POSITION_TARGET_LOCAL_NED (the default) or
//! SET_POSITION_TARGET_GLOBAL_INT, in a form ArduCopter accepts.
//!
//! ArduCopter (ArduCopter/GCS_MAVLink_Copter.cpp) flies both with position and
//! velocity used as `set_destination_posvel…`, but only LOCAL_NED passes the
//! acceleration on (`set_destination_posvelaccel`); GLOBAL_INT's handler calls
//! `set_destination_posvel` and drops it. LOCAL_NED's x, y, z are metres north,
//! east, down from the EKF origin (the GPS_GLOBAL_ORIGIN it reports).

use mavlink::dialects::ardupilotmega::{
    MavFrame, PositionTargetTypemask as Tm, SET_POSITION_TARGET_GLOBAL_INT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use rf_model::geo::LocalFrame;

use super::Setpoint;

/// Which SET_POSITION_TARGET message carries the setpoints (FOLL_SP_FRAME).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SetpointFrame {
    /// SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED from the EKF origin
    /// (FOLL_SP_FRAME 0): position, velocity and acceleration all flown.
    #[default]
    LocalNed,
    /// SET_POSITION_TARGET_GLOBAL_INT, altitude AMSL (FOLL_SP_FRAME 1): ArduCopter
    /// ignores its acceleration.
    GlobalInt,
}

impl SetpointFrame {
    /// From the FOLL_SP_FRAME value.
    pub fn from_param(v: f32) -> Option<Self> {
        match v {
            0.0 => Some(Self::LocalNed),
            1.0 => Some(Self::GlobalInt),
            _ => None,
        }
    }

    /// The FOLL_SP_FRAME value.
    pub fn param(self) -> f32 {
        match self {
            Self::LocalNed => 0.0,
            Self::GlobalInt => 1.0,
        }
    }

    /// The message's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::LocalNed => "SET_POSITION_TARGET_LOCAL_NED",
            Self::GlobalInt => "SET_POSITION_TARGET_GLOBAL_INT",
        }
    }
}

/// Position + velocity + acceleration + yaw used; yaw rate ignored (2048). All three
/// groups are used whole: ArduCopter reads a partly ignored group as used and
/// refuses the mix, and takes position, velocity and acceleration together as
/// `set_destination_posvelaccel` (a zero acceleration is a valid feed-forward).
pub const SETPOINT_TYPE_MASK: Tm = Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;

/// The message for `sp` in MAV_FRAME_GLOBAL_INT (altitude AMSL), yaw in radians in
/// (−π, π]. `None` when any value is not finite or the position is off the globe,
/// so that the autopilot never sees a setpoint it would refuse (ArduCopter stops the
/// vehicle on an invalid one).
pub fn setpoint_message(
    sp: &Setpoint,
    target_system: u8,
    target_component: u8,
    time_boot_ms: u32,
) -> Option<SET_POSITION_TARGET_GLOBAL_INT_DATA> {
    let finite = [sp.pos.lat_deg, sp.pos.lon_deg, sp.pos.alt_m, sp.yaw_deg]
        .iter()
        .chain(sp.vel_ned_mps.iter())
        .chain(sp.accel_ned_mss.iter())
        .all(|v| v.is_finite());
    if !finite || sp.pos.lat_deg.abs() > 90.0 || sp.pos.lon_deg.abs() > 180.0 {
        return None;
    }
    let yaw = sp.yaw_deg.to_radians();
    let yaw = match yaw.rem_euclid(std::f64::consts::TAU) {
        w if w > std::f64::consts::PI => w - std::f64::consts::TAU,
        w => w,
    };
    let alt = sp.pos.alt_m as f32;
    let vel = sp.vel_ned_mps.map(|v| v as f32);
    let acc = sp.accel_ned_mss.map(|v| v as f32);
    if !alt.is_finite() || !vel.iter().chain(acc.iter()).all(|v| v.is_finite()) {
        return None;
    }
    Some(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms,
        lat_int: (sp.pos.lat_deg * 1e7).round() as i32,
        lon_int: (sp.pos.lon_deg * 1e7).round() as i32,
        alt,
        vx: vel.x,
        vy: vel.y,
        vz: vel.z,
        afx: acc.x,
        afy: acc.y,
        afz: acc.z,
        yaw: yaw as f32,
        yaw_rate: 0.0,
        type_mask: SETPOINT_TYPE_MASK,
        target_system,
        target_component,
        // ArduCopter takes GLOBAL_INT (AMSL) as GLOBAL; the
        // dialect marks it superseded by GLOBAL, which means the same.
        #[allow(deprecated)]
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
    })
}

/// The message for `sp` in MAV_FRAME_LOCAL_NED: x, y, z in metres north, east and
/// down from `origin` (the autopilot's EKF origin), yaw in radians in (−π, π], the
/// same type mask. `None` for any non-finite value.
pub fn setpoint_message_local_ned(
    sp: &Setpoint,
    origin: &LocalFrame,
    target_system: u8,
    target_component: u8,
    time_boot_ms: u32,
) -> Option<SET_POSITION_TARGET_LOCAL_NED_DATA> {
    let g = setpoint_message(sp, target_system, target_component, time_boot_ms)?;
    let ned = origin.ned_of(&sp.pos).map(|v| v as f32);
    if !ned.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: ned.x,
        y: ned.y,
        z: ned.z,
        vx: g.vx,
        vy: g.vy,
        vz: g.vz,
        afx: g.afx,
        afy: g.afy,
        afz: g.afz,
        yaw: g.yaw,
        yaw_rate: 0.0,
        type_mask: SETPOINT_TYPE_MASK,
        target_system,
        target_component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rf_model::geo::GeoPoint;

    fn sp() -> Setpoint {
        Setpoint {
            pos: GeoPoint::new(-35.363_261_4, 149.165_230_6, 604.25),
            vel_ned_mps: Vector3::new(5.0, -0.5, 0.25),
            accel_ned_mss: Vector3::new(-2.5, 0.75, -0.125),
            yaw_deg: 270.0,
        }
    }

    #[test]
    fn the_type_mask_uses_position_velocity_acceleration_and_yaw() {
        // Bits: 0-2 position, 3-5 velocity, 6-8 acceleration, 9 force, 10 yaw,
        // 11 yaw rate (MAVLink POSITION_TARGET_TYPEMASK).
        assert_eq!(SETPOINT_TYPE_MASK.bits(), 0b1000_0000_0000);
        assert_eq!(SETPOINT_TYPE_MASK.bits(), 2048);
        let m = setpoint_message(&sp(), 2, 1, 1234).expect("valid");
        assert!(
            m.type_mask
                .contains(Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        );
        for used in [
            Tm::POSITION_TARGET_TYPEMASK_X_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_FORCE_SET,
        ] {
            assert!(!m.type_mask.contains(used), "{used:?} must not be set");
        }
        #[allow(deprecated)]
        let global_int = MavFrame::MAV_FRAME_GLOBAL_INT;
        assert_eq!(m.coordinate_frame, global_int);
        assert_eq!(
            (m.target_system, m.target_component, m.time_boot_ms),
            (2, 1, 1234)
        );
    }

    #[test]
    fn fields_carry_the_setpoint() {
        let m = setpoint_message(&sp(), 2, 1, 0).expect("valid");
        assert_eq!(m.lat_int, -353_632_614);
        assert_eq!(m.lon_int, 1_491_652_306);
        assert!((m.alt - 604.25).abs() < 1e-4);
        assert_eq!((m.vx, m.vy, m.vz), (5.0, -0.5, 0.25));
        assert_eq!((m.afx, m.afy, m.afz), (-2.5, 0.75, -0.125));
        // 270° is −90° in MAVLink's radians.
        assert!(
            (f64::from(m.yaw) + std::f64::consts::FRAC_PI_2).abs() < 1e-6,
            "{}",
            m.yaw
        );
        let north = Setpoint {
            yaw_deg: 360.0,
            ..sp()
        };
        assert!(setpoint_message(&north, 2, 1, 0).expect("valid").yaw.abs() < 1e-6);
        let south = Setpoint {
            yaw_deg: 180.0,
            ..sp()
        };
        let y = setpoint_message(&south, 2, 1, 0).expect("valid").yaw;
        assert!((f64::from(y) - std::f64::consts::PI).abs() < 1e-6, "{y}");
    }

    #[test]
    fn local_ned_is_metres_from_the_origin_with_the_acceleration() {
        let origin = LocalFrame::new(GeoPoint::new(-35.363_261_4, 149.165_230_6, 584.0));
        let p = origin.geo_of(&Vector3::new(12.5, -3.25, -20.25));
        let s = Setpoint { pos: p, ..sp() };
        let m = setpoint_message_local_ned(&s, &origin, 2, 1, 99).expect("valid");
        assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(m.type_mask, SETPOINT_TYPE_MASK);
        assert!(
            (m.x - 12.5).abs() < 1e-3 && (m.y + 3.25).abs() < 1e-3,
            "{m:?}"
        );
        // Down: 20.25 m above the origin.
        assert!((m.z + 20.25).abs() < 1e-3, "{}", m.z);
        assert_eq!((m.vx, m.vy, m.vz), (5.0, -0.5, 0.25));
        assert_eq!((m.afx, m.afy, m.afz), (-2.5, 0.75, -0.125));
        assert!((f64::from(m.yaw) + std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(
            (m.target_system, m.target_component, m.time_boot_ms),
            (2, 1, 99)
        );
        let mut bad = s;
        bad.accel_ned_mss.y = f64::NAN;
        assert!(setpoint_message_local_ned(&bad, &origin, 2, 1, 0).is_none());
        assert_eq!(
            SetpointFrame::from_param(1.0),
            Some(SetpointFrame::GlobalInt)
        );
        assert_eq!(SetpointFrame::from_param(0.5), None);
        assert_eq!(SetpointFrame::default().param(), 0.0);
    }

    #[test]
    fn non_finite_or_off_globe_setpoints_are_refused() {
        let mut bad = sp();
        bad.vel_ned_mps.y = f64::NAN;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.pos.alt_m = f64::INFINITY;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.yaw_deg = f64::NAN;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.pos.lat_deg = 91.0;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.vel_ned_mps.x = 1e300; // finite in f64, infinite as f32
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.accel_ned_mss.z = f64::NAN;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
        let mut bad = sp();
        bad.accel_ned_mss.x = -1e300;
        assert!(setpoint_message(&bad, 1, 1, 0).is_none());
    }
}
