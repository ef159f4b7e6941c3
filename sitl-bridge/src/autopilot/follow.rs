//! FOLLOW (mode 23): ArduPilot's own follow, after `libraries/AP_Follow/AP_Follow.cpp`
//! and `ArduCopter/mode_follow.cpp` (the velocity form of ArduCopter 4.0–4.5):
//!
//! - The lead vehicle is FOLL_SYSID (0: the first vehicle heard, forgotten after
//!   10 s of silence). Its position comes from GLOBAL_POSITION_INT (altitude
//!   above home with FOLL_ALT_TYPE 1, above mean sea level with 0; a message
//!   with lat = lon = 0 is ignored) or FOLLOW_TARGET (altitude above mean sea
//!   level), as `AP_Follow::handle_msg`; the heading from GLOBAL_POSITION_INT.hdg.
//!   The estimate is the last report moved on by its velocity, and is dropped 3 s
//!   after the last report (`AP_FOLLOW_TIMEOUT_MS`).
//! - A lead further than FOLL_DIST_MAX is ignored. FOLL_OFS_X/Y/Z (north, east,
//!   down, or forward, right, down of the lead's heading with FOLL_OFS_TYPE 1)
//!   place the follower; all three zero means "keep the offset the follower had
//!   when it first saw the lead" (`init_offsets_if_required`, with the sign of
//!   ArduPilot 4.1 and later: the follower stays where it is relative to the
//!   lead), cleared again when the mode is left.
//! - The demand is a velocity: the lead's velocity plus FOLL_POS_P × the
//!   distance to the offset point, scaled to WPNAV_SPEED horizontally, limited
//!   to WPNAV_SPEED_UP / _DN vertically, and slowed near the point as
//!   `AC_Avoid::limit_velocity` with half the acceleration limits, flown by
//!   GUIDED's velocity controller. Yaw per FOLL_YAW_BEHAVE.
//! - Without a lead the demand is zero: the vehicle stops and holds.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{FOLLOW_TARGET_DATA, GLOBAL_POSITION_INT_DATA};
use nalgebra::Vector3;

use super::geo::{GeoPoint, ned_from_geo};
use super::modes::NavCtx;
use super::{Autopilot, Outbox};
use crate::control::shaping::sqrt_controller;
use crate::control::{ControlTarget, YawTarget};

/// The estimate is dropped this long after the last report, s.
const TIMEOUT_S: f64 = 3.0;
/// With FOLL_SYSID 0 the lead is forgotten after this long without a report, s.
const SYSID_TIMEOUT_S: f64 = 10.0;
/// Horizontal position gain of the slow-down near the point (PSC_POSXY_P's
/// default), 1/s.
const SLOWDOWN_P_XY: f64 = 1.0;
/// Vertical position gain of the slow-down (PSC_POSZ_P's default), 1/s.
const SLOWDOWN_P_Z: f64 = 1.0;
/// Vertical acceleration limit of the slow-down (WPNAV_ACCEL_Z's default), m/s².
const ACCEL_Z_MSS: f64 = 1.0;

/// What the follower knows of its lead.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FollowState {
    /// The system followed (FOLL_SYSID, or the first heard when that is 0).
    sysid_to_follow: u8,
    /// Last reported position, internal NED frame, and its time.
    target_ned_m: Option<(Vector3<f64>, f64)>,
    target_vel_ned_mps: Vector3<f64>,
    /// Last reported heading, radians, and its time.
    heading: Option<(f64, f64)>,
    /// Offsets taken from the geometry when FOLL_OFS_* are all zero.
    auto_offset_ned_m: Option<Vector3<f64>>,
    /// Reports taken from the lead since boot.
    pub reports: u64,
}

/// What FOLLOW flies towards this step.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// Follower → lead, metres NED.
    dist_ned_m: Vector3<f64>,
    /// Follower → lead + offset, metres NED.
    dist_offs_ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
}

impl Autopilot {
    fn follow_enabled(&self) -> bool {
        self.param("FOLL_ENABLE") >= 0.5
    }

