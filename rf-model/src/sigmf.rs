//! SigMF recordings of array samples: core plus the `spatial` extension.
//!
//! A recording is `BASE.sigmf-meta` (JSON) and `BASE.sigmf-data` (raw `cf32_le`,
//! interleaved by sample: all channels of snapshot 0, then snapshot 1, …).
//!
//! Written and required on read:
//! - global: `core:datatype` = `"cf32_le"`, `core:version`, `core:sample_rate` (Hz),
//!   `core:num_channels` (= elements), `spatial:num_elements` (= `core:num_channels`),
//!   `spatial:channel_index` = 0; `core:extensions` lists `spatial` (and the optional
//!   `rfmodel` namespace of this crate).
//! - captures: at least one, each with `core:sample_start`; `core:frequency` (Hz) on
//!   each capture written; `spatial:element_geometry`, a list of `{"point": [x, y, z]}`,
//!   on the first capture.
//!
//! Deviation from the spatial extension: its coordinate reference system has +z up
//! (ISO 80000-2), while `spatial:element_geometry` here holds metres in the body frame
//! FRD (x forward, y right, z down) as docs/conventions.md requires, i.e. (x, −y, −z) of the
//! extension's frame. The writer says so in the global field `rfmodel:frame` =
//! `"body_frd"`. Azimuth (clockwise from +x) and elevation (above the x–y plane) mean
//! the same in both. A reader also accepts `spatial:element_geometry` in the global
//! object (older files).
//!
//! Annotations (optional, written by the synthesizer): one per true source, over the
//! whole recording, with `spatial:signal_bearing` {`azimuth`, `elevation`, `range`}
//! (degrees, body frame; metres) and `rfmodel:power_dbm`, `rfmodel:waveform`
//! (`"gaussian"`, `"ifc"` or `"tone"`), `rfmodel:ifc` (`"T.G"`) and
//! `rfmodel:freq_offset_hz` as they apply.

use crate::Cf32;
use crate::geometry::{ArrayGeometry, Direction};
use crate::ifc::IfcId;
use crate::synth::{Snapshots, Waveform};
use nalgebra::Vector3;
use serde_json::{Map, Value, json};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// SigMF core version written.
pub const SIGMF_VERSION: &str = "1.2.0";
/// Version of the `spatial` extension followed.
pub const SPATIAL_VERSION: &str = "1.1.0";
/// Bytes per complex sample of one channel (`cf32_le`).
pub const BYTES_PER_SAMPLE: u64 = 8;
/// Most channels (array elements) a recording may have. The RF front-end's frames
/// carry at most 65 535; a DF array of more than 1024 elements is not an airframe's,
/// and the bound keeps every size computed from the count far from overflow.
pub const MAX_CHANNELS: usize = 1024;
/// Highest accepted `core:sample_rate`, samples/s (100 GS/s, beyond any receiver
/// that records `cf32_le`).
pub const MAX_SAMPLE_RATE_HZ: f64 = 1e11;
/// Highest accepted centre frequency, Hz: 3 THz, the top of the radio spectrum (ITU).
pub const MAX_FREQ_HZ: f64 = 3e12;
/// Largest accepted element coordinate, metres (an array on one airframe).
pub const MAX_ELEMENT_COORD_M: f64 = 1000.0;
/// Elements closer than this, metres, are the same point (refused: two channels of
/// one steering phase make the covariance singular).
pub const MIN_ELEMENT_SPACING_M: f64 = 1e-6;

/// What is wrong with a recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SigmfError {
    /// A file could not be read or written.
    #[error("{file}: {message}")]
    Io { file: String, message: String },
    /// The metadata is not valid JSON.
    #[error("{file}:{line}:{column}: not valid JSON: {message}")]
    Json {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// A required field is absent.
    #[error("{file}: missing required field `{field}`")]
    Missing { file: String, field: String },
    /// A field has the wrong type or an unaccepted value.
    #[error("{file}: field `{field}` is {found}; expected {expected}")]
    Invalid {
        file: String,
        field: String,
        found: String,
        expected: String,
    },
    /// Channel counts disagree between fields.
    #[error("{file}: `{field}` says {found} channels but `{other}` says {expected}")]
    ChannelMismatch {
        file: String,
        field: String,
        found: usize,
        other: String,
        expected: usize,
    },
    /// The data file's length is not a whole number of snapshots.
    #[error(
        "{file}: truncated: {bytes} bytes is not a multiple of {frame_bytes} \
         (core:num_channels = {channels} × 8 bytes per cf32_le sample)"
    )]
    Truncated {
        file: String,
        bytes: u64,
        frame_bytes: u64,
        channels: usize,
    },
    /// A sample is NaN or infinite.
    #[error("{file}: sample {sample}, channel {channel} is not finite ({value})")]
    NonFinite {
        file: String,
        sample: u64,
        channel: usize,
        value: String,
    },
    /// A block to write does not have the recording's channel count.
    #[error("{file}: block of {found} channels written to a recording of {expected}")]
    BlockShape {
        file: String,
        found: usize,
        expected: usize,
    },
}

/// One capture segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// First sample (snapshot) of the segment.
    pub sample_start: u64,
    /// Centre frequency, Hz, if given.
    pub freq_hz: Option<f64>,
}

/// A true source recorded in an annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceAnnotation {
    /// First sample the annotation covers.
    pub sample_start: u64,
    /// Number of samples covered, if given.
    pub sample_count: Option<u64>,
    /// Direction, body frame.
    pub dir: Direction,
    /// Distance, metres, if given.
    pub range_m: Option<f64>,
    /// Received power per element, dBm, if given.
    pub power_dbm: Option<f64>,
    /// The waveform, if given.
    pub waveform: Option<Waveform>,
}

