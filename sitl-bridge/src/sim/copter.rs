//! 6-DoF quadrotor rigid body: the paper's eq. 12–13 without small-angle shortcuts.
//!
//! State: position and velocity in local NED, attitude as a unit quaternion (body
//! FRD → NED), body rates in FRD, and each motor's thrust. Forces: rotor thrust along
//! body −z, body drag (linear + quadratic in airspeed, i.e. velocity relative to the
//! wind), gravity, ground reaction. Torques: each rotor's thrust moment `r × F`, its
//! reaction torque `±k·T` about body z, aerodynamic rotational damping; Euler's
//! equations with the full inertia tensor including the gyroscopic term `ω × Iω`.
//!
//! Integration: semi-implicit (symplectic) Euler at a fixed step (400 Hz or more):
//! velocity and body rate are advanced with the current forces, then position with
//! the new velocity and attitude with the rotation `exp(ω·dt)` of the new rate (its
//! Taylor series, exact to 1e-12 at these step sizes), and the quaternion is
//! renormalised. Why not RK4: a step costs one force
//! evaluation instead of four (100 vehicles must run far faster than real time), the
//! scheme does not drift in energy for the conservative parts (checked by a test),
//! and at 400 Hz its local error is far below the model's own uncertainty. The motor
//! lag is integrated exactly for a held command (`1 − exp(−dt/τ)`).
//!
//! Ground: the ground is the plane `down = ground_down_m` (the spawn height). On the
//! ground the vehicle is `landed`: it does not sink, slide or tip (levelled, keeping
//! its heading), and it lifts off when the thrust's upward component exceeds its
//! weight. Touching down zeroes its velocity (a rigid, high-friction ground).

use super::airframe::{Airframe, GRAVITY_MSS, Motor};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// The true state of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Simulated time since creation, s.
    pub time_s: f64,
    /// Position, m, local NED.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, m/s, NED.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude, body FRD → NED.
    pub att: UnitQuaternion<f64>,
    /// Body rates, rad/s, FRD.
    pub rate_frd_radps: Vector3<f64>,
    /// Kinematic acceleration over the last step, m/s², NED (zero when landed).
    pub accel_ned_mss: Vector3<f64>,
    /// Each motor's thrust, N (ArduPilot motor order).
    pub motor_thrust_n: [f64; 4],
    /// Resting on the ground.
    pub landed: bool,
}

impl RigidBodyState {
    /// Specific force an accelerometer would measure, m/s², body FRD.
    pub fn specific_force_frd_mss(&self) -> Vector3<f64> {
        let f_ned = self.accel_ned_mss - Vector3::new(0.0, 0.0, GRAVITY_MSS);
        self.att.inverse_transform_vector(&f_ned)
    }

    /// Euler angles (roll, pitch, yaw), rad, ZYX convention.
    pub fn euler_rad(&self) -> (f64, f64, f64) {
        self.att.euler_angles()
    }
}

/// A simulated quadrotor body.
#[derive(Debug, Clone)]
pub struct Copter {
    motors: [Motor; 4],
    mass_kg: f64,
    inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    thrust_max_n: f64,
    thrust_expo: f64,
    spin_min: f64,
    spin_span: f64,
    yaw_k_m: f64,
    motor_tau_s: f64,
    drag_lin: Vector3<f64>,
    drag_quad: Vector3<f64>,
    rot_damping: f64,
    /// Cached motor-lag blend factor for the last dt.
    lag_cache: (f64, f64),
    ground_down_m: f64,
    state: RigidBodyState,
}

/// `exp(θ/2)` for a small rotation vector θ, by its Taylor series (no trigonometry):
/// the error is below 1e-12 for |θ| < 0.05 rad, i.e. body rates up to 20 rad/s at
/// 400 Hz; larger steps fall back to the exact form.
fn rotation_increment(theta: &Vector3<f64>) -> UnitQuaternion<f64> {
    let t2 = theta.norm_squared();
    if t2 > 0.0025 {
        return UnitQuaternion::from_scaled_axis(*theta);
    }
    let w = 1.0 - t2 / 8.0 + t2 * t2 / 384.0;
    let k = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0;
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
        w,
        k * theta.x,
        k * theta.y,
        k * theta.z,
    ))
}

/// Level attitude with the heading of `q`.
fn level_with_heading(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = q.euler_angles();
    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
}

