//! The scenario file: what to fly, where, with which faults, and how to judge it.
//!
//! A scenario is TOML (`config/scenarios/*.toml`); every key is documented in
//! sitl-bridge/README.md "Scenarios". Unknown keys, missing keys and values out
//! of range are refused with the file, the key, the line and what is accepted.
//! A formation whose preset spacing is below the minimum separation (the
//! scenario's `min_separation_m`, itself at least the airframe's rotor span) is
//! refused too: it cannot be flown without two vehicles touching.

use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use rf_model::ifc::IfcId;
use serde::Deserialize;
use toml::Spanned;

use crate::sim::{Airframe, GpsSetup, Gust, WindConfig};
use crate::world::Home;

/// Simulated time 0 of a scenario without `start_unix_s`: 2026-01-01 00:00 UTC.
pub const DEFAULT_START_UNIX_S: f64 = 1_767_225_600.0;

/// Largest scenario, vehicles (MAVLink system ids 1 ..= 254).
pub const MAX_SCENARIO_VEHICLES: usize = crate::world::MAX_VEHICLES;

/// What is wrong with a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Syntax, unknown or missing keys, wrong types (toml's message names the key).
    #[error("{path}:{line}: {message}")]
    Toml {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A value that parsed but is not accepted.
    #[error("{path}:{line}: `{key}` = {value}: {expected}")]
    Value {
        path: PathBuf,
        line: usize,
        key: String,
        value: String,
        expected: String,
    },
    /// The formation cannot be flown as set.
    #[error("{path}: {message}")]
    Formation { path: PathBuf, message: String },
    #[error("{path}: airframe `{name}`: {message}")]
    Airframe {
        path: PathBuf,
        name: String,
        message: String,
    },
}

// ---------------------------------------------------------------------------
// The file as written.

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    description: String,
    duration_s: Spanned<f64>,
    seed: u64,
    settle_s: Spanned<f64>,
    #[serde(default)]
    resettle_s: Option<Spanned<f64>>,
    #[serde(default)]
    sample_hz: Option<Spanned<f64>>,
    #[serde(default)]
    start_unix_s: Option<Spanned<f64>>,
    takeoff_alt_m: Spanned<f64>,
    airframe: Spanned<String>,
    #[serde(default)]
    companion_config: Option<Spanned<String>>,
    gps: Spanned<String>,
    min_separation_m: Spanned<f64>,
    #[serde(default)]
    slot_accel_mss: Option<Spanned<f64>>,
    #[serde(default)]
    home: Option<RawHome>,
    #[serde(default)]
    wind: Option<RawWind>,
    #[serde(default)]
    radio: Option<RawRadio>,
    #[serde(default)]
    rf: Option<RawRf>,
    #[serde(rename = "vehicle")]
    vehicles: Vec<Spanned<RawVehicle>>,
    #[serde(default, rename = "interferer")]
    interferers: Vec<Spanned<RawInterferer>>,
    #[serde(default)]
    mission: Option<Spanned<RawMission>>,
    #[serde(default, rename = "event")]
    events: Vec<Spanned<RawEvent>>,
    #[serde(default)]
    follower_params: BTreeMap<String, Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHome {
    lat_deg: Spanned<f64>,
    lon_deg: Spanned<f64>,
    alt_m: Spanned<f64>,
    yaw_deg: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWind {
    speed_mps: Spanned<f64>,
    from_deg: Spanned<f64>,
    #[serde(default)]
    turbulence_mps: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRadio {
    range_m: Spanned<f64>,
    latency_ms: Spanned<f64>,
    loss: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRf {
    frame_hz: Spanned<f64>,
    #[serde(default)]
    snapshots: Option<Spanned<i64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPreset {
    distance_m: Spanned<f64>,
    az_deg: Spanned<f64>,
    el_deg: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    ifc: Spanned<String>,
    #[serde(default)]
    follow: Option<Spanned<String>>,
    #[serde(default)]
    offset: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    preset: Option<Spanned<RawPreset>>,
    spawn_ned_m: Spanned<[f64; 3]>,
    #[serde(default)]
    companion_start_s: Option<Spanned<f64>>,
    #[serde(default)]
    ekf_origin_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRelative {
    vehicle: Spanned<i64>,
    distance_m: Spanned<f64>,
    az_deg: Spanned<f64>,
    el_deg: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInterferer {
    #[serde(default)]
    ifc: Option<Spanned<String>>,
    #[serde(default)]
    tone: Option<bool>,
    power_dbm: Spanned<f64>,
    #[serde(default)]
    pos_ned_m: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    relative: Option<Spanned<RawRelative>>,
    #[serde(default)]
    moving: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMission {
    speed_mps: Spanned<f64>,
    #[serde(default)]
    mode: Option<Spanned<String>>,
    #[serde(default)]
    waypoints_ned_m: Option<Spanned<Vec<[f64; 3]>>>,
    #[serde(default)]
    waypoints_geo: Option<Spanned<Vec<[f64; 3]>>>,
    #[serde(default)]
    start_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    at_s: Spanned<f64>,
    action: Spanned<String>,
    #[serde(default)]
    vehicle: Option<Spanned<i64>>,
    #[serde(default)]
    name: Option<Spanned<String>>,
    #[serde(default)]
    value: Option<Spanned<f64>>,
    #[serde(default)]
    via: Option<Spanned<String>>,
    #[serde(default)]
    duration_s: Option<Spanned<f64>>,
    #[serde(default)]
    offset_ned_m: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    peak_ned_mps: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    mode: Option<Spanned<String>>,
}

// ---------------------------------------------------------------------------
// The validated scenario.

/// Which GPS receivers the vehicles carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GpsKind {
    /// A standalone u-blox class receiver (metre-level errors).
    Default,
    /// RTK-fixed receivers (centimetre-level errors).
    Rtk,
}

impl GpsKind {
    pub fn setup(self) -> GpsSetup {
        match self {
            GpsKind::Default => GpsSetup::default_receivers(),
            GpsKind::Rtk => GpsSetup::rtk(),
        }
    }
}

/// The radio medium's link budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadioSpec {
    /// Members farther apart than this do not hear each other, m.
    pub range_m: f64,
    /// One-way latency, ms.
    pub latency_ms: f64,
    /// Probability a frame is lost, 0..1.
    pub loss: f64,
}

impl Default for RadioSpec {
    fn default() -> Self {
        Self {
            range_m: 1000.0,
            latency_ms: 20.0,
            loss: 0.0,
        }
    }
}

/// The RF feed's rate and block size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RfSpec {
    /// Array frames per simulated second, Hz.
    pub frame_hz: f64,
    /// Snapshots per frame.
    pub snapshots: usize,
}

impl Default for RfSpec {
    fn default() -> Self {
        Self {
            frame_hz: 50.0,
            snapshots: 256,
        }
    }
}

/// A follower's place relative to its leader: metres, leader heading frame
/// (FRD: +x ahead, +y right, +z down), as ArduPilot FOLL_OFS_* with
/// FOLL_OFS_TYPE 1.
pub type OffsetFrd = Vector3<f64>;

/// The paper's form of an offset: distance and the preset angles of the
/// direction from the follower TO the leader in the leader's heading frame
/// (az clockwise from the leader's heading, el above the horizontal).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Preset {
    pub distance_m: f64,
    pub az_deg: f64,
    pub el_deg: f64,
}

impl Preset {
    /// offset = −d·u(az, el).
    pub fn offset(&self) -> OffsetFrd {
        let (az, el) = (self.az_deg.to_radians(), self.el_deg.to_radians());
        -self.distance_m * Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
    }

    /// The preset angles of an offset (the inverse of [`Preset::offset`]).
    pub fn of_offset(offset: &OffsetFrd) -> Self {
        let d = -offset;
        let distance_m = d.norm();
        let az_deg = (d.y.atan2(d.x).to_degrees() + 360.0) % 360.0;
        let el_deg = if distance_m > 0.0 {
            (-d.z / distance_m).clamp(-1.0, 1.0).asin().to_degrees()
        } else {
            0.0
        };
        Self {
            distance_m,
            az_deg,
            el_deg,
        }
    }
}

/// One vehicle of the scenario (vehicle i has system id i + 1).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// Its own code (tier and group).
    pub ifc: IfcId,
    /// Whom it follows if not by the tier rule (`follow` key).
    pub follow_override: Option<IfcId>,
    /// Its place relative to its leader; `None` for the swarm leader.
    pub offset: Option<OffsetFrd>,
    /// Given as the paper's preset (distance and angles) rather than x, y, z.
    pub preset_given: bool,
    /// Where it starts on the ground, world NED from the scenario's home, m.
    pub spawn_ned_m: Vector3<f64>,
    /// The vehicle it follows (index), resolved from the codes.
    pub leader: Option<usize>,
    /// When the runner starts its companion, simulated s (`companion_start_s`,
    /// default 0: at once).
    pub companion_start_s: f64,
    /// When its autopilot's EKF sets the origin and home from GPS, s after boot
    /// (`ekf_origin_s`, default ArduCopter's 7.5 s).
    pub ekf_origin_s: f64,
}

/// What an interferer transmits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InterfererSignal {
    /// Another group's beacon code.
    Ifc(IfcId),
    /// An unmodulated carrier.
    Tone,
}

/// Where an interferer is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InterfererPlace {
    /// A fixed point, world NED from home, m.
    Fixed(Vector3<f64>),
    /// In a direction seen from a vehicle's formation slot, in the swarm
    /// leader's heading frame; `moving`: it keeps that place as the formation
    /// flies (a neighbouring group flying alongside), else it stays where that
    /// was at the start.
    Relative {
        vehicle: usize,
        distance_m: f64,
        az_deg: f64,
        el_deg: f64,
        moving: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InterfererSpec {
    pub signal: InterfererSignal,
    /// Transmit power, dBm (0 dBi antenna).
    pub power_dbm: f64,
    pub place: InterfererPlace,
}

/// How the swarm leader flies its route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionMode {
    /// Uploaded by the MAVLink mission protocol and flown in AUTO.
    Auto,
    /// Flown by the ground station with GUIDED velocity setpoints towards each
    /// waypoint in turn.
    GuidedVelocity,
}

/// The swarm leader's route.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionSpec {
    /// Cruise speed, m/s.
    pub speed_mps: f64,
    pub mode: MissionMode,
    /// World NED from home, m (down negative above ground).
    pub waypoints_ned_m: Vec<Vector3<f64>>,
    /// Sim time the leader sets off, s (after every vehicle reached its
    /// altitude).
    pub start_s: f64,
}