/// The parts of a recording's metadata this crate uses.
#[derive(Debug, Clone, PartialEq)]
pub struct SigmfMeta {
    /// Complex sample rate, samples/s.
    pub sample_rate_hz: f64,
    /// Number of interleaved channels (= array elements).
    pub num_channels: usize,
    /// Element positions, metres, body FRD, if the recording has them.
    pub element_geometry_m: Option<Vec<Vector3<f64>>>,
    /// Capture segments in order.
    pub captures: Vec<Capture>,
    /// True sources, for synthetic recordings.
    pub sources: Vec<SourceAnnotation>,
    /// Free-text description (`core:description`), if any.
    pub description: Option<String>,
    /// IFC chip rate of the beacons in the recording, chips/s (`rfmodel:ifc_chip_rate`),
    /// if known: the receiver needs it to despread the codes.
    pub ifc_chip_rate_hz: Option<f64>,
}

impl SigmfMeta {
    /// A description of a recording to write.
    pub fn new(sample_rate_hz: f64, freq_hz: f64, array: &ArrayGeometry) -> Self {
        Self {
            sample_rate_hz,
            num_channels: array.len(),
            element_geometry_m: Some(array.elements.iter().map(|e| e.pos_m).collect()),
            captures: vec![Capture {
                sample_start: 0,
                freq_hz: Some(freq_hz),
            }],
            sources: Vec::new(),
            description: None,
            ifc_chip_rate_hz: None,
        }
    }

    /// The carrier frequency at sample 0 (first capture), Hz.
    pub fn freq_hz(&self) -> Option<f64> {
        self.captures.first().and_then(|c| c.freq_hz)
    }

    /// The centre frequency in force at `sample`, Hz.
    pub fn freq_at(&self, sample: u64) -> Option<f64> {
        self.captures
            .iter()
            .rev()
            .find(|c| c.sample_start <= sample)
            .and_then(|c| c.freq_hz)
    }

    /// The recording's array (ideal elements at the recorded positions, carrier from
    /// the first capture's `core:frequency`); `None` when it has no element geometry.
    pub fn array_geometry(&self, file: &str) -> Result<Option<ArrayGeometry>, SigmfError> {
        let Some(pos) = &self.element_geometry_m else {
            return Ok(None);
        };
        let freq_hz = self.freq_hz().ok_or_else(|| SigmfError::Missing {
            file: file.to_string(),
            field: "captures[0].core:frequency (needed for the element geometry)".into(),
        })?;
        Ok(Some(ArrayGeometry::from_positions(pos, freq_hz)))
    }

    /// Snapshots in a data file of `bytes` bytes (`file` names it in errors): refused
    /// unless it is a whole number of snapshots.
    pub fn snapshots_in(&self, bytes: u64, file: &str) -> Result<u64, SigmfError> {
        // num_channels ≤ MAX_CHANNELS (parse_meta), so neither overflows nor is 0.
        let frame_bytes = self.num_channels as u64 * BYTES_PER_SAMPLE;
        if frame_bytes == 0 || !bytes.is_multiple_of(frame_bytes) {
            return Err(SigmfError::Truncated {
                file: file.to_string(),
                bytes,
                frame_bytes,
                channels: self.num_channels,
            });
        }
        Ok(bytes / frame_bytes)
    }

    /// Check that every capture and annotation lies within a data file of
    /// `num_snapshots` snapshots; `file` (the metadata) names the field in errors.
    pub fn check_extent(&self, num_snapshots: u64, file: &str) -> Result<(), SigmfError> {
        let f = Fields { file };
        for (i, c) in self.captures.iter().enumerate() {
            if c.sample_start > 0 && c.sample_start >= num_snapshots {
                return Err(f.invalid(
                    &format!("captures[{i}].core:sample_start"),
                    c.sample_start.to_string(),
                    &format!("a sample of the data file (it holds {num_snapshots})"),
                ));
            }
        }
        for (i, s) in self.sources.iter().enumerate() {
            let at = format!("annotations[{i}]");
            if s.sample_start > num_snapshots {
                return Err(f.invalid(
                    &format!("{at}.core:sample_start"),
                    s.sample_start.to_string(),
                    &format!("at most the data file's {num_snapshots} samples"),
                ));
            }
            if let Some(n) = s.sample_count
                && s.sample_start
                    .checked_add(n)
                    .is_none_or(|end| end > num_snapshots)
            {
                return Err(f.invalid(
                    &format!("{at}.core:sample_count"),
                    n.to_string(),
                    &format!(
                        "at most {} (the data file holds {num_snapshots} samples from {})",
                        num_snapshots - s.sample_start,
                        s.sample_start
                    ),
                ));
            }
        }
        Ok(())
    }

    fn to_json(&self) -> Value {
        let mut global = Map::new();
        global.insert("core:datatype".into(), json!("cf32_le"));
        global.insert("core:version".into(), json!(SIGMF_VERSION));
        global.insert("core:sample_rate".into(), json!(self.sample_rate_hz));
        global.insert("core:num_channels".into(), json!(self.num_channels));
        global.insert(
            "core:extensions".into(),
            json!([
                {"name": "spatial", "version": SPATIAL_VERSION, "optional": false},
                {"name": "rfmodel", "version": env!("CARGO_PKG_VERSION"), "optional": true}
            ]),
        );
        global.insert("core:recorder".into(), json!("rf-model"));
        if let Some(d) = &self.description {
            global.insert("core:description".into(), json!(d));
        }
        global.insert("spatial:num_elements".into(), json!(self.num_channels));
        global.insert("spatial:channel_index".into(), json!(0));
        global.insert("rfmodel:frame".into(), json!("body_frd"));
        if let Some(r) = self.ifc_chip_rate_hz {
            global.insert("rfmodel:ifc_chip_rate".into(), json!(r));
        }

        let captures: Vec<Value> = self
            .captures
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let mut m = Map::new();
                m.insert("core:sample_start".into(), json!(c.sample_start));
                if let Some(f) = c.freq_hz {
                    m.insert("core:frequency".into(), json!(f));
                }
                if let (0, Some(g)) = (i, &self.element_geometry_m) {
                    let pts: Vec<Value> = g
                        .iter()
                        .map(|p| json!({"point": [p.x, p.y, p.z]}))
                        .collect();
                    m.insert("spatial:element_geometry".into(), Value::Array(pts));
                }
                Value::Object(m)
            })
            .collect();

        let annotations: Vec<Value> = self.sources.iter().map(annotation_json).collect();
        json!({"global": global, "captures": captures, "annotations": annotations})
    }
}

