//! The cascade: position → velocity → acceleration → lean angles and throttle →
//! attitude → body rates → mixer, after ArduPilot's AC_PosControl and
//! AC_AttitudeControl_Multi.
//!
//! - A kinematic reference (position, velocity, acceleration) moves toward the
//!   demanded position with the speed (WPNAV_SPEED, _UP, _DN), acceleration
//!   (WPNAV_ACCEL, _ACCEL_Z) and jerk (PSC_JERK_XY, _Z) limits; the square-root
//!   controller decides when to brake.
//! - The vehicle tracks the reference: position P (square root, PSC_POSXY_P /
//!   PSC_POSZ_P) → velocity PID with the reference velocity and acceleration as
//!   feed-forward (PSC_VELXY_*, PSC_VELZ_P) → acceleration. Horizontally the
//!   acceleration becomes lean angles (`accel_to_lean_angles`, limited by ANGLE_MAX);
//!   vertically an acceleration PI (PSC_ACCZ_*) on the measured acceleration adds to
//!   the hover throttle (MOT_THST_HOVER) scaled by the demanded acceleration (a
//!   feed-forward ArduPilot leaves to the PI; with the linearised thrust curve it is
//!   exact), divided by the cosine of the tilt (angle boost).
//! - The braking point is planned with 70 % of the acceleration limit and the lag of
//!   the jerk-limited stage (see [`super::shaping::approach_speed`]), so the reference
//!   arrives without overshoot, as ArduPilot's S-curves do.
//! - Attitude: the error quaternion between the measured and the demanded attitude,
//!   as a rotation vector in the body frame, goes through a square-root controller per
//!   axis (ATC_ANG_*_P with ATC_ACCEL_*_MAX) to body-rate targets, plus the target's
//!   yaw rate as feed-forward.
//! - Rate PIDs (ATC_RAT_*) output normalised roll/pitch/yaw for the mixer, as in
//!   ArduPilot. Their gains are therefore in "motor output per rad/s", not torque: the
//!   angular acceleration a unit of output buys is `thrust_max·arm·(factor sum)/I`,
//!   about 220 rad/s² on the default airframe (for which ArduCopter's defaults are
//!   right) and about 3 rad/s² on the paper's Table 1 airframe, whose file retunes
//!   the rate and angle gains accordingly.
//!
//! Units: parameters are stored in ArduPilot's units (cm/s, centidegrees); they are
//! converted to SI here, where they are used.

use super::mixer::{MixLimits, Mixer};
use super::params::{ControlParams, P};
use super::shaping::{
    ShapeLimits, approach_speed, approach_speed_2d, limit_2d, shape_accel, shape_accel_2d,
    sqrt_controller, sqrt_controller_2d, sqrt_controller_inverse,
};
use super::target::{ControlTarget, NavState, YawTarget};
use crate::sim::airframe::{Airframe, GRAVITY_MSS};
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use std::f64::consts::PI;

const CM: f64 = 0.01;
const CDEG: f64 = PI / 18000.0;

/// What the controller asked for in its last update (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutput {
    /// Reference position, m, NED.
    pub ref_pos_ned_m: Vector3<f64>,
    /// Reference velocity, m/s, NED.
    pub ref_vel_ned_mps: Vector3<f64>,
    /// Acceleration demand, m/s², NED.
    pub accel_target_ned_mss: Vector3<f64>,
    /// Demanded attitude, body FRD → NED (`euler_angles()` gives roll, pitch, yaw).
    pub att_target: UnitQuaternion<f64>,
    /// Body-rate targets, rad/s, FRD.
    pub rate_target_frd_radps: Vector3<f64>,
    /// Normalised roll, pitch, yaw demands and collective thrust fraction.
    pub rpyt: [f64; 4],
    /// Limits hit by the mixer.
    pub mix_limits: MixLimits,
    /// Motor outputs, 0..1.
    pub motor_cmd: [f64; 4],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Idle,
    Level,
    Position,
    Velocity,
    Accel,
}