/// Where a PARAM_SET travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Via {
    /// The vehicle's GCS port (through its autopilot's routing).
    Gcs,
    /// The radio medium, from the ground station.
    Radio,
}

/// A flight mode a script may command (ArduCopter numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeName {
    Stabilize,
    Auto,
    Guided,
    Loiter,
    Rtl,
    Land,
    Brake,
}

impl ModeName {
    pub const ACCEPTED: &'static str =
        "\"STABILIZE\", \"AUTO\", \"GUIDED\", \"LOITER\", \"RTL\", \"LAND\" or \"BRAKE\"";

    pub fn parse(s: &str) -> Option<Self> {
        Some(match s.to_ascii_uppercase().as_str() {
            "STABILIZE" => Self::Stabilize,
            "AUTO" => Self::Auto,
            "GUIDED" => Self::Guided,
            "LOITER" => Self::Loiter,
            "RTL" => Self::Rtl,
            "LAND" => Self::Land,
            "BRAKE" => Self::Brake,
            _ => return None,
        })
    }

    /// ArduCopter `custom_mode`.
    pub fn custom_mode(self) -> u32 {
        match self {
            Self::Stabilize => 0,
            Self::Auto => 3,
            Self::Guided => 4,
            Self::Loiter => 5,
            Self::Rtl => 6,
            Self::Land => 9,
            Self::Brake => 17,
        }
    }
}