fn annotation_json(s: &SourceAnnotation) -> Value {
    let mut m = Map::new();
    m.insert("core:sample_start".into(), json!(s.sample_start));
    if let Some(n) = s.sample_count {
        m.insert("core:sample_count".into(), json!(n));
    }
    let mut bearing = Map::new();
    bearing.insert("azimuth".into(), json!(s.dir.az_deg));
    bearing.insert("elevation".into(), json!(s.dir.el_deg));
    if let Some(r) = s.range_m {
        bearing.insert("range".into(), json!(r));
    }
    m.insert("spatial:signal_bearing".into(), Value::Object(bearing));
    if let Some(p) = s.power_dbm {
        m.insert("rfmodel:power_dbm".into(), json!(p));
    }
    let label = match s.waveform {
        Some(Waveform::Gaussian) => {
            m.insert("rfmodel:waveform".into(), json!("gaussian"));
            "Gaussian source".to_string()
        }
        Some(Waveform::Ifc { id }) => {
            m.insert("rfmodel:waveform".into(), json!("ifc"));
            m.insert("rfmodel:ifc".into(), json!(id.to_string()));
            format!("IFC {id} beacon")
        }
        Some(Waveform::Tone { freq_offset_hz }) => {
            m.insert("rfmodel:waveform".into(), json!("tone"));
            m.insert("rfmodel:freq_offset_hz".into(), json!(freq_offset_hz));
            "tone".to_string()
        }
        None => "source".to_string(),
    };
    m.insert(
        "core:description".into(),
        json!(format!(
            "{label} at az {:.3}°, el {:.3}°",
            s.dir.az_deg, s.dir.el_deg
        )),
    );
    Value::Object(m)
}

/// `BASE.sigmf-meta` and `BASE.sigmf-data` for a path given with either extension or
/// none.
pub fn recording_paths(path: &Path) -> (PathBuf, PathBuf) {
    let s = path.to_string_lossy();
    let base = s
        .strip_suffix(".sigmf-meta")
        .or_else(|| s.strip_suffix(".sigmf-data"))
        .unwrap_or(&s)
        .to_string();
    (
        PathBuf::from(format!("{base}.sigmf-meta")),
        PathBuf::from(format!("{base}.sigmf-data")),
    )
}

fn io_err(path: &Path, what: &str, e: std::io::Error) -> SigmfError {
    SigmfError::Io {
        file: path.display().to_string(),
        message: format!("cannot {what}: {e}"),
    }
}

