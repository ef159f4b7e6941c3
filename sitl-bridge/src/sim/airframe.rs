//! The physical airframe: the `[vehicle]` section of an airframe TOML file.
//!
//! An airframe file has the top-level keys `name`, `description`, `[array]` (the
//! antenna array, read by `rf-model`; accepted and skipped here) and `[vehicle]`
//! (this module). Unknown keys, missing keys and out-of-range values are errors that
//! name the file, the key, the line and the accepted range.
//!
//! Motor numbering and spin directions follow ArduPilot's `AP_MotorsMatrix`:
//! quad-X: 1 front-right (CCW), 2 back-left (CCW), 3 front-left (CW), 4 back-right
//! (CW); quad-plus: 1 right (CCW), 2 left (CCW), 3 front (CW), 4 back (CW). The plus
//! layout is the paper's eq. 13 (roll from the left/right pair, pitch from the
//! front/back pair, yaw from the CW/CCW imbalance times the torque coefficient k).

use nalgebra::{Matrix3, Vector3};
use rf_model::textpos::line as line_of;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use toml::Spanned;

/// Standard gravity, m/s².
pub const GRAVITY_MSS: f64 = 9.80665;

/// Error loading an airframe file.
#[derive(Debug, thiserror::Error)]
pub enum AirframeError {
    /// The file could not be read.
    #[error("{file}: cannot read airframe file: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key, a missing key or a wrong type (the message
    /// carries the line and column).
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    /// A value outside its accepted range.
    #[error("{file}:{line}: `{key}` = {value} is out of range; expected {range}")]
    Range {
        file: String,
        line: usize,
        key: String,
        value: f64,
        range: String,
    },
    /// A parameter override in `[vehicle.params]` that the controller refuses.
    #[error("{file}:{line}: `vehicle.params.{name}`: {reason}")]
    Param {
        file: String,
        line: usize,
        name: String,
        reason: String,
    },
    /// The motors cannot lift the vehicle with margin to manoeuvre.
    #[error(
        "{file}: the motors give {max_thrust_n:.1} N in total but hovering needs {weight_n:.1} N; \
         expected total thrust at least 1.25 × weight (raise `vehicle.motor_thrust_max_n`)"
    )]
    CannotHover {
        file: String,
        max_thrust_n: f64,
        weight_n: f64,
    },
}

/// Motor layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum FrameType {
    /// Four arms at ±45° and ±135° from the nose.
    #[serde(rename = "quad-x")]
    QuadX,
    /// Four arms at 0°, 90°, 180°, 270° (the paper's eq. 13).
    #[serde(rename = "quad-plus")]
    QuadPlus,
}

/// One motor's place on the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Rotor hub position, metres, body FRD (z = 0: rotor plane through the centre of mass).
    pub pos_frd_m: Vector3<f64>,
    /// +1 for a counter-clockwise rotor (seen from above), whose reaction torque yaws
    /// the body clockwise (positive yaw); −1 for a clockwise rotor.
    pub yaw_dir: f64,
    /// Mixer factors (ArduPilot normalisation: roll/pitch scaled to ±0.5, yaw ±0.5).
    pub roll_factor: f64,
    pub pitch_factor: f64,
    pub yaw_factor: f64,
}

/// Battery model parameters (`[vehicle.battery]`).
#[derive(Debug, Clone, PartialEq)]
pub struct BatterySpec {
    /// Cells in series.
    pub cells: u32,
    /// Capacity, mAh.
    pub capacity_mah: f64,
    /// Open-circuit cell voltage when full, V.
    pub cell_full_v: f64,
    /// Open-circuit cell voltage when empty, V.
    pub cell_empty_v: f64,
    /// Pack internal resistance, Ω.
    pub internal_resistance_ohm: f64,
    /// Constant current for the avionics, A.
    pub avionics_current_a: f64,
    /// Overall propulsion efficiency (rotor figure of merit × motor × ESC), 0..1.
    pub power_efficiency: f64,
}

