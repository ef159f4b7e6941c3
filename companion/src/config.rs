//! `companion run`'s configuration: a TOML file (`--config FILE`) with the command
//! line on top (an option given on the command line wins over the file).
//!
//! Every option has a TOML key (sections `[autopilot]`, `[radio]`, `[rf]`,
//! `[follow]`, `[beacon]`, `[df]`, `[log]`); every key is optional and falls back to
//! its default. Unknown keys, wrong types and out-of-range values are errors naming
//! the file, the key, the line and what is accepted.
//!
//! Settings that are also companion parameters (IFC_TG, FOLL_*, BCN_*, ATCC_RATE) are
//! kept as [`ParamOverrides`]: the run loop starts from the parameter defaults, loads
//! the persisted parameter file and then applies these, so what the operator gives
//! explicitly wins over what a ground station persisted earlier.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use clap::Args;
use rf_model::IfcId;
use serde::Deserialize;
use toml::Spanned;

use crate::guidance::{FsAction, GuidanceMode, Offset, SetpointFrame};
use crate::link::{ADDRESS_FORMS, Address, SigningKey};
use crate::params::{ParamSpec, Params};
use crate::roles::{BeaconMode, follow_tg_param, tg_param};

/// Default IFC chip rate of the SITL RF feed, chips/s (v4 contracts: 2 samples/chip
/// at 2.0e6 S/s).
pub const DEFAULT_CHIP_RATE_HZ: f64 = 1.0e6;
/// Most snapshots accepted in one RF front-end array frame (the SITL bridge sends 256).
pub const DEFAULT_RF_MAX_SNAPSHOTS: usize = 4096;
/// How long periodic work waits for the first array frame by default, s.
pub const DEFAULT_FIRST_FRAME_WAIT_S: f64 = 5.0;

/// Default rate of the vehicle's position forwarded on the radio for ground stations,
/// Hz: MAVProxy's default stream rate. Followers use the ATCC, not this; on a
/// 100-vehicle swarm every extra hertz is 100 more frames per second on one channel.
pub const DEFAULT_RADIO_POSITION_RATE_HZ: f64 = 4.0;
/// Default frame time after which `spectrum.json` is written, s.
pub const DEFAULT_SPECTRUM_AT_S: f64 = 20.0;
/// The companion's MAVLink component id (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const COMPANION_COMPID: u8 = 191;

/// `companion run`'s command line. Every option is also a TOML key (shown in
/// brackets); the command line wins.
#[derive(Args, Debug, Clone, Default)]
pub struct RunArgs {
    /// TOML configuration file; command-line options override its keys.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// SITL instance I (as ArduPilot's -I): autopilot tcp:127.0.0.1:5762+10I, RF
    /// tcp:127.0.0.1:5766+10I, radio tcp:127.0.0.1:5768+10I, system id I+1
    /// [autopilot.instance; default 0].
    #[arg(long, short = 'I', value_name = "I")]
    pub instance: Option<u16>,

    /// MAVLink system id of the vehicle (the autopilot's), 1..=254
    /// [autopilot.sysid; default instance + 1].
    #[arg(long, value_name = "ID")]
    pub sysid: Option<u8>,

    /// Autopilot link: tcp:HOST:PORT, udpin:IP:PORT, udpout:IP:PORT or
    /// serial:DEVICE:BAUD [autopilot.address].
    #[arg(long, value_name = "ADDR")]
    pub autopilot: Option<String>,

    /// Radio modem link (an XBee in transparent mode is serial:DEVICE:BAUD), or
    /// `none` [radio.address].
    #[arg(long, value_name = "ADDR|none")]
    pub radio: Option<String>,

    /// RF front-end link (tcp:HOST:PORT or serial:DEVICE:BAUD), or `none`
    /// [rf.address].
    #[arg(long, value_name = "ADDR|none")]
    pub rf: Option<String>,

    /// The robot's own code T.G: 1.0 swarm leader, 2.G group leaders, 3.G.. followers
    /// [follow.ifc; parameter IFC_TG].
    #[arg(long, value_name = "T.G")]
    pub ifc: Option<IfcId>,

    /// Follow this code instead of the one the tier rule gives (T ≥ 3 follows
    /// (T−1).G, tier 2 follows 1.0, tier 1 follows nobody) [follow.follow; FOLL_TG].
    #[arg(long, value_name = "T.G")]
    pub follow: Option<IfcId>,