/// Parse and validate a recording's metadata text; `file` names it in errors.
pub fn parse_meta(text: &str, file: &str) -> Result<SigmfMeta, SigmfError> {
    let root: Value = serde_json::from_str(text).map_err(|e| SigmfError::Json {
        file: file.to_string(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    let f = Fields { file };
    let global = f.object(&root, "global")?;
    let datatype = f.string(global, "global", "core:datatype")?;
    if datatype != "cf32_le" {
        return Err(f.invalid(
            "global.core:datatype",
            format!("\"{datatype}\""),
            "\"cf32_le\"",
        ));
    }
    f.string(global, "global", "core:version")?;
    let sample_rate_hz = f.number(global, "global", "core:sample_rate")?;
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0 && sample_rate_hz <= MAX_SAMPLE_RATE_HZ)
    {
        return Err(f.invalid(
            "global.core:sample_rate",
            sample_rate_hz.to_string(),
            "a number of samples/s in (0, 1e11]",
        ));
    }
    let num_channels = f.count(global, "global", "core:num_channels")?;
    if !(1..=MAX_CHANNELS).contains(&num_channels) {
        return Err(f.invalid(
            "global.core:num_channels",
            num_channels.to_string(),
            "an integer in 1 ..= 1024",
        ));
    }
    let num_elements = f.count(global, "global", "spatial:num_elements")?;
    if num_elements != num_channels {
        return Err(SigmfError::ChannelMismatch {
            file: file.into(),
            field: "global.spatial:num_elements".into(),
            found: num_elements,
            other: "global.core:num_channels".into(),
            expected: num_channels,
        });
    }
    let channel_index = f.count(global, "global", "spatial:channel_index")?;
    if channel_index != 0 {
        return Err(f.invalid(
            "global.spatial:channel_index",
            channel_index.to_string(),
            "0 (all elements in this one recording)",
        ));
    }
    let description = global
        .get("core:description")
        .and_then(Value::as_str)
        .map(str::to_string);
    let ifc_chip_rate_hz = match global.get("rfmodel:ifc_chip_rate") {
        None => None,
        Some(v) => match v.as_f64() {
            Some(r) if r.is_finite() && r > 0.0 && r <= sample_rate_hz => Some(r),
            _ => {
                return Err(f.invalid(
                    "global.rfmodel:ifc_chip_rate",
                    v.to_string(),
                    "a number of chips/s in (0, core:sample_rate]",
                ));
            }
        },
    };

    let caps = root.get("captures").ok_or_else(|| f.missing("captures"))?;
    let caps = caps
        .as_array()
        .ok_or_else(|| f.invalid("captures", type_name(caps), "an array of capture objects"))?;
    if caps.is_empty() {
        return Err(f.invalid("captures", "an empty array".into(), "at least one capture"));
    }
    let mut captures = Vec::with_capacity(caps.len());
    let mut element_geometry_m = None;
    for (i, c) in caps.iter().enumerate() {
        let at = format!("captures[{i}]");
        let obj = c
            .as_object()
            .ok_or_else(|| f.invalid(&at, type_name(c), "an object"))?;
        let sample_start = f.count(obj, &at, "core:sample_start")? as u64;
        if let Some(prev) = captures.last().map(|c: &Capture| c.sample_start)
            && sample_start <= prev
        {
            return Err(f.invalid(
                &format!("{at}.core:sample_start"),
                sample_start.to_string(),
                "more than the previous capture's (captures in sample order)",
            ));
        }
        let freq_hz = match obj.get("core:frequency") {
            None => None,
            Some(v) => Some(
                v.as_f64()
                    .filter(|x| x.is_finite() && *x > 0.0 && *x <= MAX_FREQ_HZ)
                    .ok_or_else(|| {
                        f.invalid(
                            &format!("{at}.core:frequency"),
                            v.to_string(),
                            "a number of Hz in (0, 3e12]",
                        )
                    })?,
            ),
        };
        if let Some(g) = obj.get("spatial:element_geometry") {
            element_geometry_m =
                Some(f.geometry(g, &format!("{at}.spatial:element_geometry"), num_channels)?);
        }
        captures.push(Capture {
            sample_start,
            freq_hz,
        });
    }
    if element_geometry_m.is_none()
        && let Some(g) = global.get("spatial:element_geometry")
    {
        element_geometry_m =
            Some(f.geometry(g, "global.spatial:element_geometry", num_channels)?);
    }

    let mut sources = Vec::new();
    if let Some(anns) = root.get("annotations") {
        let anns = anns.as_array().ok_or_else(|| {
            f.invalid(
                "annotations",
                type_name(anns),
                "an array of annotation objects",
            )
        })?;
        for (i, a) in anns.iter().enumerate() {
            if let Some(s) = f.annotation(a, i)? {
                sources.push(s);
            }
        }
    }
    Ok(SigmfMeta {
        sample_rate_hz,
        num_channels,
        element_geometry_m,
        captures,
        sources,
        description,
        ifc_chip_rate_hz,
    })
}

fn type_name(v: &Value) -> String {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
    .to_string()
}

struct Fields<'a> {
    file: &'a str,
}

impl Fields<'_> {
    fn missing(&self, field: &str) -> SigmfError {
        SigmfError::Missing {
            file: self.file.into(),
            field: field.into(),
        }
    }

    fn invalid(&self, field: &str, found: String, expected: &str) -> SigmfError {
        SigmfError::Invalid {
            file: self.file.into(),
            field: field.into(),
            found,
            expected: expected.into(),
        }
    }

    fn object<'v>(&self, v: &'v Value, key: &str) -> Result<&'v Map<String, Value>, SigmfError> {
        let x = v.get(key).ok_or_else(|| self.missing(key))?;
        x.as_object()
            .ok_or_else(|| self.invalid(key, type_name(x), "an object"))
    }

    fn get<'v>(
        &self,
        obj: &'v Map<String, Value>,
        at: &str,
        key: &str,
    ) -> Result<&'v Value, SigmfError> {
        obj.get(key)
            .ok_or_else(|| self.missing(&format!("{at}.{key}")))
    }

    fn string<'v>(
        &self,
        obj: &'v Map<String, Value>,
        at: &str,
        key: &str,
    ) -> Result<&'v str, SigmfError> {
        let v = self.get(obj, at, key)?;
        v.as_str()
            .ok_or_else(|| self.invalid(&format!("{at}.{key}"), type_name(v), "a string"))
    }

    fn number(&self, obj: &Map<String, Value>, at: &str, key: &str) -> Result<f64, SigmfError> {
        let v = self.get(obj, at, key)?;
        v.as_f64()
            .ok_or_else(|| self.invalid(&format!("{at}.{key}"), type_name(v), "a number"))
    }

    fn count(&self, obj: &Map<String, Value>, at: &str, key: &str) -> Result<usize, SigmfError> {
        let v = self.get(obj, at, key)?;
        v.as_u64()
            .and_then(|x| usize::try_from(x).ok())
            .ok_or_else(|| {
                self.invalid(
                    &format!("{at}.{key}"),
                    v.to_string(),
                    "a non-negative integer",
                )
            })
    }

    fn geometry(
        &self,
        g: &Value,
        at: &str,
        num_channels: usize,
    ) -> Result<Vec<Vector3<f64>>, SigmfError> {
        let list = g
            .as_array()
            .ok_or_else(|| self.invalid(at, type_name(g), "an array of {\"point\": [x, y, z]}"))?;
        if list.len() != num_channels {
            return Err(SigmfError::ChannelMismatch {
                file: self.file.into(),
                field: at.into(),
                found: list.len(),
                other: "global.core:num_channels".into(),
                expected: num_channels,
            });
        }
        list.iter()
            .enumerate()
            .map(|(i, p)| {
                let field = format!("{at}[{i}].point");
                let pt = p
                    .get("point")
                    .ok_or_else(|| self.missing(&field))?
                    .as_array()
                    .filter(|a| a.len() == 3)
                    .ok_or_else(|| self.invalid(&field, p.to_string(), "[x, y, z] in metres"))?;
                let c: Vec<f64> = pt.iter().filter_map(Value::as_f64).collect();
                if c.len() != 3
                    || c.iter()
                        .any(|x| !(x.is_finite() && x.abs() <= MAX_ELEMENT_COORD_M))
                {
                    return Err(self.invalid(
                        &field,
                        p.to_string(),
                        "[x, y, z] in metres, each finite and within ±1000",
                    ));
                }
                Ok(Vector3::new(c[0], c[1], c[2]))
            })
            .collect::<Result<Vec<_>, _>>()
            .and_then(|pos| {
                for (j, b) in pos.iter().enumerate() {
                    if let Some(i) = pos[..j]
                        .iter()
                        .position(|a| (a - b).norm() < MIN_ELEMENT_SPACING_M)
                    {
                        return Err(self.invalid(
                            &format!("{at}[{j}].point"),
                            format!("[{}, {}, {}] (the point of element {i})", b.x, b.y, b.z),
                            "distinct element positions (at least 1e-6 m apart)",
                        ));
                    }
                }
                Ok(pos)
            })
    }

    /// An optional number field that must be finite and satisfy `ok`.
    fn opt_number(
        &self,
        obj: &Map<String, Value>,
        at: &str,
        key: &str,
        ok: impl Fn(f64) -> bool,
        expected: &str,
    ) -> Result<Option<f64>, SigmfError> {
        match obj.get(key) {
            None => Ok(None),
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() && ok(x) => Ok(Some(x)),
                _ => Err(self.invalid(&format!("{at}.{key}"), v.to_string(), expected)),
            },
        }
    }

    /// A true-source annotation, or `None` for annotations without a bearing.
    fn annotation(&self, a: &Value, i: usize) -> Result<Option<SourceAnnotation>, SigmfError> {
        let at = format!("annotations[{i}]");
        let Some(obj) = a.as_object() else {
            return Err(self.invalid(&at, type_name(a), "an object"));
        };
        let Some(b) = obj.get("spatial:signal_bearing") else {
            return Ok(None);
        };
        let bat = format!("{at}.spatial:signal_bearing");
        let b = b
            .as_object()
            .ok_or_else(|| self.invalid(&bat, type_name(b), "a bearing object"))?;
        let az = self.number(b, &bat, "azimuth")?;
        if !az.is_finite() {
            return Err(self.invalid(
                &format!("{bat}.azimuth"),
                az.to_string(),
                "a finite number of degrees",
            ));
        }
        let el = self
            .opt_number(
                b,
                &bat,
                "elevation",
                |x| (-90.0..=90.0).contains(&x),
                "a number of degrees in -90 ..= 90",
            )?
            .unwrap_or(0.0);
        let range_m = self.opt_number(b, &bat, "range", |x| x > 0.0, "a number of metres > 0")?;
        let power_dbm = self.opt_number(
            obj,
            &at,
            "rfmodel:power_dbm",
            |x| x.abs() <= 1000.0,
            "a number of dBm within ±1000",
        )?;
        let waveform = match obj.get("rfmodel:waveform").and_then(Value::as_str) {
            Some("gaussian") => Some(Waveform::Gaussian),
            Some("tone") => Some(Waveform::Tone {
                freq_offset_hz: self
                    .opt_number(
                        obj,
                        &at,
                        "rfmodel:freq_offset_hz",
                        |x| x.abs() <= MAX_SAMPLE_RATE_HZ,
                        "a finite number of Hz",
                    )?
                    .unwrap_or(0.0),
            }),
            Some("ifc") => {
                let text = self.string(obj, &at, "rfmodel:ifc")?;
                let id: IfcId = text.parse().map_err(|e: crate::ifc::IfcError| {
                    self.invalid(
                        &format!("{at}.rfmodel:ifc"),
                        format!("\"{text}\""),
                        &e.to_string(),
                    )
                })?;
                Some(Waveform::Ifc { id })
            }
            Some(other) => {
                return Err(self.invalid(
                    &format!("{at}.rfmodel:waveform"),
                    format!("\"{other}\""),
                    "\"gaussian\", \"ifc\" or \"tone\"",
                ));
            }
            None => None,
        };
        let sample_count = match obj.get("core:sample_count") {
            None => None,
            Some(_) => Some(self.count(obj, &at, "core:sample_count")? as u64),
        };
        Ok(Some(SourceAnnotation {
            sample_start: self.count(obj, &at, "core:sample_start")? as u64,
            sample_count,
            dir: Direction::new(az, el),
            range_m,
            power_dbm,
            waveform,
        }))
    }
}

