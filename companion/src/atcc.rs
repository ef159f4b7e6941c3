//! The ATCC (air traffic control code): each vehicle's identity, role and state on
//! the radio, carried in a stock MAVLink FOLLOW_TARGET (id 144) so that any GCS can
//! read the position.
//!
//! `custom_state` (u64) layout: bits 0–7 tier, 8–15 group, 16–23 follow tier,
//! 24–31 follow group (both 0xFF when following nobody), 32–39 flags, 40–47 the
//! beacon power in dBm as an i8; bits 48–63 are zero (ignored on reception, for
//! later additions).

use mavlink::dialects::ardupilotmega::{
    FOLLOW_TARGET_DATA, LOCAL_POSITION_NED_COV_DATA, MavEstimatorType,
};
use nalgebra::{Matrix3, Vector3};
use rf_model::geo::GeoPoint;
use rf_model::{IfcError, IfcId};

use crate::guidance::LeaderTrack;
use crate::guidance::frames::yaw_of_quaternion;

/// FOLLOW_TARGET est_capabilities bits always sent: position, velocity, attitude +
/// rates. [`CAP_ACC`] is added when the ATCC carries an acceleration.
pub const EST_CAPABILITIES: u8 = 1 | 2 | 8;
const CAP_POS: u8 = 1;
const CAP_VEL: u8 = 2;
/// est_capabilities bit 2: `acc` holds the sender's acceleration.
pub const CAP_ACC: u8 = 4;
const CAP_ATT: u8 = 8;
const NOBODY: u8 = 0xFF;

/// The state flags of an ATCC (custom_state bits 32–39).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct AtccFlags {
    /// bit 0: the beacon is transmitting.
    pub beacon_on: bool,
    /// bit 1: guidance is gps-only.
    pub gps_only: bool,
    /// bit 2: the leader is seen on the array.
    pub leader_seen: bool,
    /// bit 3: following (state Follow).
    pub following: bool,
    /// bit 4: holding (leader lost).
    pub holding: bool,
    /// bit 5: in failsafe.
    pub failsafe: bool,
    /// bit 6: `timestamp` is UNIX time in ms (the sender's autopilot's
    /// SYSTEM_TIME), at the instant of the position; clear: the sender's mission
    /// clock in ms (docs/autopilot-integration.md, "Time base").
    pub unix_time: bool,
    /// bit 7: the sender's vehicle is airborne (its autopilot's landed state, or
    /// more than 1 m above home).
    pub airborne: bool,
}

impl AtccFlags {
    /// The flag byte.
    pub fn bits(&self) -> u8 {
        [
            self.beacon_on,
            self.gps_only,
            self.leader_seen,
            self.following,
            self.holding,
            self.failsafe,
            self.unix_time,
            self.airborne,
        ]
        .iter()
        .enumerate()
        .fold(0, |acc, (i, &on)| acc | (u8::from(on) << i))
    }

    /// From the flag byte.
    pub fn from_bits(b: u8) -> Self {
        let bit = |i: u8| b & (1 << i) != 0;
        Self {
            beacon_on: bit(0),
            gps_only: bit(1),
            leader_seen: bit(2),
            following: bit(3),
            holding: bit(4),
            failsafe: bit(5),
            unix_time: bit(6),
            airborne: bit(7),
        }
    }
}

/// One vehicle's ATCC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Atcc {
    /// MAVLink system id of the sender (its vehicle's).
    pub sysid: u8,
    /// Its own identity (tier, group).
    pub ifc: IfcId,
    /// Whom it follows, if anyone.
    pub follow: Option<IfcId>,
    /// Its state.
    pub flags: AtccFlags,
    /// Its beacon power, dBm (whole dBm on the wire).
    pub beacon_power_dbm: i8,
    /// Position, altitude AMSL.
    pub pos: GeoPoint,
    /// Velocity NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Acceleration NED, m/s², measured on board (`acc`, est_capabilities bit 2);
    /// `None` = unknown.
    pub accel_ned_mss: Option<Vector3<f64>>,
    /// Attitude quaternion [w, x, y, z] (all zero = unknown).
    pub attitude_q: [f32; 4],
    /// Body rates (roll, pitch, yaw), rad/s.
    pub rates: [f32; 3],
    /// Position variance [σ²_n, σ²_e, σ²_d], m² (0 = unknown).
    pub pos_var: [f32; 3],
    /// When the position was valid: UNIX time in ms when `flags.unix_time`, else
    /// the sender's mission clock in ms.
    pub time_ms: u64,
}

