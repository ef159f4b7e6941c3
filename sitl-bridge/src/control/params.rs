//! Controller parameters, declared once with ArduPilot's names, units, ranges and
//! ArduCopter's defaults, for the controller, the airframe overrides and the MAVLink
//! parameter protocol.
//!
//! Units are ArduPilot's (cm/s, cm/s², centidegrees, …) so that a ground station
//! that knows ArduCopter reads and writes them unchanged; the controller converts to
//! SI when it reads them. The ranges are hard bounds: a little wider than
//! ArduPilot's advisory `@Range` where an airframe (the paper's, with ~70× a real
//! quad's inertia) needs it.
//!
//! Defaults verified against ArduPilot's source (AC_PosControl.cpp and
//! AC_AttitudeControl_Multi.h): PSC_POSXY_P 1.0, PSC_VELXY_P 2.0 / I 1.0 / D 0.5 /
//! IMAX 1000, PSC_VELXY_FLTD 5 Hz, PSC_POSZ_P 1.0, PSC_VELZ_P 5.0, PSC_ACCZ_P 0.5 /
//! I 1.0 / D 0 / IMAX 800, ATC_RAT_RLL/PIT P 0.135 / I 0.135 / D 0.0036 / IMAX 0.5 /
//! FLTD 20 Hz. Taken from ArduCopter's parameter documentation (not re-verified
//! here): ATC_RAT_YAW P 0.18 / I 0.018, ATC_ANG_*_P 4.5, ATC_ACCEL_R/P_MAX 110000,
//! ATC_ACCEL_Y_MAX 27000, ANGLE_MAX 3000, WPNAV_SPEED 1000, WPNAV_ACCEL 250,
//! WPNAV_SPEED_UP 250, WPNAV_SPEED_DN 150, WPNAV_ACCEL_Z 100, PSC_JERK_XY 5,
//! PSC_JERK_Z 5, PILOT_SPEED_UP 250, LAND_SPEED 50, MOT_SPIN_* and MOT_THST_*.

use crate::sim::airframe::{Airframe, AirframeError};

/// One parameter's declaration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// ArduPilot name (at most 16 characters).
    pub name: &'static str,
    /// Unit as ArduPilot writes it (`cm/s`, `cdeg`, …; empty for a pure gain).
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// ArduCopter default (before airframe overrides).
    pub default: f32,
    /// One line for the ground station.
    pub description: &'static str,
}

/// A refused parameter read or write.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No parameter of that name.
    #[error("no parameter named `{0}`")]
    Unknown(String),
    /// Value outside the accepted range.
    #[error("{name} = {value} is out of range; expected {min} ..= {max} {unit}")]
    OutOfRange {
        name: &'static str,
        value: f32,
        min: f32,
        max: f32,
        unit: &'static str,
    },
}

macro_rules! params {
    ($( $id:ident, $unit:literal, $min:expr, $max:expr, $def:expr, $desc:literal; )*) => {
        /// Index of a parameter (its ArduPilot name).
        #[allow(non_camel_case_types, clippy::upper_case_acronyms)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum P { $( $id ),* }

        const DEFS: &[ParamDef] = &[ $( ParamDef {
            name: stringify!($id), unit: $unit, min: $min, max: $max, default: $def,
            description: $desc,
        } ),* ];
    };
}