/// A physical airframe.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// Short name (`name` key).
    pub name: String,
    /// One-line description.
    pub description: String,
    /// Motor layout.
    pub frame: FrameType,
    /// Take-off mass, kg.
    pub mass_kg: f64,
    /// Inertia tensor about the centre of mass in body FRD, kg·m².
    pub inertia_kgm2: Matrix3<f64>,
    /// Centre-to-rotor distance, m.
    pub arm_length_m: f64,
    /// Thrust of one motor at full output, N.
    pub motor_thrust_max_n: f64,
    /// Thrust-curve curvature (ArduPilot MOT_THST_EXPO): thrust fraction =
    /// (1 − e)·x + e·x² of the throttle x between spin_min and spin_max.
    pub thrust_expo: f64,
    /// Output (0..1) below which a motor makes no thrust (MOT_SPIN_MIN).
    pub spin_min: f64,
    /// Output (0..1) at which a motor gives full thrust (MOT_SPIN_MAX).
    pub spin_max: f64,
    /// Output (0..1) when armed and idle on the ground (MOT_SPIN_ARM).
    pub spin_arm: f64,
    /// Rotor reaction torque per newton of thrust (the paper's k), N·m/N = m.
    pub yaw_torque_coeff_m: f64,
    /// First-order motor (thrust) time constant, s.
    pub motor_time_constant_s: f64,
    /// Linear body drag per axis (FRD), N per m/s of airspeed.
    pub drag_linear_frd_nspm: Vector3<f64>,
    /// Quadratic body drag per axis (FRD), N per (m/s)².
    pub drag_quad_frd_ns2pm2: Vector3<f64>,
    /// Aerodynamic rotational damping, N·m per rad/s.
    pub rot_damping_nmspr: f64,
    /// Propeller diameter, m (for the induced power in the battery model).
    pub prop_diameter_m: f64,
    /// Battery.
    pub battery: BatterySpec,
    /// Controller parameter overrides for this airframe (ArduPilot names, their
    /// units), as the file gives them: the controller's table checks them
    /// ([`crate::control::params::airframe_from_toml_str`], the loader every
    /// command uses).
    pub params: BTreeMap<String, f32>,
    /// The line of each override in its file, for messages.
    pub param_lines: BTreeMap<String, usize>,
}

// ---- raw file layout -------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    name: String,
    description: String,
    /// Owned by `rf-model`; skipped here.
    #[allow(dead_code)]
    array: Option<serde::de::IgnoredAny>,
    vehicle: RawVehicle,
}

type Num = Spanned<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    frame: FrameType,
    mass_kg: Num,
    ixx_kgm2: Num,
    iyy_kgm2: Num,
    izz_kgm2: Num,
    #[serde(default)]
    ixy_kgm2: Option<Num>,
    #[serde(default)]
    ixz_kgm2: Option<Num>,
    #[serde(default)]
    iyz_kgm2: Option<Num>,
    arm_length_m: Num,
    motor_thrust_max_n: Num,
    thrust_expo: Num,
    spin_min: Num,
    spin_max: Num,
    spin_arm: Num,
    yaw_torque_coeff_m: Num,
    motor_time_constant_s: Num,
    drag_linear_frd_nspm: Spanned<[f64; 3]>,
    drag_quad_frd_ns2pm2: Spanned<[f64; 3]>,
    rot_damping_nmspr: Num,
    prop_diameter_m: Num,
    battery: RawBattery,
    #[serde(default)]
    params: BTreeMap<String, Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBattery {
    cells: Spanned<i64>,
    capacity_mah: Num,
    cell_full_v: Num,
    cell_empty_v: Num,
    internal_resistance_ohm: Num,
    avionics_current_a: Num,
    power_efficiency: Num,
}

struct Checker<'a> {
    file: &'a str,
    text: &'a str,
}