/// Why a FOLLOW_TARGET is not a valid ATCC.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AtccError {
    /// est_capabilities lacks the position bit.
    #[error(
        "FOLLOW_TARGET from system {sysid} has no position (est_capabilities {caps:#x}, expected bit 0 set)"
    )]
    NoPosition { sysid: u8, caps: u8 },
    /// Latitude and longitude both 0: an autopilot without a position yet (ArduPilot
    /// streams zeros until its EKF has an origin). No sender may broadcast it.
    #[error("FOLLOW_TARGET from system {sysid} is at 0°, 0° (a vehicle without a position yet)")]
    NoFix { sysid: u8 },
    /// Latitude/longitude outside ±90°/±180°.
    #[error("FOLLOW_TARGET from system {sysid}: lat {lat} / lon {lon} degE7 is off the globe")]
    OffGlobe { sysid: u8, lat: i32, lon: i32 },
    /// A field is NaN or infinite.
    #[error("FOLLOW_TARGET from system {sysid}: {field} is not finite")]
    NotFinite { sysid: u8, field: &'static str },
    /// The sender's tier/group has no code.
    #[error("FOLLOW_TARGET from system {sysid}: own IFC: {source}")]
    BadIfc {
        sysid: u8,
        #[source]
        source: IfcError,
    },
    /// The followed tier/group has no code (and is not 0xFF/0xFF).
    #[error("FOLLOW_TARGET from system {sysid}: followed IFC: {source}")]
    BadFollow {
        sysid: u8,
        #[source]
        source: IfcError,
    },
}

impl Atcc {
    /// The FOLLOW_TARGET carrying this ATCC (est_capabilities = pos, vel, att, and
    /// acc when the acceleration is known; acc = 0 otherwise). Non-finite values go
    /// out as 0 (unknown), never as NaN; a non-finite acceleration is not sent.
    pub fn to_follow_target(&self) -> FOLLOW_TARGET_DATA {
        let (ft, fg) = self.follow.map_or((NOBODY, NOBODY), |f| (f.tier, f.group));
        let custom_state = u64::from(self.ifc.tier)
            | u64::from(self.ifc.group) << 8
            | u64::from(ft) << 16
            | u64::from(fg) << 24
            | u64::from(self.flags.bits()) << 32
            | u64::from(self.beacon_power_dbm as u8) << 40;
        let f = |v: f64| if v.is_finite() { v as f32 } else { 0.0 };
        let clean = |v: f32| if v.is_finite() { v } else { 0.0 };
        let deg_e7 = |d: f64, lim: f64| {
            if d.is_finite() {
                (d.clamp(-lim, lim) * 1e7).round() as i32
            } else {
                0
            }
        };
        let acc = self
            .accel_ned_mss
            .map(|a| a.map(|v| v as f32))
            .filter(|a| a.iter().all(|v| v.is_finite()));
        FOLLOW_TARGET_DATA {
            timestamp: self.time_ms,
            custom_state,
            lat: deg_e7(self.pos.lat_deg, 90.0),
            lon: deg_e7(self.pos.lon_deg, 180.0),
            alt: f(self.pos.alt_m),
            vel: [
                f(self.vel_ned_mps.x),
                f(self.vel_ned_mps.y),
                f(self.vel_ned_mps.z),
            ],
            acc: acc.map_or([0.0; 3], |a| [a.x, a.y, a.z]),
            attitude_q: self.attitude_q.map(clean),
            rates: self.rates.map(clean),
            position_cov: self.pos_var.map(clean),
            est_capabilities: EST_CAPABILITIES | if acc.is_some() { CAP_ACC } else { 0 },
        }
    }

