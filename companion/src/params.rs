//! The companion's own parameters (MAVLink parameter protocol, component 191): one
//! table with name, default, range, unit and meaning, used by the parameter
//! protocol, the state file and the guidance configuration.
//!
//! Values are f32 as on the wire. INT32 parameters hold whole numbers, carried
//! float-cast (ArduPilot's habit) — the value 201 is sent as 201.0.
//!
//! State file (TOML): one `NAME = value` per parameter, written atomically (a temp
//! file in the same directory, synced, then renamed over the old one). A parameter
//! missing from the file keeps its default (so a newer build reads an older file);
//! an unknown name, a non-number or a value out of range is an error naming the
//! file, the key, the line and the accepted range.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use mavlink::dialects::ardupilotmega::MavParamType;
use rf_model::IfcId;

use crate::guidance::{FsAction, GuidanceConfig, GuidanceMode, Offset, SetpointFrame};
use crate::roles::{self, BeaconMode};

/// One parameter's declaration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// MAVLink param_id (≤ 16 characters).
    pub name: &'static str,
    /// Value at first start.
    pub default: f32,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// Unit ("" when dimensionless).
    pub unit: &'static str,
    /// What it does.
    pub description: &'static str,
    /// MAV_PARAM_TYPE on the wire.
    pub param_type: MavParamType,
}

const REAL32: MavParamType = MavParamType::MAV_PARAM_TYPE_REAL32;
const INT32: MavParamType = MavParamType::MAV_PARAM_TYPE_INT32;

/// The table, in index order (PARAM_VALUE param_index).
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "IFC_TG",
        default: 100.0,
        min: 100.0,
        max: 916.0,
        unit: "",
        description: "Own IFC code, tier*100+group (100 = 1.0 swarm leader, 201 = 2.1); a change switches the role and the beacon code at once",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_TG",
        default: 0.0,
        min: 0.0,
        max: 916.0,
        unit: "",
        description: "Leader to follow, tier*100+group; 0 = by the tier rule (T>=3 follows (T-1).G, tier 2 follows 1.0)",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_OFS_X",
        default: -2.0,
        min: -100.0,
        max: 100.0,
        unit: "m",
        description: "Offset from the leader, ahead (+) along the leader's heading",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_OFS_Y",
        default: 0.0,
        min: -100.0,
        max: 100.0,
        unit: "m",
        description: "Offset from the leader, right (+) of the leader's heading",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_OFS_Z",
        default: 0.0,
        min: -100.0,
        max: 100.0,
        unit: "m",
        description: "Offset from the leader, below (+) the leader",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_TIMEOUT",
        default: 3.0,
        min: 0.1,
        max: 60.0,
        unit: "s",
        description: "Leader neither heard on the radio nor seen on the array for this long: hold position",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_FS_TIMEOUT",
        default: 10.0,
        min: 0.0,
        max: 600.0,
        unit: "s",
        description: "Holding for this long: take FOLL_FS_ACTION",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_FS_ACTION",
        default: 1.0,
        min: 0.0,
        max: 2.0,
        unit: "",
        description: "Leader-loss failsafe: 0 hold, 1 RTL, 2 LAND",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_MIN_SEP",
        default: 1.0,
        min: 0.0,
        max: 50.0,
        unit: "m",
        description: "Never command a setpoint closer than this to any known vehicle",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_SLOT_ACC",
        default: 1.0,
        min: 0.0,
        max: 10.0,
        unit: "m/s/s",
        description: "Slot's acceleration round the leader when it turns (0: turns at once)",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_GUIDANCE",
        default: 0.0,
        min: 0.0,
        max: 1.0,
        unit: "",
        description: "Guidance: 0 DoA-aided, 1 gps-only (the array ignored)",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_SP_RATE",
        default: 20.0,
        min: 1.0,
        max: 50.0,
        unit: "Hz",
        description: "Setpoint rate (at most the array frame rate in lockstep)",
        param_type: REAL32,
    },
    ParamSpec {
        name: "BCN_ENABLE",
        default: 2.0,
        min: 0.0,
        max: 2.0,
        unit: "",
        description: "Own IFC beacon: 0 off, 1 on, 2 auto (on while anyone follows me or I am tier 1)",
        param_type: INT32,
    },
    ParamSpec {
        name: "BCN_POWER",
        default: 0.0,
        min: -40.0,
        max: 30.0,
        unit: "dBm",
        description: "Beacon transmit power (whole dBm in the ATCC)",
        param_type: REAL32,
    },
    ParamSpec {
        name: "ATCC_RATE",
        default: 10.0,
        min: 1.0,
        max: 20.0,
        unit: "Hz",
        description: "ATCC (FOLLOW_TARGET) broadcast rate on the radio",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_RANGE_W",
        default: 0.9,
        min: 0.0,
        max: 1.0,
        unit: "",
        description: "Weight of the beacon's RSSI range against the GPS range along the DoA",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_SP_FRAME",
        default: 0.0,
        min: 0.0,
        max: 1.0,
        unit: "",
        description: "Setpoint message: 0 SET_POSITION_TARGET_LOCAL_NED from the EKF origin (position, velocity, acceleration), 1 SET_POSITION_TARGET_GLOBAL_INT (ArduCopter ignores its acceleration)",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_SYSID",
        default: 0.0,
        min: 0.0,
        max: 254.0,
        unit: "",
        description: "MAVLink system id of the leader's vehicle; 0 = whoever carries the leader's IFC; never this vehicle's own",
        param_type: INT32,
    },
    ParamSpec {
        name: "FOLL_TKOFF_ALT",
        default: 2.5,
        min: 0.5,
        max: 100.0,
        unit: "m",
        description: "Height above home below which setpoints are never sent (a takeoff is left to finish), and the least height of the companion's own takeoff",
        param_type: REAL32,
    },
    ParamSpec {
        name: "FOLL_AUTO_TKOFF",
        default: 0.0,
        min: 0.0,
        max: 1.0,
        unit: "",
        description: "1: take off by itself (MAV_CMD_NAV_TAKEOFF) when armed in GUIDED on the ground and the leader is airborne",
        param_type: INT32,
    },
];