/// Reads a recording block by block, never holding more than one block in memory.
pub struct SigmfReader {
    meta: SigmfMeta,
    meta_path: PathBuf,
    data_path: PathBuf,
    data: BufReader<File>,
    num_snapshots: u64,
    next_sample: u64,
    check_finite: bool,
    buf: Vec<u8>,
}

impl SigmfReader {
    /// Open `BASE.sigmf-meta` and its data file (`path` may name either file or the
    /// base). Validates the metadata and the data file's length.
    pub fn open(path: &Path) -> Result<Self, SigmfError> {
        let (meta_path, data_path) = recording_paths(path);
        let text = std::fs::read_to_string(&meta_path)
            .map_err(|e| io_err(&meta_path, "read the metadata", e))?;
        let meta = parse_meta(&text, &meta_path.display().to_string())?;
        let file =
            File::open(&data_path).map_err(|e| io_err(&data_path, "open the data file", e))?;
        let bytes = file
            .metadata()
            .map_err(|e| io_err(&data_path, "read the data file's length", e))?
            .len();
        let num_snapshots = meta.snapshots_in(bytes, &data_path.display().to_string())?;
        meta.check_extent(num_snapshots, &meta_path.display().to_string())?;
        Ok(Self {
            num_snapshots,
            meta,
            meta_path,
            data_path,
            data: BufReader::with_capacity(1 << 20, file),
            next_sample: 0,
            check_finite: true,
            buf: Vec::new(),
        })
    }

    /// Accept NaN and infinite samples instead of refusing them.
    pub fn allow_non_finite(mut self) -> Self {
        self.check_finite = false;
        self
    }

    /// The validated metadata.
    pub fn meta(&self) -> &SigmfMeta {
        &self.meta
    }

    /// Path of the metadata file.
    pub fn meta_path(&self) -> &Path {
        &self.meta_path
    }

    /// The recording's array, if it has element geometry (see [`SigmfMeta::array_geometry`]).
    pub fn array_geometry(&self) -> Result<Option<ArrayGeometry>, SigmfError> {
        self.meta
            .array_geometry(&self.meta_path.display().to_string())
    }

    /// Snapshots in the recording.
    pub fn num_snapshots(&self) -> u64 {
        self.num_snapshots
    }

    /// Index of the next snapshot a read returns.
    pub fn position(&self) -> u64 {
        self.next_sample
    }