    /// The ATCC in a FOLLOW_TARGET from system `sysid`. Missing velocity or attitude
    /// (per est_capabilities) read as zero (unknown), a missing acceleration as
    /// `None`.
    pub fn from_follow_target(sysid: u8, m: &FOLLOW_TARGET_DATA) -> Result<Atcc, AtccError> {
        if m.est_capabilities & CAP_POS == 0 {
            return Err(AtccError::NoPosition {
                sysid,
                caps: m.est_capabilities,
            });
        }
        if m.lat == 0 && m.lon == 0 {
            return Err(AtccError::NoFix { sysid });
        }
        if m.lat.unsigned_abs() > 900_000_000 || m.lon.unsigned_abs() > 1_800_000_000 {
            return Err(AtccError::OffGlobe {
                sysid,
                lat: m.lat,
                lon: m.lon,
            });
        }
        let finite = |field: &'static str, v: &[f32]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(AtccError::NotFinite { sysid, field })
            }
        };
        finite("alt", &[m.alt])?;
        let has_vel = m.est_capabilities & CAP_VEL != 0;
        let has_att = m.est_capabilities & CAP_ATT != 0;
        let has_acc = m.est_capabilities & CAP_ACC != 0;
        if has_vel {
            finite("vel", &m.vel)?;
        }
        if has_acc {
            finite("acc", &m.acc)?;
        }
        if has_att {
            finite("attitude_q", &m.attitude_q)?;
            finite("rates", &m.rates)?;
        }
        finite("position_cov", &m.position_cov)?;
        let cs = m.custom_state;
        let byte = |i: u32| (cs >> (8 * i)) as u8;
        let ifc =
            IfcId::new(byte(0), byte(1)).map_err(|source| AtccError::BadIfc { sysid, source })?;
        let follow = match (byte(2), byte(3)) {
            (NOBODY, NOBODY) => None,
            (t, g) => {
                Some(IfcId::new(t, g).map_err(|source| AtccError::BadFollow { sysid, source })?)
            }
        };
        Ok(Atcc {
            sysid,
            ifc,
            follow,
            flags: AtccFlags::from_bits(byte(4)),
            beacon_power_dbm: byte(5) as i8,
            pos: GeoPoint::new(
                f64::from(m.lat) * 1e-7,
                f64::from(m.lon) * 1e-7,
                f64::from(m.alt),
            ),
            vel_ned_mps: if has_vel {
                Vector3::new(
                    f64::from(m.vel[0]),
                    f64::from(m.vel[1]),
                    f64::from(m.vel[2]),
                )
            } else {
                Vector3::zeros()
            },
            accel_ned_mss: has_acc.then(|| {
                Vector3::new(
                    f64::from(m.acc[0]),
                    f64::from(m.acc[1]),
                    f64::from(m.acc[2]),
                )
            }),
            attitude_q: if has_att { m.attitude_q } else { [0.0; 4] },
            rates: if has_att { m.rates } else { [0.0; 3] },
            pos_var: m.position_cov,
            time_ms: m.timestamp,
        })
    }

    /// Heading from the attitude, degrees [0, 360); `None` when the attitude is
    /// unknown.
    pub fn yaw_deg(&self) -> Option<f64> {
        yaw_of_quaternion(self.attitude_q).map(|y| rf_model::geometry::wrap_deg_360(y.to_degrees()))
    }

    /// The leader track guidance uses, received at `receive_time_s` (own clock).
    /// Without attitude the heading is the course over ground (north when slower
    /// than 0.5 m/s).
    pub fn leader_track(&self, receive_time_s: f64) -> LeaderTrack {
        let v = self.vel_ned_mps;
        let yaw_deg = self.yaw_deg().unwrap_or_else(|| {
            if v.x.hypot(v.y) > 0.5 {
                rf_model::geometry::wrap_deg_360(v.y.atan2(v.x).to_degrees())
            } else {
                0.0
            }
        });
        LeaderTrack {
            pos: self.pos,
            vel_ned_mps: v,
            accel_ned_mss: self.accel_ned_mss,
            yaw_deg,
            sender_time_s: self.time_ms as f64 * 1e-3,
            receive_time_s,
            beacon_power_dbm: f64::from(self.beacon_power_dbm),
        }
    }
}

/// A follower's position relative to its leader as its array measured it (the
/// fused relative vector of docs/guidance.md §A), broadcast after each ATCC in a
/// stock LOCAL_POSITION_NED_COV (id 64) whose local frame has its origin at the
/// sender's leader (the one its ATCC names) and NED axes: x, y, z the sender's
/// position from the leader, vx, vy, vz its velocity relative to the leader's, the
/// covariance's position block (indices 0, 1, 2, 9, 10, 17 of the upper triangle)
/// the position's covariance; the other covariance entries are 0 (not
/// estimated), acceleration NaN (unknown), estimator type UNKNOWN.
///
/// Two followers of one leader hold their relative position this way to the
/// array's accuracy (centimetres across the line of sight), not to the GPS's
/// (both receivers' private errors, 0.6 m per axis): that is what keeps 2 m slots
/// apart in truth (docs/guidance.md §B).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderRelative {
    /// The sender's position from its leader, NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// The sender's velocity relative to its leader's, NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Covariance of `pos_ned_m`, NED, m².
    pub cov_ned_m2: Matrix3<f64>,
    /// The stamp of the ATCC it goes with (same time base), ms.
    pub time_ms: u64,
}