/// A change made by [`Params::set`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamChange {
    /// The parameter.
    pub name: &'static str,
    /// Its index in the table.
    pub index: usize,
    /// Value before.
    pub old: f32,
    /// Value now.
    pub new: f32,
    /// Its MAV_PARAM_TYPE (for the PARAM_VALUE answer).
    pub param_type: MavParamType,
}

impl ParamChange {
    /// True when the value actually changed.
    pub fn changed(&self) -> bool {
        self.old != self.new
    }
}

/// What was wrong with a parameter name, value or state file.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// No such parameter.
    #[error("no parameter named `{name}`")]
    UnknownName { name: String },
    /// NaN or infinite.
    #[error("{name} = {value}: not a finite number")]
    NotFinite { name: &'static str, value: f32 },
    /// Outside the declared range.
    #[error("{name} = {value} is out of range; accepted {min} ..= {max}{unit}")]
    OutOfRange {
        name: &'static str,
        value: f32,
        min: f32,
        max: f32,
        unit: &'static str,
    },
    /// An INT32 parameter given a fraction.
    #[error("{name} = {value}: expected a whole number in {min} ..= {max}")]
    NotInteger {
        name: &'static str,
        value: f32,
        min: f32,
        max: f32,
    },
    /// In range, but not a meaningful value (e.g. an IFC with no code).
    #[error("{name} = {value}: {reason}")]
    Invalid {
        name: &'static str,
        value: f32,
        reason: String,
    },
    /// The state file could not be read or written.
    #[error("parameter file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The state file is not TOML of `NAME = number` lines.
    #[error("parameter file {}: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    /// A key in the state file that is not a parameter.
    #[error("parameter file {}, line {line}: unknown key `{key}`; expected one of {}", path.display(), names_list())]
    UnknownKey {
        path: PathBuf,
        key: String,
        line: usize,
    },
    /// A value in the state file that is not a number.
    #[error("parameter file {}, line {line}: `{key}` must be a number", path.display())]
    NotANumber {
        path: PathBuf,
        key: String,
        line: usize,
    },
    /// A value in the state file the table refuses.
    #[error("parameter file {}, line {line}: {source}", path.display())]
    BadValue {
        path: PathBuf,
        line: usize,
        #[source]
        source: Box<ParamError>,
    },
}

fn names_list() -> String {
    PARAMS.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
}

/// The parameter values (always valid: every change goes through the checks).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: Vec<f32>,
}

impl Default for Params {
    fn default() -> Self {
        Self::new()
    }
}