    /// Offset from the leader, metres, in the leader's heading frame: +X ahead,
    /// +Y right, +Z down (FOLL_OFS_X/Y/Z) [follow.offset_m].
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_triple, conflicts_with = "preset")]
    pub offset: Option<[f64; 3]>,

    /// The paper's form of the offset: distance D (m) and the preset angles AZ, EL
    /// (degrees) of the direction from the follower to the leader in the leader's
    /// heading frame (az clockwise from its heading, el above horizontal)
    /// [follow.preset = {distance_m, az_deg, el_deg}].
    #[arg(long, value_name = "D,AZ,EL", allow_hyphen_values = true, value_parser = parse_triple)]
    pub preset: Option<[f64; 3]>,

    /// Airframe TOML whose [array] section is the antenna array [rf.airframe;
    /// default: the built-in default airframe's array].
    #[arg(long, value_name = "FILE")]
    pub airframe: Option<PathBuf>,

    /// Setpoint message: `local-ned` (SET_POSITION_TARGET_LOCAL_NED from the EKF
    /// origin: position, velocity, acceleration) or `global-int`
    /// (SET_POSITION_TARGET_GLOBAL_INT; ArduCopter drops its acceleration)
    /// [follow.setpoint_frame; FOLL_SP_FRAME; default local-ned].
    #[arg(long, value_name = "local-ned|global-int", value_parser = parse_setpoint_frame)]
    pub setpoint_frame: Option<SetpointFrame>,

    /// MAVLink system id of the leader's vehicle; its ATCC is taken only from it
    /// (default: whoever carries the leader's IFC). Never this vehicle's own
    /// [follow.leader_sysid; FOLL_SYSID].
    #[arg(long, value_name = "ID")]
    pub leader_sysid: Option<u8>,

    /// Minimum separation from every other vehicle, metres: setpoints are kept this
    /// far (plus the position uncertainty) from the leader and the neighbours
    /// [follow.min_separation_m; FOLL_MIN_SEP].
    #[arg(long, value_name = "M")]
    pub min_separation: Option<f64>,

    /// Highest acceleration of the slot round the leader when the leader turns,
    /// m/s² (0: the slot turns with the leader's heading at once)
    /// [follow.slot_accel_mss; FOLL_SLOT_ACC].
    #[arg(long, value_name = "MSS")]
    pub slot_accel: Option<f64>,

    /// Take off by itself (MAV_CMD_NAV_TAKEOFF) when armed in GUIDED on the ground
    /// and the leader is airborne [follow.auto_takeoff; FOLL_AUTO_TKOFF].
    #[arg(long)]
    pub auto_takeoff: bool,

    /// Guidance: `doa` (array direction fused with GPS) or `gps-only` (the array is
    /// ignored; the baseline) [follow.guidance; FOLL_GUIDANCE].
    #[arg(long, value_name = "doa|gps-only", value_parser = parse_guidance)]
    pub guidance: Option<GuidanceMode>,

    /// MAVLink 2 signing key for the radio: 64 hex digits, passphrase:TEXT
    /// (SHA-256 of TEXT, as MAVProxy's `signing setup`), or file:PATH (a file
    /// holding either; it must be private, chmod 600) [radio.signing_key; a
    /// config file holding the key must be private too].
    #[arg(long, value_name = "HEX|passphrase:TEXT")]
    pub signing_key: Option<String>,

    /// With a signing key: still accept unsigned telemetry (ATCC) from the radio;
    /// commands are refused either way [radio.accept_unsigned_telemetry].
    #[arg(long)]
    pub accept_unsigned_telemetry: bool,

    /// Where parameters changed in flight are persisted (TOML) [follow.params_file;
    /// default companion-<sysid>.params.toml in the working directory].
    #[arg(long, value_name = "FILE")]
    pub params_file: Option<PathBuf>,

    /// Write per-frame telemetry (frames.jsonl, spectrum.json) into DIR
    /// [log.telemetry_dir].
    #[arg(long, value_name = "DIR")]
    pub telemetry: Option<PathBuf>,

    /// Frame time (s) at or after which spectrum.json is written, for the first frame
    /// with a leader [log.spectrum_at_s; default 20].
    #[arg(long, value_name = "S")]
    pub spectrum_at: Option<f64>,

    /// IFC chip rate of the beacons, chips/s [rf.chip_rate_hz; default 1e6].
    #[arg(long, value_name = "HZ")]
    pub rf_chip_rate: Option<f64>,

    /// Most snapshots in one array frame from the RF front-end: a frame header
    /// declaring more is refused at once instead of being waited for
    /// [rf.max_snapshots; default 4096; 1 ..= 65536].
    #[arg(long, value_name = "N")]
    pub rf_max_snapshots: Option<f64>,

    /// How long, wall seconds from start, heartbeats and everything periodic wait
    /// for the RF front-end's first array frame (it may be a lockstep simulator's,
    /// whose frame time then rules); `sitl-bridge run` gives its companions the
    /// time it gives all of them to connect [rf.first_frame_wait_s; default 5;
    /// 0 ..= 3600].
    #[arg(long, value_name = "S")]
    pub rf_first_frame_wait: Option<f64>,

    /// Log level: error, warn, info, debug or trace; RUST_LOG (e.g.
    /// `companion=debug`) wins when set [log.level; default info].
    #[arg(long, value_name = "LEVEL")]
    pub log_level: Option<LogLevel>,
}

/// `--setpoint-frame`'s parser.
fn parse_setpoint_frame(s: &str) -> Result<SetpointFrame, String> {
    match s {
        "local-ned" => Ok(SetpointFrame::LocalNed),
        "global-int" => Ok(SetpointFrame::GlobalInt),
        _ => Err(format!("`{s}`: expected local-ned or global-int")),
    }
}

/// `--guidance`'s parser.
fn parse_guidance(s: &str) -> Result<GuidanceMode, String> {
    match s {
        "doa" => Ok(GuidanceMode::Doa),
        "gps-only" => Ok(GuidanceMode::GpsOnly),
        _ => Err(format!("`{s}`: expected `doa` or `gps-only`")),
    }
}

/// Log verbosity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogLevel {
    Error,
    Warn,
    Info,
    Debug,
    Trace,
}

impl FromStr for LogLevel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "error" => Self::Error,
            "warn" => Self::Warn,
            "info" => Self::Info,
            "debug" => Self::Debug,
            "trace" => Self::Trace,
            _ => {
                return Err(format!("`{s}`: expected error, warn, info, debug or trace"));
            }
        })
    }
}

