//! Array geometries from the `[array]` section of an airframe file (TOML).
//!
//! ```toml
//! [array]
//! carrier_hz = 2.4e9              # carrier frequency, Hz
//!
//! # Exactly one layout table:
//! [array.stacked_rings]           # or array.ula / array.ura / array.uca / array.elements
//! rings = 2
//! elements_per_ring = 8
//! spacing_wavelengths = 0.5       # adjacent elements along a ring (or spacing_m,
//!                                 # radius_m, radius_wavelengths)
//! ring_spacing_wavelengths = 0.5  # between rings (or ring_spacing_m)
//!
//! [array.mount]                   # optional: the whole array in the body frame
//! roll_deg = 0.0
//! pitch_deg = 0.0
//! yaw_deg = 0.0
//! offset_m = [0.0, 0.0, -0.1]     # body FRD, metres
//!
//! [array.errors]                  # optional: per-element gain and phase errors
//! gain_db = [0.1, -0.2, …]        # listed per element, or
//! gain_std_db = 0.5               # drawn (normal) with `seed`
//! phase_deg = [1.0, …]            # listed per element, or
//! phase_std_deg = 3.0
//! seed = 1
//! ```
//!
//! Layouts are built in an array frame centred on its origin, then rotated by the mount
//! (Z-Y-X Euler angles: yaw about z, then pitch about the new y, then roll about the new
//! x, as for a vehicle's attitude) and shifted by `offset_m`:
//! - `ula`: `elements` along `axis` ("x", "y" or "z"; default "y"), element k at
//!   (k − (N−1)/2)·d.
//! - `ura`: `rows` × `columns` in `plane` ("xy", "xz", "yz"; default "xy"): row index along
//!   the plane's first axis, column index along its second, spacings `row_spacing_*` and
//!   `column_spacing_*` (or one `spacing_*` for both). Channel order is row-major.
//! - `uca`: `elements` on a circle in `plane` (default "xy"), element k at angle
//!   `first_element_deg` + 360°·k/N from the plane's first axis towards its second; the
//!   size is the radius or the chord between adjacent elements.
//! - `stacked_rings`: `rings` uniform circles about the body z axis, each of
//!   `elements_per_ring` in the x–y plane (element 0 of every ring at azimuth
//!   `first_element_deg`), ring i at z = (i − (R−1)/2)·Δz, so ring 0 is the top ring
//!   (FRD z points down). Channel order is ring by ring.
//! - `elements`: `positions_m` or `positions_wavelengths`, a list of `[x, y, z]` in the
//!   array frame.

use crate::geometry::{ArrayGeometry, Element, SPEED_OF_LIGHT_MPS};
use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;
use std::f64::consts::TAU;
use std::ops::Range;
use std::path::Path;
use toml::Spanned;

/// Accepted carrier frequencies, Hz.
pub const CARRIER_RANGE_HZ: (f64, f64) = (1.0e6, 1.0e11);
/// Largest number of elements of an array.
pub const MAX_ELEMENTS: i64 = 1024;