/// Why a LOCAL_POSITION_NED_COV is not a usable [`LeaderRelative`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LeaderRelativeError {
    /// Position, velocity or covariance not finite.
    #[error("LOCAL_POSITION_NED_COV from system {sysid}: {field} is not finite")]
    NotFinite { sysid: u8, field: &'static str },
    /// Farther than any formation slot, or faster than any vehicle.
    #[error("LOCAL_POSITION_NED_COV from system {sysid}: {field} {value:.1} is out of range")]
    OutOfRange {
        sysid: u8,
        field: &'static str,
        value: f64,
    },
    /// The covariance is not symmetric positive semi-definite.
    #[error("LOCAL_POSITION_NED_COV from system {sysid}: the position covariance is not positive")]
    BadCovariance { sysid: u8 },
}

/// Farthest a follower's reported position from its leader may be, m.
const MAX_LEADER_RELATIVE_M: f64 = 1000.0;
/// Fastest relative velocity taken, m/s.
const MAX_RELATIVE_SPEED_MPS: f64 = 100.0;
/// Position-block indices of the 9 × 9 upper triangle, row-major: xx, xy, xz, yy,
/// yz, zz.
const COV_INDEX: [usize; 6] = [0, 1, 2, 9, 10, 17];

impl LeaderRelative {
    /// The LOCAL_POSITION_NED_COV carrying it.
    pub fn to_local_position_ned_cov(&self) -> LOCAL_POSITION_NED_COV_DATA {
        let f = |v: f64| if v.is_finite() { v as f32 } else { 0.0 };
        let c = &self.cov_ned_m2;
        let mut covariance = [0.0f32; 45];
        let entries = [
            c[(0, 0)],
            c[(0, 1)],
            c[(0, 2)],
            c[(1, 1)],
            c[(1, 2)],
            c[(2, 2)],
        ];
        for (i, v) in COV_INDEX.iter().zip(entries) {
            covariance[*i] = f(v);
        }
        LOCAL_POSITION_NED_COV_DATA {
            time_usec: self.time_ms.saturating_mul(1000),
            x: f(self.pos_ned_m.x),
            y: f(self.pos_ned_m.y),
            z: f(self.pos_ned_m.z),
            vx: f(self.vel_ned_mps.x),
            vy: f(self.vel_ned_mps.y),
            vz: f(self.vel_ned_mps.z),
            ax: f32::NAN,
            ay: f32::NAN,
            az: f32::NAN,
            covariance,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN,
        }
    }