impl LogLevel {
    /// The tracing level.
    pub fn level(self) -> tracing::Level {
        match self {
            Self::Error => tracing::Level::ERROR,
            Self::Warn => tracing::Level::WARN,
            Self::Info => tracing::Level::INFO,
            Self::Debug => tracing::Level::DEBUG,
            Self::Trace => tracing::Level::TRACE,
        }
    }
}

/// A formation offset as configured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetSpec {
    /// Metres, leader heading frame FRD.
    Frd([f64; 3]),
    /// The paper's distance (m) and preset angles (degrees).
    Preset {
        distance_m: f64,
        az_deg: f64,
        el_deg: f64,
    },
}

/// Companion parameters given explicitly in the file or on the command line, as
/// (name, value) in the parameter protocol's units; applied after the persisted file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamOverrides {
    pub values: Vec<(&'static str, f32)>,
}

impl ParamOverrides {
    fn set(&mut self, name: &'static str, value: f32) {
        self.values.retain(|(n, _)| *n != name);
        self.values.push((name, value));
    }

    /// The value given for `name`, if any.
    pub fn get(&self, name: &str) -> Option<f32> {
        self.values.iter().find(|(n, _)| *n == name).map(|p| p.1)
    }
}

/// Direction-finding settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DfSettings {
    /// Fixed number of sources, or None for the MDL estimate.
    pub sources: Option<usize>,
    /// Lowest elevation searched, degrees.
    pub el_min_deg: f64,
    /// Highest elevation searched, degrees.
    pub el_max_deg: f64,
    /// Diagonal loading, fraction of the mean element power.
    pub loading_rel: f64,
    /// Forward–backward averaging (centro-symmetric arrays only).
    pub forward_backward: bool,
    /// False-alarm probability of leader detection.
    pub false_alarm_prob: f64,
    /// Find the leader code-aided (acquire every beacon's code, estimate the
    /// signatures jointly, known-waveform ML; docs/direction-finding.md) rather than
    /// MUSIC first and the code afterwards. Needed once beacons outnumber what
    /// MUSIC resolves; costs ~2 ms a frame.
    pub code_aided: bool,
}

impl Default for DfSettings {
    fn default() -> Self {
        let d = crate::df::DfConfig::default();
        Self {
            sources: None,
            el_min_deg: d.music.el_min_deg,
            el_max_deg: d.music.el_max_deg,
            loading_rel: d.loading_rel,
            forward_backward: d.forward_backward,
            false_alarm_prob: d.false_alarm_prob,
            code_aided: d.code_aided,
        }
    }
}

/// The resolved configuration of `companion run`.
#[derive(Debug, Clone)]
pub struct Config {
    /// SITL instance whose default endpoints were used.
    pub instance: u16,
    /// The vehicle's MAVLink system id.
    pub sysid: u8,
    /// Autopilot link.
    pub autopilot: Address,
    /// Radio modem link, if any.
    pub radio: Option<Address>,
    /// RF front-end link, if any.
    pub rf: Option<Address>,
    /// Airframe file for the array (None: the built-in default airframe's array).
    pub airframe: Option<PathBuf>,
    /// Radio signing key.
    pub signing_key: Option<SigningKey>,
    /// With a key: accept unsigned ATCC telemetry.
    pub accept_unsigned_telemetry: bool,
    /// Persisted parameter file.
    pub params_file: PathBuf,
    /// Telemetry directory.
    pub telemetry_dir: Option<PathBuf>,
    /// spectrum.json trigger time (frame time), s.
    pub spectrum_at_s: f64,
    /// IFC chip rate, chips/s.
    pub chip_rate_hz: f64,
    /// Most snapshots accepted in one array frame.
    pub rf_max_snapshots: usize,
    /// How long periodic work waits for the first array frame at start.
    pub rf_first_frame_wait: Duration,
    /// Expected one-way radio latency used to extrapolate the leader's ATCC, s.
    pub link_latency_s: f64,
    /// Rate of the autopilot's GLOBAL_POSITION_INT forwarded on the radio for ground
    /// stations, Hz (0: never).
    pub radio_position_rate_hz: f64,
    /// Log level (RUST_LOG wins).
    pub log_level: LogLevel,
    /// Direction finding.
    pub df: DfSettings,
    /// The formation offset as given (also in `params` as FOLL_OFS_*).
    pub offset: Option<OffsetSpec>,
    /// Companion parameters given explicitly.
    pub params: ParamOverrides,
    /// Whether the autopilot, radio and RF addresses were given (command line or
    /// file); otherwise they are sitl-bridge's defaults for the instance.
    pub autopilot_given: bool,
    pub radio_given: bool,
    pub rf_given: bool,
}

/// What is wrong with the configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {reason}")]
    Read { path: String, reason: String },
    /// TOML syntax, an unknown key or a wrong type (toml's message names the line).
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// A value out of its accepted range or of the wrong form.
    #[error("{path}:{line}: {key} = {value}: expected {expected}")]
    Value {
        path: String,
        key: String,
        line: usize,
        value: String,
        expected: String,
    },
    /// A file holding the signing key that others can read.
    #[error(
        "{path} holds the signing key but group or others can read it (mode {mode:03o}); make it private: chmod 600 {path}"
    )]
    KeyFilePermissions { path: String, mode: u32 },
    /// A command-line value out of range or of the wrong form.
    #[error("--{option} {value}: expected {expected}")]
    Option {
        option: &'static str,
        value: String,
        expected: String,
    },
}