impl Copter {
    /// A vehicle resting on the ground at `pos_ned_m` (its height defines the
    /// ground), heading `yaw_rad` clockwise from north.
    pub fn new(af: &Airframe, pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        let state = RigidBodyState {
            time_s: 0.0,
            pos_ned_m,
            vel_ned_mps: Vector3::zeros(),
            att: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            rate_frd_radps: Vector3::zeros(),
            accel_ned_mss: Vector3::zeros(),
            motor_thrust_n: [0.0; 4],
            landed: true,
        };
        Self::with_state(af, state, pos_ned_m.z)
    }

    /// A vehicle in an arbitrary state (e.g. hovering at altitude, for tests), with
    /// the ground at `ground_down_m`.
    pub fn with_state(af: &Airframe, state: RigidBodyState, ground_down_m: f64) -> Self {
        let inertia = af.inertia_kgm2;
        // The airframe loader checks positive-definiteness, so the inverse exists.
        let inertia_inv = inertia.try_inverse().unwrap_or_else(Matrix3::identity);
        Self {
            motors: af.motors(),
            mass_kg: af.mass_kg,
            inertia,
            inertia_inv,
            thrust_max_n: af.motor_thrust_max_n,
            thrust_expo: af.thrust_expo,
            spin_min: af.spin_min,
            spin_span: af.spin_max - af.spin_min,
            yaw_k_m: af.yaw_torque_coeff_m,
            motor_tau_s: af.motor_time_constant_s,
            drag_lin: af.drag_linear_frd_nspm,
            drag_quad: af.drag_quad_frd_ns2pm2,
            rot_damping: af.rot_damping_nmspr,
            lag_cache: (f64::NAN, 0.0),
            ground_down_m,
            state,
        }
    }

    /// The true state.
    pub fn state(&self) -> &RigidBodyState {
        &self.state
    }

    /// Ground height (down coordinate), m.
    pub fn ground_down_m(&self) -> f64 {
        self.ground_down_m
    }

    /// Mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Thrust of one motor at output `u` (0..1), N, steady state.
    fn thrust_of(&self, u: f64) -> f64 {
        let x = ((u - self.spin_min) / self.spin_span).clamp(0.0, 1.0);
        self.thrust_max_n * ((1.0 - self.thrust_expo) * x + self.thrust_expo * x * x)
    }

    /// Advance by `dt_s` with motor outputs `motor_cmd` (0..1, ArduPilot motor
    /// order; values outside are clamped, NaN counts as 0) in a wind of
    /// `wind_ned_mps`.
    pub fn step(&mut self, dt_s: f64, motor_cmd: &[f64; 4], wind_ned_mps: &Vector3<f64>) {
        if dt_s <= 0.0 || !dt_s.is_finite() {
            return;
        }
        if self.lag_cache.0 != dt_s {
            self.lag_cache = (dt_s, 1.0 - (-dt_s / self.motor_tau_s).exp());
        }
        let blend = self.lag_cache.1;
        let s = &mut self.state;
        let mut thrust_sum = 0.0;
        let mut torque_frd = Vector3::zeros();
        for (i, m) in self.motors.iter().enumerate() {
            let u = if motor_cmd[i].is_nan() {
                0.0
            } else {
                motor_cmd[i]
            };
            let x = ((u - self.spin_min) / self.spin_span).clamp(0.0, 1.0);
            let t_cmd =
                self.thrust_max_n * ((1.0 - self.thrust_expo) * x + self.thrust_expo * x * x);
            let t = s.motor_thrust_n[i] + blend * (t_cmd - s.motor_thrust_n[i]);
            s.motor_thrust_n[i] = t;
            thrust_sum += t;
            // r × (0, 0, −T) = (−y·T, x·T, 0), plus the rotor's reaction torque.
            torque_frd += Vector3::new(
                -m.pos_frd_m.y * t,
                m.pos_frd_m.x * t,
                m.yaw_dir * self.yaw_k_m * t,
            );
        }
        let rot = s.att.to_rotation_matrix();
        let air_frd = rot.inverse_transform_vector(&(s.vel_ned_mps - wind_ned_mps));
        let drag_frd = -(self.drag_lin.component_mul(&air_frd)
            + self
                .drag_quad
                .component_mul(&air_frd.abs().component_mul(&air_frd)));
        let force_frd = Vector3::new(0.0, 0.0, -thrust_sum) + drag_frd;
        let force_ned = rot * force_frd + Vector3::new(0.0, 0.0, self.mass_kg * GRAVITY_MSS);
        s.time_s += dt_s;

        if s.landed {
            // Lift off only when the net force points up; otherwise the ground holds it.
            if force_ned.z >= 0.0 {
                s.vel_ned_mps = Vector3::zeros();
                s.rate_frd_radps = Vector3::zeros();
                s.accel_ned_mss = Vector3::zeros();
                s.pos_ned_m.z = self.ground_down_m;
                s.att = level_with_heading(&s.att);
                return;
            }
            s.landed = false;
        }

        let accel = force_ned / self.mass_kg;
        torque_frd -= self.rot_damping * s.rate_frd_radps;
        let w = s.rate_frd_radps;
        let w_dot = self.inertia_inv * (torque_frd - w.cross(&(self.inertia * w)));
        s.vel_ned_mps += accel * dt_s;
        s.pos_ned_m += s.vel_ned_mps * dt_s;
        s.rate_frd_radps += w_dot * dt_s;
        s.att *= rotation_increment(&(s.rate_frd_radps * dt_s));
        s.att.renormalize_fast();
        s.accel_ned_mss = accel;

        if s.pos_ned_m.z >= self.ground_down_m {
            s.pos_ned_m.z = self.ground_down_m;
            if s.vel_ned_mps.z >= 0.0 {
                s.landed = true;
                s.vel_ned_mps = Vector3::zeros();
                s.rate_frd_radps = Vector3::zeros();
                s.accel_ned_mss = Vector3::zeros();
                s.att = level_with_heading(&s.att);
            }
        }
    }