    /// From a LOCAL_POSITION_NED_COV of system `sysid`, checked.
    pub fn from_local_position_ned_cov(
        sysid: u8,
        m: &LOCAL_POSITION_NED_COV_DATA,
    ) -> Result<Self, LeaderRelativeError> {
        let v3 = |a: f32, b: f32, c: f32| Vector3::new(f64::from(a), f64::from(b), f64::from(c));
        let pos = v3(m.x, m.y, m.z);
        let vel = v3(m.vx, m.vy, m.vz);
        let cov_at = |i: usize| f64::from(m.covariance[COV_INDEX[i]]);
        #[rustfmt::skip]
        let cov = Matrix3::new(
            cov_at(0), cov_at(1), cov_at(2),
            cov_at(1), cov_at(3), cov_at(4),
            cov_at(2), cov_at(4), cov_at(5),
        );
        for (field, ok) in [
            ("position", pos.iter().all(|v| v.is_finite())),
            ("velocity", vel.iter().all(|v| v.is_finite())),
            ("covariance", cov.iter().all(|v| v.is_finite())),
        ] {
            if !ok {
                return Err(LeaderRelativeError::NotFinite { sysid, field });
            }
        }
        if pos.norm() > MAX_LEADER_RELATIVE_M {
            return Err(LeaderRelativeError::OutOfRange {
                sysid,
                field: "position",
                value: pos.norm(),
            });
        }
        if vel.norm() > MAX_RELATIVE_SPEED_MPS {
            return Err(LeaderRelativeError::OutOfRange {
                sysid,
                field: "velocity",
                value: vel.norm(),
            });
        }
        // Positive definite (a zero covariance claims certainty no array has).
        if cov.cholesky().is_none() {
            return Err(LeaderRelativeError::BadCovariance { sysid });
        }
        Ok(Self {
            pos_ned_m: pos,
            vel_ned_mps: vel,
            cov_ned_m2: cov,
            time_ms: m.time_usec / 1000,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::guidance::frames::quaternion_of_euler;

    fn sample() -> Atcc {
        Atcc {
            sysid: 3,
            ifc: IfcId::new(3, 2).expect("valid"),
            follow: Some(IfcId::new(2, 2).expect("valid")),
            flags: AtccFlags {
                beacon_on: true,
                leader_seen: true,
                following: true,
                ..AtccFlags::default()
            },
            beacon_power_dbm: -7,
            pos: GeoPoint::new(-35.363_261_9, 149.165_230_1, 612.5),
            vel_ned_mps: Vector3::new(5.0, -0.25, 0.5),
            accel_ned_mss: Some(Vector3::new(-2.5, 0.75, -0.125)),
            attitude_q: quaternion_of_euler(0.02, -0.1, 120f64.to_radians()),
            rates: [0.01, -0.02, 0.3],
            pos_var: [0.5, 0.5, 1.2],
            time_ms: 123_456,
        }
    }

    #[test]
    fn custom_state_layout() {
        let m = sample().to_follow_target();
        // tier 3, group 2, follows 2.2, flags 0b1101, power −7 dBm = 0xF9.
        assert_eq!(m.custom_state, 0x0000_F90D_0202_0203);
        // pos, vel, acc, att.
        assert_eq!(m.est_capabilities, 15);
        assert_eq!(m.acc, [-2.5, 0.75, -0.125]);
        let unknown = Atcc {
            accel_ned_mss: None,
            ..sample()
        }
        .to_follow_target();
        assert_eq!((unknown.est_capabilities, unknown.acc), (11, [0.0; 3]));
        let nan = Atcc {
            accel_ned_mss: Some(Vector3::new(0.0, f64::NAN, 0.0)),
            ..sample()
        }
        .to_follow_target();
        assert_eq!((nan.est_capabilities, nan.acc), (11, [0.0; 3]));
        let nobody = Atcc {
            follow: None,
            ifc: IfcId::SWARM_LEADER,
            flags: AtccFlags::default(),
            beacon_power_dbm: 0,
            ..sample()
        };
        assert_eq!(nobody.to_follow_target().custom_state, 0xFFFF_0001);
    }

    #[test]
    fn round_trip() {
        let a = sample();
        let m = a.to_follow_target();
        let b = Atcc::from_follow_target(3, &m).expect("valid");
        assert_eq!(b.ifc, a.ifc);
        assert_eq!(b.follow, a.follow);
        assert_eq!(b.flags, a.flags);
        assert_eq!(b.beacon_power_dbm, -7);
        assert_eq!(b.time_ms, 123_456);
        // degE7 is 1.1 cm; altitude and velocity go as f32.
        assert!((b.pos.lat_deg - a.pos.lat_deg).abs() < 1e-7);
        assert!((b.pos.lon_deg - a.pos.lon_deg).abs() < 1e-7);
        assert!((b.pos.alt_m - 612.5).abs() < 1e-4);
        assert!((b.vel_ned_mps - a.vel_ned_mps).norm() < 1e-6);
        assert_eq!(b.accel_ned_mss, a.accel_ned_mss);
        assert!((b.yaw_deg().expect("attitude") - 120.0).abs() < 1e-3);
        for bits in 0..=255u8 {
            assert_eq!(AtccFlags::from_bits(bits).bits(), bits);
        }
        let t = b.leader_track(124.0);
        assert!((t.sender_time_s - 123.456).abs() < 1e-9 && t.beacon_power_dbm == -7.0);
        assert_eq!(t.accel_ned_mss, Some(Vector3::new(-2.5, 0.75, -0.125)));
        // Without the acc bit the field is unknown, whatever it holds.
        let mut m = a.to_follow_target();
        m.est_capabilities &= !CAP_ACC;
        let c = Atcc::from_follow_target(3, &m).expect("valid");
        assert_eq!(
            (c.accel_ned_mss, c.leader_track(0.0).accel_ned_mss),
            (None, None)
        );
        assert!((t.yaw_deg - 120.0).abs() < 1e-3);
    }

    #[test]
    fn refusals() {
        let good = sample().to_follow_target();
        let mut m = good.clone();
        m.custom_state = (m.custom_state & !0xFFFF) | 0x11_01; // 1.17
        let e = Atcc::from_follow_target(3, &m).unwrap_err();
        assert!(matches!(e, AtccError::BadIfc { sysid: 3, .. }), "{e}");
        assert!(e.to_string().contains("IFC 1.17 has no code"), "{e}");
        let mut m = good.clone();
        m.custom_state = (m.custom_state & !0xFFFF_0000) | 0x00FF_0000; // follow 255.0
        assert!(matches!(
            Atcc::from_follow_target(3, &m),
            Err(AtccError::BadFollow { .. })
        ));
        let mut m = good.clone();
        m.vel[1] = f32::NAN;
        let e = Atcc::from_follow_target(3, &m).unwrap_err();
        assert_eq!(
            e,
            AtccError::NotFinite {
                sysid: 3,
                field: "vel"
            }
        );
        assert_eq!(
            e.to_string(),
            "FOLLOW_TARGET from system 3: vel is not finite"
        );
        let mut m = good.clone();
        m.acc[2] = f32::INFINITY;
        assert!(matches!(
            Atcc::from_follow_target(3, &m),
            Err(AtccError::NotFinite { field: "acc", .. })
        ));
        let mut m = good.clone();
        m.alt = f32::INFINITY;
        assert!(matches!(
            Atcc::from_follow_target(3, &m),
            Err(AtccError::NotFinite { field: "alt", .. })
        ));
        let mut m = good.clone();
        m.lat = 900_000_001;
        assert!(matches!(
            Atcc::from_follow_target(3, &m),
            Err(AtccError::OffGlobe { .. })
        ));
        let mut m = good.clone();
        (m.lat, m.lon, m.alt) = (0, 0, 0.0);
        let e = Atcc::from_follow_target(3, &m).unwrap_err();
        assert_eq!(e, AtccError::NoFix { sysid: 3 });
        assert!(e.to_string().contains("0°, 0°"), "{e}");
        let mut m = good.clone();
        m.est_capabilities = 0;
        assert!(matches!(
            Atcc::from_follow_target(3, &m),
            Err(AtccError::NoPosition { .. })
        ));
    }

    #[test]
    fn unknown_attitude_heads_along_the_track() {
        let mut m = sample().to_follow_target();
        m.est_capabilities = CAP_POS | CAP_VEL;
        m.vel = [0.0, -3.0, 0.0]; // flying west
        let a = Atcc::from_follow_target(3, &m).expect("valid");
        assert_eq!(a.yaw_deg(), None);
        assert!((a.leader_track(0.0).yaw_deg - 270.0).abs() < 1e-9);
    }

    #[test]
    fn a_leader_relative_position_round_trips_and_bad_ones_are_refused() {
        #[rustfmt::skip]
        let cov = Matrix3::new(
            0.09, 0.01, 0.0,
            0.01, 0.04, 0.002,
            0.0, 0.002, 0.25,
        );
        let rel = LeaderRelative {
            pos_ned_m: Vector3::new(-3.0, 1.0, 0.25),
            vel_ned_mps: Vector3::new(0.5, -0.25, 0.0),
            cov_ned_m2: cov,
            time_ms: 123_456,
        };
        let m = rel.to_local_position_ned_cov();
        assert_eq!(m.time_usec, 123_456_000);
        assert!(m.ax.is_nan(), "acceleration goes out unknown");
        let back = LeaderRelative::from_local_position_ned_cov(4, &m).expect("valid");
        assert_eq!(back.time_ms, rel.time_ms);
        assert!((back.pos_ned_m - rel.pos_ned_m).norm() < 1e-6);
        assert!((back.vel_ned_mps - rel.vel_ned_mps).norm() < 1e-6);
        assert!((back.cov_ned_m2 - cov).norm() < 1e-7);

        let mut bad = m.clone();
        bad.y = f32::NAN;
        assert_eq!(
            LeaderRelative::from_local_position_ned_cov(4, &bad),
            Err(LeaderRelativeError::NotFinite {
                sysid: 4,
                field: "position"
            })
        );
        let mut bad = m.clone();
        bad.x = 5000.0;
        let e = LeaderRelative::from_local_position_ned_cov(4, &bad).unwrap_err();
        assert!(
            e.to_string().contains("position 5000.0 is out of range"),
            "{e}"
        );
        let mut bad = m.clone();
        bad.covariance = [0.0; 45];
        assert_eq!(
            LeaderRelative::from_local_position_ned_cov(4, &bad),
            Err(LeaderRelativeError::BadCovariance { sysid: 4 })
        );
    }
}
