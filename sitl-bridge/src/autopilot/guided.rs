//! GUIDED mode: takeoff and the SET_POSITION_TARGET_* setpoints, following
//! ArduCopter's `GCS_MAVLink_Copter.cpp` (`handle_message_set_position_target_*`)
//! and `mode_guided.cpp`:
//!
//! - A group (position, velocity, acceleration) is ignored when ANY of its three
//!   ignore bits is set (ArduCopter tests `type_mask & X_IGNORE|Y_IGNORE|Z_IGNORE`).
//!   FORCE_SET with acceleration used stops the vehicle.
//! - SET_POSITION_TARGET_LOCAL_NED: frames LOCAL_NED (from the EKF origin),
//!   LOCAL_OFFSET_NED (position added to the current one), BODY_NED and
//!   BODY_OFFSET_NED (position, velocity and acceleration x/y rotated by the
//!   current heading, position added to the current one, yaw relative to the
//!   current heading); anything else stops. Position + velocity (+ acceleration)
//!   → `set_destination_posvelaccel`: all three are used.
//! - SET_POSITION_TARGET_GLOBAL_INT: frames GLOBAL(_INT) (altitude above mean
//!   sea level) and GLOBAL_RELATIVE_ALT(_INT) (above home), checked only when the
//!   position is used; terrain frames stop (no terrain data here). Position +
//!   velocity → `set_destination_posvel`: the ACCELERATION IS DROPPED, even when
//!   its bits say it is used. Velocity (+ acceleration) and acceleration alone
//!   take it.
//! - Dispatch as ArduCopter: position + velocity; velocity (+ accel); accel only;
//!   position only (flown as a straight track at WPNAV_SPEED); anything else
//!   (position + accel, nothing) stops. Velocities over 1000 m/s, NaNs, bad
//!   lat/lon and a position without an EKF origin stop the vehicle at its
//!   stopping point, as `mode_guided.init(true)`.
//! - Yaw: yaw angle, else yaw rate, else ArduCopter's auto-yaw default
//!   (WP_YAW_BEHAVIOR, see `yaw`): a target without yaw turns the vehicle to
//!   face its direction of travel, as `set_yaw_state` does.
//! - Outside GUIDED a setpoint is ignored silently (counted).
//! - Velocity and acceleration targets time out after GUID_TIMEOUT: velocity
//!   and acceleration go to zero and the vehicle stops.

use mavlink::dialects::ardupilotmega::{
    MavFrame, PositionTargetTypemask as Tm, SET_POSITION_TARGET_GLOBAL_INT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;

use super::geo::{GeoPoint, ned_from_geo};
use super::modes::{FlightMode, NavCtx};
use super::wpnav::{Takeoff, Track};
use super::{Autopilot, Outbox};
use crate::control::{ControlTarget, YawTarget};

/// What GUIDED is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum GuidedSub {
    /// No target yet: hold the stopping point once airborne.
    None,
    /// The takeoff climb (MAV_CMD_NAV_TAKEOFF); holds its altitude once done.
    Takeoff(Takeoff),
    /// Flying a straight track to a position.
    Wp { track: Track, yaw: Yaw },
    /// Position target moving with its velocity, plus feed-forwards.
    PosVelAccel {
        pos_ned_m: Vector3<f64>,
        vel_ned_mps: Vector3<f64>,
        accel_ned_mss: Vector3<f64>,
        yaw: Yaw,
        set_s: f64,
    },
    VelAccel {
        vel_ned_mps: Vector3<f64>,
        accel_ned_mss: Vector3<f64>,
        yaw: Yaw,
        set_s: f64,
    },
    Accel {
        accel_ned_mss: Vector3<f64>,
        yaw: Yaw,
        set_s: f64,
    },
}

/// A setpoint's heading demand: `None` = ArduCopter's auto-yaw default.
type Yaw = Option<YawTarget>;

/// What POSITION_TARGET_LOCAL_NED reports of the GUIDED target (internal
/// frame): the parts in use, as ArduCopter's `send_position_target_local_ned`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GuidedReport {
    pub pos_ned_m: Option<Vector3<f64>>,
    pub vel_ned_mps: Option<Vector3<f64>>,
    pub accel_ned_mss: Option<Vector3<f64>>,
}

#[derive(Debug, Clone)]
pub(crate) struct GuidedState {
    pub sub: GuidedSub,
    /// Setpoints refused as invalid (each one stopped the vehicle).
    pub rejected: u64,
}