params! {
    PSC_POSXY_P,    "",      0.1, 5.0,    1.0,   "Horizontal position P gain: velocity per metre of error";
    PSC_VELXY_P,    "",      0.05, 8.0,   2.0,   "Horizontal velocity P gain: acceleration per m/s of error";
    PSC_VELXY_I,    "",      0.0, 4.0,    1.0,   "Horizontal velocity I gain";
    PSC_VELXY_D,    "",      0.0, 2.0,    0.5,   "Horizontal velocity D gain";
    PSC_VELXY_IMAX, "cm/s/s", 0.0, 4500.0, 1000.0, "Horizontal velocity integrator limit";
    PSC_VELXY_FLTD, "Hz",    0.5, 50.0,   5.0,   "Horizontal velocity D-term filter";
    PSC_POSZ_P,     "",      0.1, 5.0,    1.0,   "Vertical position P gain";
    PSC_VELZ_P,     "",      0.5, 15.0,   5.0,   "Vertical velocity P gain";
    PSC_ACCZ_P,     "",      0.05, 3.0,   0.5,   "Vertical acceleration P gain (throttle per 1000 cm/s/s)";
    PSC_ACCZ_I,     "",      0.0, 6.0,    1.0,   "Vertical acceleration I gain";
    PSC_ACCZ_D,     "",      0.0, 1.0,    0.0,   "Vertical acceleration D gain";
    PSC_ACCZ_IMAX,  "d%",    0.0, 1000.0, 800.0, "Vertical acceleration integrator limit, tenths of a percent of throttle";
    PSC_JERK_XY,    "m/s/s/s", 1.0, 50.0, 5.0,   "Horizontal jerk limit of the position target";
    PSC_JERK_Z,     "m/s/s/s", 1.0, 50.0, 5.0,   "Vertical jerk limit of the position target";
    ATC_ANG_RLL_P,  "",      0.5, 12.0,   4.5,   "Roll angle P gain: rate per radian of error";
    ATC_ANG_PIT_P,  "",      0.5, 12.0,   4.5,   "Pitch angle P gain";
    ATC_ANG_YAW_P,  "",      0.5, 12.0,   4.5,   "Yaw angle P gain";
    ATC_RAT_RLL_P,  "",      0.0, 10.0,   0.135, "Roll rate P gain: normalised output per rad/s";
    ATC_RAT_RLL_I,  "",      0.0, 10.0,   0.135, "Roll rate I gain";
    ATC_RAT_RLL_D,  "",      0.0, 1.0,    0.0036, "Roll rate D gain";
    ATC_RAT_RLL_IMAX, "",    0.0, 1.0,    0.5,   "Roll rate integrator limit";
    ATC_RAT_RLL_FLTD, "Hz",  1.0, 100.0,  20.0,  "Roll rate D-term filter";
    ATC_RAT_PIT_P,  "",      0.0, 10.0,   0.135, "Pitch rate P gain";
    ATC_RAT_PIT_I,  "",      0.0, 10.0,   0.135, "Pitch rate I gain";
    ATC_RAT_PIT_D,  "",      0.0, 1.0,    0.0036, "Pitch rate D gain";
    ATC_RAT_PIT_IMAX, "",    0.0, 1.0,    0.5,   "Pitch rate integrator limit";
    ATC_RAT_PIT_FLTD, "Hz",  1.0, 100.0,  20.0,  "Pitch rate D-term filter";
    ATC_RAT_YAW_P,  "",      0.0, 20.0,   0.18,  "Yaw rate P gain";
    ATC_RAT_YAW_I,  "",      0.0, 10.0,   0.018, "Yaw rate I gain";
    ATC_RAT_YAW_D,  "",      0.0, 1.0,    0.0,   "Yaw rate D gain";
    ATC_RAT_YAW_IMAX, "",    0.0, 1.0,    0.5,   "Yaw rate integrator limit";
    ATC_RAT_YAW_FLTE, "Hz",  0.5, 100.0,  2.5,   "Yaw rate error filter";
    ATC_ACCEL_R_MAX, "cdeg/s/s", 100.0, 180000.0, 110000.0, "Roll acceleration limit of the angle controller";
    ATC_ACCEL_P_MAX, "cdeg/s/s", 100.0, 180000.0, 110000.0, "Pitch acceleration limit of the angle controller";
    ATC_ACCEL_Y_MAX, "cdeg/s/s", 100.0, 72000.0, 27000.0, "Yaw acceleration limit of the angle controller";
    ANGLE_MAX,      "cdeg",  1000.0, 8000.0, 3000.0, "Maximum lean angle";
    WPNAV_SPEED,    "cm/s",  20.0, 2000.0, 1000.0, "Horizontal cruise speed of the position controller";
    WPNAV_ACCEL,    "cm/s/s", 50.0, 500.0, 250.0, "Horizontal acceleration of the position controller";
    WPNAV_SPEED_UP, "cm/s",  10.0, 1000.0, 250.0, "Climb speed of the position controller";
    WPNAV_SPEED_DN, "cm/s",  10.0, 500.0, 150.0, "Descent speed of the position controller";
    WPNAV_ACCEL_Z,  "cm/s/s", 50.0, 500.0, 100.0, "Vertical acceleration of the position controller";
    PILOT_SPEED_UP, "cm/s",  50.0, 500.0, 250.0, "Climb rate for pilot-style (Level) control";
    PILOT_SPEED_DN, "cm/s",  0.0, 500.0,  0.0,   "Descent rate for pilot-style control (0: PILOT_SPEED_UP)";
    LAND_SPEED,     "cm/s",  30.0, 200.0, 50.0,  "Final descent rate when landing";
    MOT_SPIN_ARM,   "",      0.0, 0.2,    0.10,  "Motor output when armed and idle";
    MOT_SPIN_MIN,   "",      0.0, 0.3,    0.15,  "Motor output at zero thrust in flight";
    MOT_SPIN_MAX,   "",      0.9, 1.0,    0.95,  "Motor output at full thrust";
    MOT_THST_EXPO,  "",      -1.0, 1.0,   0.65,  "Thrust curve curvature";
    MOT_THST_HOVER, "",      0.125, 0.6875, 0.35, "Thrust fraction to hover";
}