impl Params {
    /// All defaults.
    pub fn new() -> Self {
        Self {
            values: PARAMS.iter().map(|p| p.default).collect(),
        }
    }

    /// Number of parameters (PARAM_VALUE param_count).
    pub fn count(&self) -> usize {
        PARAMS.len()
    }

    /// The declaration of `name`.
    pub fn spec(name: &str) -> Option<&'static ParamSpec> {
        PARAMS.iter().find(|p| p.name == name)
    }

    /// Index of `name` in the table.
    pub fn index_of(name: &str) -> Option<usize> {
        PARAMS.iter().position(|p| p.name == name)
    }

    /// The value of `name`.
    pub fn get(&self, name: &str) -> Option<f32> {
        Self::index_of(name).map(|i| self.values[i])
    }

    /// Declaration and value at `index` (PARAM_REQUEST_READ by index).
    pub fn by_index(&self, index: usize) -> Option<(&'static ParamSpec, f32)> {
        PARAMS.get(index).map(|s| (s, self.values[index]))
    }

    /// Every parameter with its value, in index order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static ParamSpec, f32)> + '_ {
        PARAMS.iter().zip(self.values.iter().copied())
    }

    /// Checks and sets `name` (PARAM_SET). Refuses unknown names, NaN, values out of
    /// range, fractions for INT32 parameters and IFC values with no code.
    pub fn set(&mut self, name: &str, value: f32) -> Result<ParamChange, ParamError> {
        let index = Self::index_of(name).ok_or_else(|| ParamError::UnknownName {
            name: name.to_string(),
        })?;
        let spec = &PARAMS[index];
        check(spec, value)?;
        let old = self.values[index];
        self.values[index] = value;
        Ok(ParamChange {
            name: spec.name,
            index,
            old,
            new: value,
            param_type: spec.param_type,
        })
    }

    /// Sets by index.
    pub fn set_by_index(&mut self, index: usize, value: f32) -> Result<ParamChange, ParamError> {
        let spec = PARAMS.get(index).ok_or_else(|| ParamError::UnknownName {
            name: format!("#{index}"),
        })?;
        self.set(spec.name, value)
    }

    fn value(&self, name: &str) -> f32 {
        // Names used here are in the table (a test checks each one).
        self.get(name).unwrap_or(f32::NAN)
    }

    /// Own identity (IFC_TG).
    pub fn own_ifc(&self) -> IfcId {
        roles::ifc_from_tg(self.value("IFC_TG")).unwrap_or(IfcId::SWARM_LEADER)
    }

    /// Sets IFC_TG.
    pub fn set_own_ifc(&mut self, id: IfcId) -> Result<ParamChange, ParamError> {
        self.set("IFC_TG", roles::tg_param(id))
    }

    /// The FOLL_TG override (`None` = by rule).
    pub fn follow_override(&self) -> Option<IfcId> {
        roles::follow_from_tg(self.value("FOLL_TG")).ok().flatten()
    }

    /// Sets FOLL_TG.
    pub fn set_follow_override(
        &mut self,
        follow: Option<IfcId>,
    ) -> Result<ParamChange, ParamError> {
        self.set("FOLL_TG", roles::follow_tg_param(follow))
    }

    /// Whom this vehicle follows (the rule with the override).
    pub fn leader(&self) -> Option<IfcId> {
        roles::leader_of(self.own_ifc(), self.follow_override())
    }

    /// BCN_ENABLE.
    pub fn beacon_mode(&self) -> BeaconMode {
        BeaconMode::from_param(self.value("BCN_ENABLE")).unwrap_or_default()
    }

    /// BCN_POWER, dBm.
    pub fn beacon_power_dbm(&self) -> f32 {
        self.value("BCN_POWER")
    }

    /// FOLL_SP_RATE, Hz.
    pub fn setpoint_rate_hz(&self) -> f32 {
        self.value("FOLL_SP_RATE")
    }

    /// ATCC_RATE, Hz.
    pub fn atcc_rate_hz(&self) -> f32 {
        self.value("ATCC_RATE")
    }

    /// FOLL_SYSID: the leader's system id, `None` for "whoever carries its code".
    pub fn leader_sysid(&self) -> Option<u8> {
        let v = self.value("FOLL_SYSID");
        (v >= 1.0).then_some(v as u8)
    }

    /// FOLL_TKOFF_ALT: the lowest setpoint above home, m.
    pub fn takeoff_alt_m(&self) -> f64 {
        f64::from(self.value("FOLL_TKOFF_ALT"))
    }

    /// FOLL_SP_FRAME.
    pub fn setpoint_frame(&self) -> SetpointFrame {
        SetpointFrame::from_param(self.value("FOLL_SP_FRAME")).unwrap_or_default()
    }

    /// FOLL_AUTO_TKOFF.
    pub fn auto_takeoff(&self) -> bool {
        self.value("FOLL_AUTO_TKOFF") == 1.0
    }

    /// FOLL_TIMEOUT: leader silence before holding, s.
    pub fn follow_timeout_s(&self) -> f64 {
        f64::from(self.value("FOLL_TIMEOUT"))
    }

    /// FOLL_GUIDANCE.
    pub fn guidance_mode(&self) -> GuidanceMode {
        if self.value("FOLL_GUIDANCE") == 1.0 {
            GuidanceMode::GpsOnly
        } else {
            GuidanceMode::Doa
        }
    }

    /// The offset FOLL_OFS_X/Y/Z.
    pub fn offset(&self) -> Offset {
        Offset::new(
            f64::from(self.value("FOLL_OFS_X")),
            f64::from(self.value("FOLL_OFS_Y")),
            f64::from(self.value("FOLL_OFS_Z")),
        )
    }

    /// `base` with the fields this table holds replaced by the parameter values
    /// (offset, mode, range weight, minimum separation, slot acceleration,
    /// timeouts, failsafe action).
    pub fn guidance_config(&self, base: &GuidanceConfig) -> GuidanceConfig {
        GuidanceConfig {
            offset: self.offset(),
            mode: self.guidance_mode(),
            range_weight: f64::from(self.value("FOLL_RANGE_W")),
            min_separation_m: f64::from(self.value("FOLL_MIN_SEP")),
            slot_accel_mss: f64::from(self.value("FOLL_SLOT_ACC")),
            follow_timeout_s: self.follow_timeout_s(),
            fs_timeout_s: f64::from(self.value("FOLL_FS_TIMEOUT")),
            fs_action: FsAction::from_param(self.value("FOLL_FS_ACTION")).unwrap_or_default(),
            ..*base
        }
    }

    /// Sets the parameters this table shares with `cfg` (e.g. from the command
    /// line's `--offset`); all or nothing: on an error nothing changed.
    pub fn set_from_guidance(
        &mut self,
        cfg: &GuidanceConfig,
    ) -> Result<Vec<ParamChange>, ParamError> {
        let mut next = self.clone();
        let o = cfg.offset;
        let mode = match cfg.mode {
            GuidanceMode::Doa => 0.0,
            GuidanceMode::GpsOnly => 1.0,
        };
        let changes = [
            ("FOLL_OFS_X", o.x_m as f32),
            ("FOLL_OFS_Y", o.y_m as f32),
            ("FOLL_OFS_Z", o.z_m as f32),
            ("FOLL_GUIDANCE", mode),
            ("FOLL_RANGE_W", cfg.range_weight as f32),
            ("FOLL_MIN_SEP", cfg.min_separation_m as f32),
            ("FOLL_SLOT_ACC", cfg.slot_accel_mss as f32),
            ("FOLL_TIMEOUT", cfg.follow_timeout_s as f32),
            ("FOLL_FS_TIMEOUT", cfg.fs_timeout_s as f32),
            ("FOLL_FS_ACTION", cfg.fs_action.param()),
        ]
        .into_iter()
        .map(|(name, v)| next.set(name, v))
        .collect::<Result<Vec<_>, _>>()?;
        *self = next;
        Ok(changes)
    }

    /// Reads a state file; parameters it lacks keep their defaults.
    pub fn load(path: &Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParamError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses state-file text; `path` is for the messages.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ParamError> {
        type Table = BTreeMap<toml::Spanned<String>, toml::Spanned<toml::Value>>;
        let table: Table = toml::from_str(text).map_err(|e| ParamError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut params = Self::new();
        for (key, value) in &table {
            let line = rf_model::textpos::line(text, key.span().start);
            let name = key.get_ref();
            if Self::index_of(name).is_none() {
                return Err(ParamError::UnknownKey {
                    path: path.to_path_buf(),
                    key: name.clone(),
                    line,
                });
            }
            let v = match value.get_ref() {
                toml::Value::Float(f) => *f as f32,
                toml::Value::Integer(i) => *i as f32,
                _ => {
                    return Err(ParamError::NotANumber {
                        path: path.to_path_buf(),
                        key: name.clone(),
                        line,
                    });
                }
            };
            params.set(name, v).map_err(|e| ParamError::BadValue {
                path: path.to_path_buf(),
                line,
                source: Box::new(e),
            })?;
        }
        Ok(params)
    }

    /// The state-file text: every parameter with its unit and meaning as a comment.
    pub fn to_toml(&self) -> String {
        let mut s = String::from(
            "# companion parameters (MAVLink component 191); written by the companion\n",
        );
        for (spec, v) in self.iter() {
            let unit = if spec.unit.is_empty() {
                String::new()
            } else {
                format!(" [{}]", spec.unit)
            };
            s.push_str(&format!(
                "\n# {}{unit}; {} ..= {}\n",
                spec.description, spec.min, spec.max
            ));
            if spec.param_type == INT32 {
                s.push_str(&format!("{} = {}\n", spec.name, v as i64));
            } else {
                // Debug keeps the decimal point (`2.0`) and round-trips the f32.
                s.push_str(&format!("{} = {:?}\n", spec.name, v));
            }
        }
        s
    }

    /// Writes the state file atomically: a temp file beside it, synced, renamed over.
    pub fn save(&self, path: &Path) -> Result<(), ParamError> {
        let io = |source| ParamError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file_name = path.file_name().ok_or_else(|| {
            io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a file path",
            ))
        })?;
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(file_name);
        tmp_name.push(".tmp");
        let tmp = path.with_file_name(tmp_name);
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(self.to_toml().as_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, path)
        };
        write().map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io(e)
        })
    }
}