impl GuidedState {
    pub(crate) fn new() -> Self {
        Self {
            sub: GuidedSub::None,
            rejected: 0,
        }
    }
}

/// One decoded setpoint, already in local NED.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Setpoint {
    pos_ned_m: Option<Vector3<f64>>,
    vel_ned_mps: Option<Vector3<f64>>,
    accel_ned_mss: Option<Vector3<f64>>,
    yaw: Yaw,
}

/// Why a setpoint was refused (each stops the vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Invalid {
    Frame,
    Force,
    NotFinite,
    LatLon,
    NoOrigin,
}

/// The groups a type_mask uses.
#[derive(Debug, Clone, Copy)]
struct Groups {
    pos: bool,
    vel: bool,
    acc: bool,
    yaw: bool,
    yaw_rate: bool,
    force: bool,
}

/// Which groups a type_mask uses: a group is ignored when any of its bits is set.
fn groups(mask: Tm) -> Groups {
    let used = |bits: Tm| !mask.intersects(bits);
    Groups {
        pos: used(
            Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        ),
        vel: used(
            Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        ),
        acc: used(
            Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
        ),
        yaw: used(Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE),
        yaw_rate: used(Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE),
        force: mask.contains(Tm::POSITION_TARGET_TYPEMASK_FORCE_SET),
    }
}

/// ArduCopter's `sane_vel_or_acc_vector`: finite and below 1000 per axis.
fn sane_velocity(v: &Vector3<f64>) -> Result<Vector3<f64>, Invalid> {
    if v.iter().all(|x| x.is_finite() && x.abs() <= 1000.0) {
        Ok(*v)
    } else {
        Err(Invalid::NotFinite)
    }
}

fn finite(v: &Vector3<f64>) -> Result<Vector3<f64>, Invalid> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(*v)
    } else {
        Err(Invalid::NotFinite)
    }
}

/// Rotates x/y from the heading frame into north/east (ArduCopter's
/// `rotate_body_frame_to_NE`: heading only, z untouched).
fn heading_to_ne(v: Vector3<f64>, yaw_rad: f64) -> Vector3<f64> {
    let (s, c) = yaw_rad.sin_cos();
    Vector3::new(v.x * c - v.y * s, v.x * s + v.y * c, v.z)
}

