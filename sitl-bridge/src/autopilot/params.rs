//! The parameter table (one entry per parameter: name, unit, range, default,
//! description) and the MAVLink parameter protocol (PARAM_REQUEST_LIST,
//! PARAM_REQUEST_READ, PARAM_SET, PARAM_VALUE).
//!
//! Values travel as MAVLink REAL32 floats; integer parameters use the C-cast
//! encoding (the float holds the integer's value), as ArduPilot advertises with
//! MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST.

use std::collections::HashMap;

use mavlink::dialects::ardupilotmega::{
    MavMessage, MavParamType, MavSeverity, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    PARAM_VALUE_DATA,
};

use super::{Autopilot, Chan, Dest, Outbox, statustext};

/// How a parameter's value is typed on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    Real32,
    Int8,
    Int16,
    Int32,
}

impl ParamKind {
    fn mav_type(self) -> MavParamType {
        match self {
            ParamKind::Real32 => MavParamType::MAV_PARAM_TYPE_REAL32,
            ParamKind::Int8 => MavParamType::MAV_PARAM_TYPE_INT8,
            ParamKind::Int16 => MavParamType::MAV_PARAM_TYPE_INT16,
            ParamKind::Int32 => MavParamType::MAV_PARAM_TYPE_INT32,
        }
    }

    fn is_integer(self) -> bool {
        self != ParamKind::Real32
    }
}

/// One parameter's declaration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// ArduPilot-style name, at most 16 characters.
    pub name: &'static str,
    /// Unit of the value as stored and sent (ArduPilot's units, e.g. "cm/s").
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    pub default: f64,
    pub kind: ParamKind,
    pub description: &'static str,
}

const fn real(
    name: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    default: f64,
    description: &'static str,
) -> ParamDef {
    int(
        ParamKind::Real32,
        name,
        unit,
        min,
        max,
        default,
        description,
    )
}

/// A parameter of any kind (the integer kinds, and REAL32 through [`real`]).
const fn int(
    kind: ParamKind,
    name: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    default: f64,
    description: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        unit,
        min,
        max,
        default,
        kind,
        description,
    }
}

use ParamKind::{Int8, Int16, Int32};