/// What the ground station's script does at a time.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// PARAM_SET on the vehicle's companion (component 191).
    ParamSet {
        vehicle: usize,
        name: String,
        value: f64,
        via: Via,
    },
    /// Every radio frame lost for a while.
    RadioOutage { duration_s: f64 },
    /// The vehicle's beacon and radio fall silent for a while.
    LeaderLoss { vehicle: usize, duration_s: f64 },
    /// The vehicle's GPS fixes shifted by an offset for a while.
    GpsGlitch {
        vehicle: usize,
        offset_ned_m: Vector3<f64>,
        duration_s: f64,
    },
    /// A wind gust (a smooth bump to `peak_ned_mps` and back over the duration).
    Gust {
        duration_s: f64,
        peak_ned_mps: Vector3<f64>,
    },
    /// A mode change commanded from the GCS port.
    Mode { vehicle: usize, mode: ModeName },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub at_s: f64,
    pub action: Action,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file it came from.
    pub path: PathBuf,
    pub name: String,
    pub description: String,
    /// Simulated length of the run, s.
    pub duration_s: f64,
    /// Seeds every random process of the world and the RF feed.
    pub seed: u64,
    /// Metrics count from this sim time on (all vehicles in formation), s.
    pub settle_s: f64,
    /// After a role change or a leader loss, the vehicles concerned are not
    /// judged for this long, s.
    pub resettle_s: f64,
    /// Truth sampling rate for the metrics, Hz.
    pub sample_hz: f64,
    /// Unix time at simulated time 0, s: fixed (not the wall clock), since
    /// the autopilots' GPS time reaches the companions and a lockstep run
    /// must repeat exactly; the `.tlog` timestamps start there.
    pub start_unix_s: f64,
    /// The swarm leader's take-off altitude above home, m.
    pub takeoff_alt_m: f64,
    /// Airframe name as written (a file in config/airframes/ or a path).
    pub airframe_name: String,
    pub airframe_path: PathBuf,
    pub airframe: Airframe,
    /// A companion configuration file (`companion run --config`) every
    /// companion of the run starts with, e.g. its direction finder's elevation
    /// sector; resolved against the scenario's folder.
    pub companion_config: Option<PathBuf>,
    pub gps: GpsKind,
    /// Closest two vehicles' formation slots may be, m.
    pub min_separation_m: f64,
    /// Highest acceleration of a slot round its leader when the leader turns,
    /// m/s² (rf_model::formation; 0: the slot turns with the leader's heading at
    /// once). The companions fly it (FOLL_SLOT_ACC) and the report judges by it.
    pub slot_accel_mss: f64,
    pub home: Home,
    /// Steady wind and turbulence, with the gust events already in it.
    pub wind: WindConfig,
    pub radio: RadioSpec,
    pub rf: RfSpec,
    pub vehicles: Vec<VehicleSpec>,
    pub interferers: Vec<InterfererSpec>,
    pub mission: Option<MissionSpec>,
    /// Sorted by time.
    pub events: Vec<Event>,
    /// Flight-controller parameters (ArduPilot names and units, the keys of an
    /// airframe's `[vehicle.params]`) every vehicle that follows a leader at the start
    /// gets over the airframe's: its autopilot's `--defaults`. The leader keeps the
    /// airframe's and flies its mission as it would alone.
    pub follower_params: BTreeMap<String, f32>,
}

/// Where scenario-relative names (`airframe = "default"`) are looked up.
fn airframes_dir(scenario_path: &Path) -> PathBuf {
    // config/scenarios/x.toml → config/airframes/
    scenario_path
        .parent()
        .and_then(Path::parent)
        .map(|p| p.join("airframes"))
        .unwrap_or_else(|| PathBuf::from("config/airframes"))
}

struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, span: Range<usize>) -> usize {
        rf_model::textpos::line(self.text, span.start)
    }

    fn value_err<T: fmt::Display>(
        &self,
        key: &str,
        v: &Spanned<T>,
        expected: impl Into<String>,
    ) -> ScenarioError {
        ScenarioError::Value {
            path: self.path.to_path_buf(),
            line: self.line_of(v.span()),
            key: key.to_string(),
            value: v.get_ref().to_string(),
            expected: expected.into(),
        }
    }

    fn err_at(
        &self,
        key: &str,
        span: Range<usize>,
        value: impl Into<String>,
        expected: impl Into<String>,
    ) -> ScenarioError {
        ScenarioError::Value {
            path: self.path.to_path_buf(),
            line: self.line_of(span),
            key: key.to_string(),
            value: value.into(),
            expected: expected.into(),
        }
    }

    /// A finite number within `lo ..= hi`.
    fn range(
        &self,
        key: &str,
        v: &Spanned<f64>,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<f64, ScenarioError> {
        let x = *v.get_ref();
        if x.is_finite() && x >= lo && x <= hi {
            Ok(x)
        } else {
            Err(self.value_err(key, v, format!("expected {lo} ..= {hi} {unit}")))
        }
    }

    fn ifc(&self, key: &str, v: &Spanned<String>) -> Result<IfcId, ScenarioError> {
        v.get_ref()
            .parse::<IfcId>()
            .and_then(|id| IfcId::new(id.tier, id.group))
            .map_err(|e| self.err_at(key, v.span(), format!("\"{}\"", v.get_ref()), e.to_string()))
    }

    fn vehicle_index(&self, key: &str, v: &Spanned<i64>, n: usize) -> Result<usize, ScenarioError> {
        let i = *v.get_ref();
        if i >= 0 && (i as usize) < n {
            Ok(i as usize)
        } else {
            Err(self.value_err(
                key,
                v,
                format!(
                    "expected a vehicle index 0 ..= {} (the order of [[vehicle]] tables)",
                    n - 1
                ),
            ))
        }
    }

    fn vec3(
        &self,
        key: &str,
        v: &Spanned<[f64; 3]>,
        limit: f64,
        unit: &str,
    ) -> Result<Vector3<f64>, ScenarioError> {
        let a = v.get_ref();
        if a.iter().all(|x| x.is_finite() && x.abs() <= limit) {
            Ok(Vector3::new(a[0], a[1], a[2]))
        } else {
            Err(self.err_at(
                key,
                v.span(),
                format!("{a:?}"),
                format!("expected three finite numbers within ±{limit} {unit}"),
            ))
        }
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Validates scenario text; `path` names it in errors and anchors the
    /// airframe lookup.
    pub fn from_toml_str(text: &str, path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let cx = Ctx { path, text };
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Toml {
            path: path.to_path_buf(),
            line: e.span().map_or(0, |s| cx.line_of(s)),
            message: e.message().trim().to_string(),
        })?;
        build(&cx, raw)
    }

    /// The swarm leader (the vehicle that follows nobody and flies the
    /// mission): the first vehicle of tier 1.
    pub fn swarm_leader(&self) -> Option<usize> {
        self.vehicles.iter().position(|v| v.leader.is_none())
    }

    /// Each vehicle's formation slot relative to the swarm leader, in its
    /// heading frame (FRD), with the leader at 0 (offsets add along the chain).
    pub fn slots_frd_m(&self) -> Vec<Vector3<f64>> {
        self.vehicles
            .iter()
            .enumerate()
            .map(|(i, _)| self.slot_of(i))
            .collect()
    }

    fn slot_of(&self, i: usize) -> Vector3<f64> {
        let mut s = Vector3::zeros();
        let mut v = i;
        // Chains are acyclic (checked at load), at most one step per vehicle.
        for _ in 0..self.vehicles.len() {
            let spec = &self.vehicles[v];
            match (spec.leader, spec.offset) {
                (Some(l), Some(o)) => {
                    s += o;
                    v = l;
                }
                _ => break,
            }
        }
        s
    }

    /// Vehicle i's take-off altitude above its home, m.
    pub fn altitude_m(&self, i: usize) -> f64 {
        self.takeoff_alt_m - self.slot_of(i).z
    }

    /// The airframe's rotor span (tip to tip across the diagonal), m: the
    /// least distance two vehicles' centres can be apart without touching.
    pub fn airframe_span_m(af: &Airframe) -> f64 {
        2.0 * af.arm_length_m + af.prop_diameter_m
    }

    /// Where an interferer is at the start, world NED m, with the swarm
    /// leader at its spawn point, climbed, heading `home.yaw_deg`.
    pub fn interferer_pos_ned_m(
        &self,
        k: usize,
        leader_pos_ned_m: &Vector3<f64>,
        leader_yaw_rad: f64,
    ) -> Vector3<f64> {
        match self.interferers[k].place {
            InterfererPlace::Fixed(p) => p,
            InterfererPlace::Relative {
                vehicle,
                distance_m,
                az_deg,
                el_deg,
                ..
            } => {
                let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), leader_yaw_rad);
                let slot = leader_pos_ned_m + rot * self.slot_of(vehicle);
                let (az, el) = (az_deg.to_radians() + leader_yaw_rad, el_deg.to_radians());
                slot + distance_m
                    * Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
            }
        }
    }
}