/// One PID with ArduPilot's habits: I clamped to IMAX, D on the error through a
/// first-order low-pass.
#[derive(Debug, Clone, Copy, Default)]
struct Pid {
    integ: f64,
    d_filt: f64,
    last_err: Option<f64>,
    alpha: Memo,
}

impl Pid {
    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        err: f64,
        kp: f64,
        ki: f64,
        kd: f64,
        imax: f64,
        fltd_hz: f64,
        dt: f64,
        integrate: bool,
    ) -> f64 {
        if integrate {
            self.integ = (self.integ + ki * err * dt).clamp(-imax, imax);
        }
        let deriv = match self.last_err {
            Some(e0) => (err - e0) / dt,
            None => 0.0,
        };
        self.last_err = Some(err);
        let alpha = self
            .alpha
            .get([fltd_hz, dt, 0.0], || lowpass_alpha(fltd_hz, dt));
        self.d_filt += alpha * (deriv - self.d_filt);
        kp * err + self.integ + kd * self.d_filt
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Pid2 {
    integ: Vector2<f64>,
    d_filt: Vector2<f64>,
    last_err: Option<Vector2<f64>>,
}

/// A value recomputed only when its inputs change (parameters and dt change rarely;
/// this runs for every vehicle at 400 Hz).
#[derive(Debug, Clone, Copy)]
struct Memo {
    key: [f64; 3],
    val: f64,
}

impl Default for Memo {
    fn default() -> Self {
        Self {
            key: [f64::NAN; 3],
            val: 0.0,
        }
    }
}

impl Memo {
    fn get(&mut self, key: [f64; 3], f: impl FnOnce() -> f64) -> f64 {
        if self.key != key {
            self.key = key;
            self.val = f();
        }
        self.val
    }
}

fn lowpass_alpha(hz: f64, dt: f64) -> f64 {
    let rc = 1.0 / (2.0 * PI * hz);
    dt / (dt + rc)
}

/// The flight controller of one vehicle.
#[derive(Debug, Clone)]
pub struct FlightController {
    params: ControlParams,
    mixer: Mixer,
    kind: Kind,
    // Kinematic reference.
    ref_pos: Vector3<f64>,
    ref_vel: Vector3<f64>,
    ref_accel: Vector3<f64>,
    yaw_target_rad: f64,
    vel_xy_pid: Pid2,
    accel_z_integ: f64,
    rate_pid: [Pid; 3],
    yaw_err_filt: f64,
    memo_leash_xy: Memo,
    memo_leash_z: Memo,
    memo_velxy_alpha: Memo,
    memo_yaw_alpha: Memo,
    memo_accel_xy_max: Memo,
    /// Heading-target quaternion for the last yaw target (rad, quaternion).
    yaw_q_cache: (f64, UnitQuaternion<f64>),
    last: ControllerOutput,
}

impl Default for ControllerOutput {
    fn default() -> Self {
        Self {
            ref_pos_ned_m: Vector3::zeros(),
            ref_vel_ned_mps: Vector3::zeros(),
            accel_target_ned_mss: Vector3::zeros(),
            att_target: UnitQuaternion::identity(),
            rate_target_frd_radps: Vector3::zeros(),
            rpyt: [0.0; 4],
            mix_limits: MixLimits::default(),
            motor_cmd: [0.0; 4],
        }
    }
}

impl FlightController {
    /// A controller for `af` with parameters `params` (usually
    /// [`ControlParams::for_airframe`]).
    pub fn new(af: &Airframe, params: ControlParams) -> Self {
        Self {
            params,
            mixer: Mixer::new(af),
            kind: Kind::Idle,
            ref_pos: Vector3::zeros(),
            ref_vel: Vector3::zeros(),
            ref_accel: Vector3::zeros(),
            yaw_target_rad: 0.0,
            vel_xy_pid: Pid2::default(),
            accel_z_integ: 0.0,
            rate_pid: [Pid::default(); 3],
            yaw_err_filt: 0.0,
            memo_leash_xy: Memo::default(),
            memo_leash_z: Memo::default(),
            memo_velxy_alpha: Memo::default(),
            memo_yaw_alpha: Memo::default(),
            memo_accel_xy_max: Memo::default(),
            yaw_q_cache: (f64::NAN, UnitQuaternion::identity()),
            last: ControllerOutput::default(),
        }
    }

    /// Parameters.
    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    /// Parameters, for the parameter protocol; changes apply from the next update.
    pub fn params_mut(&mut self) -> &mut ControlParams {
        &mut self.params
    }

    /// Clear integrators and re-seed the reference from the vehicle at the next
    /// update (call on arming, landing and mode changes that must not carry state).
    pub fn reset(&mut self) {
        self.kind = Kind::Idle;
        self.vel_xy_pid = Pid2::default();
        self.accel_z_integ = 0.0;
        self.rate_pid = [Pid::default(); 3];
        self.yaw_err_filt = 0.0;
    }

    /// What the last update asked for.
    pub fn last_output(&self) -> &ControllerOutput {
        &self.last
    }

    /// Current reference position (where the vehicle is being flown now), m, NED.
    pub fn reference_pos_ned_m(&self) -> Vector3<f64> {
        self.ref_pos
    }

    /// One control step: motor outputs 0..1 in ArduPilot's motor order.
    pub fn update(&mut self, dt_s: f64, nav: &NavState, target: &ControlTarget) -> [f64; 4] {
        if dt_s <= 0.0 || !dt_s.is_finite() {
            return self.last.motor_cmd;
        }
        let kind = match target {
            ControlTarget::Idle { .. } => Kind::Idle,
            ControlTarget::Level { .. } => Kind::Level,
            ControlTarget::Position { .. } => Kind::Position,
            ControlTarget::Velocity { .. } => Kind::Velocity,
            ControlTarget::Accel { .. } => Kind::Accel,
        };
        if kind != self.kind {
            self.enter(kind, nav);
        }
        match *target {
            ControlTarget::Idle { armed } => {
                let u = if armed {
                    self.params.f(P::MOT_SPIN_ARM)
                } else {
                    0.0
                };
                self.last = ControllerOutput {
                    motor_cmd: [u; 4],
                    ..ControllerOutput::default()
                };
                self.last.ref_pos_ned_m = nav.pos_ned_m;
                self.ref_pos = nav.pos_ned_m;
                [u; 4]
            }
            ControlTarget::Level {
                climb_rate_mps,
                yaw,
            } => {
                let up = self.params.f(P::PILOT_SPEED_UP) * CM;
                let dn = match self.params.f(P::PILOT_SPEED_DN) {
                    x if x > 0.0 => x * CM,
                    _ => up,
                };
                let vz = (-climb_rate_mps).clamp(-up, dn);
                self.ref_pos = nav.pos_ned_m;
                self.ref_vel = Vector3::new(0.0, 0.0, vz);
                self.ref_accel = Vector3::zeros();
                let az = self.vel_z_to_accel(nav, vz, 0.0);
                self.attitude_and_rates(dt_s, nav, Vector2::zeros(), az, &yaw, true)
            }
            ControlTarget::Position {
                pos_ned_m,
                vel_ff_ned_mps,
                accel_ff_ned_mss,
                yaw,
                limit_total,
            } => {
                self.shape(
                    dt_s,
                    Some(pos_ned_m),
                    vel_ff_ned_mps,
                    accel_ff_ned_mss,
                    limit_total,
                );
                let (axy, az) = self.track(dt_s, nav);
                self.attitude_and_rates(dt_s, nav, axy, az, &yaw, false)
            }
            ControlTarget::Velocity {
                vel_ned_mps,
                accel_ff_ned_mss,
                yaw,
            } => {
                self.shape(dt_s, None, vel_ned_mps, accel_ff_ned_mss, true);
                let (axy, az) = self.track(dt_s, nav);
                self.attitude_and_rates(dt_s, nav, axy, az, &yaw, false)
            }
            ControlTarget::Accel { accel_ned_mss, yaw } => {
                self.ref_pos = nav.pos_ned_m;
                self.ref_vel = nav.vel_ned_mps;
                self.ref_accel = accel_ned_mss;
                let axy = Vector2::new(accel_ned_mss.x, accel_ned_mss.y);
                self.attitude_and_rates(dt_s, nav, axy, accel_ned_mss.z, &yaw, false)
            }
        }
    }

    fn enter(&mut self, kind: Kind, nav: &NavState) {
        // Seed the reference from the vehicle so a new mode starts without a jump.
        if self.kind == Kind::Idle || kind == Kind::Idle {
            self.reset();
            self.yaw_target_rad = yaw_of(&nav.att);
        }
        if self.kind == Kind::Idle || kind == Kind::Accel || kind == Kind::Level {
            self.ref_pos = nav.pos_ned_m;
            self.ref_vel = nav.vel_ned_mps;
            self.ref_accel = Vector3::zeros();
        }
        self.kind = kind;
    }

    fn xy_limits(&self) -> (ShapeLimits, f64) {
        let p = &self.params;
        (
            ShapeLimits {
                pos_p: p.f(P::PSC_POSXY_P),
                accel_max: p.f(P::WPNAV_ACCEL) * CM,
                jerk_max: p.f(P::PSC_JERK_XY),
            },
            p.f(P::WPNAV_SPEED) * CM,
        )
    }

    fn z_limits(&self) -> (ShapeLimits, f64, f64) {
        let p = &self.params;
        (
            ShapeLimits {
                pos_p: p.f(P::PSC_POSZ_P),
                accel_max: p.f(P::WPNAV_ACCEL_Z) * CM,
                jerk_max: p.f(P::PSC_JERK_Z),
            },
            p.f(P::WPNAV_SPEED_UP) * CM,
            p.f(P::WPNAV_SPEED_DN) * CM,
        )
    }

    /// Advance the kinematic reference toward `dest` (or at velocity `vel` when
    /// there is no destination). `limit_total` as in [`ControlTarget::Position`]:
    /// false bounds the correction alone (speed and acceleration), so a reference
    /// that started late can catch up with a path that already uses the full
    /// acceleration limit, as ArduCopter's GUIDED does.
    fn shape(
        &mut self,
        dt: f64,
        dest: Option<Vector3<f64>>,
        vel: Vector3<f64>,
        accel_ff: Vector3<f64>,
        limit_total: bool,
    ) {
        let (lxy, speed_xy) = self.xy_limits();
        let (lz, up, dn) = self.z_limits();
        let ref_pos_xy = self.ref_pos.xy();
        let vel_xy = Vector2::new(vel.x, vel.y);
        let (mut corr_xy, mut corr_z) = (Vector2::zeros(), 0.0);
        if let Some(d) = dest {
            corr_xy = approach_speed_2d(d.xy() - ref_pos_xy, self.ref_vel.xy() - vel_xy, &lxy);
            corr_z = approach_speed(d.z - self.ref_pos.z, self.ref_vel.z - vel.z, &lz);
        }
        let (vcmd_xy, vcmd_z) = if limit_total {
            (
                limit_2d(vel_xy + corr_xy, speed_xy),
                (vel.z + corr_z).clamp(-up, dn),
            )
        } else {
            (
                vel_xy + limit_2d(corr_xy, speed_xy),
                vel.z + corr_z.clamp(-up, dn),
            )
        };
        let a_xy = shape_accel_2d(
            vcmd_xy,
            self.ref_vel.xy(),
            self.ref_accel.xy(),
            accel_ff.xy(),
            &lxy,
            dt,
            limit_total,
        );
        let a_z = shape_accel(
            vcmd_z,
            self.ref_vel.z,
            self.ref_accel.z,
            accel_ff.z,
            &lz,
            dt,
            limit_total,
        );
        self.ref_accel = Vector3::new(a_xy.x, a_xy.y, a_z);
        self.ref_vel += self.ref_accel * dt;
        self.ref_pos += self.ref_vel * dt;
    }

    /// Track the reference: (horizontal acceleration demand, vertical acceleration
    /// demand), m/s², NED.
    fn track(&mut self, dt: f64, nav: &NavState) -> (Vector2<f64>, f64) {
        let p = &self.params;
        let (lxy, speed_xy) = self.xy_limits();
        let (lz, up, dn) = self.z_limits();
        let kp_xy = p.f(P::PSC_POSXY_P);
        let kp_z = p.f(P::PSC_POSZ_P);
        // Leash: the vehicle may lag its reference by at most the distance at which
        // the position loop would ask for full speed; beyond it the reference waits.
        let leash_xy = self
            .memo_leash_xy
            .get([speed_xy, kp_xy, lxy.accel_max], || {
                sqrt_controller_inverse(speed_xy, kp_xy, lxy.accel_max)
            });
        let mut err_xy = self.ref_pos.xy() - nav.pos_ned_m.xy();
        if err_xy.norm() > leash_xy {
            err_xy = limit_2d(err_xy, leash_xy);
            let rp = nav.pos_ned_m.xy() + err_xy;
            self.ref_pos.x = rp.x;
            self.ref_pos.y = rp.y;
        }
        let mut err_z = self.ref_pos.z - nav.pos_ned_m.z;
        let speed_z = if err_z < 0.0 { up } else { dn };
        let leash_z = self.memo_leash_z.get([speed_z, kp_z, lz.accel_max], || {
            sqrt_controller_inverse(speed_z, kp_z, lz.accel_max)
        });
        if err_z.abs() > leash_z {
            err_z = err_z.clamp(-leash_z, leash_z);
            self.ref_pos.z = nav.pos_ned_m.z + err_z;
        }

        let vel_target_xy =
            self.ref_vel.xy() + sqrt_controller_2d(err_xy, kp_xy, lxy.accel_max, dt);
        let vel_err = vel_target_xy - nav.vel_ned_mps.xy();
        let pid = &mut self.vel_xy_pid;
        let integrate = !nav.landed;
        if integrate {
            let imax = p.f(P::PSC_VELXY_IMAX) * CM;
            pid.integ = limit_2d(pid.integ + vel_err * (p.f(P::PSC_VELXY_I) * dt), imax);
        }
        let deriv = pid
            .last_err
            .map_or(Vector2::zeros(), |e0| (vel_err - e0) / dt);
        pid.last_err = Some(vel_err);
        let fltd = p.f(P::PSC_VELXY_FLTD);
        let alpha = self
            .memo_velxy_alpha
            .get([fltd, dt, 0.0], || lowpass_alpha(fltd, dt));
        pid.d_filt += (deriv - pid.d_filt) * alpha;
        let accel_xy = self.ref_accel.xy()
            + vel_err * p.f(P::PSC_VELXY_P)
            + pid.integ
            + pid.d_filt * p.f(P::PSC_VELXY_D);

        let vel_target_z = self.ref_vel.z + sqrt_controller(err_z, kp_z, lz.accel_max, dt);
        let az = self.vel_z_to_accel(nav, vel_target_z, self.ref_accel.z);
        (accel_xy, az)
    }

    fn vel_z_to_accel(&self, nav: &NavState, vel_target_z: f64, accel_ff_z: f64) -> f64 {
        accel_ff_z + self.params.f(P::PSC_VELZ_P) * (vel_target_z - nav.vel_ned_mps.z)
    }

    /// Lean angles and throttle from the acceleration demand, then the attitude and
    /// rate loops and the mixer.
    fn attitude_and_rates(
        &mut self,
        dt: f64,
        nav: &NavState,
        accel_xy: Vector2<f64>,
        accel_z: f64,
        yaw: &YawTarget,
        level: bool,
    ) -> [f64; 4] {
        let p = &self.params;
        let angle_max = p.f(P::ANGLE_MAX) * CDEG;
        let accel_xy_max = self
            .memo_accel_xy_max
            .get([angle_max, 0.0, 0.0], || GRAVITY_MSS * angle_max.tan());
        let accel_xy = limit_2d(accel_xy, accel_xy_max);

        // Heading target.
        let mut yaw_rate_ff = 0.0;
        match *yaw {
            YawTarget::Hold => {}
            YawTarget::Angle { yaw_rad } => self.yaw_target_rad = yaw_rad,
            YawTarget::Rate { yaw_rate_radps } => {
                yaw_rate_ff = yaw_rate_radps;
                self.yaw_target_rad += yaw_rate_radps * dt;
                let yaw_now = yaw_of(&nav.att);
                // Do not let the target run away from a vehicle that cannot follow.
                let lag = wrap_pi(self.yaw_target_rad - yaw_now);
                let max_lag = 0.5;
                if lag.abs() > max_lag {
                    self.yaw_target_rad = yaw_now + max_lag.copysign(lag);
                }
            }
        }
        self.yaw_target_rad = wrap_pi(self.yaw_target_rad);

        // accel_to_lean_angles (ArduPilot), in the frame of the heading target the
        // tilt is composed with below: pitch = atan(−fwd/g), roll =
        // atan(right·cos(pitch)/g). So the thrust points where the acceleration is
        // asked for in the earth frame whatever the heading error, as ArduCopter's
        // thrust vector does (`input_thrust_vector_heading`); decomposed in the
        // vehicle's own heading instead, a 180° turn leans the wrong way. Built
        // directly as half-angle quaternions (cos from the tangent by a square
        // root) because this runs for every vehicle at 400 Hz; the |accel| limit
        // above keeps both angles within ANGLE_MAX.
        if self.yaw_q_cache.0 != self.yaw_target_rad {
            let (s, c) = (0.5 * self.yaw_target_rad).sin_cos();
            self.yaw_q_cache = (
                self.yaw_target_rad,
                UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, 0.0, 0.0, s)),
            );
        }
        let q_tilt = if level {
            UnitQuaternion::identity()
        } else {
            // cos and sin of the heading target from its half-angle quaternion.
            let (ch, sh) = (self.yaw_q_cache.1.w, self.yaw_q_cache.1.k);
            let (c, s) = (ch * ch - sh * sh, 2.0 * ch * sh);
            let fwd = accel_xy.x * c + accel_xy.y * s;
            let right = -accel_xy.x * s + accel_xy.y * c;
            let hp = (GRAVITY_MSS * GRAVITY_MSS + fwd * fwd).sqrt();
            let (cp, sp) = (GRAVITY_MSS / hp, -fwd / hp);
            let rt = right * cp;
            let hr = (GRAVITY_MSS * GRAVITY_MSS + rt * rt).sqrt();
            let (cr, sr) = (GRAVITY_MSS / hr, rt / hr);
            let half = |c: f64, s: f64| {
                let ch = (0.5 * (1.0 + c)).sqrt();
                (ch, 0.5 * s / ch)
            };
            let (cph, sph) = half(cp, sp);
            let (crh, srh) = half(cr, sr);
            let qp = nalgebra::Quaternion::new(cph, 0.0, sph, 0.0);
            let qr = nalgebra::Quaternion::new(crh, srh, 0.0, 0.0);
            UnitQuaternion::new_unchecked(qp * qr)
        };
        let q_target = self.yaw_q_cache.1 * q_tilt;

        // Throttle: hover + accel PI on the measured vertical acceleration.
        let hover = p.f(P::MOT_THST_HOVER);
        let err_up = -accel_z - (-nav.accel_ned_mss.z);
        let ki = p.f(P::PSC_ACCZ_I);
        let imax = p.f(P::PSC_ACCZ_IMAX) * 0.001;
        // ArduPilot: accel in cm/s², output ×0.001 → throttle; that is 0.1 per m/s².
        self.accel_z_integ = (self.accel_z_integ + 0.1 * ki * err_up * dt).clamp(-imax, imax);
        let thr_ff = hover * (1.0 + (-accel_z) / GRAVITY_MSS).max(0.0);
        let mut throttle = thr_ff + 0.1 * p.f(P::PSC_ACCZ_P) * err_up + self.accel_z_integ;
        // Angle boost, limited as ArduPilot does (at most ×2).
        let tilt_cos = (nav.att * Vector3::z()).z;
        throttle /= tilt_cos.max(0.5);
        let throttle = throttle.clamp(0.0, 1.0);

        // Attitude error as a body-frame rotation vector.
        let mut q_err = nav.att.inverse() * q_target;
        if q_err.w < 0.0 {
            q_err = UnitQuaternion::new_unchecked(-q_err.into_inner());
        }
        let e = q_err.scaled_axis();
        let acc = [
            p.f(P::ATC_ACCEL_R_MAX) * CDEG,
            p.f(P::ATC_ACCEL_P_MAX) * CDEG,
            p.f(P::ATC_ACCEL_Y_MAX) * CDEG,
        ];
        let angp = [
            p.f(P::ATC_ANG_RLL_P),
            p.f(P::ATC_ANG_PIT_P),
            p.f(P::ATC_ANG_YAW_P),
        ];
        let ff_body = nav
            .att
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, yaw_rate_ff));
        let mut rate_t = Vector3::zeros();
        for i in 0..3 {
            rate_t[i] = sqrt_controller(e[i], angp[i], acc[i], dt) + ff_body[i];
        }

        // Rate PIDs → normalised demands.
        let integrate = !nav.landed;
        let err = rate_t - nav.rate_frd_radps;
        let roll = self.rate_pid[0].update(
            err.x,
            p.f(P::ATC_RAT_RLL_P),
            p.f(P::ATC_RAT_RLL_I),
            p.f(P::ATC_RAT_RLL_D),
            p.f(P::ATC_RAT_RLL_IMAX),
            p.f(P::ATC_RAT_RLL_FLTD),
            dt,
            integrate,
        );
        let pitch = self.rate_pid[1].update(
            err.y,
            p.f(P::ATC_RAT_PIT_P),
            p.f(P::ATC_RAT_PIT_I),
            p.f(P::ATC_RAT_PIT_D),
            p.f(P::ATC_RAT_PIT_IMAX),
            p.f(P::ATC_RAT_PIT_FLTD),
            dt,
            integrate,
        );
        // Yaw: the error is filtered (ATC_RAT_YAW_FLTE), as ArduCopter does.
        let flte = p.f(P::ATC_RAT_YAW_FLTE);
        let alpha = self
            .memo_yaw_alpha
            .get([flte, dt, 0.0], || lowpass_alpha(flte, dt));
        self.yaw_err_filt += alpha * (err.z - self.yaw_err_filt);
        let yaw_out = self.rate_pid[2].update(
            self.yaw_err_filt,
            p.f(P::ATC_RAT_YAW_P),
            p.f(P::ATC_RAT_YAW_I),
            p.f(P::ATC_RAT_YAW_D),
            p.f(P::ATC_RAT_YAW_IMAX),
            20.0,
            dt,
            integrate,
        );
        let (roll, pitch, yaw_out) = (
            roll.clamp(-1.0, 1.0),
            pitch.clamp(-1.0, 1.0),
            yaw_out.clamp(-1.0, 1.0),
        );
        let (cmd, lim) = self.mixer.mix(p, roll, pitch, yaw_out, throttle);
        self.last = ControllerOutput {
            ref_pos_ned_m: self.ref_pos,
            ref_vel_ned_mps: self.ref_vel,
            accel_target_ned_mss: Vector3::new(accel_xy.x, accel_xy.y, accel_z),
            att_target: q_target,
            rate_target_frd_radps: rate_t,
            rpyt: [roll, pitch, yaw_out, throttle],
            mix_limits: lim,
            motor_cmd: cmd,
        };
        cmd
    }
}

/// Heading (ZYX yaw) of an attitude, rad: one atan2 instead of all three Euler angles.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Wrap an angle into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}