/// The controller's parameter values, indexed by [`P`] or by name.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    values: Vec<f32>,
}

impl Default for ControlParams {
    /// ArduCopter's defaults.
    fn default() -> Self {
        Self {
            values: DEFS.iter().map(|d| d.default).collect(),
        }
    }
}

impl std::ops::Index<P> for ControlParams {
    type Output = f32;
    fn index(&self, p: P) -> &f32 {
        &self.values[p as usize]
    }
}

/// Loads an airframe file with its controller overrides checked
/// ([`airframe_from_toml_str`]).
pub fn load_airframe(path: impl AsRef<std::path::Path>) -> Result<Airframe, AirframeError> {
    let af = Airframe::from_file(path.as_ref())?;
    check_overrides(&af, &path.as_ref().display().to_string())?;
    Ok(af)
}

/// Parses an airframe (physics: [`Airframe::from_toml_str`]) and checks its
/// `[vehicle.params]` overrides against the controller's table, so that a typo
/// or an out-of-range gain is refused at load time with its line; `file` names
/// the origin in messages.
pub fn airframe_from_toml_str(text: &str, file: &str) -> Result<Airframe, AirframeError> {
    let af = Airframe::from_toml_str(text, file)?;
    check_overrides(&af, file)?;
    Ok(af)
}

fn check_overrides(af: &Airframe, file: &str) -> Result<(), AirframeError> {
    let mut probe = ControlParams::for_airframe(af);
    for (name, &x) in &af.params {
        probe.set(name, x).map_err(|e| AirframeError::Param {
            file: file.to_string(),
            line: af.param_lines.get(name).copied().unwrap_or(0),
            name: name.clone(),
            reason: e.to_string(),
        })?;
    }
    Ok(())
}