fn check(spec: &'static ParamSpec, value: f32) -> Result<(), ParamError> {
    let name = spec.name;
    if !value.is_finite() {
        return Err(ParamError::NotFinite { name, value });
    }
    if value < spec.min || value > spec.max {
        return Err(ParamError::OutOfRange {
            name,
            value,
            min: spec.min,
            max: spec.max,
            unit: if spec.unit.is_empty() {
                ""
            } else {
                unit_suffix(spec.unit)
            },
        });
    }
    if spec.param_type == INT32 && value.fract() != 0.0 {
        return Err(ParamError::NotInteger {
            name,
            value,
            min: spec.min,
            max: spec.max,
        });
    }
    let invalid = |reason: String| ParamError::Invalid {
        name,
        value,
        reason,
    };
    match name {
        "IFC_TG" => roles::ifc_from_tg(value)
            .map(|_| ())
            .map_err(|e| invalid(e.to_string())),
        "FOLL_TG" => roles::follow_from_tg(value)
            .map(|_| ())
            .map_err(|e| invalid(e.to_string())),
        _ => Ok(()),
    }
}

fn unit_suffix(unit: &'static str) -> &'static str {
    match unit {
        "m" => " m",
        "s" => " s",
        "Hz" => " Hz",
        "dBm" => " dBm",
        _ => "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_well_formed() {
        let p = Params::new();
        assert_eq!(p.count(), 20);
        for (i, (spec, v)) in p.iter().enumerate() {
            assert!(
                spec.name.len() <= 16,
                "{} is longer than a param_id",
                spec.name
            );
            assert!(
                spec.min <= spec.default && spec.default <= spec.max,
                "{}",
                spec.name
            );
            assert_eq!(Params::index_of(spec.name), Some(i));
            assert_eq!(p.by_index(i).map(|(s, _)| s.name), Some(spec.name));
            assert!(check(spec, v).is_ok(), "default of {} refused", spec.name);
        }
        assert!(p.by_index(20).is_none());
        // Every name the accessors use exists.
        for name in [
            "IFC_TG",
            "FOLL_TG",
            "FOLL_OFS_X",
            "FOLL_OFS_Y",
            "FOLL_OFS_Z",
            "FOLL_TIMEOUT",
            "FOLL_FS_TIMEOUT",
            "FOLL_FS_ACTION",
            "FOLL_MIN_SEP",
            "FOLL_SLOT_ACC",
            "FOLL_GUIDANCE",
            "FOLL_SP_RATE",
            "BCN_ENABLE",
            "BCN_POWER",
            "ATCC_RATE",
            "FOLL_RANGE_W",
            "FOLL_SYSID",
            "FOLL_TKOFF_ALT",
            "FOLL_SP_FRAME",
            "FOLL_AUTO_TKOFF",
        ] {
            assert!(p.get(name).is_some(), "{name}");
        }
        assert_eq!(p.get("FOLL_TIMEOUT"), Some(3.0));
        assert_eq!(p.get("FOLL_FS_TIMEOUT"), Some(10.0));
        assert_eq!(p.beacon_mode(), BeaconMode::Auto);
        assert_eq!(p.own_ifc(), IfcId::SWARM_LEADER);
        assert_eq!(p.leader(), None);
        // The typed accessors give the table's defaults (the code once read
        // ATCC_RATE with a fallback of 5 where the table says 10).
        assert_eq!(p.atcc_rate_hz(), 10.0);
        assert_eq!(p.setpoint_rate_hz(), 20.0);
        assert_eq!(p.leader_sysid(), None);
        assert_eq!(p.takeoff_alt_m(), 2.5);
        assert_eq!(p.setpoint_frame(), SetpointFrame::LocalNed);
        assert!(!p.auto_takeoff());
        assert_eq!(p.follow_timeout_s(), 3.0);
        assert_eq!(p.guidance_mode(), GuidanceMode::Doa);
    }

    #[test]
    fn set_checks_name_range_and_kind() {
        let mut p = Params::new();
        let c = p.set("FOLL_OFS_Y", 2.5).expect("in range");
        assert_eq!((c.name, c.index, c.old, c.new), ("FOLL_OFS_Y", 3, 0.0, 2.5));
        assert!(c.changed());
        assert_eq!(p.get("FOLL_OFS_Y"), Some(2.5));

        let e = p.set("FOLL_TIMEOUT", 0.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "FOLL_TIMEOUT = 0 is out of range; accepted 0.1 ..= 60 s"
        );
        let e = p.set("FOLL_RANGE_W", 1.5).unwrap_err();
        assert_eq!(
            e.to_string(),
            "FOLL_RANGE_W = 1.5 is out of range; accepted 0 ..= 1"
        );
        let e = p.set("FOLL_FS_ACTION", 1.5).unwrap_err();
        assert_eq!(
            e.to_string(),
            "FOLL_FS_ACTION = 1.5: expected a whole number in 0 ..= 2"
        );
        let e = p.set("BCN_POWER", f32::NAN).unwrap_err();
        assert!(
            matches!(
                e,
                ParamError::NotFinite {
                    name: "BCN_POWER",
                    ..
                }
            ),
            "{e}"
        );
        let e = p.set("FOLL_OFSX", 1.0).unwrap_err();
        assert_eq!(e.to_string(), "no parameter named `FOLL_OFSX`");
        let e = p.set("IFC_TG", 117.0).unwrap_err();
        assert!(e.to_string().contains("IFC 1.17 has no code"), "{e}");
        assert!(p.set("FOLL_TG", 101.0).is_err());
        // Nothing refused changed anything.
        assert_eq!(p.get("FOLL_TIMEOUT"), Some(3.0));
        assert_eq!(p.get("IFC_TG"), Some(100.0));
        assert!(p.set_by_index(99, 1.0).is_err());
        assert_eq!(
            p.set_by_index(5, 4.0).map(|c| c.name).ok(),
            Some("FOLL_TIMEOUT")
        );
    }

    #[test]
    fn roles_through_parameters() {
        let mut p = Params::new();
        p.set("IFC_TG", 302.0).expect("valid");
        assert_eq!(p.own_ifc(), IfcId { tier: 3, group: 2 });
        assert_eq!(p.leader(), Some(IfcId { tier: 2, group: 2 }));
        p.set_follow_override(Some(IfcId { tier: 3, group: 1 }))
            .expect("valid");
        assert_eq!(p.get("FOLL_TG"), Some(301.0));
        assert_eq!(p.leader(), Some(IfcId { tier: 3, group: 1 }));
        let c = p.set_own_ifc(IfcId { tier: 2, group: 5 }).expect("valid");
        assert_eq!((c.old, c.new), (302.0, 205.0));
    }

    #[test]
    fn guidance_config_both_ways() {
        let mut p = Params::new();
        p.set("FOLL_OFS_X", -2.0).expect("ok");
        p.set("FOLL_OFS_Y", 2.0).expect("ok");
        p.set("FOLL_GUIDANCE", 1.0).expect("ok");
        p.set("FOLL_FS_ACTION", 2.0).expect("ok");
        p.set("FOLL_MIN_SEP", 0.4).expect("ok");
        let base = GuidanceConfig {
            link_latency_s: 0.2,
            ..GuidanceConfig::default()
        };
        let cfg = p.guidance_config(&base);
        assert_eq!(cfg.offset, Offset::new(-2.0, 2.0, 0.0));
        assert_eq!(cfg.mode, GuidanceMode::GpsOnly);
        assert_eq!(cfg.fs_action, FsAction::Land);
        assert!((cfg.min_separation_m - 0.4).abs() < 1e-6);
        assert_eq!(cfg.link_latency_s, 0.2);

        let mut q = Params::new();
        let changes = q.set_from_guidance(&cfg).expect("valid");
        assert_eq!(changes.len(), 10);
        assert_eq!(q.guidance_config(&base), cfg);
        // All or nothing.
        let bad = GuidanceConfig {
            offset: Offset::new(1.0, 1.0, 1.0),
            follow_timeout_s: 1000.0,
            ..cfg
        };
        assert!(q.set_from_guidance(&bad).is_err());
        assert_eq!(q.offset(), Offset::new(-2.0, 2.0, 0.0));
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("companion-params-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn persistence_round_trip() {
        let dir = temp_dir("rt");
        let path = dir.join("params.toml");
        let mut p = Params::new();
        p.set("IFC_TG", 201.0).expect("ok");
        p.set("FOLL_OFS_X", -0.1).expect("ok");
        p.set("FOLL_OFS_Y", 2.75).expect("ok");
        p.set("BCN_POWER", -12.0).expect("ok");
        p.set("FOLL_RANGE_W", 0.3).expect("ok");
        p.save(&path).expect("saved");
        let q = Params::load(&path).expect("loaded");
        assert_eq!(q, p, "every value comes back bit for bit");
        // No temp file left behind; the file reads as TOML with the comments.
        let names: Vec<_> = std::fs::read_dir(&dir)
            .expect("dir")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("params.toml")]);
        let text = std::fs::read_to_string(&path).expect("text");
        assert!(text.contains("IFC_TG = 201\n"), "{text}");
        assert!(text.contains("FOLL_OFS_X = -0.1\n"), "{text}");
        // Saving again replaces the file.
        p.set("IFC_TG", 305.0).expect("ok");
        p.save(&path).expect("saved");
        assert_eq!(
            Params::load(&path).expect("loaded").own_ifc(),
            IfcId { tier: 3, group: 5 }
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn state_file_errors_name_file_key_and_line() {
        let path = Path::new("/var/lib/companion/params.toml");
        let p = Params::parse("IFC_TG = 201\nFOLL_OFS_Y = 1.5\n", path).expect("valid");
        assert_eq!(p.get("FOLL_OFS_Y"), Some(1.5));
        assert_eq!(
            p.get("FOLL_TIMEOUT"),
            Some(3.0),
            "missing keys keep defaults"
        );

        let e = Params::parse("IFC_TG = 201\n\nFOLL_OFFSET = 2\n", path).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with(
                "parameter file /var/lib/companion/params.toml, line 3: unknown key `FOLL_OFFSET`"
            ),
            "{msg}"
        );
        assert!(
            msg.contains("FOLL_OFS_X"),
            "lists the accepted names: {msg}"
        );

        let e = Params::parse("# c\nFOLL_TIMEOUT = 99\n", path).unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter file /var/lib/companion/params.toml, line 2: FOLL_TIMEOUT = 99 is out of range; accepted 0.1 ..= 60 s"
        );
        let e = Params::parse("BCN_POWER = \"loud\"\n", path).unwrap_err();
        assert!(
            e.to_string()
                .contains("line 1: `BCN_POWER` must be a number"),
            "{e}"
        );
        let e = Params::parse("FOLL_TIMEOUT = nan\n", path).unwrap_err();
        assert!(e.to_string().contains("not a finite number"), "{e}");
        let e = Params::parse("FOLL_TIMEOUT = = 3\n", path).unwrap_err();
        assert!(matches!(e, ParamError::Syntax { .. }), "{e}");
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = Params::load(Path::new("/nonexistent/params.toml")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("parameter file /nonexistent/params.toml:"),
            "{e}"
        );
    }
}