fn yaw_target(
    use_yaw: bool,
    yaw: f32,
    use_rate: bool,
    rate: f32,
    relative_to: Option<f64>,
) -> Result<Yaw, Invalid> {
    if use_yaw {
        let y = f64::from(yaw);
        if !y.is_finite() {
            return Err(Invalid::NotFinite);
        }
        let yaw_rad = y + relative_to.unwrap_or(0.0);
        return Ok(Some(YawTarget::Angle {
            yaw_rad: (yaw_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI,
        }));
    }
    if use_rate {
        let r = f64::from(rate);
        if !r.is_finite() {
            return Err(Invalid::NotFinite);
        }
        return Ok(Some(YawTarget::Rate { yaw_rate_radps: r }));
    }
    Ok(None)
}

impl Autopilot {
    pub(crate) fn guided_enter(&mut self) {
        self.guided.sub = GuidedSub::None;
    }

    pub(crate) fn guided_exit(&mut self) {
        self.guided.sub = GuidedSub::None;
    }

    pub(crate) fn guided_is_taking_off(&self) -> bool {
        matches!(self.guided.sub, GuidedSub::Takeoff(_))
    }

    /// Setpoints refused as invalid since boot.
    pub fn guided_rejected(&self) -> u64 {
        self.guided.rejected
    }

    /// MAV_CMD_NAV_TAKEOFF in GUIDED: climb vertically to `alt_m` above home.
    /// Err holds the reason for the refusal.
    pub(crate) fn guided_takeoff(&mut self, alt_m: f64) -> Result<(), &'static str> {
        if self.modes.mode != FlightMode::Guided {
            return Err("takeoff needs GUIDED");
        }
        if !self.armed {
            return Err("not armed");
        }
        if !self.sensed.landed {
            return Err("already flying");
        }
        if !alt_m.is_finite() || alt_m <= 0.0 {
            return Err("altitude must be above home");
        }
        self.guided.sub = GuidedSub::Takeoff(Takeoff::new(&self.sensed.nav.pos_ned_m, alt_m));
        Ok(())
    }

    /// Flies a straight track to `pos_ned_m` (MAV_CMD_DO_REPOSITION).
    pub(crate) fn guided_goto(&mut self, pos_ned_m: Vector3<f64>) {
        self.apply_setpoint(Setpoint {
            pos_ned_m: Some(pos_ned_m),
            vel_ned_mps: None,
            accel_ned_mss: None,
            yaw: None,
        });
    }

    /// Stops the vehicle: ArduCopter's `mode_guided.init(true)` after an invalid
    /// setpoint (hold the stopping point).
    fn guided_stop(&mut self) {
        self.guided.rejected += 1;
        let ctx = self.nav_ctx(0.0);
        let stop = ctx.stopping_point();
        self.guided.sub = GuidedSub::Wp {
            track: Track::new(stop, stop, Vector3::zeros()),
            yaw: None,
        };
    }

    fn accepts_setpoints(&mut self) -> bool {
        if self.modes.mode == FlightMode::Guided {
            true
        } else {
            self.ignored_msgs += 1;
            false
        }
    }

    pub(super) fn handle_set_position_target_local(
        &mut self,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) {
        if self.accepts_setpoints() {
            let decoded = self.decode_local(m);
            self.apply_decoded(decoded);
        }
    }

    pub(super) fn handle_set_position_target_global(
        &mut self,
        m: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
    ) {
        if self.accepts_setpoints() {
            let decoded = self.decode_global(m);
            self.apply_decoded(decoded);
        }
    }

    /// A decoded setpoint is flown; an invalid one stops the vehicle, as ArduCopter.
    fn apply_decoded(&mut self, decoded: Result<Setpoint, Invalid>) {
        match decoded {
            Ok(sp) => self.apply_setpoint(sp),
            Err(why) => {
                tracing::debug!(target: "autopilot", "setpoint refused ({why:?}): stopping");
                self.guided_stop();
            }
        }
    }

    fn decode_local(&self, m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Result<Setpoint, Invalid> {
        let (body, offset) = match m.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => (false, false),
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (false, true),
            MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => (true, true),
            _ => return Err(Invalid::Frame),
        };
        let g = groups(m.type_mask);
        if g.force && g.acc {
            return Err(Invalid::Force);
        }
        let yaw_now = self.sensed.yaw_rad();
        let rot = |v: Vector3<f64>| if body { heading_to_ne(v, yaw_now) } else { v };
        let v3 = |x: f32, y: f32, z: f32| Vector3::new(f64::from(x), f64::from(y), f64::from(z));
        let pos = if g.pos {
            let p = rot(finite(&v3(m.x, m.y, m.z))?);
            if self.ekf.origin.is_none() {
                // ArduCopter needs a position estimate for the offset frames;
                // without an origin the local frame does not exist either.
                return Err(Invalid::NoOrigin);
            }
            Some(if offset {
                p + self.sensed.nav.pos_ned_m
            } else {
                self.internal_of_local(&p).ok_or(Invalid::NoOrigin)?
            })
        } else {
            None
        };
        let vel = if g.vel {
            Some(rot(sane_velocity(&v3(m.vx, m.vy, m.vz))?))
        } else {
            None
        };
        let acc = if g.acc {
            Some(rot(finite(&v3(m.afx, m.afy, m.afz))?))
        } else {
            None
        };
        let yaw = yaw_target(
            g.yaw,
            m.yaw,
            g.yaw_rate,
            m.yaw_rate,
            body.then_some(yaw_now),
        )?;
        Ok(Setpoint {
            pos_ned_m: pos,
            vel_ned_mps: vel,
            accel_ned_mss: acc,
            yaw,
        })
    }

    fn decode_global(&self, m: &SET_POSITION_TARGET_GLOBAL_INT_DATA) -> Result<Setpoint, Invalid> {
        let g = groups(m.type_mask);
        if g.force && g.acc {
            return Err(Invalid::Force);
        }
        let v3 = |x: f32, y: f32, z: f32| Vector3::new(f64::from(x), f64::from(y), f64::from(z));
        let pos = if g.pos {
            if m.lat_int.unsigned_abs() > 900_000_000 || m.lon_int.unsigned_abs() > 1_800_000_000 {
                return Err(Invalid::LatLon);
            }
            // The frame matters only for a position (ArduCopter converts it to a
            // Location altitude frame there and nowhere else).
            let relative = match m.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => false,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => true,
                _ => return Err(Invalid::Frame),
            };
            let alt = f64::from(m.alt);
            if !alt.is_finite() {
                return Err(Invalid::NotFinite);
            }
            if self.ekf.origin.is_none() {
                // `Location::get_vector_from_origin_NEU` fails without an origin.
                return Err(Invalid::NoOrigin);
            }
            let p = GeoPoint {
                lat_deg: f64::from(m.lat_int) * 1e-7,
                lon_deg: f64::from(m.lon_int) * 1e-7,
                alt_m: if relative { self.home.alt_m + alt } else { alt },
            };
            Some(ned_from_geo(&self.origin, &p))
        } else {
            None
        };
        let vel = if g.vel {
            Some(sane_velocity(&v3(m.vx, m.vy, m.vz))?)
        } else {
            None
        };
        let acc = if g.acc {
            Some(finite(&v3(m.afx, m.afy, m.afz))?)
        } else {
            None
        };
        // `set_destination_posvel`: a position + velocity target takes no
        // acceleration from this message.
        let acc = if pos.is_some() && vel.is_some() {
            None
        } else {
            acc
        };
        let yaw = yaw_target(g.yaw, m.yaw, g.yaw_rate, m.yaw_rate, None)?;
        Ok(Setpoint {
            pos_ned_m: pos,
            vel_ned_mps: vel,
            accel_ned_mss: acc,
            yaw,
        })
    }

    fn apply_setpoint(&mut self, sp: Setpoint) {
        let now = self.now_s;
        let zero = Vector3::zeros();
        self.guided.sub = match (sp.pos_ned_m, sp.vel_ned_mps, sp.accel_ned_mss) {
            (Some(p), Some(v), a) => GuidedSub::PosVelAccel {
                pos_ned_m: p,
                vel_ned_mps: v,
                accel_ned_mss: a.unwrap_or(zero),
                yaw: sp.yaw,
                set_s: now,
            },
            (None, Some(v), a) => GuidedSub::VelAccel {
                vel_ned_mps: v,
                accel_ned_mss: a.unwrap_or(zero),
                yaw: sp.yaw,
                set_s: now,
            },
            (None, None, Some(a)) => GuidedSub::Accel {
                accel_ned_mss: a,
                yaw: sp.yaw,
                set_s: now,
            },
            (Some(p), None, None) => {
                // Start the track from where the current target is, so a
                // stream of position targets gives a smooth path.
                let (from, vel) = match self.last_target {
                    ControlTarget::Position {
                        pos_ned_m,
                        vel_ff_ned_mps,
                        ..
                    } if !self.sensed.landed => (pos_ned_m, vel_ff_ned_mps),
                    _ => (self.sensed.nav.pos_ned_m, self.sensed.nav.vel_ned_mps),
                };
                GuidedSub::Wp {
                    track: Track::new(from, p, vel),
                    yaw: sp.yaw,
                }
            }
            _ => {
                self.guided_stop();
                return;
            }
        };
    }

    pub(super) fn run_guided(&mut self, ctx: &NavCtx, _out: &mut Outbox) -> ControlTarget {
        let timeout_s = self.cfg.guid_timeout_s;
        let taking_off = self.guided_is_taking_off();
        if ctx.landed && !taking_off {
            // ArduCopter keeps the motors at ground idle until a takeoff.
            return ControlTarget::Idle { armed: true };
        }
        let zero = Vector3::zeros();
        let (target, yaw) = match &mut self.guided.sub {
            GuidedSub::None => {
                let stop = ctx.stopping_point();
                self.guided.sub = GuidedSub::Wp {
                    track: Track::new(stop, stop, zero),
                    yaw: None,
                };
                (NavCtx::hold(stop, YawTarget::Hold), None)
            }
            GuidedSub::Takeoff(t) => {
                let t = *t;
                if t.complete(&ctx.pos_ned_m, &ctx.vel_ned_mps, ctx.lim.speed_up_mps) {
                    // Hold the takeoff altitude, as ArduCopter's GUIDED does
                    // once `auto_takeoff` completes.
                    self.guided.sub = GuidedSub::Wp {
                        track: Track::new(t.dest(), t.dest(), zero),
                        yaw: Some(YawTarget::Hold),
                    };
                }
                (t.target(YawTarget::Hold), Some(YawTarget::Hold))
            }
            GuidedSub::Wp { track, yaw } => {
                track.step(ctx.dt, &ctx.lim, &ctx.pos_ned_m);
                (track.target(yaw.unwrap_or(YawTarget::Hold)), *yaw)
            }
            GuidedSub::PosVelAccel {
                pos_ned_m,
                vel_ned_mps,
                accel_ned_mss,
                yaw,
                set_s,
            } => {
                if ctx.now_s - *set_s > timeout_s {
                    *vel_ned_mps = zero;
                    *accel_ned_mss = zero;
                }
                *pos_ned_m += *vel_ned_mps * ctx.dt;
                *vel_ned_mps += *accel_ned_mss * ctx.dt;
                let t = ControlTarget::Position {
                    pos_ned_m: *pos_ned_m,
                    vel_ff_ned_mps: *vel_ned_mps,
                    accel_ff_ned_mss: *accel_ned_mss,
                    yaw: yaw.unwrap_or(YawTarget::Hold),
                    limit_total: false,
                };
                (t, *yaw)
            }
            GuidedSub::VelAccel {
                vel_ned_mps,
                accel_ned_mss,
                yaw,
                set_s,
            } => {
                if ctx.now_s - *set_s > timeout_s {
                    *vel_ned_mps = zero;
                    *accel_ned_mss = zero;
                }
                let t = ControlTarget::Velocity {
                    vel_ned_mps: *vel_ned_mps,
                    accel_ff_ned_mss: *accel_ned_mss,
                    yaw: yaw.unwrap_or(YawTarget::Hold),
                };
                (t, *yaw)
            }
            GuidedSub::Accel {
                accel_ned_mss,
                yaw,
                set_s,
            } => {
                let yaw = *yaw;
                if ctx.now_s - *set_s > timeout_s {
                    self.guided.sub = GuidedSub::VelAccel {
                        vel_ned_mps: zero,
                        accel_ned_mss: zero,
                        yaw,
                        set_s: f64::NEG_INFINITY,
                    };
                    let t = ControlTarget::Velocity {
                        vel_ned_mps: zero,
                        accel_ff_ned_mss: zero,
                        yaw: yaw.unwrap_or(YawTarget::Hold),
                    };
                    (t, yaw)
                } else {
                    let t = ControlTarget::Accel {
                        accel_ned_mss: *accel_ned_mss,
                        yaw: yaw.unwrap_or(YawTarget::Hold),
                    };
                    (t, yaw)
                }
            }
        };
        match yaw {
            Some(_) => target,
            None => self.auto_yaw.apply(
                target,
                ctx.auto_yaw_mode(false),
                ctx.lim.speed_xy_mps,
                &ctx.vel_ned_mps,
            ),
        }
    }

    /// The GUIDED target as POSITION_TARGET_LOCAL_NED reports it (internal
    /// frame); None outside GUIDED or without a target.
    pub(crate) fn guided_report(&self) -> Option<GuidedReport> {
        if self.modes.mode != FlightMode::Guided || !self.armed {
            return None;
        }
        let r = |p: Option<Vector3<f64>>, v: Option<Vector3<f64>>, a: Option<Vector3<f64>>| {
            Some(GuidedReport {
                pos_ned_m: p,
                vel_ned_mps: v,
                accel_ned_mss: a,
            })
        };
        match self.guided.sub {
            GuidedSub::None => None,
            GuidedSub::Takeoff(t) => r(Some(t.dest()), None, None),
            GuidedSub::Wp { track, .. } => r(Some(track.dest()), None, None),
            GuidedSub::PosVelAccel {
                pos_ned_m,
                vel_ned_mps,
                accel_ned_mss,
                ..
            } => r(Some(pos_ned_m), Some(vel_ned_mps), Some(accel_ned_mss)),
            GuidedSub::VelAccel {
                vel_ned_mps,
                accel_ned_mss,
                ..
            } => r(None, Some(vel_ned_mps), Some(accel_ned_mss)),
            GuidedSub::Accel { accel_ned_mss, .. } => r(None, None, Some(accel_ned_mss)),
        }
    }

    /// GUIDED's destination for POSITION_TARGET_GLOBAL_INT (ArduCopter's
    /// `ModeGuided::get_wp`: the WP/position sub-mode only, not the takeoff nor
    /// the velocity-driven ones).
    pub(crate) fn guided_wp_destination(&self) -> Option<Vector3<f64>> {
        match self.guided.sub {
            GuidedSub::Wp { track, .. } => Some(track.dest()),
            _ => None,
        }
    }
}