    /// Continue reading at snapshot `sample` (clamped to the end).
    pub fn seek(&mut self, sample: u64) -> Result<(), SigmfError> {
        let sample = sample.min(self.num_snapshots);
        let offset = sample * self.meta.num_channels as u64 * BYTES_PER_SAMPLE;
        self.data
            .seek(SeekFrom::Start(offset))
            .map_err(|e| io_err(&self.data_path, "seek in the data file", e))?;
        self.next_sample = sample;
        Ok(())
    }

    /// The next block of up to `k` snapshots (fewer at the end of the recording), or
    /// `None` once every snapshot has been read.
    pub fn read_block(&mut self, k: usize) -> Result<Option<Snapshots>, SigmfError> {
        let left = self.num_snapshots - self.next_sample;
        let n = (k as u64).min(left) as usize;
        if n == 0 {
            return Ok(None);
        }
        let m = self.meta.num_channels;
        self.buf.resize(n * m * BYTES_PER_SAMPLE as usize, 0);
        self.data
            .read_exact(&mut self.buf)
            .map_err(|e| io_err(&self.data_path, "read the data file", e))?;
        let mut out = Snapshots::zeros(m, n);
        // Column-major storage is the file's interleaved-by-sample order.
        for (dst, b) in out.as_mut_slice().iter_mut().zip(self.buf.chunks_exact(8)) {
            let re = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            let im = f32::from_le_bytes([b[4], b[5], b[6], b[7]]);
            *dst = Cf32::new(re, im);
        }
        if self.check_finite
            && let Some(i) = out
                .as_slice()
                .iter()
                .position(|v| !(v.re.is_finite() && v.im.is_finite()))
        {
            return Err(SigmfError::NonFinite {
                file: self.data_path.display().to_string(),
                sample: self.next_sample + (i / m) as u64,
                channel: i % m,
                value: out.as_slice()[i].to_string(),
            });
        }
        self.next_sample += n as u64;
        Ok(Some(out))
    }
}

/// Writes a recording block by block; the metadata is written by [`SigmfWriter::finish`].
pub struct SigmfWriter {
    meta: SigmfMeta,
    meta_path: PathBuf,
    data_path: PathBuf,
    data: BufWriter<File>,
    written: u64,
}

impl SigmfWriter {
    /// Create `BASE.sigmf-data` (truncating it) for a recording described by `meta`.
    pub fn create(path: &Path, meta: SigmfMeta) -> Result<Self, SigmfError> {
        let (meta_path, data_path) = recording_paths(path);
        let file =
            File::create(&data_path).map_err(|e| io_err(&data_path, "create the data file", e))?;
        Ok(Self {
            meta,
            meta_path,
            data_path,
            data: BufWriter::with_capacity(1 << 20, file),
            written: 0,
        })
    }

    /// Append a block (channels × snapshots).
    pub fn write_block(&mut self, block: &Snapshots) -> Result<(), SigmfError> {
        if block.nrows() != self.meta.num_channels {
            return Err(SigmfError::BlockShape {
                file: self.data_path.display().to_string(),
                found: block.nrows(),
                expected: self.meta.num_channels,
            });
        }
        let mut bytes = Vec::with_capacity(block.len() * 8);
        for v in block.as_slice() {
            bytes.extend_from_slice(&v.re.to_le_bytes());
            bytes.extend_from_slice(&v.im.to_le_bytes());
        }
        self.data
            .write_all(&bytes)
            .map_err(|e| io_err(&self.data_path, "write the data file", e))?;
        self.written += block.ncols() as u64;
        Ok(())
    }

    /// Snapshots written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Add a true-source annotation.
    pub fn annotate(&mut self, source: SourceAnnotation) {
        self.meta.sources.push(source);
    }