fn build(cx: &Ctx, raw: RawScenario) -> Result<Scenario, ScenarioError> {
    let path = cx.path;
    let duration_s = cx.range("duration_s", &raw.duration_s, 1.0, 86_400.0, "s")?;
    let settle_s = cx.range(
        "settle_s",
        &raw.settle_s,
        0.0,
        duration_s,
        "s (within duration_s)",
    )?;
    let resettle_s = match &raw.resettle_s {
        Some(v) => cx.range("resettle_s", v, 0.0, 600.0, "s")?,
        None => 10.0,
    };
    let sample_hz = match &raw.sample_hz {
        Some(v) => cx.range("sample_hz", v, 10.0, 400.0, "Hz")?,
        None => 20.0,
    };
    let start_unix_s = match &raw.start_unix_s {
        Some(v) => cx.range("start_unix_s", v, 0.0, 4.0e9, "s since 1970 (Unix time)")?,
        None => DEFAULT_START_UNIX_S,
    };
    let takeoff_alt_m = cx.range(
        "takeoff_alt_m",
        &raw.takeoff_alt_m,
        1.0,
        500.0,
        "m above home",
    )?;
    let gps = match raw.gps.get_ref().as_str() {
        "default" => GpsKind::Default,
        "rtk" => GpsKind::Rtk,
        _ => {
            return Err(cx.err_at(
                "gps",
                raw.gps.span(),
                format!("\"{}\"", raw.gps.get_ref()),
                "expected \"default\" or \"rtk\"",
            ));
        }
    };

    // Airframe: a name in config/airframes/, or a path relative to the scenario.
    let af_name = raw.airframe.get_ref().clone();
    let af_path = if af_name.ends_with(".toml") {
        path.parent().unwrap_or(Path::new(".")).join(&af_name)
    } else {
        airframes_dir(path).join(format!("{af_name}.toml"))
    };
    if !af_path.is_file() {
        return Err(cx.err_at(
            "airframe",
            raw.airframe.span(),
            format!("\"{af_name}\""),
            format!(
                "expected the name of a file in {} (without .toml) or a path to an airframe .toml; {} does not exist",
                airframes_dir(path).display(),
                af_path.display()
            ),
        ));
    }
    let airframe =
        crate::control::params::load_airframe(&af_path).map_err(|e| ScenarioError::Airframe {
            path: path.to_path_buf(),
            name: af_name.clone(),
            message: e.to_string(),
        })?;
    let companion_config = match &raw.companion_config {
        None => None,
        Some(c) => {
            let p = path.parent().unwrap_or(Path::new(".")).join(c.get_ref());
            if !p.is_file() {
                return Err(cx.err_at(
                    "companion_config",
                    c.span(),
                    format!("\"{}\"", c.get_ref()),
                    format!(
                        "expected a companion configuration file (TOML, relative to the scenario's folder); {} does not exist",
                        p.display()
                    ),
                ));
            }
            Some(p)
        }
    };
    // Checked against the controller's table, as the airframe's own overrides are.
    let mut follower_params = BTreeMap::new();
    let mut probe = crate::control::ControlParams::for_airframe(&airframe);
    for (name, v) in &raw.follower_params {
        let x = *v.get_ref() as f32;
        probe.set(name, x).map_err(|e| {
            cx.err_at(
                &format!("follower_params.{name}"),
                v.span(),
                v.get_ref().to_string(),
                e.to_string(),
            )
        })?;
        follower_params.insert(name.clone(), x);
    }
    let span_m = Scenario::airframe_span_m(&airframe);
    let min_separation_m = cx.range("min_separation_m", &raw.min_separation_m, 0.0, 1000.0, "m")?;
    if min_separation_m < span_m {
        return Err(cx.value_err(
            "min_separation_m",
            &raw.min_separation_m,
            format!(
                "below the airframe `{af_name}`'s rotor span {span_m:.2} m (2 × arm + propeller): \
                 expected at least {span_m:.2} m"
            ),
        ));
    }

    let slot_accel_mss = match &raw.slot_accel_mss {
        Some(v) => cx.range("slot_accel_mss", v, 0.0, 10.0, "m/s²")?,
        None => 1.0,
    };

    let home = match &raw.home {
        None => Home::default(),
        Some(h) => Home {
            lat_deg: cx.range("home.lat_deg", &h.lat_deg, -90.0, 90.0, "degrees")?,
            lon_deg: cx.range("home.lon_deg", &h.lon_deg, -180.0, 180.0, "degrees")?,
            alt_m: cx.range("home.alt_m", &h.alt_m, -500.0, 10_000.0, "m AMSL")?,
            yaw_deg: cx
                .range("home.yaw_deg", &h.yaw_deg, -360.0, 360.0, "degrees")?
                .rem_euclid(360.0),
        },
    };
    let mut wind = WindConfig::default();
    if let Some(w) = &raw.wind {
        wind.speed_mps = cx.range("wind.speed_mps", &w.speed_mps, 0.0, 30.0, "m/s")?;
        wind.from_deg = cx.range("wind.from_deg", &w.from_deg, -360.0, 360.0, "degrees")?;
        if let Some(t) = &w.turbulence_mps {
            wind.turbulence_mps = cx.range("wind.turbulence_mps", t, 0.0, 10.0, "m/s")?;
        }
    }
    let radio = match &raw.radio {
        None => RadioSpec::default(),
        Some(r) => RadioSpec {
            range_m: cx.range("radio.range_m", &r.range_m, 1.0, 100_000.0, "m")?,
            latency_ms: cx.range("radio.latency_ms", &r.latency_ms, 0.0, 5000.0, "ms")?,
            loss: cx.range("radio.loss", &r.loss, 0.0, 1.0, "(a probability)")?,
        },
    };
    let rf = match &raw.rf {
        None => RfSpec::default(),
        Some(r) => RfSpec {
            frame_hz: cx.range("rf.frame_hz", &r.frame_hz, 1.0, 200.0, "Hz")?,
            snapshots: match &r.snapshots {
                None => 256,
                Some(k) => {
                    let n = *k.get_ref();
                    if (16..=4096).contains(&n) {
                        n as usize
                    } else {
                        return Err(cx.value_err(
                            "rf.snapshots",
                            k,
                            "expected 16 ..= 4096 snapshots",
                        ));
                    }
                }
            },
        },
    };

    // Vehicles.
    let n = raw.vehicles.len();
    if n == 0 || n > MAX_SCENARIO_VEHICLES {
        return Err(ScenarioError::Formation {
            path: path.to_path_buf(),
            message: format!("{n} [[vehicle]] tables; expected 1 ..= {MAX_SCENARIO_VEHICLES}"),
        });
    }
    let mut vehicles = Vec::with_capacity(n);
    for (i, sv) in raw.vehicles.iter().enumerate() {
        let v = sv.get_ref();
        let key = |k: &str| format!("vehicle[{i}].{k}");
        let ifc = cx.ifc(&key("ifc"), &v.ifc)?;
        let follow_override = match &v.follow {
            Some(f) => Some(cx.ifc(&key("follow"), f)?),
            None => None,
        };
        let offset = match (&v.offset, &v.preset) {
            (Some(o), None) => Some(cx.vec3(&key("offset"), o, 1000.0, "m")?),
            (None, Some(p)) => {
                let p = p.get_ref();
                let preset = Preset {
                    distance_m: cx.range(
                        &key("preset.distance_m"),
                        &p.distance_m,
                        0.1,
                        1000.0,
                        "m",
                    )?,
                    az_deg: cx.range(&key("preset.az_deg"), &p.az_deg, -360.0, 360.0, "degrees")?,
                    el_deg: cx.range(&key("preset.el_deg"), &p.el_deg, -90.0, 90.0, "degrees")?,
                };
                Some(preset.offset())
            }
            (Some(o), Some(_)) => {
                return Err(cx.err_at(
                    &key("offset"),
                    o.span(),
                    "offset and preset",
                    "expected one of `offset = [x, y, z]` or `preset = { distance_m, az_deg, el_deg }`",
                ));
            }
            (None, None) => None,
        };
        let spawn_ned_m = cx.vec3(&key("spawn_ned_m"), &v.spawn_ned_m, 10_000.0, "m")?;
        if spawn_ned_m.z != 0.0 {
            return Err(cx.err_at(
                &key("spawn_ned_m"),
                v.spawn_ned_m.span(),
                format!("{:?}", v.spawn_ned_m.get_ref()),
                "expected down = 0: vehicles start on the ground",
            ));
        }
        let leads_nobody = follow_override.is_none() && ifc.tier == 1;
        match (leads_nobody, offset.is_some()) {
            (true, true) => {
                return Err(cx.err_at(
                    &key("offset"),
                    sv.span(),
                    format!("IFC {ifc}"),
                    "a tier-1 vehicle follows nobody: remove its offset/preset (or give `follow`)",
                ));
            }
            (false, false) => {
                return Err(cx.err_at(
                    &key("offset"),
                    sv.span(),
                    format!("IFC {ifc}"),
                    "a follower needs `offset = [x, y, z]` (m, leader heading frame FRD) or `preset = { distance_m, az_deg, el_deg }`",
                ));
            }
            _ => {}
        }
        let companion_start_s = match &v.companion_start_s {
            Some(t) => cx.range(
                &key("companion_start_s"),
                t,
                0.0,
                duration_s,
                "s (within the scenario's duration_s)",
            )?,
            None => 0.0,
        };
        let ekf_origin_s = match &v.ekf_origin_s {
            Some(t) => cx.range(&key("ekf_origin_s"), t, 0.0, 600.0, "s after boot")?,
            None => crate::autopilot::EKF_ORIGIN_DELAY_S,
        };
        vehicles.push(VehicleSpec {
            ifc,
            follow_override,
            offset,
            preset_given: v.preset.is_some(),
            spawn_ned_m,
            leader: None,
            companion_start_s,
            ekf_origin_s,
        });
    }
    // Leaders from codes: the vehicle transmitting the code it follows. A code is a
    // leader's identity when someone follows it (its beacon is the one they steer
    // by, its ATCC is bound to its system id) or when it is the swarm leader's
    // (tier 1, always on the air): such a code on two vehicles is refused, at the
    // second. Followers nobody follows share their group's code (the tier rule:
    // every 3.G follows 2.G; tiers.toml, scale.toml).
    let wanted: Vec<Option<IfcId>> = vehicles
        .iter()
        .map(|v| v.follow_override.or_else(|| leader_code(v.ifc)))
        .collect();
    let mut by_code: BTreeMap<IfcId, usize> = BTreeMap::new();
    for (i, v) in vehicles.iter().enumerate() {
        let Some(&first) = by_code.get(&v.ifc) else {
            by_code.insert(v.ifc, i);
            continue;
        };
        let why = match wanted.iter().position(|w| *w == Some(v.ifc)) {
            _ if v.ifc.tier == 1 => "the swarm leader's code, always on the air".to_string(),
            Some(f) => format!("vehicle {f} follows it"),
            None => continue,
        };
        return Err(cx.err_at(
            &format!("vehicle[{i}].ifc"),
            raw.vehicles[i].get_ref().ifc.span(),
            format!("\"{}\"", v.ifc),
            format!(
                "expected a leader's code on one vehicle only: vehicle {first} has IFC {} ({why})",
                v.ifc
            ),
        ));
    }
    for (i, (v, raw_v)) in vehicles.iter_mut().zip(&raw.vehicles).enumerate() {
        let Some(code) = wanted[i] else { continue };
        let line = cx.line_of(raw_v.span());
        match by_code.get(&code) {
            Some(&l) if l != i => v.leader = Some(l),
            None => {
                return Err(ScenarioError::Formation {
                    path: path.to_path_buf(),
                    message: format!(
                        "line {line}: vehicle {i} (IFC {}) follows IFC {code}, which no vehicle has",
                        v.ifc
                    ),
                });
            }
            Some(_) => {
                return Err(ScenarioError::Formation {
                    path: path.to_path_buf(),
                    message: format!("line {line}: vehicle {i} would follow itself (IFC {code})"),
                });
            }
        }
    }
    // No cycles: every chain ends at a vehicle that follows nobody.
    for i in 0..n {
        let mut v = i;
        let mut hops = 0;
        while let Some(l) = vehicles[v].leader {
            v = l;
            hops += 1;
            if hops > n {
                return Err(ScenarioError::Formation {
                    path: path.to_path_buf(),
                    message: format!("vehicle {i}'s chain of leaders is a loop"),
                });
            }
        }
    }

    let interferers = raw
        .interferers
        .iter()
        .enumerate()
        .map(|(k, si)| {
            let r = si.get_ref();
            let key = |s: &str| format!("interferer[{k}].{s}");
            let signal = match (&r.ifc, r.tone) {
                (Some(c), None | Some(false)) => InterfererSignal::Ifc(cx.ifc(&key("ifc"), c)?),
                (None, Some(true)) => InterfererSignal::Tone,
                _ => {
                    return Err(cx.err_at(
                        &key("ifc"),
                        si.span(),
                        "neither or both of ifc and tone",
                        "expected `ifc = \"T.G\"` or `tone = true`",
                    ));
                }
            };
            let power_dbm = cx.range(&key("power_dbm"), &r.power_dbm, -50.0, 40.0, "dBm")?;
            let place = match (&r.pos_ned_m, &r.relative) {
                (Some(p), None) => InterfererPlace::Fixed(cx.vec3(&key("pos_ned_m"), p, 100_000.0, "m")?),
                (None, Some(rel)) => {
                    let rel = rel.get_ref();
                    InterfererPlace::Relative {
                        vehicle: cx.vehicle_index(&key("relative.vehicle"), &rel.vehicle, n)?,
                        distance_m: cx.range(&key("relative.distance_m"), &rel.distance_m, 0.5, 100_000.0, "m")?,
                        az_deg: cx.range(&key("relative.az_deg"), &rel.az_deg, -360.0, 360.0, "degrees")?,
                        el_deg: cx.range(&key("relative.el_deg"), &rel.el_deg, -90.0, 90.0, "degrees")?,
                        moving: r.moving.unwrap_or(false),
                    }
                }
                _ => {
                    return Err(cx.err_at(
                        &key("pos_ned_m"),
                        si.span(),
                        "neither or both of pos_ned_m and relative",
                        "expected `pos_ned_m = [n, e, d]` or `relative = { vehicle, distance_m, az_deg, el_deg }`",
                    ));
                }
            };
            if r.moving.is_some() && matches!(place, InterfererPlace::Fixed(_)) {
                return Err(cx.err_at(
                    &key("moving"),
                    si.span(),
                    "moving with pos_ned_m",
                    "`moving` applies to a `relative` interferer only",
                ));
            }
            Ok(InterfererSpec {
                signal,
                power_dbm,
                place,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;

    let mission = match &raw.mission {
        None => None,
        Some(sm) => {
            let m = sm.get_ref();
            let speed_mps = cx.range("mission.speed_mps", &m.speed_mps, 0.1, 20.0, "m/s")?;
            let mode = match &m.mode {
                None => MissionMode::Auto,
                Some(s) => match s.get_ref().as_str() {
                    "auto" => MissionMode::Auto,
                    "guided-velocity" => MissionMode::GuidedVelocity,
                    _ => {
                        return Err(cx.err_at(
                            "mission.mode",
                            s.span(),
                            format!("\"{}\"", s.get_ref()),
                            "expected \"auto\" or \"guided-velocity\"",
                        ));
                    }
                },
            };
            let frame = rf_model::geo::LocalFrame::new(rf_model::geo::GeoPoint::new(
                home.lat_deg,
                home.lon_deg,
                home.alt_m,
            ));
            let waypoints_ned_m: Vec<Vector3<f64>> = match (&m.waypoints_ned_m, &m.waypoints_geo) {
                (Some(w), None) => w
                    .get_ref()
                    .iter()
                    .map(|p| Vector3::new(p[0], p[1], p[2]))
                    .collect(),
                (None, Some(w)) => w
                    .get_ref()
                    .iter()
                    .map(|p| {
                        // [lat, lon, alt above home]
                        let mut ned =
                            frame.ned_of(&rf_model::geo::GeoPoint::new(p[0], p[1], home.alt_m));
                        ned.z = -p[2];
                        ned
                    })
                    .collect(),
                _ => {
                    return Err(cx.err_at(
                        "mission.waypoints_ned_m",
                        sm.span(),
                        "neither or both of waypoints_ned_m and waypoints_geo",
                        "expected `waypoints_ned_m = [[n, e, d], …]` (m from home) or `waypoints_geo = [[lat_deg, lon_deg, alt_m above home], …]`",
                    ));
                }
            };
            let wp_span = m
                .waypoints_ned_m
                .as_ref()
                .map(|w| w.span())
                .or_else(|| m.waypoints_geo.as_ref().map(|w| w.span()))
                .unwrap_or(sm.span());
            if waypoints_ned_m.is_empty()
                || waypoints_ned_m.iter().any(|p| {
                    !(p.iter().all(|x| x.is_finite() && x.abs() < 100_000.0) && p.z < -0.5)
                })
            {
                return Err(cx.err_at(
                    "mission.waypoints",
                    wp_span,
                    format!("{} waypoints", waypoints_ned_m.len()),
                    "expected at least one waypoint, finite, within 100 km, at least 0.5 m above home (down < -0.5)",
                ));
            }
            let start_s = match &m.start_s {
                Some(s) => cx.range(
                    "mission.start_s",
                    s,
                    0.0,
                    duration_s,
                    "s (within duration_s)",
                )?,
                None => 15.0,
            };
            Some(MissionSpec {
                speed_mps,
                mode,
                waypoints_ned_m,
                start_s,
            })
        }
    };

    let mut events = Vec::new();
    for (k, se) in raw.events.iter().enumerate() {
        let e = se.get_ref();
        let key = |s: &str| format!("event[{k}].{s}");
        let at_s = cx.range(
            &key("at_s"),
            &e.at_s,
            0.0,
            duration_s,
            "s (within duration_s)",
        )?;
        let missing = |what: &str| {
            cx.err_at(
                &key(what),
                se.span(),
                "missing",
                format!("action \"{}\" needs `{what}`", e.action.get_ref()),
            )
        };
        let vehicle = || -> Result<usize, ScenarioError> {
            let v = e.vehicle.as_ref().ok_or_else(|| missing("vehicle"))?;
            cx.vehicle_index(&key("vehicle"), v, n)
        };
        let duration = || -> Result<f64, ScenarioError> {
            let d = e.duration_s.as_ref().ok_or_else(|| missing("duration_s"))?;
            cx.range(&key("duration_s"), d, 0.01, duration_s, "s")
        };
        // Keys that belong to other actions are refused, so a typo cannot pass
        // silently.
        let allowed: &[&str] = match e.action.get_ref().as_str() {
            "param_set" => &["vehicle", "name", "value", "via"],
            "radio_outage" => &["duration_s"],
            "leader_loss" => &["vehicle", "duration_s"],
            "gps_glitch" => &["vehicle", "offset_ned_m", "duration_s"],
            "gust" => &["duration_s", "peak_ned_mps"],
            "mode" => &["vehicle", "mode"],
            other => {
                return Err(cx.err_at(
                    &key("action"),
                    e.action.span(),
                    format!("\"{other}\""),
                    "expected \"param_set\", \"radio_outage\", \"leader_loss\", \"gps_glitch\", \"gust\" or \"mode\"",
                ));
            }
        };
        let present: [(&str, Option<Range<usize>>); 8] = [
            ("vehicle", e.vehicle.as_ref().map(|v| v.span())),
            ("name", e.name.as_ref().map(|v| v.span())),
            ("value", e.value.as_ref().map(|v| v.span())),
            ("via", e.via.as_ref().map(|v| v.span())),
            ("duration_s", e.duration_s.as_ref().map(|v| v.span())),
            ("offset_ned_m", e.offset_ned_m.as_ref().map(|v| v.span())),
            ("peak_ned_mps", e.peak_ned_mps.as_ref().map(|v| v.span())),
            ("mode", e.mode.as_ref().map(|v| v.span())),
        ];
        for (name, span) in present {
            if let Some(span) = span
                && !allowed.contains(&name)
            {
                let written = cx.text.get(span.clone()).unwrap_or("").to_string();
                return Err(cx.err_at(
                    &key(name),
                    span,
                    written,
                    format!(
                        "action \"{}\" takes only {}",
                        e.action.get_ref(),
                        allowed.join(", ")
                    ),
                ));
            }
        }
        let action = match e.action.get_ref().as_str() {
            "param_set" => {
                let name = e.name.as_ref().ok_or_else(|| missing("name"))?;
                let pname = name.get_ref();
                if pname.is_empty() || pname.len() > 16 || !pname.is_ascii() {
                    return Err(cx.err_at(
                        &key("name"),
                        name.span(),
                        format!("\"{pname}\""),
                        "expected a parameter name of 1 ..= 16 ASCII characters",
                    ));
                }
                if !COMPANION_PARAMS.contains(&pname.as_str()) {
                    return Err(cx.err_at(
                        &key("name"),
                        name.span(),
                        format!("\"{pname}\""),
                        format!(
                            "expected one of the companion's parameters: {}",
                            COMPANION_PARAMS.join(", ")
                        ),
                    ));
                }
                let value = e.value.as_ref().ok_or_else(|| missing("value"))?;
                match pname.as_str() {
                    "IFC_TG" => tg_code(*value.get_ref()).map(|_| ()),
                    "FOLL_TG" if *value.get_ref() != 0.0 => tg_code(*value.get_ref()).map(|_| ()),
                    _ => Ok(()),
                }
                .map_err(|expected| cx.value_err(&key("value"), value, expected))?;
                let via = match e.via.as_ref().map(|v| (v.get_ref().as_str(), v.span())) {
                    None | Some(("gcs", _)) => Via::Gcs,
                    Some(("radio", _)) => Via::Radio,
                    Some((other, span)) => {
                        return Err(cx.err_at(
                            &key("via"),
                            span,
                            format!("\"{other}\""),
                            "expected \"gcs\" or \"radio\"",
                        ));
                    }
                };
                Action::ParamSet {
                    vehicle: vehicle()?,
                    name: pname.clone(),
                    value: cx.range(&key("value"), value, -1e7, 1e7, "")?,
                    via,
                }
            }
            "radio_outage" => Action::RadioOutage {
                duration_s: duration()?,
            },
            "leader_loss" => Action::LeaderLoss {
                vehicle: vehicle()?,
                duration_s: duration()?,
            },
            "gps_glitch" => {
                let o = e
                    .offset_ned_m
                    .as_ref()
                    .ok_or_else(|| missing("offset_ned_m"))?;
                Action::GpsGlitch {
                    vehicle: vehicle()?,
                    offset_ned_m: cx.vec3(&key("offset_ned_m"), o, 1000.0, "m")?,
                    duration_s: duration()?,
                }
            }
            "gust" => {
                let p = e
                    .peak_ned_mps
                    .as_ref()
                    .ok_or_else(|| missing("peak_ned_mps"))?;
                Action::Gust {
                    duration_s: duration()?,
                    peak_ned_mps: cx.vec3(&key("peak_ned_mps"), p, 30.0, "m/s")?,
                }
            }
            _ => {
                let m = e.mode.as_ref().ok_or_else(|| missing("mode"))?;
                let mode = ModeName::parse(m.get_ref()).ok_or_else(|| {
                    cx.err_at(
                        &key("mode"),
                        m.span(),
                        format!("\"{}\"", m.get_ref()),
                        format!("expected {}", ModeName::ACCEPTED),
                    )
                })?;
                Action::Mode {
                    vehicle: vehicle()?,
                    mode,
                }
            }
        };
        if let Action::Gust {
            duration_s,
            peak_ned_mps,
        } = &action
        {
            wind.gusts.push(Gust {
                start_s: at_s,
                duration_s: *duration_s,
                peak_ned_mps: *peak_ned_mps,
            });
        }
        events.push(Event { at_s, action });
    }
    events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));

    let scenario = Scenario {
        path: path.to_path_buf(),
        name: raw.name,
        description: raw.description,
        duration_s,
        seed: raw.seed,
        settle_s,
        resettle_s,
        sample_hz,
        start_unix_s,
        takeoff_alt_m,
        airframe_name: af_name,
        airframe_path: af_path,
        airframe,
        companion_config,
        gps,
        min_separation_m,
        slot_accel_mss,
        home,
        wind,
        radio,
        rf,
        vehicles,
        interferers,
        mission,
        events,
        follower_params,
    };
    check_spacing(&scenario)?;
    Ok(scenario)
}

/// The companion's parameters (companion/src/params.rs), the names a `param_set`
/// event may set: the events go to the companion's component.
pub const COMPANION_PARAMS: &[&str] = &[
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
    "FOLL_SP_FRAME",
    "FOLL_SYSID",
    "FOLL_TKOFF_ALT",
    "FOLL_AUTO_TKOFF",
];

/// The code an IFC_TG (or non-zero FOLL_TG) value T·100 + G stands for, as the
/// companion decodes it; the error says what is accepted.
pub fn tg_code(value: f64) -> Result<IfcId, String> {
    let expected = || {
        format!(
            "expected tier·100 + group of an IFC code: 100 (1.0), or T·100 + G for tier T in 2 ..= {} and group G in 1 ..= {}",
            rf_model::ifc::MAX_TIER,
            rf_model::ifc::GROUPS_PER_TIER
        )
    };
    if !(value.is_finite() && value.fract() == 0.0 && (0.0..=25_599.0).contains(&value)) {
        return Err(expected());
    }
    let v = value as u32;
    IfcId::new((v / 100) as u8, (v % 100) as u8).map_err(|_| expected())
}

/// The code a vehicle follows by the tier rule (docs/conventions.md): T ≥ 3 follows
/// (T−1).G, tier 2 the swarm leader, tier 1 nobody.
pub fn leader_code(own: IfcId) -> Option<IfcId> {
    match own.tier {
        0 | 1 => None,
        2 => Some(IfcId::SWARM_LEADER),
        t => Some(IfcId {
            tier: t - 1,
            group: own.group,
        }),
    }
}

/// Every pair of formation slots and of spawn points at least the minimum
/// separation apart.
fn check_spacing(s: &Scenario) -> Result<(), ScenarioError> {
    let slots = s.slots_frd_m();
    let min = s.min_separation_m;
    let mut worst: Option<(usize, usize, f64)> = None;
    for i in 0..slots.len() {
        for j in i + 1..slots.len() {
            let d = (slots[i] - slots[j]).norm();
            if d < min && worst.is_none_or(|w| d < w.2) {
                worst = Some((i, j, d));
            }
        }
    }
    if let Some((i, j, d)) = worst {
        return Err(ScenarioError::Formation {
            path: s.path.clone(),
            message: format!(
                "vehicles {i} and {j} would fly {d:.2} m apart in formation, below min_separation_m = {min} m \
                 (the airframe `{}`'s rotor span is {:.2} m); spread their offsets or presets",
                s.airframe_name,
                Scenario::airframe_span_m(&s.airframe)
            ),
        });
    }
    for i in 0..s.vehicles.len() {
        for j in i + 1..s.vehicles.len() {
            let d = (s.vehicles[i].spawn_ned_m - s.vehicles[j].spawn_ned_m).norm();
            if d < min {
                return Err(ScenarioError::Formation {
                    path: s.path.clone(),
                    message: format!(
                        "vehicles {i} and {j} spawn {d:.2} m apart, below min_separation_m = {min} m"
                    ),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_the_direction_from_follower_to_leader() {
        let d = 8f64.sqrt();
        // The paper's arrow: left follower sees its leader at 45°, right at −45°.
        let left = Preset {
            distance_m: d,
            az_deg: 45.0,
            el_deg: 0.0,
        }
        .offset();
        assert!(
            (left - Vector3::new(-2.0, -2.0, 0.0)).norm() < 1e-12,
            "{left:?}"
        );
        let right = Preset {
            distance_m: d,
            az_deg: 315.0,
            el_deg: 0.0,
        }
        .offset();
        assert!(
            (right - Vector3::new(-2.0, 2.0, 0.0)).norm() < 1e-12,
            "{right:?}"
        );
        // 1 m above and 0.5 m behind: the leader is ahead and below.
        let p = Preset::of_offset(&Vector3::new(-0.5, 0.0, -1.0));
        assert!(
            p.az_deg.abs() < 1e-12 && (p.el_deg + 63.434_948_8).abs() < 1e-6,
            "{p:?}"
        );
        let back = p.offset();
        assert!((back - Vector3::new(-0.5, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn companion_start_and_ekf_origin_are_read_and_checked() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/scenarios/ardu-follow.toml"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let sc = Scenario::from_toml_str(&text, path).unwrap();
        assert_eq!(sc.vehicles[0].companion_start_s, 0.0);
        assert_eq!(sc.vehicles[1].companion_start_s, 3.0);
        assert_eq!(sc.vehicles[0].ekf_origin_s, 7.5);
        assert_eq!(sc.vehicles[1].ekf_origin_s, 9.5);
        // After the end of the run: refused with the key, the line and the range.
        let late = text.replace("companion_start_s = 3.0", "companion_start_s = 90.0");
        let e = Scenario::from_toml_str(&late, path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("companion_start_s") && e.contains("expected 0 ..= 60"),
            "{e}"
        );
        let bad = text.replace("ekf_origin_s = 9.5", "ekf_origin_s = -1.0");
        let e = Scenario::from_toml_str(&bad, path).unwrap_err().to_string();
        assert!(e.contains("ekf_origin_s") && e.contains("0 ..= 600"), "{e}");
        // Without the keys: at once, and ArduCopter's 7.5 s.
        let plain = text
            .replace("companion_start_s = 3.0\n", "")
            .replace("ekf_origin_s = 9.5\n", "");
        let sc = Scenario::from_toml_str(&plain, path).unwrap();
        assert_eq!(sc.vehicles[1].companion_start_s, 0.0);
        assert_eq!(
            sc.vehicles[1].ekf_origin_s,
            crate::autopilot::EKF_ORIGIN_DELAY_S
        );
    }

    #[test]
    fn the_tier_rule_names_each_leader() {
        let id = |t, g| IfcId { tier: t, group: g };
        assert_eq!(leader_code(id(1, 0)), None);
        assert_eq!(leader_code(id(2, 3)), Some(IfcId::SWARM_LEADER));
        assert_eq!(leader_code(id(4, 2)), Some(id(3, 2)));
    }
}