impl Checker<'_> {
    /// `value` must lie in [min, max] (`open_min`: strictly above min).
    fn range(
        &self,
        key: &str,
        v: &Num,
        min: f64,
        max: f64,
        open_min: bool,
    ) -> Result<f64, AirframeError> {
        let x = *v.get_ref();
        let ok = x.is_finite() && (if open_min { x > min } else { x >= min }) && x <= max;
        if ok {
            Ok(x)
        } else {
            Err(self.range_err(key, v.span().start, x, min, max, open_min))
        }
    }

    fn range_err(
        &self,
        key: &str,
        offset: usize,
        x: f64,
        min: f64,
        max: f64,
        open_min: bool,
    ) -> AirframeError {
        let lo = if open_min { "(" } else { "[" };
        AirframeError::Range {
            file: self.file.to_string(),
            line: line_of(self.text, offset),
            key: key.to_string(),
            value: x,
            range: format!("{lo}{min}, {max}]"),
        }
    }

    fn vec3(
        &self,
        key: &str,
        v: &Spanned<[f64; 3]>,
        min: f64,
        max: f64,
    ) -> Result<Vector3<f64>, AirframeError> {
        for &x in v.get_ref() {
            if !(x.is_finite() && x >= min && x <= max) {
                return Err(self.range_err(key, v.span().start, x, min, max, false));
            }
        }
        let a = v.get_ref();
        Ok(Vector3::new(a[0], a[1], a[2]))
    }
}