    /// Flush the data and write the metadata; returns the two paths (meta, data).
    pub fn finish(mut self) -> Result<(PathBuf, PathBuf), SigmfError> {
        self.data
            .flush()
            .map_err(|e| io_err(&self.data_path, "write the data file", e))?;
        let text =
            serde_json::to_string_pretty(&self.meta.to_json()).map_err(|e| SigmfError::Io {
                file: self.meta_path.display().to_string(),
                message: format!("cannot encode the metadata: {e}"),
            })?;
        std::fs::write(&self.meta_path, text + "\n")
            .map_err(|e| io_err(&self.meta_path, "write the metadata", e))?;
        Ok((self.meta_path, self.data_path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Noise, Source, SynthConfig, synthesize};

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rf-model-sigmf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn write_rec(name: &str, k: usize) -> (PathBuf, Snapshots, ArrayGeometry) {
        let arr = ArrayGeometry::default_airframe();
        let src = [Source::new(
            Direction::new(45.0, 5.0),
            10.0,
            Waveform::Ifc {
                id: IfcId::SWARM_LEADER,
            },
        )];
        let cfg = SynthConfig::new(2e6, 1e6, Noise::PowerDbm(0.0));
        let x = synthesize(&arr, &src, &cfg, k, 4).unwrap();
        let base = tmp(name);
        let mut w = SigmfWriter::create(&base, SigmfMeta::new(2e6, arr.freq_hz, &arr)).unwrap();
        // Two blocks, to exercise appending.
        w.write_block(&x.columns(0, k / 2).into_owned()).unwrap();
        w.write_block(&x.columns(k / 2, k - k / 2).into_owned())
            .unwrap();
        w.annotate(SourceAnnotation {
            sample_start: 0,
            sample_count: Some(k as u64),
            dir: src[0].dir,
            range_m: Some(30.0),
            power_dbm: Some(10.0),
            waveform: Some(src[0].waveform),
        });
        w.finish().unwrap();
        (base, x, arr)
    }

    /// Rewrite the metadata of recording `base` with `edit`.
    fn edit_meta(base: &Path, edit: impl FnOnce(&mut Value)) -> String {
        let (meta_path, _) = recording_paths(base);
        let mut v: Value =
            serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&meta_path, v.to_string()).unwrap();
        meta_path.display().to_string()
    }

    fn open_err(base: &Path) -> String {
        SigmfReader::open(base)
            .err()
            .expect("open must fail")
            .to_string()
    }

    #[test]
    fn round_trip_preserves_samples_geometry_and_annotations() {
        let (base, x, arr) = write_rec("roundtrip", 1000);
        let mut r = SigmfReader::open(&base.with_extension("sigmf-meta")).unwrap();
        assert_eq!(r.num_snapshots(), 1000);
        let mut got = Vec::new();
        while let Some(b) = r.read_block(256).unwrap() {
            got.push(b);
        }
        assert_eq!(
            got.iter().map(|b| b.ncols()).collect::<Vec<_>>(),
            [256, 256, 256, 232]
        );
        let mut col = 0;
        for b in &got {
            assert_eq!(b, &x.columns(col, b.ncols()));
            col += b.ncols();
        }
        let rec_arr = r.array_geometry().unwrap().unwrap();
        assert_eq!(rec_arr.freq_hz, arr.freq_hz);
        for (a, b) in rec_arr.elements.iter().zip(&arr.elements) {
            // JSON decimal round trip: within 1e-15 m.
            assert!((a.pos_m - b.pos_m).norm() < 1e-15);
        }
        let s = &r.meta().sources[0];
        assert_eq!(s.dir, Direction::new(45.0, 5.0));
        assert_eq!(
            s.waveform,
            Some(Waveform::Ifc {
                id: IfcId::SWARM_LEADER
            })
        );
        assert_eq!((s.range_m, s.power_dbm), (Some(30.0), Some(10.0)));
        r.seek(999).unwrap();
        assert_eq!(r.read_block(10).unwrap().unwrap(), x.columns(999, 1));
    }

    #[test]
    fn written_metadata_has_the_contract_fields() {
        let (base, _, _) = write_rec("fields", 8);
        let (meta_path, data_path) = recording_paths(&base);
        let v: Value = serde_json::from_str(&std::fs::read_to_string(meta_path).unwrap()).unwrap();
        let g = &v["global"];
        assert_eq!(g["core:datatype"], "cf32_le");
        assert_eq!(g["core:num_channels"], 16);
        assert_eq!(g["spatial:num_elements"], 16);
        assert_eq!(g["spatial:channel_index"], 0);
        assert_eq!(g["core:sample_rate"], 2e6);
        assert_eq!(g["core:extensions"][0]["name"], "spatial");
        assert_eq!(v["captures"][0]["core:sample_start"], 0);
        assert_eq!(v["captures"][0]["core:frequency"], 2.4e9);
        assert_eq!(
            v["captures"][0]["spatial:element_geometry"]
                .as_array()
                .unwrap()
                .len(),
            16
        );
        assert_eq!(std::fs::metadata(data_path).unwrap().len(), 8 * 16 * 8);
    }

    #[test]
    fn wrong_datatype_is_refused_naming_the_field() {
        let (base, _, _) = write_rec("datatype", 8);
        let file = edit_meta(&base, |v| v["global"]["core:datatype"] = json!("ci16_le"));
        assert_eq!(
            open_err(&base),
            format!("{file}: field `global.core:datatype` is \"ci16_le\"; expected \"cf32_le\"")
        );
    }

    #[test]
    fn channel_count_mismatches_are_refused() {
        let (base, _, _) = write_rec("channels", 8);
        let file = edit_meta(&base, |v| v["global"]["spatial:num_elements"] = json!(8));
        assert_eq!(
            open_err(&base),
            format!(
                "{file}: `global.spatial:num_elements` says 8 channels but `global.core:num_channels` says 16"
            )
        );
        let (base, _, _) = write_rec("geometry", 8);
        edit_meta(&base, |v| {
            v["captures"][0]["spatial:element_geometry"]
                .as_array_mut()
                .unwrap()
                .pop();
        });
        assert!(
            open_err(&base).contains("`captures[0].spatial:element_geometry` says 15 channels")
        );
    }

    #[test]
    fn truncated_data_is_refused_with_the_sizes() {
        let (base, _, _) = write_rec("truncated", 8);
        let (_, data_path) = recording_paths(&base);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&data_path)
            .unwrap();
        f.set_len(8 * 16 * 8 - 4).unwrap();
        assert_eq!(
            open_err(&base),
            format!(
                "{}: truncated: 1020 bytes is not a multiple of 128 (core:num_channels = 16 × 8 bytes per cf32_le sample)",
                data_path.display()
            )
        );
    }

    #[test]
    fn missing_fields_are_named() {
        for (field, remove) in [
            ("global.core:sample_rate", "core:sample_rate"),
            ("global.core:num_channels", "core:num_channels"),
            ("global.spatial:num_elements", "spatial:num_elements"),
            ("global.core:datatype", "core:datatype"),
        ] {
            let (base, _, _) = write_rec(&format!("missing-{remove}"), 8);
            let file = edit_meta(&base, |v| {
                v["global"].as_object_mut().unwrap().remove(remove);
            });
            assert_eq!(
                open_err(&base),
                format!("{file}: missing required field `{field}`")
            );
        }
        let (base, _, _) = write_rec("missing-captures", 8);
        edit_meta(&base, |v| {
            v.as_object_mut().unwrap().remove("captures");
        });
        assert!(open_err(&base).contains("missing required field `captures`"));
        let (base, _, _) = write_rec("missing-freq", 8);
        edit_meta(&base, |v| {
            v["captures"][0]
                .as_object_mut()
                .unwrap()
                .remove("core:frequency");
        });
        let r = SigmfReader::open(&base).unwrap();
        assert!(
            r.array_geometry()
                .unwrap_err()
                .to_string()
                .contains("captures[0].core:frequency")
        );
    }

    /// A change to a valid recording's metadata.
    type Edit = Box<dyn Fn(&mut Value)>;