/// The autopilot's own parameters (navigation, modes, and the SITL environment
/// knobs under ArduPilot SITL's names, which the world reads each step).
pub const AUTOPILOT_PARAMS: &[ParamDef] = &[
    int(
        Int8,
        "SYSID_THISMAV",
        "",
        1.0,
        255.0,
        1.0,
        "MAVLink system id of this vehicle (takes effect at restart)",
    ),
    real(
        "GUID_TIMEOUT",
        "s",
        0.1,
        5.0,
        3.0,
        "Guided velocity/acceleration target timeout; the vehicle stops after it",
    ),
    int(
        Int32,
        "RTL_ALT",
        "cm",
        200.0,
        300_000.0,
        1500.0,
        "RTL return altitude above home (current altitude if higher)",
    ),
    int(
        Int32,
        "RTL_SPEED",
        "cm/s",
        0.0,
        2000.0,
        0.0,
        "RTL horizontal speed; 0 = WPNAV_SPEED",
    ),
    int(
        Int32,
        "RTL_LOIT_TIME",
        "ms",
        0.0,
        60_000.0,
        5000.0,
        "RTL hover time above home before descending",
    ),
    int(
        Int16,
        "LAND_SPEED",
        "cm/s",
        30.0,
        200.0,
        50.0,
        "Final descent speed below LAND_ALT_LOW",
    ),
    int(
        Int16,
        "LAND_SPEED_HIGH",
        "cm/s",
        0.0,
        2500.0,
        0.0,
        "Descent speed above LAND_ALT_LOW; 0 = WPNAV_SPEED_DN",
    ),
    int(
        Int16,
        "LAND_ALT_LOW",
        "cm",
        100.0,
        10_000.0,
        1000.0,
        "Altitude below which LAND descends at LAND_SPEED",
    ),
    real(
        "WPNAV_SPEED",
        "cm/s",
        20.0,
        2000.0,
        1000.0,
        "Horizontal waypoint speed",
    ),
    real(
        "WPNAV_SPEED_UP",
        "cm/s",
        10.0,
        1000.0,
        250.0,
        "Climb speed in AUTO, GUIDED takeoff and RTL",
    ),
    real(
        "WPNAV_SPEED_DN",
        "cm/s",
        10.0,
        500.0,
        150.0,
        "Descent speed in AUTO and RTL",
    ),
    real(
        "WPNAV_ACCEL",
        "cm/s/s",
        50.0,
        500.0,
        250.0,
        "Waypoint horizontal acceleration",
    ),
    real(
        "WPNAV_RADIUS",
        "cm",
        5.0,
        1000.0,
        200.0,
        "Waypoint acceptance radius",
    ),
    int(
        Int8,
        "WP_YAW_BEHAVIOR",
        "",
        0.0,
        3.0,
        2.0,
        "Yaw without a yaw demand (AUTO legs, GUIDED targets): 0 hold, 1 face next waypoint, 2 face next waypoint except RTL, 3 face along the ground track",
    ),
    real(
        "DISARM_DELAY",
        "s",
        0.0,
        127.0,
        10.0,
        "Disarm after this long landed and idle; 0 = never",
    ),
    int(
        Int16,
        "ARMING_CHECK",
        "",
        0.0,
        1.0,
        1.0,
        "1 = run pre-arm checks, 0 = skip them",
    ),
    real(
        "CIRCLE_RADIUS",
        "cm",
        0.0,
        200_000.0,
        1000.0,
        "CIRCLE: radius; the centre is this far ahead of the vehicle when the mode starts",
    ),
    real(
        "CIRCLE_RATE",
        "deg/s",
        -90.0,
        90.0,
        20.0,
        "CIRCLE: turn rate, positive clockwise",
    ),
    int(
        Int8,
        "FOLL_ENABLE",
        "",
        0.0,
        1.0,
        0.0,
        "FOLLOW: 1 = follow the vehicle FOLL_SYSID",
    ),
    int(
        Int16,
        "FOLL_SYSID",
        "",
        0.0,
        255.0,
        0.0,
        "FOLLOW: system id of the lead vehicle; 0 = the first vehicle heard",
    ),
    real(
        "FOLL_DIST_MAX",
        "m",
        1.0,
        1000.0,
        100.0,
        "FOLLOW: a lead vehicle further than this is ignored",
    ),
    int(
        Int8,
        "FOLL_OFS_TYPE",
        "",
        0.0,
        1.0,
        0.0,
        "FOLLOW: offsets 0 north-east-down, 1 relative to the lead vehicle's heading",
    ),
    real(
        "FOLL_OFS_X",
        "m",
        -100.0,
        100.0,
        0.0,
        "FOLLOW: offset north (or forward) of the lead vehicle; all three 0 = keep the offset found when the lead is first seen",
    ),
    real(
        "FOLL_OFS_Y",
        "m",
        -100.0,
        100.0,
        0.0,
        "FOLLOW: offset east (or right) of the lead vehicle",
    ),
    real(
        "FOLL_OFS_Z",
        "m",
        -100.0,
        100.0,
        0.0,
        "FOLLOW: offset below the lead vehicle",
    ),
    int(
        Int8,
        "FOLL_YAW_BEHAVE",
        "",
        0.0,
        3.0,
        1.0,
        "FOLLOW: yaw 0 none, 1 face the lead vehicle, 2 same as the lead vehicle, 3 direction of flight",
    ),
    real(
        "FOLL_POS_P",
        "",
        0.01,
        1.0,
        0.1,
        "FOLLOW: position error gain (velocity per metre of error)",
    ),
    int(
        Int8,
        "FOLL_ALT_TYPE",
        "",
        0.0,
        1.0,
        1.0,
        "FOLLOW: altitude of the lead 0 above mean sea level, 1 above home",
    ),
    real(
        "SRTL_ACCURACY",
        "m",
        0.0,
        10.0,
        2.0,
        "SMART_RTL: a point is recorded every time the vehicle has moved this far",
    ),
    int(
        Int16,
        "SRTL_POINTS",
        "",
        0.0,
        500.0,
        300.0,
        "SMART_RTL: most points recorded; 0 = SMART_RTL off",
    ),
    real(
        "SIM_WIND_SPD",
        "m/s",
        0.0,
        40.0,
        0.0,
        "Simulated steady wind speed",
    ),
    real(
        "SIM_WIND_DIR",
        "deg",
        0.0,
        360.0,
        180.0,
        "Simulated wind direction (where it blows from), clockwise from north",
    ),
    real(
        "SIM_WIND_TURB",
        "m/s",
        0.0,
        10.0,
        0.0,
        "Simulated turbulence intensity (Dryden, 1 σ)",
    ),
    int(
        Int8,
        "SIM_GPS_DISABLE",
        "",
        0.0,
        1.0,
        0.0,
        "1 = the simulated GPS gives no fix",
    ),
    int(
        Int8,
        "SIM_GPS_HZ",
        "Hz",
        1.0,
        20.0,
        5.0,
        "Simulated GPS update rate",
    ),
    int(
        Int16,
        "SIM_GPS_LAG_MS",
        "ms",
        0.0,
        500.0,
        100.0,
        "Simulated GPS latency",
    ),
    real(
        "SIM_GPS_NOISE",
        "m",
        0.0,
        10.0,
        0.0,
        "Simulated GPS white position noise (1 σ)",
    ),
    int(
        Int8,
        "SIM_GPS_NUMSATS",
        "",
        0.0,
        40.0,
        10.0,
        "Simulated satellites in view",
    ),
    real(
        "SIM_GPS_DRIFTALT",
        "m",
        0.0,
        10.0,
        0.0,
        "Simulated GPS altitude drift amplitude",
    ),
];