impl ControlParams {
    /// Every parameter's declaration, in a stable order (the MAVLink index).
    pub fn param_defs() -> &'static [ParamDef] {
        DEFS
    }

    /// Defaults adjusted to an airframe: the MOT_* values describe its motors, then
    /// its `[vehicle.params]` overrides are applied (they were validated on load).
    pub fn for_airframe(af: &Airframe) -> Self {
        let mut p = Self::default();
        let mut put = |id: P, v: f64| {
            let d = &DEFS[id as usize];
            p.values[id as usize] = (v as f32).clamp(d.min, d.max);
        };
        put(P::MOT_SPIN_ARM, af.spin_arm);
        put(P::MOT_SPIN_MIN, af.spin_min);
        put(P::MOT_SPIN_MAX, af.spin_max);
        put(P::MOT_THST_EXPO, af.thrust_expo);
        put(P::MOT_THST_HOVER, af.hover_thrust_fraction());
        for (name, &v) in &af.params {
            // Checked when the airframe was loaded (load_airframe); one loaded
            // without the check, or built by hand, keeps the default.
            let _ = p.set(name, v);
        }
        p
    }

    /// Index of a parameter name in [`ControlParams::param_defs`].
    pub fn index_of(name: &str) -> Option<usize> {
        DEFS.iter().position(|d| d.name == name)
    }

    /// A parameter's value by name.
    pub fn get(&self, name: &str) -> Option<f32> {
        Self::index_of(name).map(|i| self.values[i])
    }

    /// Set a parameter by name; out of range or unknown is refused, naming the range.
    pub fn set(&mut self, name: &str, value: f32) -> Result<(), ParamError> {
        let i = Self::index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        let d = &DEFS[i];
        if !(value.is_finite() && value >= d.min && value <= d.max) {
            return Err(ParamError::OutOfRange {
                name: d.name,
                value,
                min: d.min,
                max: d.max,
                unit: d.unit,
            });
        }
        self.values[i] = value;
        Ok(())
    }

    /// Value as f64 (the controller's working precision).
    pub(crate) fn f(&self, p: P) -> f64 {
        self[p] as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT_AIRFRAME: &str = include_str!("../../../config/airframes/default.toml");

    #[test]
    fn a_bad_override_in_an_airframe_is_refused_with_its_line() {
        let text =
            DEFAULT_AIRFRAME.replace("[vehicle.params]", "[vehicle.params]\nATC_RAT_RLL_Q = 1.0");
        let line = text
            .lines()
            .position(|l| l.starts_with("ATC_RAT_RLL_Q"))
            .expect("inserted")
            + 1;
        let e = airframe_from_toml_str(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("x.toml:{line}:")) && e.contains("ATC_RAT_RLL_Q"),
            "{e}"
        );
        // The physics alone does not know the controller's table.
        assert!(Airframe::from_toml_str(&text, "x.toml").is_ok());
        assert!(airframe_from_toml_str(DEFAULT_AIRFRAME, "d").is_ok());
    }

    #[test]
    fn defaults_are_arducopters() {
        let p = ControlParams::default();
        assert_eq!(p.get("PSC_POSXY_P"), Some(1.0));
        assert_eq!(p.get("PSC_VELXY_P"), Some(2.0));
        assert_eq!(p.get("ATC_RAT_RLL_P"), Some(0.135));
        assert_eq!(p.get("WPNAV_SPEED"), Some(1000.0));
        assert_eq!(p.get("ANGLE_MAX"), Some(3000.0));
    }

    #[test]
    fn names_are_unique_and_fit_mavlink() {
        let defs = ControlParams::param_defs();
        for (i, d) in defs.iter().enumerate() {
            assert!(d.name.len() <= 16, "{} too long for PARAM_VALUE", d.name);
            assert!(
                d.min <= d.default && d.default <= d.max,
                "{} default out of range",
                d.name
            );
            assert_eq!(ControlParams::index_of(d.name), Some(i));
        }
    }

    #[test]
    fn set_sticks_and_range_is_enforced() {
        let mut p = ControlParams::default();
        p.set("WPNAV_SPEED", 500.0).unwrap();
        assert_eq!(p.get("WPNAV_SPEED"), Some(500.0));
        let e = p.set("WPNAV_SPEED", 5000.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "WPNAV_SPEED = 5000 is out of range; expected 20 ..= 2000 cm/s"
        );
        assert_eq!(p.get("WPNAV_SPEED"), Some(500.0));
        assert!(matches!(p.set("NOPE", 1.0), Err(ParamError::Unknown(_))));
        assert!(p.set("ANGLE_MAX", f32::NAN).is_err());
    }
}