    #[test]
    fn out_of_range_fields_are_refused_naming_the_field() {
        let cases: [(&str, Edit, &str); 14] = [
            (
                "rate-huge",
                Box::new(|v| v["global"]["core:sample_rate"] = json!(1e308)),
                "field `global.core:sample_rate` is 100000000000000000000000",
            ),
            (
                "rate-negative",
                Box::new(|v| v["global"]["core:sample_rate"] = json!(-2e6)),
                "field `global.core:sample_rate` is -2000000; expected a number of samples/s in (0, 1e11]",
            ),
            (
                "carrier-zero",
                Box::new(|v| v["captures"][0]["core:frequency"] = json!(0.0)),
                "field `captures[0].core:frequency` is 0.0; expected a number of Hz in (0, 3e12]",
            ),
            (
                "channels-2e61",
                Box::new(|v| {
                    v["global"]["core:num_channels"] = json!(1u64 << 61);
                    v["global"]["spatial:num_elements"] = json!(1u64 << 61);
                }),
                "field `global.core:num_channels` is 2305843009213693952; expected an integer in 1 ..= 1024",
            ),
            (
                "channels-zero",
                Box::new(|v| v["global"]["core:num_channels"] = json!(0)),
                "field `global.core:num_channels` is 0; expected an integer in 1 ..= 1024",
            ),
            (
                "coincident",
                Box::new(|v| {
                    let g = &mut v["captures"][0]["spatial:element_geometry"];
                    g[7] = g[2].clone();
                }),
                "field `captures[0].spatial:element_geometry[7].point` is",
            ),
            (
                "far-element",
                Box::new(|v| {
                    v["captures"][0]["spatial:element_geometry"][3]["point"][1] = json!(1e9)
                }),
                "field `captures[0].spatial:element_geometry[3].point` is",
            ),
            (
                "annotation-huge",
                Box::new(|v| {
                    v["annotations"][0]["core:sample_count"] = json!(1_000_000_000_000_000_000u64)
                }),
                "field `annotations[0].core:sample_count` is 1000000000000000000; expected at most 8 (the data file holds 8 samples from 0)",
            ),
            (
                "annotation-overflow",
                Box::new(|v| {
                    v["annotations"][0]["core:sample_start"] = json!(4);
                    v["annotations"][0]["core:sample_count"] = json!(u64::MAX);
                }),
                "field `annotations[0].core:sample_count` is 18446744073709551615; expected at most 4",
            ),
            (
                "annotation-start",
                Box::new(|v| v["annotations"][0]["core:sample_start"] = json!(9)),
                "field `annotations[0].core:sample_start` is 9; expected at most the data file's 8 samples",
            ),
            (
                "elevation",
                Box::new(|v| {
                    v["annotations"][0]["spatial:signal_bearing"]["elevation"] = json!(95.0)
                }),
                "field `annotations[0].spatial:signal_bearing.elevation` is 95.0; expected a number of degrees in -90 ..= 90",
            ),
            (
                "capture-order",
                Box::new(|v| {
                    v["captures"]
                        .as_array_mut()
                        .unwrap()
                        .push(json!({"core:sample_start": 0}))
                }),
                "field `captures[1].core:sample_start` is 0; expected more than the previous capture's",
            ),
            (
                "capture-beyond",
                Box::new(|v| {
                    v["captures"]
                        .as_array_mut()
                        .unwrap()
                        .push(json!({"core:sample_start": 8}))
                }),
                "field `captures[1].core:sample_start` is 8; expected a sample of the data file (it holds 8)",
            ),
            (
                "chip-rate",
                Box::new(|v| v["global"]["rfmodel:ifc_chip_rate"] = json!(4e6)),
                "field `global.rfmodel:ifc_chip_rate` is 4000000.0; expected a number of chips/s in (0, core:sample_rate]",
            ),
        ];
        for (name, edit, expected) in cases {
            let (base, _, _) = write_rec(&format!("range-{name}"), 8);
            let file = edit_meta(&base, edit);
            let e = open_err(&base);
            assert!(e.starts_with(&format!("{file}: {expected}")), "{name}: {e}");
        }
    }

    #[test]
    fn bad_json_reports_line_and_column() {
        let (base, _, _) = write_rec("badjson", 8);
        let (meta_path, _) = recording_paths(&base);
        std::fs::write(&meta_path, "{\n  \"global\": {,\n}").unwrap();
        let e = open_err(&base);
        assert!(
            e.starts_with(&format!("{}:2:", meta_path.display())) && e.contains("not valid JSON"),
            "{e}"
        );
    }

    #[test]
    fn non_finite_samples_are_refused_unless_allowed() {
        let (base, _, _) = write_rec("nan", 8);
        let (_, data_path) = recording_paths(&base);
        let mut bytes = std::fs::read(&data_path).unwrap();
        // Snapshot 3, channel 5, imaginary part.
        let at = (3 * 16 + 5) * 8 + 4;
        bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&data_path, bytes).unwrap();
        let err = SigmfReader::open(&base).unwrap().read_block(8).unwrap_err();
        assert!(
            matches!(
                err,
                SigmfError::NonFinite {
                    sample: 3,
                    channel: 5,
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string()
                .contains("sample 3, channel 5 is not finite")
        );
        let mut r = SigmfReader::open(&base).unwrap().allow_non_finite();
        assert!(r.read_block(8).unwrap().unwrap()[(5, 3)].im.is_nan());
    }

    #[test]
    fn a_missing_data_file_is_named() {
        let (base, _, _) = write_rec("nodata", 8);
        let (_, data_path) = recording_paths(&base);
        std::fs::remove_file(&data_path).unwrap();
        assert!(open_err(&base).starts_with(&format!(
            "{}: cannot open the data file",
            data_path.display()
        )));
    }

    #[test]
    fn blocks_of_the_wrong_shape_are_refused() {
        let arr = ArrayGeometry::default_airframe();
        let mut w = SigmfWriter::create(&tmp("shape"), SigmfMeta::new(1e6, 2.4e9, &arr)).unwrap();
        let e = w.write_block(&Snapshots::zeros(4, 2)).unwrap_err();
        assert!(matches!(
            e,
            SigmfError::BlockShape {
                found: 4,
                expected: 16,
                ..
            }
        ));
    }
}