    /// The lead's GLOBAL_POSITION_INT (`AP_Follow::handle_msg`).
    pub(super) fn follow_handle_global_position(
        &mut self,
        header: &MavHeader,
        m: &GLOBAL_POSITION_INT_DATA,
    ) {
        if !self.follow_accepts(header) || (m.lat == 0 && m.lon == 0) {
            return;
        }
        let relative = self.param("FOLL_ALT_TYPE") >= 0.5;
        let alt_m = if relative {
            self.home.alt_m + f64::from(m.relative_alt) * 1e-3
        } else {
            f64::from(m.alt) * 1e-3
        };
        let vel = Vector3::new(f64::from(m.vx), f64::from(m.vy), f64::from(m.vz)) * 0.01;
        let heading = (m.hdg <= 36000).then(|| f64::from(m.hdg).to_radians() * 0.01);
        self.follow_take(m.lat, m.lon, alt_m, vel, heading);
    }

    /// The lead's FOLLOW_TARGET (altitude above mean sea level).
    pub(super) fn follow_handle_follow_target(
        &mut self,
        header: &MavHeader,
        m: &FOLLOW_TARGET_DATA,
    ) {
        if !self.follow_accepts(header) || (m.lat == 0 && m.lon == 0) {
            return;
        }
        let v = |i: usize| f64::from(m.vel[i]);
        let vel = Vector3::new(v(0), v(1), v(2));
        if !vel.iter().all(|x| x.is_finite()) || !m.alt.is_finite() {
            self.ignored_msgs += 1;
            return;
        }
        let [w, x, y, z] = m.attitude_q.map(f64::from);
        let q = nalgebra::Quaternion::new(w, x, y, z);
        let heading = (q.norm() > 0.5 && q.coords.iter().all(|c| c.is_finite())).then(|| {
            nalgebra::UnitQuaternion::from_quaternion(q)
                .euler_angles()
                .2
        });
        self.follow_take(m.lat, m.lon, f64::from(m.alt), vel, heading);
    }

    /// True when a report from `header` is the lead's (and picks the lead when
    /// FOLL_SYSID is 0).
    fn follow_accepts(&mut self, header: &MavHeader) -> bool {
        if !self.follow_enabled() {
            return false;
        }
        let Ok(sender) = u8::try_from(header.system_id) else {
            return false;
        };
        if sender == self.sysid {
            return false;
        }
        let configured = self.param("FOLL_SYSID") as u8;
        let f = &mut self.follow;
        if configured != 0 {
            f.sysid_to_follow = configured;
        } else if f.sysid_to_follow != 0 && f.sysid_to_follow != sender {
            let stale = f
                .target_ned_m
                .is_none_or(|(_, t)| self.now_s - t > SYSID_TIMEOUT_S);
            if stale {
                f.sysid_to_follow = 0;
            }
        }
        if f.sysid_to_follow != 0 && f.sysid_to_follow != sender {
            return false;
        }
        f.sysid_to_follow = sender;
        true
    }

    fn follow_take(
        &mut self,
        lat_e7: i32,
        lon_e7: i32,
        alt_m: f64,
        vel_ned_mps: Vector3<f64>,
        heading_rad: Option<f64>,
    ) {
        if lat_e7.unsigned_abs() > 900_000_000 || lon_e7.unsigned_abs() > 1_800_000_000 {
            self.ignored_msgs += 1;
            return;
        }
        let p = GeoPoint {
            lat_deg: f64::from(lat_e7) * 1e-7,
            lon_deg: f64::from(lon_e7) * 1e-7,
            alt_m,
        };
        let now = self.now_s;
        let f = &mut self.follow;
        f.target_ned_m = Some((ned_from_geo(&self.origin, &p), now));
        f.target_vel_ned_mps = vel_ned_mps;
        if let Some(h) = heading_rad {
            f.heading = Some((h, now));
        }
        f.reports += 1;
    }

    /// The lead's heading while fresh, radians.
    fn follow_heading(&self) -> Option<f64> {
        self.follow
            .heading
            .filter(|(_, t)| self.now_s - t <= TIMEOUT_S)
            .map(|(h, _)| h)
    }