/// What went wrong with a parameter access.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {name}")]
    Unknown { name: String },
    #[error("{name} {value} out of range [{min}, {max}] {unit}")]
    OutOfRange {
        name: &'static str,
        value: f64,
        min: f64,
        max: f64,
        unit: &'static str,
    },
    #[error("{name}: value is not a finite number")]
    NotFinite { name: &'static str },
    #[error("parameter name {name} is longer than 16 characters")]
    NameTooLong { name: &'static str },
}

/// All parameters of one vehicle: declarations and current values, in a fixed
/// order (sorted by name; PARAM_VALUE's `param_index` is the position here).
#[derive(Debug, Clone)]
pub struct ParamTable {
    defs: Vec<ParamDef>,
    values: Vec<f64>,
    index: HashMap<&'static str, usize>,
    changed: Vec<usize>,
}

impl ParamTable {
    /// The autopilot's own parameters merged with `extra` (e.g. the flight
    /// controller's `param_defs()`); a name present in both keeps the `extra`
    /// declaration, since the owner of the gain knows its range best.
    pub fn new(extra: &[ParamDef]) -> Result<Self, ParamError> {
        let mut by_name: HashMap<&'static str, ParamDef> = HashMap::new();
        for d in AUTOPILOT_PARAMS.iter().chain(extra) {
            if d.name.len() > 16 {
                return Err(ParamError::NameTooLong { name: d.name });
            }
            by_name.insert(d.name, *d);
        }
        let mut defs: Vec<ParamDef> = by_name.into_values().collect();
        defs.sort_by(|a, b| a.name.cmp(b.name));
        let values = defs.iter().map(|d| d.default).collect();
        let index = defs.iter().enumerate().map(|(i, d)| (d.name, i)).collect();
        Ok(Self {
            defs,
            values,
            index,
            changed: Vec::new(),
        })
    }

    /// Only the autopilot's own parameters.
    pub fn autopilot_only() -> Self {
        Self::new(&[]).unwrap_or_else(|_| unreachable!("own names are ≤ 16 characters"))
    }

    pub fn len(&self) -> usize {
        self.defs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.defs.is_empty()
    }

    pub fn defs(&self) -> &[ParamDef] {
        &self.defs
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.index_of(name).map(|i| self.values[i])
    }

    pub fn by_index(&self, i: usize) -> Option<(&ParamDef, f64)> {
        self.defs.get(i).map(|d| (d, self.values[i]))
    }

    /// Sets a value after checking its range; integer parameters are rounded.
    /// Returns the value now in force.
    pub fn set(&mut self, name: &str, value: f64) -> Result<f64, ParamError> {
        let i = self.index_of(name).ok_or_else(|| ParamError::Unknown {
            name: name.to_string(),
        })?;
        let d = self.defs[i];
        if !value.is_finite() {
            return Err(ParamError::NotFinite { name: d.name });
        }
        let v = if d.kind.is_integer() {
            value.round()
        } else {
            value
        };
        if v < d.min || v > d.max {
            return Err(ParamError::OutOfRange {
                name: d.name,
                value,
                min: d.min,
                max: d.max,
                unit: d.unit,
            });
        }
        if self.values[i] != v {
            self.values[i] = v;
            if !self.changed.contains(&i) {
                self.changed.push(i);
            }
        }
        Ok(v)
    }

    /// Parameters changed since the last call, with their new values.
    pub fn take_changes(&mut self) -> Vec<(&'static str, f64)> {
        self.changed
            .drain(..)
            .map(|i| (self.defs[i].name, self.values[i]))
            .collect()
    }
}

/// A parameter's value, or its declared default if the table lacks it (the
/// autopilot's own parameters are always present; this only guards against a
/// table built by hand).
pub(crate) fn value_or_default(table: &ParamTable, name: &str) -> f64 {
    table.get(name).unwrap_or_else(|| {
        AUTOPILOT_PARAMS
            .iter()
            .find(|d| d.name == name)
            .map_or(0.0, |d| d.default)
    })
}

/// How many PARAM_VALUEs a channel gets per pacing slot during a list
/// download, and how often the slot comes round. ArduPilot paces the list by
/// link bandwidth; 10 per 20 ms (500/s) keeps a TCP link far from full.
const LIST_BURST: usize = 10;
const LIST_PERIOD_S: f64 = 0.02;

/// Per-channel progress of PARAM_REQUEST_LIST downloads.
#[derive(Debug, Clone)]
pub(crate) struct ParamProtocol {
    /// Next index to send and the time of the last burst, per channel.
    cursors: Vec<Option<(usize, f64)>>,
}

impl ParamProtocol {
    pub(crate) fn new(num_chans: usize) -> Self {
        Self {
            cursors: vec![None; num_chans],
        }
    }
}

fn param_value_msg(table: &ParamTable, i: usize) -> Option<MavMessage> {
    let (d, v) = table.by_index(i)?;
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: v as f32,
        param_count: table.len() as u16,
        param_index: i as u16,
        param_id: d.name.into(),
        param_type: d.kind.mav_type(),
    }))
}