    /// Thrust each motor would settle at for output `u`, N (for tests and tuning).
    pub fn steady_thrust_n(&self, u: f64) -> f64 {
        self.thrust_of(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::airframe::output_for_thrust_fraction;

    fn airframe(name: &str) -> Airframe {
        Airframe::from_file(format!(
            "{}/../config/airframes/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
    }

    fn airborne(af: &Airframe, alt_m: f64) -> Copter {
        let state = RigidBodyState {
            time_s: 0.0,
            pos_ned_m: Vector3::new(0.0, 0.0, -alt_m),
            vel_ned_mps: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            rate_frd_radps: Vector3::zeros(),
            accel_ned_mss: Vector3::zeros(),
            motor_thrust_n: [0.0; 4],
            landed: false,
        };
        Copter::with_state(af, state, 0.0)
    }

    const DT: f64 = 1.0 / 400.0;

    #[test]
    fn free_fall_follows_gravity() {
        // Without drag: exactly v = g·t; semi-implicit Euler drops ½g·t² + ½g·t·dt.
        let text = include_str!("../../../config/airframes/default.toml")
            .replace("[0.15, 0.15, 0.25]", "[0.0, 0.0, 0.0]")
            .replace("[0.03, 0.03, 0.06]", "[0.0, 0.0, 0.0]");
        let af = Airframe::from_toml_str(&text, "t").unwrap();
        let mut c = airborne(&af, 100.0);
        for _ in 0..400 {
            c.step(DT, &[0.0; 4], &Vector3::zeros());
        }
        let s = c.state();
        assert!(
            (s.vel_ned_mps.z - GRAVITY_MSS).abs() < 1e-9,
            "{}",
            s.vel_ned_mps.z
        );
        let drop = s.pos_ned_m.z + 100.0;
        assert!(
            (drop - 0.5 * GRAVITY_MSS * (1.0 + DT)).abs() < 1e-9,
            "drop {drop}"
        );
        assert!((s.accel_ned_mss.z - GRAVITY_MSS).abs() < 1e-12);
        // With the airframe's drag the fall is slower.
        let mut d = airborne(&airframe("default"), 100.0);
        for _ in 0..400 {
            d.step(DT, &[0.0; 4], &Vector3::zeros());
        }
        assert!(d.state().vel_ned_mps.z < 0.9 * GRAVITY_MSS);
    }

    #[test]
    fn hover_thrust_balances_weight() {
        for name in ["default", "paper-table1"] {
            let af = airframe(name);
            let u = output_for_thrust_fraction(
                af.hover_thrust_fraction(),
                af.thrust_expo,
                af.spin_min,
                af.spin_max,
            );
            let mut c = airborne(&af, 10.0);
            c.state.motor_thrust_n = [af.mass_kg * GRAVITY_MSS / 4.0; 4];
            for _ in 0..4000 {
                c.step(DT, &[u; 4], &Vector3::zeros());
            }
            let s = c.state();
            // Ten seconds at the hover output: stays within 1 mm and level.
            assert!(
                (s.pos_ned_m.z + 10.0).abs() < 1e-3,
                "{name}: {}",
                s.pos_ned_m.z
            );
            assert!(s.rate_frd_radps.norm() < 1e-9, "{name}");
        }
    }

    #[test]
    fn yaw_torque_spins_about_z_only() {
        let af = airframe("default");
        let hover = output_for_thrust_fraction(
            af.hover_thrust_fraction(),
            af.thrust_expo,
            af.spin_min,
            af.spin_max,
        );
        let mut c = airborne(&af, 50.0);
        // CCW motors (1, 2) up, CW motors (3, 4) down: same total thrust, net +yaw torque.
        let d = 0.05;
        let cmd = [hover + d, hover + d, hover - d, hover - d];
        for _ in 0..200 {
            c.step(DT, &cmd, &Vector3::zeros());
        }
        let s = c.state();
        assert!(s.rate_frd_radps.z > 0.5, "yaw rate {}", s.rate_frd_radps.z);
        assert!(s.rate_frd_radps.x.abs() < 1e-9 && s.rate_frd_radps.y.abs() < 1e-9);
        let (r, p, _) = s.euler_rad();
        assert!(r.abs() < 1e-9 && p.abs() < 1e-9);
    }

    #[test]
    fn torque_free_spin_conserves_energy_and_momentum() {
        // Asymmetric inertia, no drag, no thrust, no gravity effect on rotation: the
        // angular momentum in NED and the rotational energy must stay constant.
        let text = include_str!("../../../config/airframes/default.toml")
            .replace("iyy_kgm2 = 0.015", "iyy_kgm2 = 0.02")
            .replace("rot_damping_nmspr = 0.002", "rot_damping_nmspr = 0.0");
        let af = Airframe::from_toml_str(&text, "t").unwrap();
        let mut c = airborne(&af, 1.0e6);
        c.state.rate_frd_radps = Vector3::new(0.3, 2.0, 0.5);
        let i = af.inertia_kgm2;
        let energy = |s: &RigidBodyState| 0.5 * s.rate_frd_radps.dot(&(i * s.rate_frd_radps));
        let momentum = |s: &RigidBodyState| s.att * (i * s.rate_frd_radps);
        let (e0, h0) = (energy(c.state()), momentum(c.state()));
        for _ in 0..4000 {
            c.step(DT, &[0.0; 4], &c.state().vel_ned_mps.clone());
        }
        let (e1, h1) = (energy(c.state()), momentum(c.state()));
        // Ten seconds of tumbling: energy within 1 %, momentum direction within 2 %.
        assert!((e1 - e0).abs() / e0 < 0.01, "energy {e0} → {e1}");
        assert!((h1 - h0).norm() / h0.norm() < 0.02, "momentum {h0} → {h1}");
        assert!((c.state().att.norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn sits_on_the_ground_and_takes_off() {
        let af = airframe("default");
        let mut c = Copter::new(&af, Vector3::new(3.0, 4.0, 0.0), 1.0);
        for _ in 0..800 {
            c.step(DT, &[af.spin_arm; 4], &Vector3::new(5.0, 0.0, 0.0));
        }
        let s = c.state();
        assert!(
            s.landed && s.pos_ned_m == Vector3::new(3.0, 4.0, 0.0),
            "{s:?}"
        );
        assert!((s.euler_rad().2 - 1.0).abs() < 1e-12);
        // Full power: off the ground and climbing.
        for _ in 0..400 {
            c.step(DT, &[0.9; 4], &Vector3::zeros());
        }
        assert!(!c.state().landed && c.state().pos_ned_m.z < -1.0);
        // Motors off: falls back and stops on the ground without sinking.
        for _ in 0..2000 {
            c.step(DT, &[0.0; 4], &Vector3::zeros());
        }
        let s = c.state();
        assert!(s.landed && s.pos_ned_m.z == 0.0 && s.vel_ned_mps.norm() == 0.0);
    }

    #[test]
    fn motor_lag_is_first_order() {
        let af = airframe("default");
        let mut c = airborne(&af, 100.0);
        let tau = af.motor_time_constant_s;
        let steps = (tau / DT).round() as usize;
        for _ in 0..steps {
            c.step(DT, &[0.95; 4], &Vector3::zeros());
        }
        // After one time constant: 1 − e⁻¹ ≈ 63 % of full thrust.
        let frac = c.state().motor_thrust_n[0] / af.motor_thrust_max_n;
        assert!((frac - 0.632).abs() < 0.01, "{frac}");
    }
}