// ---------------------------------------------------------------- the TOML file

type Num = Spanned<f64>;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    #[serde(default)]
    autopilot: AutopilotSection,
    #[serde(default)]
    radio: RadioSection,
    #[serde(default)]
    rf: RfSection,
    #[serde(default)]
    follow: FollowSection,
    #[serde(default)]
    beacon: BeaconSection,
    #[serde(default)]
    df: DfSection,
    #[serde(default)]
    log: LogSection,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct AutopilotSection {
    /// Link address.
    address: Option<Spanned<String>>,
    /// SITL instance.
    instance: Option<Num>,
    /// System id.
    sysid: Option<Num>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RadioSection {
    address: Option<Spanned<String>>,
    signing_key: Option<Spanned<String>>,
    accept_unsigned_telemetry: Option<bool>,
    /// ATCC broadcast rate, Hz.
    atcc_rate_hz: Option<Num>,
    /// Expected one-way latency, s.
    latency_s: Option<Num>,
    /// The autopilot's GLOBAL_POSITION_INT forwarded on the radio, Hz.
    position_rate_hz: Option<Num>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RfSection {
    address: Option<Spanned<String>>,
    airframe: Option<PathBuf>,
    chip_rate_hz: Option<Num>,
    max_snapshots: Option<Num>,
    first_frame_wait_s: Option<Num>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PresetToml {
    distance_m: Num,
    az_deg: Num,
    el_deg: Num,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FollowSection {
    ifc: Option<Spanned<String>>,
    follow: Option<Spanned<String>>,
    offset_m: Option<Spanned<[f64; 3]>>,
    preset: Option<Spanned<PresetToml>>,
    guidance: Option<GuidanceMode>,
    setpoint_frame: Option<SetpointFrame>,
    leader_sysid: Option<Num>,
    takeoff_alt_m: Option<Num>,
    auto_takeoff: Option<bool>,
    setpoint_rate_hz: Option<Num>,
    timeout_s: Option<Num>,
    fs_timeout_s: Option<Num>,
    fs_action: Option<FsAction>,
    min_separation_m: Option<Num>,
    slot_accel_mss: Option<Num>,
    range_weight: Option<Num>,
    params_file: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BeaconSection {
    mode: Option<BeaconMode>,
    power_dbm: Option<Num>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DfSection {
    /// Fixed count, or absent for MDL.
    sources: Option<Num>,
    el_min_deg: Option<Num>,
    el_max_deg: Option<Num>,
    loading_rel: Option<Num>,
    forward_backward: Option<bool>,
    false_alarm_prob: Option<Num>,
    code_aided: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LogSection {
    level: Option<LogLevel>,
    telemetry_dir: Option<PathBuf>,
    spectrum_at_s: Option<Num>,
}

/// Reads values out of the file with their lines for errors.
struct FileCx<'a> {
    path: &'a str,
    text: &'a str,
}

impl FileCx<'_> {
    fn line(&self, offset: usize) -> usize {
        rf_model::textpos::line(self.text, offset)
    }

    fn err(&self, key: &str, offset: usize, value: String, expected: &str) -> ConfigError {
        ConfigError::Value {
            path: self.path.to_string(),
            key: key.to_string(),
            line: self.line(offset),
            value,
            expected: expected.to_string(),
        }
    }

    /// A number in [lo, hi].
    fn num(
        &self,
        key: &str,
        v: &Option<Num>,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<Option<f64>, ConfigError> {
        let Some(v) = v else { return Ok(None) };
        let x = *v.get_ref();
        if x.is_finite() && x >= lo && x <= hi {
            Ok(Some(x))
        } else {
            Err(self.err(
                key,
                v.span().start,
                x.to_string(),
                &format!("{lo} ..= {hi} {unit}"),
            ))
        }
    }

    /// A companion parameter's value, checked against the parameter table's range.
    fn param(
        &self,
        key: &str,
        name: &'static str,
        v: &Option<Num>,
        params: &mut ParamOverrides,
    ) -> Result<(), ConfigError> {
        let spec = param_spec(name);
        if let Some(x) = self.num(key, v, f64::from(spec.min), f64::from(spec.max), spec.unit)? {
            params.set(name, x as f32);
        }
        Ok(())
    }

    /// A whole number in [lo, hi].
    fn int(
        &self,
        key: &str,
        v: &Option<Num>,
        lo: u32,
        hi: u32,
    ) -> Result<Option<u32>, ConfigError> {
        let Some(v) = v else { return Ok(None) };
        let x = *v.get_ref();
        if x.fract() == 0.0 && x >= lo as f64 && x <= hi as f64 {
            Ok(Some(x as u32))
        } else {
            Err(self.err(
                key,
                v.span().start,
                x.to_string(),
                &format!("a whole number {lo} ..= {hi}"),
            ))
        }
    }

    fn parsed<T: FromStr>(
        &self,
        key: &str,
        v: &Option<Spanned<String>>,
        expected: &str,
    ) -> Result<Option<T>, ConfigError>
    where
        T::Err: fmt::Display,
    {
        let Some(v) = v else { return Ok(None) };
        v.get_ref().parse::<T>().map(Some).map_err(|e| {
            self.err(
                key,
                v.span().start,
                format!("\"{}\"", v.get_ref()),
                &format!("{expected} ({e})"),
            )
        })
    }
}

/// An endpoint option: an address, or explicitly none.
#[derive(Debug, Clone, PartialEq)]
enum Endpoint {
    None,
    At(Address),
}

impl FromStr for Endpoint {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "none" {
            Ok(Self::None)
        } else {
            s.parse::<Address>()
                .map(Self::At)
                .map_err(|e| e.to_string())
        }
    }
}

/// A signing key: 64 hex digits or passphrase:TEXT.
/// Refuses a file holding a signing key that group or others can read (Unix
/// permission bits `mode & 0o077`), as ssh does for private keys.
pub fn check_key_file_private(path: &std::path::Path) -> Result<(), ConfigError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let meta = std::fs::metadata(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(ConfigError::KeyFilePermissions {
                path: path.display().to_string(),
                mode,
            });
        }
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}

/// `--signing-key file:PATH`: the key file's first line that is not blank or a
/// `#` comment, in either form (64 hex digits or passphrase:TEXT); the file must be
/// private.
fn read_key_file(path: &str) -> Result<SigningKey, ConfigError> {
    let p = std::path::Path::new(path);
    check_key_file_private(p)?;
    let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
        path: path.to_string(),
        reason: e.to_string(),
    })?;
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    if line.starts_with("file:") {
        return Err(ConfigError::Read {
            path: path.to_string(),
            reason: "a key file holds the key itself, not file:PATH".into(),
        });
    }
    parse_key(line).map_err(|e| ConfigError::Read {
        path: path.to_string(),
        reason: e,
    })
}

fn parse_key(s: &str) -> Result<SigningKey, String> {
    match s.strip_prefix("passphrase:") {
        Some("") => Err("passphrase: is empty; expected passphrase:TEXT".into()),
        Some(text) => Ok(SigningKey::from_passphrase(text)),
        None => SigningKey::from_hex(s).map_err(|e| format!("{e}; or passphrase:TEXT")),
    }
}

fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("`{s}`: expected three numbers separated by commas"));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{p}` in `{s}` is not a finite number"))?;
    }
    Ok(out)
}

fn opt_err(
    option: &'static str,
    value: impl fmt::Display,
    expected: impl Into<String>,
) -> ConfigError {
    ConfigError::Option {
        option,
        value: value.to_string(),
        expected: expected.into(),
    }
}

/// Checks a command-line number against a range.
fn cli_num(option: &'static str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
    if x.is_finite() && x >= lo && x <= hi {
        Ok(x)
    } else {
        Err(opt_err(option, x, format!("{lo} ..= {hi} {unit}")))
    }
}

/// The parameter table's entry (every name used here is in it).
fn param_spec(name: &'static str) -> &'static ParamSpec {
    static FALLBACK: ParamSpec = ParamSpec {
        name: "",
        default: 0.0,
        min: f32::MIN,
        max: f32::MAX,
        unit: "",
        description: "",
        param_type: mavlink::dialects::ardupilotmega::MavParamType::MAV_PARAM_TYPE_REAL32,
    };
    Params::spec(name).unwrap_or(&FALLBACK)
}

/// Each offset component within FOLL_OFS_*'s range.
fn check_offset(o: &Offset) -> Result<(), String> {
    let ok = [
        ("FOLL_OFS_X", o.x_m),
        ("FOLL_OFS_Y", o.y_m),
        ("FOLL_OFS_Z", o.z_m),
    ]
    .iter()
    .all(|&(name, v)| {
        let s = param_spec(name);
        v.is_finite() && v >= f64::from(s.min) && v <= f64::from(s.max)
    });
    if ok {
        Ok(())
    } else {
        let s = param_spec("FOLL_OFS_X");
        Err(format!("each of X, Y, Z in {} ..= {} m", s.min, s.max))
    }
}

fn check_preset(d: f64, az: f64, el: f64) -> Result<(), String> {
    let angles_ok = d.is_finite()
        && d > 0.0
        && az.is_finite()
        && (-360.0..=360.0).contains(&az)
        && (-90.0..=90.0).contains(&el);
    if !angles_ok {
        return Err(
            "a distance above 0 m, azimuth in -360 ..= 360°, elevation in -90 ..= 90°".into(),
        );
    }
    check_offset(&Offset::from_preset(d, az, el)).map_err(|e| format!("an offset with {e}"))
}

impl Config {
    /// Resolve the configuration from the command line (reading `--config` if given).
    pub fn from_args(args: &RunArgs) -> Result<Config, ConfigError> {
        let (text, path) = match &args.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                    path: p.display().to_string(),
                    reason: e.to_string(),
                })?;
                (text, p.display().to_string())
            }
            None => (String::new(), String::from("(no config file)")),
        };
        let cfg = Self::from_text_and_args(&text, &path, args)?;
        if let Some(p) = &args.config
            && args.signing_key.is_none()
            && cfg.signing_key.is_some()
        {
            check_key_file_private(p)?;
        }
        Ok(cfg)
    }

    /// Resolve from TOML text (named `path` in errors) and the command line.
    pub fn from_text_and_args(
        text: &str,
        path: &str,
        args: &RunArgs,
    ) -> Result<Config, ConfigError> {
        let file: FileConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let cx = FileCx { path, text };
        let mut params = ParamOverrides::default();

        // [autopilot]
        let instance = match args.instance {
            Some(i) if i > 999 => return Err(opt_err("instance", i, "0 ..= 999")),
            Some(i) => i,
            None => cx
                .int("autopilot.instance", &file.autopilot.instance, 0, 999)?
                .unwrap_or(0) as u16,
        };
        let sysid = match args.sysid {
            Some(s) if s == 0 || s == 255 => return Err(opt_err("sysid", s, "1 ..= 254")),
            Some(s) => s,
            None => match cx.int("autopilot.sysid", &file.autopilot.sysid, 1, 254)? {
                Some(s) => s as u8,
                None => {
                    let s = instance + 1;
                    if s > 254 {
                        return Err(opt_err(
                            "instance",
                            instance,
                            "an instance below 254 (system id instance+1), or give --sysid",
                        ));
                    }
                    s as u8
                }
            },
        };
        let sitl = |offset: u16| -> Address {
            Address::Tcp {
                host: "127.0.0.1".to_string(),
                port: 5760 + offset + 10 * instance,
            }
        };
        const ADDR_FORMS: &str = ADDRESS_FORMS;
        let endpoint = |option: &'static str,
                        key: &str,
                        cli: &Option<String>,
                        file_v: &Option<Spanned<String>>,
                        default: u16,
                        none_ok: bool|
         -> Result<Option<Address>, ConfigError> {
            let expected = if none_ok {
                format!("{ADDR_FORMS}, or none")
            } else {
                ADDR_FORMS.to_string()
            };
            let e = match cli {
                Some(s) => Some(
                    s.parse::<Endpoint>()
                        .map_err(|e| opt_err(option, s, format!("{expected} ({e})")))?,
                ),
                None => cx.parsed::<Endpoint>(key, file_v, &expected)?,
            };
            match e {
                None => Ok(Some(sitl(default))),
                Some(Endpoint::At(a)) => Ok(Some(a)),
                Some(Endpoint::None) if none_ok => Ok(None),
                Some(Endpoint::None) => Err(match cli {
                    Some(s) => opt_err(option, s, ADDR_FORMS),
                    None => cx.err(
                        key,
                        file_v.as_ref().map_or(0, |v| v.span().start),
                        "\"none\"".into(),
                        ADDR_FORMS,
                    ),
                }),
            }
        };
        let autopilot = endpoint(
            "autopilot",
            "autopilot.address",
            &args.autopilot,
            &file.autopilot.address,
            2,
            false,
        )?
        .unwrap_or_else(|| sitl(2));
        let radio = endpoint(
            "radio",
            "radio.address",
            &args.radio,
            &file.radio.address,
            8,
            true,
        )?;
        let rf = endpoint("rf", "rf.address", &args.rf, &file.rf.address, 6, true)?;

        // [radio]
        let signing_key = match &args.signing_key {
            Some(s) => match s.strip_prefix("file:") {
                Some(path) => Some(read_key_file(path)?),
                None => {
                    Some(parse_key(s).map_err(|e| opt_err("signing-key", "(key not shown)", e))?)
                }
            },
            None => match &file.radio.signing_key {
                Some(v) => Some(parse_key(v.get_ref()).map_err(|e| {
                    cx.err(
                        "radio.signing_key",
                        v.span().start,
                        "(key not shown)".into(),
                        &e,
                    )
                })?),
                None => None,
            },
        };
        let accept_unsigned_telemetry =
            args.accept_unsigned_telemetry || file.radio.accept_unsigned_telemetry.unwrap_or(false);
        cx.param(
            "radio.atcc_rate_hz",
            "ATCC_RATE",
            &file.radio.atcc_rate_hz,
            &mut params,
        )?;
        let link_latency_s = cx
            .num("radio.latency_s", &file.radio.latency_s, 0.0, 2.0, "s")?
            .unwrap_or(0.02);
        let radio_position_rate_hz = cx
            .num(
                "radio.position_rate_hz",
                &file.radio.position_rate_hz,
                0.0,
                50.0,
                "Hz",
            )?
            .unwrap_or(DEFAULT_RADIO_POSITION_RATE_HZ);

        // [rf]
        let airframe = args.airframe.clone().or(file.rf.airframe.clone());
        let chip_rate_hz = match args.rf_chip_rate {
            Some(x) => cli_num("rf-chip-rate", x, 1.0, 1.0e9, "chips/s")?,
            None => cx
                .num(
                    "rf.chip_rate_hz",
                    &file.rf.chip_rate_hz,
                    1.0,
                    1.0e9,
                    "chips/s",
                )?
                .unwrap_or(DEFAULT_CHIP_RATE_HZ),
        };
        let rf_max_snapshots = match args.rf_max_snapshots {
            Some(x) => cli_num("rf-max-snapshots", x, 1.0, 65536.0, "snapshots")?,
            None => cx
                .num(
                    "rf.max_snapshots",
                    &file.rf.max_snapshots,
                    1.0,
                    65536.0,
                    "snapshots",
                )?
                .unwrap_or(DEFAULT_RF_MAX_SNAPSHOTS as f64),
        } as usize;
        let rf_first_frame_wait_s = match args.rf_first_frame_wait {
            Some(x) => cli_num("rf-first-frame-wait", x, 0.0, 3600.0, "s")?,
            None => cx
                .num(
                    "rf.first_frame_wait_s",
                    &file.rf.first_frame_wait_s,
                    0.0,
                    3600.0,
                    "s",
                )?
                .unwrap_or(DEFAULT_FIRST_FRAME_WAIT_S),
        };
        let rf_first_frame_wait = Duration::from_secs_f64(rf_first_frame_wait_s);

        // [follow]
        let f = &file.follow;
        let ifc = match args.ifc {
            Some(i) => Some(i),
            None => cx.parsed::<IfcId>("follow.ifc", &f.ifc, "T.G such as \"1.0\" or \"2.1\"")?,
        };
        if let Some(i) = ifc {
            params.set("IFC_TG", tg_param(i));
        }
        let follow = match args.follow {
            Some(i) => Some(i),
            None => {
                cx.parsed::<IfcId>("follow.follow", &f.follow, "T.G such as \"1.0\" or \"2.1\"")?
            }
        };
        if let Some(i) = follow {
            params.set("FOLL_TG", follow_tg_param(Some(i)));
        }
        let offset = match (args.offset, args.preset) {
            (Some(o), _) => {
                check_offset(&Offset::new(o[0], o[1], o[2]))
                    .map_err(|e| opt_err("offset", format!("{},{},{}", o[0], o[1], o[2]), e))?;
                Some(OffsetSpec::Frd(o))
            }
            (None, Some([d, az, el])) => {
                check_preset(d, az, el)
                    .map_err(|e| opt_err("preset", format!("{d},{az},{el}"), e))?;
                Some(OffsetSpec::Preset {
                    distance_m: d,
                    az_deg: az,
                    el_deg: el,
                })
            }
            (None, None) => match (&f.offset_m, &f.preset) {
                (Some(o), Some(_)) => {
                    return Err(cx.err(
                        "follow.offset_m",
                        o.span().start,
                        format!("{:?}", o.get_ref()),
                        "either follow.offset_m or follow.preset, not both",
                    ));
                }
                (Some(o), None) => {
                    let v = *o.get_ref();
                    check_offset(&Offset::new(v[0], v[1], v[2])).map_err(|e| {
                        cx.err("follow.offset_m", o.span().start, format!("{v:?}"), &e)
                    })?;
                    Some(OffsetSpec::Frd(v))
                }
                (None, Some(p)) => {
                    let q = p.get_ref();
                    let (d, az, el) = (
                        *q.distance_m.get_ref(),
                        *q.az_deg.get_ref(),
                        *q.el_deg.get_ref(),
                    );
                    check_preset(d, az, el).map_err(|e| {
                        cx.err(
                            "follow.preset",
                            p.span().start,
                            format!("{{distance_m = {d}, az_deg = {az}, el_deg = {el}}}"),
                            &e,
                        )
                    })?;
                    Some(OffsetSpec::Preset {
                        distance_m: d,
                        az_deg: az,
                        el_deg: el,
                    })
                }
                (None, None) => None,
            },
        };
        if let Some(fr) = args.setpoint_frame.or(f.setpoint_frame) {
            params.set("FOLL_SP_FRAME", fr.param());
        }
        match args.leader_sysid {
            Some(l) if l == sysid => {
                return Err(opt_err(
                    "leader-sysid",
                    l,
                    format!(
                        "the leader's system id, not this vehicle's own ({sysid}); every ArduCopter SITL defaults to SYSID_THISMAV 1: give each vehicle its own"
                    ),
                ));
            }
            Some(l) if l == 0 || l == 255 => {
                return Err(opt_err("leader-sysid", l, "1 ..= 254"));
            }
            Some(l) => params.set("FOLL_SYSID", f32::from(l)),
            None => {
                if let Some(l) = cx.int("follow.leader_sysid", &f.leader_sysid, 1, 254)? {
                    if l == u32::from(sysid) {
                        let v = f.leader_sysid.as_ref().map_or(0, |v| v.span().start);
                        return Err(cx.err(
                            "follow.leader_sysid",
                            v,
                            l.to_string(),
                            &format!(
                                "the leader's system id, not this vehicle's own ({sysid}); every ArduCopter SITL defaults to SYSID_THISMAV 1: give each vehicle its own"
                            ),
                        ));
                    }
                    params.set("FOLL_SYSID", l as f32);
                }
            }
        }
        cx.param(
            "follow.takeoff_alt_m",
            "FOLL_TKOFF_ALT",
            &f.takeoff_alt_m,
            &mut params,
        )?;
        if args.auto_takeoff || f.auto_takeoff == Some(true) {
            params.set("FOLL_AUTO_TKOFF", 1.0);
        } else if f.auto_takeoff == Some(false) {
            params.set("FOLL_AUTO_TKOFF", 0.0);
        }
        let guidance = args.guidance.or(f.guidance);
        if let Some(g) = guidance {
            params.set(
                "FOLL_GUIDANCE",
                if g == GuidanceMode::GpsOnly { 1.0 } else { 0.0 },
            );
        }
        cx.param(
            "follow.setpoint_rate_hz",
            "FOLL_SP_RATE",
            &f.setpoint_rate_hz,
            &mut params,
        )?;
        cx.param(
            "follow.timeout_s",
            "FOLL_TIMEOUT",
            &f.timeout_s,
            &mut params,
        )?;
        cx.param(
            "follow.fs_timeout_s",
            "FOLL_FS_TIMEOUT",
            &f.fs_timeout_s,
            &mut params,
        )?;
        if let Some(a) = f.fs_action {
            params.set("FOLL_FS_ACTION", a.param());
        }
        cx.param(
            "follow.min_separation_m",
            "FOLL_MIN_SEP",
            &f.min_separation_m,
            &mut params,
        )?;
        if let Some(m) = args.min_separation {
            let spec = param_spec("FOLL_MIN_SEP");
            let m = cli_num(
                "min-separation",
                m,
                f64::from(spec.min),
                f64::from(spec.max),
                "m",
            )?;
            params.set("FOLL_MIN_SEP", m as f32);
        }
        cx.param(
            "follow.slot_accel_mss",
            "FOLL_SLOT_ACC",
            &f.slot_accel_mss,
            &mut params,
        )?;
        if let Some(a) = args.slot_accel {
            let spec = param_spec("FOLL_SLOT_ACC");
            let a = cli_num(
                "slot-accel",
                a,
                f64::from(spec.min),
                f64::from(spec.max),
                "m/s²",
            )?;
            params.set("FOLL_SLOT_ACC", a as f32);
        }
        cx.param(
            "follow.range_weight",
            "FOLL_RANGE_W",
            &f.range_weight,
            &mut params,
        )?;
        let params_file = args
            .params_file
            .clone()
            .or(f.params_file.clone())
            .unwrap_or_else(|| PathBuf::from(format!("companion-{sysid}.params.toml")));

        // [beacon]
        if let Some(m) = file.beacon.mode {
            params.set("BCN_ENABLE", m.param());
        }
        cx.param(
            "beacon.power_dbm",
            "BCN_POWER",
            &file.beacon.power_dbm,
            &mut params,
        )?;

        // [df]
        let d = &file.df;
        let mut df = DfSettings::default();
        if let Some(n) = cx.int("df.sources", &d.sources, 1, 63)? {
            df.sources = Some(n as usize);
        }
        if let Some(x) = cx.num("df.el_min_deg", &d.el_min_deg, -90.0, 90.0, "deg")? {
            df.el_min_deg = x;
        }
        if let Some(x) = cx.num("df.el_max_deg", &d.el_max_deg, -90.0, 90.0, "deg")? {
            df.el_max_deg = x;
        }
        if df.el_min_deg >= df.el_max_deg {
            let (key, v) = (&"df.el_max_deg", &d.el_max_deg);
            return Err(cx.err(
                key,
                v.as_ref()
                    .or(d.el_min_deg.as_ref())
                    .map_or(0, |v| v.span().start),
                df.el_max_deg.to_string(),
                &format!("df.el_max_deg above df.el_min_deg ({})", df.el_min_deg),
            ));
        }
        if let Some(x) = cx.num(
            "df.loading_rel",
            &d.loading_rel,
            0.0,
            10.0,
            "(fraction of the mean element power)",
        )? {
            df.loading_rel = x;
        }
        if let Some(b) = d.forward_backward {
            df.forward_backward = b;
        }
        if let Some(b) = d.code_aided {
            df.code_aided = b;
        }
        if let Some(x) = cx.num(
            "df.false_alarm_prob",
            &d.false_alarm_prob,
            1e-12,
            0.1,
            "(probability)",
        )? {
            df.false_alarm_prob = x;
        }

        // [log]
        let log_level = args.log_level.or(file.log.level).unwrap_or(LogLevel::Info);
        let telemetry_dir = args.telemetry.clone().or(file.log.telemetry_dir.clone());
        let spectrum_at_s = match args.spectrum_at {
            Some(x) => cli_num("spectrum-at", x, 0.0, 1.0e7, "s")?,
            None => cx
                .num(
                    "log.spectrum_at_s",
                    &file.log.spectrum_at_s,
                    0.0,
                    1.0e7,
                    "s",
                )?
                .unwrap_or(DEFAULT_SPECTRUM_AT_S),
        };

        // Offsets as parameters, so a GCS sees and can change them.
        if let Some(o) = offset {
            let off = offset_of(o);
            params.set("FOLL_OFS_X", off.x_m as f32);
            params.set("FOLL_OFS_Y", off.y_m as f32);
            params.set("FOLL_OFS_Z", off.z_m as f32);
        }

        Ok(Config {
            instance,
            sysid,
            autopilot,
            radio,
            rf,
            airframe,
            signing_key,
            accept_unsigned_telemetry,
            params_file,
            telemetry_dir,
            spectrum_at_s,
            chip_rate_hz,
            rf_max_snapshots,
            rf_first_frame_wait,
            link_latency_s,
            radio_position_rate_hz,
            log_level,
            df,
            offset,
            params,
            autopilot_given: args.autopilot.is_some() || file.autopilot.address.is_some(),
            radio_given: args.radio.is_some() || file.radio.address.is_some(),
            rf_given: args.rf.is_some() || file.rf.address.is_some(),
        })
    }

    /// The airframe's array (or the built-in default airframe's).
    pub fn array(&self) -> Result<rf_model::ArrayGeometry, ConfigError> {
        match &self.airframe {
            Some(p) => rf_model::load_airframe_array(p).map_err(|e| ConfigError::Read {
                path: p.display().to_string(),
                reason: e.to_string(),
            }),
            None => Ok(rf_model::ArrayGeometry::default_airframe()),
        }
    }

    /// Where the parameter file lives, for messages.
    pub fn params_path(&self) -> &Path {
        &self.params_file
    }
}

/// The offset in the leader's heading frame FRD.
pub fn offset_of(o: OffsetSpec) -> Offset {
    match o {
        OffsetSpec::Frd([x, y, z]) => Offset::new(x, y, z),
        OffsetSpec::Preset {
            distance_m,
            az_deg,
            el_deg,
        } => Offset::from_preset(distance_m, az_deg, el_deg),
    }
}