impl Autopilot {
    pub(super) fn handle_param_request_list(&mut self, chan: Chan) {
        // Starting over restarts the list from index 0, as ArduPilot does.
        self.param_proto.cursors[chan] = Some((0, f64::NEG_INFINITY));
    }

    pub(super) fn handle_param_request_read(
        &mut self,
        chan: Chan,
        m: &PARAM_REQUEST_READ_DATA,
        out: &mut Outbox,
    ) {
        // param_index −1 means "look up by name".
        let i = if m.param_index >= 0 {
            Some(m.param_index as usize)
        } else {
            m.param_id
                .to_str()
                .ok()
                .and_then(|n| self.params.index_of(n))
        };
        match i.and_then(|i| param_value_msg(&self.params, i)) {
            Some(msg) => out.push(Dest::Chan(chan), msg),
            // ArduPilot stays silent about unknown names; say why for the user.
            None => statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Unknown parameter {}", m.param_id.to_str().unwrap_or("?")),
            ),
        }
    }

    pub(super) fn handle_param_set(&mut self, m: &PARAM_SET_DATA, out: &mut Outbox) {
        let name = m.param_id.to_str().unwrap_or("");
        let Some(i) = self.params.index_of(name) else {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Unknown parameter {name}"),
            );
            return;
        };
        match self.params.set(name, f64::from(m.param_value)) {
            Ok(_) => self.refresh_config(),
            Err(e) => statustext(out, MavSeverity::MAV_SEVERITY_WARNING, &e.to_string()),
        }
        // The value in force goes to every channel so all GCSs stay in step.
        if let Some(msg) = param_value_msg(&self.params, i) {
            out.push(Dest::AllChans, msg);
        }
    }

    pub(super) fn update_param_stream(&mut self, out: &mut Outbox) {
        let now = self.now_s;
        let n = self.params.len();
        for chan in 0..self.param_proto.cursors.len() {
            let Some((next, last)) = self.param_proto.cursors[chan] else {
                continue;
            };
            if now - last < LIST_PERIOD_S {
                continue;
            }
            let end = (next + LIST_BURST).min(n);
            for i in next..end {
                if let Some(msg) = param_value_msg(&self.params, i) {
                    out.push(Dest::Chan(chan), msg);
                }
            }
            self.param_proto.cursors[chan] = (end < n).then_some((end, now));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_check_refuses_and_keeps_the_old_value() {
        let mut t = ParamTable::autopilot_only();
        assert_eq!(t.get("RTL_ALT"), Some(1500.0));
        let e = t.set("RTL_ALT", 50.0).unwrap_err();
        assert_eq!(e.to_string(), "RTL_ALT 50 out of range [200, 300000] cm");
        assert_eq!(t.get("RTL_ALT"), Some(1500.0));
        assert_eq!(t.set("RTL_ALT", 2000.4), Ok(2000.0));
        assert_eq!(t.take_changes(), vec![("RTL_ALT", 2000.0)]);
        assert!(t.take_changes().is_empty());
        assert!(matches!(
            t.set("NO_SUCH", 1.0),
            Err(ParamError::Unknown { .. })
        ));
    }

    #[test]
    fn extra_definitions_merge_and_override() {
        let extra = [
            real("PSC_POSXY_P", "1/s", 0.5, 2.0, 1.0, "position P"),
            real(
                "WPNAV_SPEED",
                "cm/s",
                20.0,
                3000.0,
                500.0,
                "owner's declaration",
            ),
        ];
        let t = ParamTable::new(&extra).unwrap();
        assert_eq!(t.len(), AUTOPILOT_PARAMS.len() + 1);
        assert_eq!(t.get("WPNAV_SPEED"), Some(500.0));
        assert_eq!(t.get("PSC_POSXY_P"), Some(1.0));
        let names: Vec<_> = t.defs().iter().map(|d| d.name).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(names, sorted);
    }
}