    /// `AP_Follow::get_target_dist_and_vel_ned`.
    fn follow_geometry(&mut self, here: &Vector3<f64>) -> Option<Geometry> {
        if !self.follow_enabled() {
            return None;
        }
        let (pos, t) = self.follow.target_ned_m?;
        let dt = self.now_s - t;
        if dt > TIMEOUT_S {
            return None;
        }
        let vel = self.follow.target_vel_ned_mps;
        let dist = pos + vel * dt - here;
        let max = self.param("FOLL_DIST_MAX");
        if max > 0.0 && dist.norm() > max {
            return None;
        }
        let ofs = Vector3::new(
            self.param("FOLL_OFS_X"),
            self.param("FOLL_OFS_Y"),
            self.param("FOLL_OFS_Z"),
        );
        let offset = if ofs == Vector3::zeros() {
            // Keep the current geometry (in the frame FOLL_OFS_TYPE names).
            *self.follow.auto_offset_ned_m.get_or_insert(-dist)
        } else if self.param("FOLL_OFS_TYPE") >= 0.5 {
            let h = self.follow_heading()?;
            let (s, c) = h.sin_cos();
            Vector3::new(ofs.x * c - ofs.y * s, ofs.y * c + ofs.x * s, ofs.z)
        } else {
            ofs
        };
        Some(Geometry {
            dist_ned_m: dist,
            dist_offs_ned_m: dist + offset,
            vel_ned_mps: vel,
        })
    }

    /// Leaving FOLLOW forgets the offsets taken from the geometry
    /// (`clear_offsets_if_required`).
    pub(crate) fn follow_exit(&mut self) {
        self.follow.auto_offset_ned_m = None;
    }

    /// One step of FOLLOW (`ModeFollow::run`).
    pub(super) fn run_follow(&mut self, ctx: &NavCtx, _out: &mut Outbox) -> ControlTarget {
        if ctx.landed {
            return ControlTarget::Idle { armed: true };
        }
        let mut vel = Vector3::zeros();
        let mut yaw = YawTarget::Hold;
        if let Some(g) = self.follow_geometry(&ctx.pos_ned_m) {
            let kp = self.param("FOLL_POS_P");
            vel = g.vel_ned_mps + g.dist_offs_ned_m * kp;
            let speed_xy = vel.xy().norm();
            if speed_xy > ctx.lim.speed_xy_mps && speed_xy > 0.0 {
                let k = ctx.lim.speed_xy_mps / speed_xy;
                vel.x *= k;
                vel.y *= k;
            }
            vel.z = vel.z.clamp(-ctx.lim.speed_up_mps, ctx.lim.speed_dn_mps);
            // Slow down horizontally near the point, along the demand
            // (`AC_Avoid::limit_velocity` with half the acceleration).
            let dist_xy = g.dist_offs_ned_m.xy().norm();
            let vxy = vel.xy();
            if vxy.norm() > 1e-9 {
                let dir = vxy / vxy.norm();
                let max = sqrt_controller(dist_xy, SLOWDOWN_P_XY, 0.5 * ctx.lim.accel_mss, ctx.dt);
                let along = vxy.dot(&dir);
                if along > max {
                    let v = vxy + dir * (max - along);
                    vel.x = v.x;
                    vel.y = v.y;
                }
            }
            let vz_max = sqrt_controller(
                g.dist_offs_ned_m.z.abs(),
                SLOWDOWN_P_Z,
                0.5 * ACCEL_Z_MSS,
                ctx.dt,
            );
            vel.z = vel.z.clamp(-vz_max, vz_max);
            yaw = match self.param("FOLL_YAW_BEHAVE") as i32 {
                1 if g.dist_ned_m.xy().norm() > 1.0 => YawTarget::Angle {
                    yaw_rad: g.dist_ned_m.y.atan2(g.dist_ned_m.x),
                },
                2 => self
                    .follow_heading()
                    .map_or(YawTarget::Hold, |h| YawTarget::Angle { yaw_rad: h }),
                3 if vel.xy().norm() > 1.0 => YawTarget::Angle {
                    yaw_rad: vel.y.atan2(vel.x),
                },
                _ => YawTarget::Hold,
            };
        }
        ControlTarget::Velocity {
            vel_ned_mps: vel,
            accel_ff_ned_mss: Vector3::zeros(),
            yaw,
        }
    }

    /// FOLLOW's destination for POSITION_TARGET_GLOBAL_INT: the lead's
    /// estimated position (`ModeFollow::get_wp`).
    pub(crate) fn follow_wp_destination(&self) -> Option<Vector3<f64>> {
        let (pos, t) = self.follow.target_ned_m?;
        let dt = self.now_s - t;
        (dt <= TIMEOUT_S).then(|| pos + self.follow.target_vel_ned_mps * dt)
    }
}