impl Airframe {
    /// Load an airframe file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, AirframeError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| AirframeError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Parse an airframe from TOML text; `file` names the origin in error messages.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, AirframeError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| AirframeError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        let c = Checker { file, text };
        let v = &raw.vehicle;
        let mass_kg = c.range("vehicle.mass_kg", &v.mass_kg, 0.0, 100.0, true)?;
        let ixx = c.range("vehicle.ixx_kgm2", &v.ixx_kgm2, 0.0, 100.0, true)?;
        let iyy = c.range("vehicle.iyy_kgm2", &v.iyy_kgm2, 0.0, 100.0, true)?;
        let izz = c.range("vehicle.izz_kgm2", &v.izz_kgm2, 0.0, 100.0, true)?;
        let prod = |key: &str, x: &Option<Num>| -> Result<f64, AirframeError> {
            match x {
                Some(x) => c.range(key, x, -10.0, 10.0, false),
                None => Ok(0.0),
            }
        };
        let ixy = prod("vehicle.ixy_kgm2", &v.ixy_kgm2)?;
        let ixz = prod("vehicle.ixz_kgm2", &v.ixz_kgm2)?;
        let iyz = prod("vehicle.iyz_kgm2", &v.iyz_kgm2)?;
        #[rustfmt::skip]
        let inertia_kgm2 = Matrix3::new(
            ixx, -ixy, -ixz,
            -ixy, iyy, -iyz,
            -ixz, -iyz, izz,
        );
        if inertia_kgm2.cholesky().is_none() {
            return Err(AirframeError::Range {
                file: file.to_string(),
                line: line_of(text, v.ixx_kgm2.span().start),
                key: "vehicle.ixx_kgm2 … iyz_kgm2".into(),
                value: ixx,
                range: "a positive-definite inertia tensor".into(),
            });
        }
        let spin_min = c.range("vehicle.spin_min", &v.spin_min, 0.0, 0.5, false)?;
        let spin_max = c.range("vehicle.spin_max", &v.spin_max, 0.6, 1.0, false)?;
        let spin_arm = c.range("vehicle.spin_arm", &v.spin_arm, 0.0, spin_min, false)?;
        let b = &v.battery;
        let cells = *b.cells.get_ref();
        if !(1..=24).contains(&cells) {
            return Err(c.range_err(
                "vehicle.battery.cells",
                b.cells.span().start,
                cells as f64,
                1.0,
                24.0,
                false,
            ));
        }
        let cell_full_v = c.range(
            "vehicle.battery.cell_full_v",
            &b.cell_full_v,
            1.0,
            5.0,
            false,
        )?;
        let battery = BatterySpec {
            cells: cells as u32,
            capacity_mah: c.range(
                "vehicle.battery.capacity_mah",
                &b.capacity_mah,
                0.0,
                1.0e6,
                true,
            )?,
            cell_full_v,
            cell_empty_v: c.range(
                "vehicle.battery.cell_empty_v",
                &b.cell_empty_v,
                1.0,
                cell_full_v,
                false,
            )?,
            internal_resistance_ohm: c.range(
                "vehicle.battery.internal_resistance_ohm",
                &b.internal_resistance_ohm,
                0.0,
                1.0,
                false,
            )?,
            avionics_current_a: c.range(
                "vehicle.battery.avionics_current_a",
                &b.avionics_current_a,
                0.0,
                20.0,
                false,
            )?,
            power_efficiency: c.range(
                "vehicle.battery.power_efficiency",
                &b.power_efficiency,
                0.0,
                1.0,
                true,
            )?,
        };
        let mut af = Airframe {
            name: raw.name.clone(),
            description: raw.description.clone(),
            frame: v.frame,
            mass_kg,
            inertia_kgm2,
            arm_length_m: c.range("vehicle.arm_length_m", &v.arm_length_m, 0.0, 5.0, true)?,
            motor_thrust_max_n: c.range(
                "vehicle.motor_thrust_max_n",
                &v.motor_thrust_max_n,
                0.0,
                1000.0,
                true,
            )?,
            thrust_expo: c.range("vehicle.thrust_expo", &v.thrust_expo, 0.0, 1.0, false)?,
            spin_min,
            spin_max,
            spin_arm,
            yaw_torque_coeff_m: c.range(
                "vehicle.yaw_torque_coeff_m",
                &v.yaw_torque_coeff_m,
                0.0,
                0.5,
                true,
            )?,
            motor_time_constant_s: c.range(
                "vehicle.motor_time_constant_s",
                &v.motor_time_constant_s,
                0.0,
                1.0,
                true,
            )?,
            drag_linear_frd_nspm: c.vec3(
                "vehicle.drag_linear_frd_nspm",
                &v.drag_linear_frd_nspm,
                0.0,
                100.0,
            )?,
            drag_quad_frd_ns2pm2: c.vec3(
                "vehicle.drag_quad_frd_ns2pm2",
                &v.drag_quad_frd_ns2pm2,
                0.0,
                100.0,
            )?,
            rot_damping_nmspr: c.range(
                "vehicle.rot_damping_nmspr",
                &v.rot_damping_nmspr,
                0.0,
                10.0,
                false,
            )?,
            prop_diameter_m: c.range(
                "vehicle.prop_diameter_m",
                &v.prop_diameter_m,
                0.0,
                3.0,
                true,
            )?,
            battery,
            params: BTreeMap::new(),
            param_lines: BTreeMap::new(),
        };
        let weight_n = af.mass_kg * GRAVITY_MSS;
        let max_thrust_n = 4.0 * af.motor_thrust_max_n;
        if max_thrust_n < 1.25 * weight_n {
            return Err(AirframeError::CannotHover {
                file: file.to_string(),
                max_thrust_n,
                weight_n,
            });
        }
        for (name, value) in &v.params {
            af.params.insert(name.clone(), *value.get_ref() as f32);
            af.param_lines
                .insert(name.clone(), line_of(text, value.span().start));
        }
        Ok(af)
    }

    /// The four motors, in ArduPilot's numbering.
    pub fn motors(&self) -> [Motor; 4] {
        // (angle clockwise from the nose, deg; yaw direction)
        let layout: [(f64, f64); 4] = match self.frame {
            FrameType::QuadX => [(45.0, 1.0), (-135.0, 1.0), (-45.0, -1.0), (135.0, -1.0)],
            FrameType::QuadPlus => [(90.0, 1.0), (-90.0, 1.0), (0.0, -1.0), (180.0, -1.0)],
        };
        let raw = layout.map(|(ang_deg, dir)| {
            let a = f64::to_radians(ang_deg);
            // ArduPilot: roll factor cos(angle + 90°), pitch factor cos(angle).
            (a, dir, (a + std::f64::consts::FRAC_PI_2).cos(), a.cos())
        });
        let max_rp = raw
            .iter()
            .map(|r| r.2.abs().max(r.3.abs()))
            .fold(0.0, f64::max);
        raw.map(|(a, dir, rf, pf)| Motor {
            pos_frd_m: Vector3::new(a.cos(), a.sin(), 0.0) * self.arm_length_m,
            yaw_dir: dir,
            roll_factor: 0.5 * rf / max_rp,
            pitch_factor: 0.5 * pf / max_rp,
            yaw_factor: 0.5 * dir,
        })
    }

    /// Thrust fraction (0..1 of `motor_thrust_max_n`) for a motor output 0..1.
    pub fn thrust_fraction(&self, output: f64) -> f64 {
        let x = ((output - self.spin_min) / (self.spin_max - self.spin_min)).clamp(0.0, 1.0);
        (1.0 - self.thrust_expo) * x + self.thrust_expo * x * x
    }

    /// Thrust fraction each motor needs to hover (ArduPilot's MOT_THST_HOVER).
    pub fn hover_thrust_fraction(&self) -> f64 {
        self.mass_kg * GRAVITY_MSS / (4.0 * self.motor_thrust_max_n)
    }
}