/// What is wrong with an airframe file's array.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {message}")]
    Io { file: String, message: String },
    /// TOML syntax, a missing or unknown key or a value of the wrong type.
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// A value outside its accepted range.
    #[error("{file}:{line}: `{key}` = {value} is out of range; expected {expected}")]
    Range {
        file: String,
        line: usize,
        key: String,
        value: String,
        expected: String,
    },
    /// Keys that exclude each other, or a choice of which none was made.
    #[error("{file}:{line}: in `{table}`: {message}")]
    Choice {
        file: String,
        line: usize,
        table: String,
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AirframeToml {
    #[allow(dead_code)]
    name: String,
    #[allow(dead_code)]
    description: String,
    array: Spanned<ArrayToml>,
    /// The simulator's physics: someone else's section.
    #[allow(dead_code)]
    vehicle: Option<serde::de::IgnoredAny>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ArrayToml {
    carrier_hz: Spanned<f64>,
    ula: Option<Spanned<UlaToml>>,
    ura: Option<Spanned<UraToml>>,
    uca: Option<Spanned<UcaToml>>,
    stacked_rings: Option<Spanned<RingsToml>>,
    elements: Option<Spanned<ElementsToml>>,
    mount: Option<MountToml>,
    errors: Option<Spanned<ErrorsToml>>,
}

type Len = Option<Spanned<f64>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UlaToml {
    elements: Spanned<i64>,
    spacing_m: Len,
    spacing_wavelengths: Len,
    axis: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UraToml {
    rows: Spanned<i64>,
    columns: Spanned<i64>,
    spacing_m: Len,
    spacing_wavelengths: Len,
    row_spacing_m: Len,
    row_spacing_wavelengths: Len,
    column_spacing_m: Len,
    column_spacing_wavelengths: Len,
    plane: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UcaToml {
    elements: Spanned<i64>,
    radius_m: Len,
    radius_wavelengths: Len,
    spacing_m: Len,
    spacing_wavelengths: Len,
    plane: Option<Spanned<String>>,
    first_element_deg: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RingsToml {
    rings: Spanned<i64>,
    elements_per_ring: Spanned<i64>,
    radius_m: Len,
    radius_wavelengths: Len,
    spacing_m: Len,
    spacing_wavelengths: Len,
    ring_spacing_m: Len,
    ring_spacing_wavelengths: Len,
    first_element_deg: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ElementsToml {
    positions_m: Option<Spanned<Vec<[f64; 3]>>>,
    positions_wavelengths: Option<Spanned<Vec<[f64; 3]>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MountToml {
    roll_deg: Option<Spanned<f64>>,
    pitch_deg: Option<Spanned<f64>>,
    yaw_deg: Option<Spanned<f64>>,
    offset_m: Option<Spanned<[f64; 3]>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ErrorsToml {
    gain_db: Option<Spanned<Vec<f64>>>,
    gain_std_db: Option<Spanned<f64>>,
    phase_deg: Option<Spanned<Vec<f64>>>,
    phase_std_deg: Option<Spanned<f64>>,
    seed: Option<Spanned<i64>>,
}

/// Read the `[array]` section of the airframe file at `path`.
pub fn load_airframe_array(path: &Path) -> Result<ArrayGeometry, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    parse_airframe_array(&text, &file)
}

/// Parse the `[array]` section of an airframe file's text; `file_name` names it in
/// errors.
pub fn parse_airframe_array(text: &str, file_name: &str) -> Result<ArrayGeometry, ConfigError> {
    let cx = Ctx {
        text,
        file: file_name,
    };
    let doc: AirframeToml = toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map_or((0, 0), |s| cx.line_col(s.start));
        ConfigError::Parse {
            file: file_name.to_string(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })?;
    cx.array(&doc.array)
}

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
}

/// Accepted lengths in metres and in wavelengths.
const LEN_M: (f64, f64) = (1.0e-4, 100.0);
const LEN_WL: (f64, f64) = (1.0e-3, 1000.0);

impl Ctx<'_> {
    fn line_col(&self, offset: usize) -> (usize, usize) {
        crate::textpos::line_col(self.text, offset)
    }

    fn line(&self, span: Range<usize>) -> usize {
        self.line_col(span.start).0
    }

    fn range_err(
        &self,
        key: &str,
        span: Range<usize>,
        value: String,
        expected: String,
    ) -> ConfigError {
        ConfigError::Range {
            file: self.file.to_string(),
            line: self.line(span),
            key: key.to_string(),
            value,
            expected,
        }
    }

    fn choice(&self, table: &str, span: Range<usize>, message: String) -> ConfigError {
        ConfigError::Choice {
            file: self.file.to_string(),
            line: self.line(span),
            table: table.to_string(),
            message,
        }
    }

    fn real(
        &self,
        key: &str,
        v: &Spanned<f64>,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<f64, ConfigError> {
        let x = *v.get_ref();
        if x.is_finite() && (lo..=hi).contains(&x) {
            Ok(x)
        } else {
            Err(self.range_err(
                key,
                v.span(),
                x.to_string(),
                format!("{lo} ..= {hi} {unit}"),
            ))
        }
    }

    fn count(&self, key: &str, v: &Spanned<i64>, lo: i64, hi: i64) -> Result<usize, ConfigError> {
        let x = *v.get_ref();
        if (lo..=hi).contains(&x) {
            Ok(x as usize)
        } else {
            Err(self.range_err(
                key,
                v.span(),
                x.to_string(),
                format!("an integer {lo} ..= {hi}"),
            ))
        }
    }

    /// Exactly one of the length keys `options` (key, value, metres per unit of the key
    /// and a converter from that key's quantity to the wanted one) must be given.
    fn one_length(
        &self,
        table: &str,
        table_span: Range<usize>,
        options: &[(&str, &Len, f64)],
    ) -> Result<(usize, f64), ConfigError> {
        let given: Vec<usize> = (0..options.len())
            .filter(|&i| options[i].1.is_some())
            .collect();
        let names = options
            .iter()
            .map(|o| format!("`{}`", o.0))
            .collect::<Vec<_>>()
            .join(", ");
        match given.as_slice() {
            [i] => {
                let (key, v, metres_per_unit) = options[*i];
                let v = v.as_ref().expect("filtered on is_some");
                let (lo, hi) = if key.ends_with("_m") { LEN_M } else { LEN_WL };
                let unit = if key.ends_with("_m") {
                    "m"
                } else {
                    "wavelengths"
                };
                let x = self.real(&format!("{table}.{key}"), v, lo, hi, unit)?;
                Ok((*i, x * metres_per_unit))
            }
            [] => Err(self.choice(
                table,
                table_span,
                format!("give exactly one of {names}; none is given"),
            )),
            [_, second, ..] => {
                let span = options[*second]
                    .1
                    .as_ref()
                    .expect("filtered on is_some")
                    .span();
                Err(self.choice(
                    table,
                    span,
                    format!("give exactly one of {names}; several are given"),
                ))
            }
        }
    }

    fn axis(
        &self,
        key: &str,
        v: &Option<Spanned<String>>,
        default: &str,
        accepted: &[&str],
    ) -> Result<String, ConfigError> {
        match v {
            None => Ok(default.to_string()),
            Some(s) if accepted.contains(&s.get_ref().as_str()) => Ok(s.get_ref().clone()),
            Some(s) => Err(self.range_err(
                key,
                s.span(),
                format!("\"{}\"", s.get_ref()),
                format!(
                    "one of {}",
                    accepted
                        .iter()
                        .map(|a| format!("\"{a}\""))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
        }
    }

    fn array(&self, arr: &Spanned<ArrayToml>) -> Result<ArrayGeometry, ConfigError> {
        let a = arr.get_ref();
        let freq_hz = self.real(
            "array.carrier_hz",
            &a.carrier_hz,
            CARRIER_RANGE_HZ.0,
            CARRIER_RANGE_HZ.1,
            "Hz",
        )?;
        let lambda = SPEED_OF_LIGHT_MPS / freq_hz;

        let layouts = [
            ("ula", a.ula.as_ref().map(|s| s.span())),
            ("ura", a.ura.as_ref().map(|s| s.span())),
            ("uca", a.uca.as_ref().map(|s| s.span())),
            ("stacked_rings", a.stacked_rings.as_ref().map(|s| s.span())),
            ("elements", a.elements.as_ref().map(|s| s.span())),
        ];
        let given: Vec<_> = layouts.iter().filter(|l| l.1.is_some()).collect();
        let all = "`[array.ula]`, `[array.ura]`, `[array.uca]`, `[array.stacked_rings]`, `[array.elements]`";
        if given.len() != 1 {
            let span = given.get(1).and_then(|l| l.1.clone()).unwrap_or(arr.span());
            let what = if given.is_empty() {
                "none is given"
            } else {
                "several are given"
            };
            return Err(self.choice(
                "array",
                span,
                format!("give exactly one layout table of {all}; {what}"),
            ));
        }

        let local: Vec<Vector3<f64>> = if let Some(t) = &a.ula {
            self.ula(t, lambda)?
        } else if let Some(t) = &a.ura {
            self.ura(t, lambda)?
        } else if let Some(t) = &a.uca {
            self.uca(t, lambda)?
        } else if let Some(t) = &a.stacked_rings {
            self.rings(t, lambda)?
        } else if let Some(t) = &a.elements {
            self.element_list(t, lambda)?
        } else {
            unreachable!("exactly one layout checked above")
        };

        let (rot, offset) = self.mount(a.mount.as_ref())?;
        let mut elements: Vec<Element> = local
            .iter()
            .map(|p| Element::ideal(rot * p + offset))
            .collect();
        if let Some(e) = &a.errors {
            self.errors(e, &mut elements)?;
        }
        Ok(ArrayGeometry { elements, freq_hz })
    }

    fn ula(&self, t: &Spanned<UlaToml>, lambda: f64) -> Result<Vec<Vector3<f64>>, ConfigError> {
        let u = t.get_ref();
        let n = self.count("array.ula.elements", &u.elements, 1, MAX_ELEMENTS)?;
        let (_, d) = self.one_length(
            "array.ula",
            t.span(),
            &[
                ("spacing_m", &u.spacing_m, 1.0),
                ("spacing_wavelengths", &u.spacing_wavelengths, lambda),
            ],
        )?;
        let axis = self.axis("array.ula.axis", &u.axis, "y", &["x", "y", "z"])?;
        let dir = match axis.as_str() {
            "x" => Vector3::x(),
            "y" => Vector3::y(),
            _ => Vector3::z(),
        };
        Ok((0..n)
            .map(|k| dir * ((k as f64 - (n as f64 - 1.0) / 2.0) * d))
            .collect())
    }

    fn plane_axes(
        &self,
        key: &str,
        v: &Option<Spanned<String>>,
    ) -> Result<(Vector3<f64>, Vector3<f64>), ConfigError> {
        let plane = self.axis(key, v, "xy", &["xy", "xz", "yz"])?;
        Ok(match plane.as_str() {
            "xy" => (Vector3::x(), Vector3::y()),
            "xz" => (Vector3::x(), Vector3::z()),
            _ => (Vector3::y(), Vector3::z()),
        })
    }

    fn ura(&self, t: &Spanned<UraToml>, lambda: f64) -> Result<Vec<Vector3<f64>>, ConfigError> {
        let u = t.get_ref();
        let rows = self.count("array.ura.rows", &u.rows, 1, MAX_ELEMENTS)?;
        let cols = self.count("array.ura.columns", &u.columns, 1, MAX_ELEMENTS)?;
        if rows * cols > MAX_ELEMENTS as usize {
            return Err(self.range_err(
                "array.ura.rows × array.ura.columns",
                u.rows.span(),
                (rows * cols).to_string(),
                format!("at most {MAX_ELEMENTS} elements"),
            ));
        }
        let common = u.spacing_m.is_some() || u.spacing_wavelengths.is_some();
        let (dr, dc) = if common {
            let (_, d) = self.one_length(
                "array.ura",
                t.span(),
                &[
                    ("spacing_m", &u.spacing_m, 1.0),
                    ("spacing_wavelengths", &u.spacing_wavelengths, lambda),
                    ("row_spacing_m", &u.row_spacing_m, 1.0),
                    (
                        "row_spacing_wavelengths",
                        &u.row_spacing_wavelengths,
                        lambda,
                    ),
                ],
            )?;
            if let Some(c) = u
                .column_spacing_m
                .as_ref()
                .or(u.column_spacing_wavelengths.as_ref())
            {
                return Err(self.choice(
                    "array.ura",
                    c.span(),
                    "`spacing_*` sets both spacings; drop `column_spacing_*` or use `row_spacing_*` with it".into(),
                ));
            }
            (d, d)
        } else {
            let (_, dr) = self.one_length(
                "array.ura",
                t.span(),
                &[
                    ("row_spacing_m", &u.row_spacing_m, 1.0),
                    (
                        "row_spacing_wavelengths",
                        &u.row_spacing_wavelengths,
                        lambda,
                    ),
                ],
            )?;
            let (_, dc) = self.one_length(
                "array.ura",
                t.span(),
                &[
                    ("column_spacing_m", &u.column_spacing_m, 1.0),
                    (
                        "column_spacing_wavelengths",
                        &u.column_spacing_wavelengths,
                        lambda,
                    ),
                ],
            )?;
            (dr, dc)
        };
        let (e1, e2) = self.plane_axes("array.ura.plane", &u.plane)?;
        let mut out = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                let x = (r as f64 - (rows as f64 - 1.0) / 2.0) * dr;
                let y = (c as f64 - (cols as f64 - 1.0) / 2.0) * dc;
                out.push(e1 * x + e2 * y);
            }
        }
        Ok(out)
    }

    /// Radius of a ring of `n` elements from the radius or the adjacent chord.
    fn ring_radius(
        &self,
        table: &str,
        span: Range<usize>,
        n: usize,
        lengths: [(&str, &Len, f64); 4],
        n_key: &str,
        n_span: Range<usize>,
    ) -> Result<f64, ConfigError> {
        let (which, value_m) = self.one_length(table, span, &lengths)?;
        if which < 2 {
            return Ok(value_m);
        }
        if n < 2 {
            return Err(self.range_err(
                n_key,
                n_span,
                n.to_string(),
                "at least 2 when the ring size is given as a spacing (use `radius_*` for one element)".into(),
            ));
        }
        // Chord between neighbours: d = 2r·sin(π/N).
        Ok(value_m / (2.0 * (std::f64::consts::PI / n as f64).sin()))
    }

    fn uca(&self, t: &Spanned<UcaToml>, lambda: f64) -> Result<Vec<Vector3<f64>>, ConfigError> {
        let u = t.get_ref();
        let n = self.count("array.uca.elements", &u.elements, 1, MAX_ELEMENTS)?;
        let r = self.ring_radius(
            "array.uca",
            t.span(),
            n,
            [
                ("radius_m", &u.radius_m, 1.0),
                ("radius_wavelengths", &u.radius_wavelengths, lambda),
                ("spacing_m", &u.spacing_m, 1.0),
                ("spacing_wavelengths", &u.spacing_wavelengths, lambda),
            ],
            "array.uca.elements",
            u.elements.span(),
        )?;
        let first = match &u.first_element_deg {
            Some(v) => self.real("array.uca.first_element_deg", v, -360.0, 360.0, "deg")?,
            None => 0.0,
        };
        let (e1, e2) = self.plane_axes("array.uca.plane", &u.plane)?;
        Ok(ring(n, r, first)
            .into_iter()
            .map(|(c, s)| e1 * c + e2 * s)
            .collect())
    }

    fn rings(&self, t: &Spanned<RingsToml>, lambda: f64) -> Result<Vec<Vector3<f64>>, ConfigError> {
        let u = t.get_ref();
        let nr = self.count("array.stacked_rings.rings", &u.rings, 1, 64)?;
        let n = self.count(
            "array.stacked_rings.elements_per_ring",
            &u.elements_per_ring,
            1,
            MAX_ELEMENTS,
        )?;
        if nr * n > MAX_ELEMENTS as usize {
            return Err(self.range_err(
                "array.stacked_rings.rings × elements_per_ring",
                u.rings.span(),
                (nr * n).to_string(),
                format!("at most {MAX_ELEMENTS} elements"),
            ));
        }
        let r = self.ring_radius(
            "array.stacked_rings",
            t.span(),
            n,
            [
                ("radius_m", &u.radius_m, 1.0),
                ("radius_wavelengths", &u.radius_wavelengths, lambda),
                ("spacing_m", &u.spacing_m, 1.0),
                ("spacing_wavelengths", &u.spacing_wavelengths, lambda),
            ],
            "array.stacked_rings.elements_per_ring",
            u.elements_per_ring.span(),
        )?;
        let dz = if nr > 1 {
            self.one_length(
                "array.stacked_rings",
                t.span(),
                &[
                    ("ring_spacing_m", &u.ring_spacing_m, 1.0),
                    (
                        "ring_spacing_wavelengths",
                        &u.ring_spacing_wavelengths,
                        lambda,
                    ),
                ],
            )?
            .1
        } else {
            0.0
        };
        let first = match &u.first_element_deg {
            Some(v) => self.real(
                "array.stacked_rings.first_element_deg",
                v,
                -360.0,
                360.0,
                "deg",
            )?,
            None => 0.0,
        };
        let mut out = Vec::with_capacity(nr * n);
        for i in 0..nr {
            let z = (i as f64 - (nr as f64 - 1.0) / 2.0) * dz;
            out.extend(
                ring(n, r, first)
                    .into_iter()
                    .map(|(c, s)| Vector3::new(c, s, z)),
            );
        }
        Ok(out)
    }

    fn element_list(
        &self,
        t: &Spanned<ElementsToml>,
        lambda: f64,
    ) -> Result<Vec<Vector3<f64>>, ConfigError> {
        let u = t.get_ref();
        let (key, list, scale, lim) = match (&u.positions_m, &u.positions_wavelengths) {
            (Some(p), None) => ("array.elements.positions_m", p, 1.0, LEN_M.1),
            (None, Some(p)) => ("array.elements.positions_wavelengths", p, lambda, LEN_WL.1),
            (None, None) => {
                return Err(self.choice(
                    "array.elements",
                    t.span(),
                    "give exactly one of `positions_m`, `positions_wavelengths`; none is given"
                        .into(),
                ));
            }
            (Some(_), Some(p)) => {
                return Err(self.choice(
                    "array.elements",
                    p.span(),
                    "give exactly one of `positions_m`, `positions_wavelengths`; both are given"
                        .into(),
                ));
            }
        };
        let pts = list.get_ref();
        if pts.is_empty() || pts.len() > MAX_ELEMENTS as usize {
            return Err(self.range_err(
                key,
                list.span(),
                format!("a list of {} positions", pts.len()),
                format!("1 ..= {MAX_ELEMENTS} positions"),
            ));
        }
        let mut out = Vec::with_capacity(pts.len());
        for (i, p) in pts.iter().enumerate() {
            if p.iter().any(|c| !c.is_finite() || c.abs() > lim) {
                return Err(self.range_err(
                    &format!("{key}[{i}]"),
                    list.span(),
                    format!("{p:?}"),
                    format!("coordinates within ±{lim}"),
                ));
            }
            out.push(Vector3::new(p[0], p[1], p[2]) * scale);
        }
        Ok(out)
    }

    fn mount(&self, m: Option<&MountToml>) -> Result<(Rotation3<f64>, Vector3<f64>), ConfigError> {
        let Some(m) = m else {
            return Ok((Rotation3::identity(), Vector3::zeros()));
        };
        let angle = |key: &str, v: &Option<Spanned<f64>>| -> Result<f64, ConfigError> {
            match v {
                Some(v) => Ok(self.real(key, v, -360.0, 360.0, "deg")?.to_radians()),
                None => Ok(0.0),
            }
        };
        let roll = angle("array.mount.roll_deg", &m.roll_deg)?;
        let pitch = angle("array.mount.pitch_deg", &m.pitch_deg)?;
        let yaw = angle("array.mount.yaw_deg", &m.yaw_deg)?;
        let offset = match &m.offset_m {
            None => Vector3::zeros(),
            Some(o) => {
                let v = o.get_ref();
                if v.iter().any(|c| !c.is_finite() || c.abs() > LEN_M.1) {
                    return Err(self.range_err(
                        "array.mount.offset_m",
                        o.span(),
                        format!("{v:?}"),
                        format!("coordinates within ±{} m", LEN_M.1),
                    ));
                }
                Vector3::new(v[0], v[1], v[2])
            }
        };
        Ok((Rotation3::from_euler_angles(roll, pitch, yaw), offset))
    }

    fn errors(&self, e: &Spanned<ErrorsToml>, elements: &mut [Element]) -> Result<(), ConfigError> {
        let u = e.get_ref();
        let n = elements.len();
        let seed = match &u.seed {
            Some(s) => Some(self.count("array.errors.seed", s, 0, i64::MAX)? as u64),
            None => None,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed.unwrap_or(0));
        let needs_seed = u.gain_std_db.is_some() || u.phase_std_deg.is_some();
        if needs_seed && seed.is_none() {
            return Err(self.choice(
                "array.errors",
                e.span(),
                "`seed` (an integer ≥ 0) is required with `gain_std_db` or `phase_std_deg`".into(),
            ));
        }
        let gains_db = self.per_element(
            "gain",
            &u.gain_db,
            &u.gain_std_db,
            n,
            (20.0, "dB"),
            (10.0, "dB"),
            e.span(),
            &mut rng,
        )?;
        let phases_deg = self.per_element(
            "phase",
            &u.phase_deg,
            &u.phase_std_deg,
            n,
            (180.0, "deg"),
            (90.0, "deg"),
            e.span(),
            &mut rng,
        )?;
        for (el, (g, p)) in elements.iter_mut().zip(gains_db.iter().zip(&phases_deg)) {
            el.gain = 10f64.powf(g / 20.0);
            el.phase_rad = p.to_radians();
        }
        Ok(())
    }

    /// A per-element error in its unit: listed, drawn, or zero.
    #[allow(clippy::too_many_arguments)]
    fn per_element(
        &self,
        what: &str,
        list: &Option<Spanned<Vec<f64>>>,
        std: &Option<Spanned<f64>>,
        n: usize,
        (list_lim, unit): (f64, &str),
        (std_lim, _): (f64, &str),
        table_span: Range<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f64>, ConfigError> {
        let list_key = format!(
            "array.errors.{what}_{}",
            if what == "gain" { "db" } else { "deg" }
        );
        let std_key = format!(
            "array.errors.{what}_std_{}",
            if what == "gain" { "db" } else { "deg" }
        );
        match (list, std) {
            (Some(_), Some(s)) => Err(self.choice(
                "array.errors",
                s.span(),
                format!("give `{list_key}` or `{std_key}`, not both"),
            )),
            (Some(l), None) => {
                let v = l.get_ref();
                if v.len() != n {
                    return Err(self.range_err(
                        &list_key,
                        l.span(),
                        format!("a list of {}", v.len()),
                        format!("one value per element: {n} values"),
                    ));
                }
                if let Some(bad) = v.iter().find(|x| !x.is_finite() || x.abs() > list_lim) {
                    return Err(self.range_err(
                        &list_key,
                        l.span(),
                        format!("… {bad} …"),
                        format!("values within ±{list_lim} {unit}"),
                    ));
                }
                Ok(v.clone())
            }
            (None, Some(s)) => {
                let sd = self.real(&std_key, s, 0.0, std_lim, unit)?;
                let normal = Normal::new(0.0, sd)
                    .map_err(|e| self.choice("array.errors", table_span, e.to_string()))?;
                Ok((0..n).map(|_| normal.sample(rng)).collect())
            }
            (None, None) => Ok(vec![0.0; n]),
        }
    }
}

/// `n` points on a circle of radius `r`, the first at `first_deg`: (first, second) axis
/// coordinates.
fn ring(n: usize, r: f64, first_deg: f64) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let ang = first_deg.to_radians() + TAU * k as f64 / n as f64;
            (r * ang.cos(), r * ang.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAMBDA: f64 = SPEED_OF_LIGHT_MPS / 2.4e9;

    fn parse(array: &str) -> Result<ArrayGeometry, ConfigError> {
        let text =
            format!("name = \"t\"\ndescription = \"test\"\n\n[array]\ncarrier_hz = 2.4e9\n{array}");
        parse_airframe_array(&text, "t.toml")
    }

    fn pos(a: &ArrayGeometry) -> Vec<Vector3<f64>> {
        a.elements.iter().map(|e| e.pos_m).collect()
    }

    #[test]
    fn ula_in_wavelengths_and_metres_agree() {
        let a = parse("[array.ula]\nelements = 4\nspacing_wavelengths = 0.5\n").unwrap();
        let b = parse(&format!(
            "[array.ula]\nelements = 4\nspacing_m = {}\n",
            LAMBDA / 2.0
        ))
        .unwrap();
        assert_eq!(a.len(), 4);
        for (p, q) in pos(&a).iter().zip(pos(&b)) {
            assert!((p - q).norm() < 1e-12);
        }
        // Along body y, centred: −1.5, −0.5, 0.5, 1.5 half-wavelengths.
        assert!((a.elements[0].pos_m - Vector3::new(0.0, -0.75 * LAMBDA, 0.0)).norm() < 1e-12);
        assert!((a.elements[3].pos_m.y - 0.75 * LAMBDA).abs() < 1e-12);
        assert_eq!(a.freq_hz, 2.4e9);
    }

    #[test]
    fn uca_spacing_is_the_chord_between_neighbours() {
        let a = parse("[array.uca]\nelements = 8\nspacing_wavelengths = 0.5\n").unwrap();
        let p = pos(&a);
        for k in 0..8 {
            let d = (p[(k + 1) % 8] - p[k]).norm();
            assert!((d - LAMBDA / 2.0).abs() < 1e-12);
            assert!(p[k].z.abs() < 1e-15);
        }
        assert!(p[0].y.abs() < 1e-15 && p[0].x > 0.0, "element 0 on +x");
        let vert = parse("[array.uca]\nelements = 6\nradius_m = 0.05\nplane = \"xz\"\n").unwrap();
        assert!(
            pos(&vert)
                .iter()
                .all(|p| p.y.abs() < 1e-15 && (p.norm() - 0.05).abs() < 1e-12)
        );
    }

    #[test]
    fn ura_is_row_major_in_its_plane() {
        let a = parse(
            "[array.ura]\nrows = 2\ncolumns = 3\nrow_spacing_m = 0.1\ncolumn_spacing_m = 0.05\n",
        )
        .unwrap();
        let p = pos(&a);
        assert_eq!(p.len(), 6);
        assert!((p[0] - Vector3::new(-0.05, -0.05, 0.0)).norm() < 1e-12);
        assert!((p[1] - Vector3::new(-0.05, 0.0, 0.0)).norm() < 1e-12);
        assert!((p[5] - Vector3::new(0.05, 0.05, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn stacked_rings_put_ring_zero_on_top() {
        let a = parse(
            "[array.stacked_rings]\nrings = 2\nelements_per_ring = 8\nspacing_wavelengths = 0.5\nring_spacing_wavelengths = 0.5\n",
        )
        .unwrap();
        let p = pos(&a);
        assert_eq!(p.len(), 16);
        assert!(
            (p[0].z + LAMBDA / 4.0).abs() < 1e-12,
            "top ring at −λ/4 (up)"
        );
        assert!((p[8].z - LAMBDA / 4.0).abs() < 1e-12);
        assert!(((p[1] - p[0]).norm() - LAMBDA / 2.0).abs() < 1e-12);
    }

    #[test]
    fn element_list_and_mount_rotate_and_offset() {
        let a = parse(
            "[array.elements]\npositions_m = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]\n\n[array.mount]\nyaw_deg = 90.0\noffset_m = [0.0, 0.0, -0.2]\n",
        )
        .unwrap();
        let p = pos(&a);
        // Yaw 90°: body x → body y.
        assert!(
            (p[0] - Vector3::new(0.0, 0.1, -0.2)).norm() < 1e-12,
            "{:?}",
            p[0]
        );
        assert!(
            (p[1] - Vector3::new(-0.1, 0.0, -0.2)).norm() < 1e-12,
            "{:?}",
            p[1]
        );
    }

    #[test]
    fn listed_errors_set_gain_and_phase() {
        let a = parse(
            "[array.ula]\nelements = 2\nspacing_wavelengths = 0.5\n\n[array.errors]\ngain_db = [0.0, 6.0]\nphase_deg = [0.0, 90.0]\n",
        )
        .unwrap();
        assert!((a.elements[1].gain - 10f64.powf(0.3)).abs() < 1e-12);
        assert!((a.elements[1].phase_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(a.elements[0].gain, 1.0);
    }

    #[test]
    fn random_errors_are_seeded_and_have_the_given_spread() {
        let text = "[array.uca]\nelements = 400\nradius_m = 1.0\n\n[array.errors]\ngain_std_db = 1.0\nphase_std_deg = 5.0\nseed = 3\n";
        let a = parse(text).unwrap();
        assert_eq!(a, parse(text).unwrap(), "same seed, same errors");
        let n = a.len() as f64;
        let g_std = (a
            .elements
            .iter()
            .map(|e| (20.0 * e.gain.log10()).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let p_std = (a
            .elements
            .iter()
            .map(|e| e.phase_rad.to_degrees().powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        // 400 draws: the sample std is within ±10 % of the true one with > 99 % probability.
        assert!((g_std - 1.0).abs() < 0.1, "{g_std}");
        assert!((p_std - 5.0).abs() < 0.5, "{p_std}");
    }

    fn err(array: &str) -> String {
        parse(array).unwrap_err().to_string()
    }

    #[test]
    fn out_of_range_values_name_file_key_line_and_range() {
        let e = err("[array.ula]\nelements = 0\nspacing_wavelengths = 0.5\n");
        assert_eq!(
            e,
            "t.toml:7: `array.ula.elements` = 0 is out of range; expected an integer 1 ..= 1024"
        );
        let e = err("[array.ula]\nelements = 4\nspacing_wavelengths = -0.5\n");
        assert!(e.starts_with("t.toml:8: `array.ula.spacing_wavelengths` = -0.5 is out of range; expected 0.001 ..= 1000 wavelengths"), "{e}");
        let text = "name = \"t\"\ndescription = \"d\"\n[array]\ncarrier_hz = 10.0\n[array.ula]\nelements = 2\nspacing_m = 0.1\n";
        let e = parse_airframe_array(text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml:4: `array.carrier_hz` = 10 is out of range; expected 1000000 ..= 100000000000 Hz"), "{e}");
        let e = err("[array.ula]\nelements = 4\nspacing_m = 0.06\naxis = \"w\"\n");
        assert!(
            e.contains(":9: `array.ula.axis` = \"w\"") && e.contains("\"x\", \"y\", \"z\""),
            "{e}"
        );
        let e =
            err("[array.ula]\nelements = 2\nspacing_m = 0.06\n[array.errors]\ngain_db = [1.0]\n");
        assert!(
            e.contains(":10: `array.errors.gain_db` = a list of 1") && e.contains("2 values"),
            "{e}"
        );
    }

    #[test]
    fn unknown_and_missing_keys_name_the_line() {
        let e = err("[array.ula]\nelements = 4\nspacing_wavelengths = 0.5\nspcing = 1\n");
        assert!(
            e.starts_with("t.toml:9:") && e.contains("unknown field `spcing`"),
            "{e}"
        );
        let e = err("[array.ula]\nspacing_wavelengths = 0.5\n");
        assert!(e.contains("missing field `elements`"), "{e}");
        let text =
            "name = \"t\"\ndescription = \"d\"\ncolour = \"red\"\n[array]\ncarrier_hz = 2.4e9\n";
        let e = parse_airframe_array(text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.toml:3:") && e.contains("unknown field `colour`"),
            "{e}"
        );
        let e = parse_airframe_array("name = \"t\"\ndescription = \"d\"\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing field `array`"), "{e}");
    }

    #[test]
    fn exclusive_choices_are_enforced() {
        let e = err("[array.ula]\nelements = 4\nspacing_m = 0.06\nspacing_wavelengths = 0.5\n");
        assert!(e.contains(":9: in `array.ula`: give exactly one of `spacing_m`, `spacing_wavelengths`; several"), "{e}");
        let e = err("[array.ula]\nelements = 4\n");
        assert!(
            e.starts_with("t.toml:6: in `array.ula`: give exactly one of")
                && e.contains("none is given"),
            "{e}"
        );
        let e = err("");
        assert!(
            e.starts_with("t.toml:4: in `array`: give exactly one layout table")
                && e.contains("none"),
            "{e}"
        );
        let e = err(
            "[array.ula]\nelements = 4\nspacing_m = 0.06\n[array.uca]\nelements = 4\nradius_m = 0.1\n",
        );
        assert!(e.contains("several are given"), "{e}");
        let e =
            err("[array.ula]\nelements = 2\nspacing_m = 0.06\n[array.errors]\ngain_std_db = 1.0\n");
        assert!(e.contains("`seed`"), "{e}");
    }

    #[test]
    fn the_vehicle_section_is_accepted_and_ignored() {
        let text = "name = \"t\"\ndescription = \"d\"\n[array]\ncarrier_hz = 2.4e9\n[array.ula]\nelements = 2\nspacing_m = 0.06\n\n[vehicle]\nmass_kg = 1.5\n[vehicle.battery]\ncells = 4\n";
        assert_eq!(parse_airframe_array(text, "x.toml").unwrap().len(), 2);
    }

    #[test]
    fn a_missing_file_is_an_io_error_naming_it() {
        let e = load_airframe_array(Path::new("/nonexistent/af.toml")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Io { file, .. } if file == "/nonexistent/af.toml"),
            "{e}"
        );
    }

    fn shipped(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/airframes")
            .join(name)
    }

    #[test]
    fn shipped_default_airframe_equals_the_code_default() {
        let file = load_airframe_array(&shipped("default.toml")).unwrap();
        let code = ArrayGeometry::default_airframe();
        assert_eq!(file.len(), 16);
        assert_eq!(file.freq_hz, code.freq_hz);
        for (f, c) in file.elements.iter().zip(&code.elements) {
            assert!(
                (f.pos_m - c.pos_m).norm() < 1e-12,
                "{:?} vs {:?}",
                f.pos_m,
                c.pos_m
            );
            assert_eq!((f.gain, f.phase_rad), (c.gain, c.phase_rad));
        }
    }

    #[test]
    fn shipped_paper_airframe_is_the_four_element_ula() {
        let a = load_airframe_array(&shipped("paper-table1.toml")).unwrap();
        assert_eq!(a.len(), 4);
        assert_eq!(a.freq_hz, 2.4e9);
        for k in 1..4 {
            let d = a.elements[k].pos_m - a.elements[k - 1].pos_m;
            assert!((d - Vector3::new(0.0, LAMBDA / 2.0, 0.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn every_shipped_airframe_has_a_valid_array() {
        let dir = shipped("");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                load_airframe_array(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2);
    }
}