/// Inverse of the thrust curve: motor output (0..1) for a thrust fraction, as
/// ArduPilot's `thrust_to_actuator` with MOT_THST_EXPO, MOT_SPIN_MIN, MOT_SPIN_MAX.
pub fn output_for_thrust_fraction(frac: f64, expo: f64, spin_min: f64, spin_max: f64) -> f64 {
    let f = frac.clamp(0.0, 1.0);
    let x = if expo.abs() < 1e-6 {
        f
    } else {
        let a = 1.0 - expo;
        (-a + (a * a + 4.0 * expo * f).sqrt()) / (2.0 * expo)
    };
    spin_min + (spin_max - spin_min) * x
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT: &str = include_str!("../../../config/airframes/default.toml");

    #[test]
    fn shipped_airframes_load() {
        for f in ["default.toml", "paper-table1.toml", "heavy-3kg.toml"] {
            let path = format!("{}/../config/airframes/{f}", env!("CARGO_MANIFEST_DIR"));
            let af = Airframe::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(af.hover_thrust_fraction() < 0.7, "{f} hovers too high");
        }
        let paper = Airframe::from_file(format!(
            "{}/../config/airframes/paper-table1.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        assert_eq!(paper.mass_kg, 2.0);
        assert_eq!(paper.inertia_kgm2[(0, 0)], 1.25);
        assert_eq!(paper.inertia_kgm2[(2, 2)], 2.5);
        assert_eq!(paper.arm_length_m, 0.25);
        assert_eq!(paper.frame, FrameType::QuadPlus);
    }

    #[test]
    fn unknown_key_is_an_error_with_its_line() {
        let text = DEFAULT.replace("mass_kg =", "mass_kgg = 1.0\nmass_kg =");
        let e = Airframe::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.toml") && e.contains("mass_kgg") && e.contains("line"),
            "{e}"
        );
    }

    #[test]
    fn missing_key_is_an_error() {
        let text: String = DEFAULT
            .lines()
            .filter(|l| !l.starts_with("izz_kgm2"))
            .collect::<Vec<_>>()
            .join("\n");
        let e = Airframe::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("izz_kgm2"), "{e}");
    }

    #[test]
    fn out_of_range_names_key_line_and_range() {
        let text = DEFAULT.replace("spin_max = 0.95", "spin_max = 1.7");
        let line = text
            .lines()
            .position(|l| l.starts_with("spin_max"))
            .unwrap()
            + 1;
        let e = Airframe::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("x.toml:{line}:")), "{e}");
        assert!(
            e.contains("vehicle.spin_max") && e.contains("[0.6, 1]"),
            "{e}"
        );
    }

    #[test]
    fn underpowered_airframe_is_refused() {
        let text = DEFAULT.replace("mass_kg = 1.5", "mass_kg = 5.0");
        let e = Airframe::from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("hovering needs"), "{e}");
    }

    #[test]
    fn thrust_curve_inverse_round_trips() {
        for &f in &[0.0, 0.1, 0.35, 0.8, 1.0] {
            let out = output_for_thrust_fraction(f, 0.65, 0.15, 0.95);
            let af = Airframe::from_toml_str(DEFAULT, "d").unwrap();
            assert!((af.thrust_fraction(out) - f).abs() < 1e-12);
        }
    }

    #[test]
    fn x_mixer_factors_follow_ardupilot() {
        let af = Airframe::from_toml_str(DEFAULT, "d").unwrap();
        let m = af.motors();
        // Motor 1 front-right: rolls left (negative), pitches up (positive), CCW.
        assert!((m[0].roll_factor + 0.5).abs() < 1e-12 && (m[0].pitch_factor - 0.5).abs() < 1e-12);
        assert_eq!(m[0].yaw_dir, 1.0);
        assert!(m[0].pos_frd_m.x > 0.0 && m[0].pos_frd_m.y > 0.0);
    }
}
