//! The report's pictures, PNG and SVG, drawn with `plotters`: trajectories
//! seen from above (paper fig. 10/17), offset error over time, a companion's
//! MUSIC spectrum over azimuth–elevation and its azimuth cut (fig. 7a/7b/12),
//! its MVDR beam pattern in polar form and in dB (fig. 8/9/13–16).
//!
//! Text is drawn with a font built into the binary (DejaVu Sans Mono, in
//! sitl-bridge/assets/fonts/), so no system font and no network are needed.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::Deserialize;

use super::metrics::{Trace, offset_error};

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSansMono.ttf");

fn register_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| "the built-in font cannot be read".to_string())
    })
    .clone()
}

/// A companion's `spectrum.json` (v4 contract).
#[derive(Debug, Clone, Deserialize)]
pub struct Spectrum {
    pub t_s: f64,
    pub az_deg: Vec<f64>,
    pub el_deg: Vec<f64>,
    /// Rows by elevation, columns by azimuth, dB.
    pub music_db: Vec<Vec<f64>>,
    #[serde(default)]
    pub sources: Vec<SpectrumSource>,
    #[serde(default)]
    pub leader_index: Option<usize>,
    /// MVDR pattern (dB) per azimuth degree at the leader's elevation.
    pub beam_az_cut_db: Vec<f64>,
    #[serde(default)]
    pub beam_el_cut_db: Vec<f64>,
    /// The beam's gain at each source's estimated direction, dB (0 at the leader).
    #[serde(default)]
    pub beam_at_sources_db: Vec<f64>,
    /// The pattern along the sources' elevations (through every source), dB.
    #[serde(default)]
    pub beam_track_az_deg: Vec<f64>,
    #[serde(default)]
    pub beam_track_db: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct SpectrumSource {
    pub az_deg: f64,
    pub el_deg: f64,
}

impl Spectrum {
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let s: Spectrum =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let rows_ok = s.music_db.len() == s.el_deg.len()
            && s.music_db.iter().all(|r| r.len() == s.az_deg.len());
        if !rows_ok || s.az_deg.is_empty() || s.el_deg.is_empty() {
            return Err(format!(
                "{}: music_db is not {} elevation rows of {} azimuth columns",
                path.display(),
                s.el_deg.len(),
                s.az_deg.len()
            ));
        }
        Ok(s)
    }

    /// The MUSIC row nearest the leader's elevation (or the strongest row).
    pub fn az_cut_db(&self) -> Vec<f64> {
        let el = self
            .leader_index
            .and_then(|i| self.sources.get(i))
            .map(|s| s.el_deg)
            .unwrap_or(0.0);
        let row = self
            .el_deg
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - el).abs().total_cmp(&(b.1 - el).abs()))
            .map_or(0, |(i, _)| i);
        self.music_db[row].clone()
    }
}

/// One follower's leader beam as the beam plots draw it.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamCurve {
    pub name: String,
    /// Azimuths (deg, body) and the gain there, dB relative to the look direction.
    pub az_deg: Vec<f64>,
    pub gain_db: Vec<f64>,
    /// The leader's estimated azimuth (the look direction).
    pub leader_az_deg: Option<f64>,
    /// The other sources MUSIC estimated: azimuth and the beam's gain at their
    /// estimated direction, dB.
    pub estimated: Vec<(f64, f64)>,
    /// The scenario's interferers' true azimuths in the body frame at that time.
    pub truth_az_deg: Vec<f64>,
}

impl Spectrum {
    /// This spectrum's beam: the cut through every source when the companion wrote
    /// one, else the cut at the leader's elevation (older files).
    pub fn beam_curve(&self, name: String, truth_az_deg: Vec<f64>) -> BeamCurve {
        let (az_deg, gain_db) = if !self.beam_track_db.is_empty()
            && self.beam_track_db.len() == self.beam_track_az_deg.len()
        {
            (self.beam_track_az_deg.clone(), self.beam_track_db.clone())
        } else {
            let step = 360.0 / self.beam_az_cut_db.len().max(1) as f64;
            (
                (0..self.beam_az_cut_db.len())
                    .map(|i| i as f64 * step)
                    .collect(),
                self.beam_az_cut_db.clone(),
            )
        };
        let estimated = self
            .sources
            .iter()
            .zip(&self.beam_at_sources_db)
            .enumerate()
            .filter(|(i, _)| Some(*i) != self.leader_index)
            .map(|(_, (src, g))| (src.az_deg, *g))
            .collect();
        BeamCurve {
            name,
            az_deg,
            gain_db,
            leader_az_deg: self
                .leader_index
                .and_then(|i| self.sources.get(i))
                .map(|s| s.az_deg),
            estimated,
            truth_az_deg,
        }
    }
}

/// The true azimuths (deg, body frame, by the vehicle's heading) from vehicle `v` to
/// the scenario's interferers at the truth sample nearest `t_s` (moving interferers
/// placed from the swarm leader as the script places them).
pub fn true_interferers_az_deg(
    sc: &super::spec::Scenario,
    trace: &Trace,
    v: usize,
    t_s: f64,
) -> Vec<f64> {
    let Some(sample) = trace
        .samples
        .iter()
        .min_by(|a, b| (a.t_s - t_s).abs().total_cmp(&(b.t_s - t_s).abs()))
    else {
        return Vec::new();
    };
    let l = sc.swarm_leader().unwrap_or(0);
    let (Some(lp), Some(ly), Some(vp), Some(vy)) = (
        sample.pos_ned_m.get(l),
        sample.yaw_rad.get(l),
        sample.pos_ned_m.get(v),
        sample.yaw_rad.get(v),
    ) else {
        return Vec::new();
    };
    (0..sc.interferers.len())
        .map(|k| {
            let d = sc.interferer_pos_ned_m(k, lp, *ly) - vp;
            (d.y.atan2(d.x) - vy).to_degrees().rem_euclid(360.0)
        })
        .collect()
}

type DrawResult = Result<(), String>;

fn e2s<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Draws `$body` once to `<stem>.png` and once to `<stem>.svg` (plotters
/// backends are distinct types, so the body is expanded for each); yields the
/// file names.
macro_rules! render {
    ($dir:expr, $stem:expr, $size:expr, |$root:ident| $body:block) => {{
        register_font()?;
        let stem: &str = $stem;
        let png = $dir.join(format!("{stem}.png"));
        let svg = $dir.join(format!("{stem}.svg"));
        {
            let area = BitMapBackend::new(&png, $size).into_drawing_area();
            area.fill(&WHITE).map_err(e2s)?;
            let $root = &area;
            (|| -> DrawResult { $body })().map_err(|e| format!("{}: {e}", png.display()))?;
            area.present()
                .map_err(|e| format!("{}: {e:?}", png.display()))?;
        }
        {
            let area = SVGBackend::new(&svg, $size).into_drawing_area();
            area.fill(&WHITE).map_err(e2s)?;
            let $root = &area;
            (|| -> DrawResult { $body })().map_err(|e| format!("{}: {e}", svg.display()))?;
            area.present()
                .map_err(|e| format!("{}: {e:?}", svg.display()))?;
        }
        Ok(vec![format!("{stem}.png"), format!("{stem}.svg")])
    }};
}

/// A chart over body azimuth 0..360° with `y` on the vertical axis, its mesh drawn.
fn azimuth_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y: std::ops::Range<f64>,
    y_desc: &str,
) -> Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    String,
> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..360.0, y)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .x_desc("azimuth (deg, body)")
        .y_desc(y_desc)
        .draw()
        .map_err(e2s)?;
    Ok(chart)
}

/// The legend key of a series drawn in `col`: a short line.
fn legend_key(col: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
}

/// The series legend, on a white box with a black border.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(position)
        .draw()
        .map_err(e2s)
}

/// Legend-only entries for the beam plots' marks: estimated interferers, true
/// interferer directions and, when drawn, the look direction.
fn beam_mark_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate<From = (f64, f64)>>(
    chart: &mut ChartContext<'a, DB, CT>,
    look_direction: bool,
) -> Result<(), String> {
    chart
        .draw_series(std::iter::empty::<TriangleMarker<(f64, f64), i32>>())
        .map_err(e2s)?
        .label("estimated interferer (gain there)")
        .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, BLACK.filled()));
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(e2s)?
        .label("true interferer direction")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 7, y)], BLACK.stroke_width(1)));
    if look_direction {
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(e2s)?
            .label("look direction (leader, estimated)")
            .legend(|(x, y)| PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], BLACK));
    }
    Ok(())
}

fn color(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = (hi - lo).max(1.0);
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// Top view (east right, north up) of every vehicle's true path, waypoints marked.
pub fn trajectories(
    dir: &Path,
    trace: &Trace,
    waypoints_ne_m: &[(f64, f64)],
    title: &str,
) -> Result<Vec<String>, String> {
    if trace.samples.is_empty() {
        return Ok(Vec::new());
    }
    let n = trace.initial.len();
    let (mut e0, mut e1, mut n0, mut n1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &trace.samples {
        for p in &s.pos_ned_m {
            e0 = e0.min(p.y);
            e1 = e1.max(p.y);
            n0 = n0.min(p.x);
            n1 = n1.max(p.x);
        }
    }
    for (wn, we) in waypoints_ne_m {
        e0 = e0.min(*we);
        e1 = e1.max(*we);
        n0 = n0.min(*wn);
        n1 = n1.max(*wn);
    }
    // Equal scales on both axes.
    let half = 0.5 * (e1 - e0).max(n1 - n0).max(2.0) * 1.08;
    let (ec, nc) = (0.5 * (e0 + e1), 0.5 * (n0 + n1));
    let labels = n <= 16;
    render!(dir, "trajectories", (900, 900), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(ec - half..ec + half, nc - half..nc + half)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .draw()
            .map_err(e2s)?;
        for v in 0..n {
            let pts: Vec<(f64, f64)> = trace
                .samples
                .iter()
                .map(|s| (s.pos_ned_m[v].y, s.pos_ned_m[v].x))
                .collect();
            let c = color(v);
            let series = chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(e2s)?;
            if labels {
                series
                    .label(format!(
                        "vehicle {v} ({})",
                        trace.ifc.get(v).map_or("", String::as_str)
                    ))
                    .legend(legend_key(c));
            }
            if let Some(last) = pts.last() {
                chart
                    .draw_series(std::iter::once(Circle::new(*last, 4, c.filled())))
                    .map_err(e2s)?;
            }
        }
        if !waypoints_ne_m.is_empty() {
            chart
                .draw_series(
                    waypoints_ne_m
                        .iter()
                        .map(|(wn, we)| Cross::new((*we, *wn), 6, BLACK.stroke_width(2))),
                )
                .map_err(e2s)?
                .label("waypoints")
                .legend(|(x, y)| Cross::new((x + 9, y), 5, BLACK.stroke_width(2)));
        }
        if labels || !waypoints_ne_m.is_empty() {
            draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        }
        Ok(())
    })
}

/// Each follower's offset error (true state) over time.
pub fn offset_errors(dir: &Path, trace: &Trace, settle_s: f64) -> Result<Vec<String>, String> {
    let n = trace.initial.len();
    let formation = trace.formation_yaws();
    let series: Vec<(usize, Vec<(f64, f64)>)> = (0..n)
        .filter_map(|v| {
            let pts: Vec<(f64, f64)> = trace
                .samples
                .iter()
                .zip(&formation)
                .filter_map(|(s, fy)| {
                    let e = trace.expectation(v, s.t_s)?;
                    Some((s.t_s, offset_error(s, v, e, fy[v]?).norm()))
                })
                .collect();
            (!pts.is_empty()).then_some((v, pts))
        })
        .collect();
    if series.is_empty() {
        return Ok(Vec::new());
    }
    let t_end = trace.samples.last().map_or(1.0, |s| s.t_s).max(1.0);
    // The scale that shows the settled part; the take-off transient goes off the top.
    let settled_max = series
        .iter()
        .flat_map(|(_, p)| p.iter().filter(|(t, _)| *t >= settle_s).map(|(_, e)| *e))
        .fold(0.0f64, f64::max);
    let y_max = (settled_max * 1.5).max(0.2);
    let labels = series.len() <= 16;
    render!(dir, "offset_error", (1000, 500), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("offset error (true state)", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, 0.0..y_max)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("error (m)")
            .draw()
            .map_err(e2s)?;
        chart
            .draw_series(LineSeries::new(
                vec![(settle_s, 0.0), (settle_s, y_max)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(e2s)?;
        for (v, pts) in &series {
            let c = color(*v);
            let s = chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|(t, e)| (*t, e.min(y_max))),
                    c.stroke_width(2),
                ))
                .map_err(e2s)?;
            if labels {
                s.label(format!("vehicle {v}")).legend(legend_key(c));
            }
        }
        if labels {
            draw_legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        Ok(())
    })
}

/// The MUSIC pseudo-spectrum over azimuth–elevation as a heat map, the
/// estimated sources marked (the leader with a ring).
pub fn music_heatmap(
    dir: &Path,
    stem: &str,
    s: &Spectrum,
    who: &str,
) -> Result<Vec<String>, String> {
    let max = s
        .music_db
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .fold(f64::MIN, f64::max);
    let min = (max - 40.0).max(
        s.music_db
            .iter()
            .flatten()
            .copied()
            .filter(|x| x.is_finite())
            .fold(f64::MAX, f64::min),
    );
    let daz = if s.az_deg.len() > 1 {
        s.az_deg[1] - s.az_deg[0]
    } else {
        1.0
    };
    let del = if s.el_deg.len() > 1 {
        s.el_deg[1] - s.el_deg[0]
    } else {
        1.0
    };
    let (az0, az1) = (s.az_deg[0], s.az_deg[s.az_deg.len() - 1] + daz);
    let (el0, el1) = (
        s.el_deg[0] - 0.5 * del,
        s.el_deg[s.el_deg.len() - 1] + 0.5 * del,
    );
    let title = format!("MUSIC spectrum, {who}, t = {:.1} s", s.t_s);
    render!(dir, stem, (1000, 560), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(&title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(az0..az1, el0..el1)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("azimuth (deg, body)")
            .y_desc("elevation (deg)")
            .draw()
            .map_err(e2s)?;
        let cells = s.music_db.iter().enumerate().flat_map(|(r, row)| {
            let el = s.el_deg[r];
            row.iter().enumerate().map(move |(c, db)| {
                let az = s.az_deg[c];
                let f = ((db - min) / (max - min).max(1e-9)).clamp(0.0, 1.0);
                Rectangle::new(
                    [(az, el - 0.5 * del), (az + daz, el + 0.5 * del)],
                    ViridisRGB::get_color(f).filled(),
                )
            })
        });
        chart.draw_series(cells).map_err(e2s)?;
        chart
            .draw_series(s.sources.iter().enumerate().map(|(i, src)| {
                let style = if Some(i) == s.leader_index {
                    RED.stroke_width(3)
                } else {
                    WHITE.stroke_width(2)
                };
                Circle::new(
                    (src.az_deg, src.el_deg),
                    if Some(i) == s.leader_index { 9 } else { 6 },
                    style,
                )
            }))
            .map_err(e2s)?;
        Ok(())
    })
}

/// A curve over azimuth 0..360 (MUSIC cut, beam pattern in dB).
fn az_curve(
    dir: &Path,
    stem: &str,
    title: &str,
    y_desc: &str,
    curves: &[(String, Vec<f64>)],
    marks: &[f64],
) -> Result<Vec<String>, String> {
    let all: Vec<f64> = curves
        .iter()
        .flat_map(|(_, c)| c.iter().copied())
        .filter(|x| x.is_finite())
        .collect();
    if all.is_empty() {
        return Ok(Vec::new());
    }
    let hi = all.iter().copied().fold(f64::MIN, f64::max);
    let lo = all.iter().copied().fold(f64::MAX, f64::min).max(hi - 60.0);
    let (lo, hi) = padded(lo, hi);
    render!(dir, stem, (1000, 500), |root| {
        let mut chart = azimuth_chart(root, title, lo..hi, y_desc)?;
        for m in marks {
            chart
                .draw_series(LineSeries::new(
                    vec![(*m, lo), (*m, hi)],
                    BLACK.mix(0.3).stroke_width(1),
                ))
                .map_err(e2s)?;
        }
        for (k, (name, c)) in curves.iter().enumerate() {
            let col = color(k);
            let step = 360.0 / c.len().max(1) as f64;
            chart
                .draw_series(LineSeries::new(
                    c.iter()
                        .enumerate()
                        .map(|(i, y)| (i as f64 * step, y.max(lo))),
                    col.stroke_width(2),
                ))
                .map_err(e2s)?
                .label(name.clone())
                .legend(legend_key(col));
        }
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        Ok(())
    })
}

/// The MUSIC azimuth cut of one or more followers (paper fig. 7b/12).
pub fn music_az_cut(
    dir: &Path,
    curves: &[(String, Vec<f64>)],
    marks: &[f64],
) -> Result<Vec<String>, String> {
    az_curve(
        dir,
        "music_azimuth_cut",
        "MUSIC spectrum, azimuth cut at the leader's elevation",
        "pseudo-spectrum (dB)",
        curves,
        marks,
    )
}

/// Lowest gain the beam plots show, dB; deeper nulls sit on this floor.
const BEAM_FLOOR_DB: f64 = -60.0;

/// What the beam plots say under their title.
const BEAM_NOTE: &str = "0 dB = look direction (leader); nulls on the estimated interferers; \
                         above 0 dB: sidelobes where no power arrives (unconstrained)";

/// The MVDR/LCMV beam pattern in dB over azimuth (paper fig. 9/15/16): the
/// look direction solid, estimated interferers as triangles at their null depth,
/// true interferer directions dashed.
pub fn beam_db(dir: &Path, curves: &[BeamCurve]) -> Result<Vec<String>, String> {
    let all: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.gain_db.iter().copied())
        .filter(|x| x.is_finite())
        .collect();
    if all.is_empty() {
        return Ok(Vec::new());
    }
    let hi = all.iter().copied().fold(0.0f64, f64::max) + 3.0;
    let lo = BEAM_FLOOR_DB;
    render!(dir, "beam_pattern_db", (1000, 560), |root| {
        let (top, body) = root.split_vertically(30);
        top.draw(&Text::new(BEAM_NOTE, (60, 8), ("sans-serif", 14)))
            .map_err(e2s)?;
        let mut chart = azimuth_chart(
            &body,
            "leader beam pattern (LCMV) through the sources' elevations",
            lo..hi,
            "gain rel. look direction (dB)",
        )?;
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.0), (360.0, 0.0)],
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(e2s)?;
        for (k, c) in curves.iter().enumerate() {
            let col = color(k);
            if let Some(a) = c.leader_az_deg {
                chart
                    .draw_series(LineSeries::new(
                        vec![(a, lo), (a, hi)],
                        col.mix(0.6).stroke_width(1),
                    ))
                    .map_err(e2s)?;
            }
            for a in &c.truth_az_deg {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(*a, lo), (*a, hi)],
                        6,
                        4,
                        col.stroke_width(1),
                    ))
                    .map_err(e2s)?;
            }
            chart
                .draw_series(LineSeries::new(
                    c.az_deg
                        .iter()
                        .zip(&c.gain_db)
                        .map(|(a, g)| (*a, g.clamp(lo, hi))),
                    col.stroke_width(2),
                ))
                .map_err(e2s)?
                .label(c.name.clone())
                .legend(legend_key(col));
            chart
                .draw_series(
                    c.estimated
                        .iter()
                        .map(|(a, g)| TriangleMarker::new((*a, g.clamp(lo, hi)), 7, col.filled())),
                )
                .map_err(e2s)?;
            chart
                .draw_series(c.estimated.iter().map(|(a, g)| {
                    let label = if *g <= lo {
                        format!("< {lo:.0} dB")
                    } else {
                        format!("{g:.0} dB")
                    };
                    Text::new(
                        label,
                        (*a + 2.0, (g.clamp(lo, hi) + 6.0).min(hi)),
                        ("sans-serif", 13).into_font().color(&col),
                    )
                }))
                .map_err(e2s)?;
        }
        // Legend entries for the marks (drawn off the plot area).
        beam_mark_legend(&mut chart, true)?;
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// The same beams in polar form, radius = gain in dB above the floor (paper
/// fig. 8/13/14), with the same marks.
pub fn beam_polar(dir: &Path, curves: &[BeamCurve]) -> Result<Vec<String>, String> {
    if curves.iter().all(|c| c.gain_db.is_empty()) {
        return Ok(Vec::new());
    }
    const FLOOR_DB: f64 = -40.0;
    let peak = curves
        .iter()
        .flat_map(|c| c.gain_db.iter().copied())
        .filter(|x| x.is_finite())
        .fold(0.0f64, f64::max);
    let r_max = (peak - FLOOR_DB).max(1.0);
    let polar = |az_deg: f64, r: f64| {
        let a = az_deg.to_radians();
        (r * a.sin(), r * a.cos())
    };
    render!(dir, "beam_pattern_polar", (800, 860), |root| {
        let (top, body) = root.split_vertically(30);
        top.draw(&Text::new(
            "bold ring: 0 dB = look direction (dot); centre: -40 dB or deeper",
            (20, 8),
            ("sans-serif", 14),
        ))
        .map_err(e2s)?;
        let lim = r_max * 1.12;
        let mut chart = ChartBuilder::on(&body)
            .caption("leader beam pattern (polar, dB)", ("sans-serif", 22))
            .margin(20)
            .build_cartesian_2d(-lim..lim, -lim..lim)
            .map_err(e2s)?;
        // Rings every 10 dB and spokes every 30°; 0° (the body's nose) up,
        // clockwise as the azimuth convention; the 0 dB ring bold.
        for k in 1..=((r_max / 10.0).ceil() as usize) {
            let r = (k as f64 * 10.0).min(r_max);
            let ring: Vec<(f64, f64)> = (0..=360).map(|d| polar(d as f64, r)).collect();
            chart
                .draw_series(LineSeries::new(ring, BLACK.mix(0.2)))
                .map_err(e2s)?;
        }
        let ring0: Vec<(f64, f64)> = (0..=360).map(|d| polar(d as f64, -FLOOR_DB)).collect();
        chart
            .draw_series(LineSeries::new(ring0, BLACK.mix(0.7).stroke_width(2)))
            .map_err(e2s)?;
        for d in (0..360).step_by(30) {
            chart
                .draw_series(LineSeries::new(
                    vec![(0.0, 0.0), polar(d as f64, r_max)],
                    BLACK.mix(0.2),
                ))
                .map_err(e2s)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{d}°"),
                    polar(d as f64, 1.06 * r_max),
                    ("sans-serif", 13),
                )))
                .map_err(e2s)?;
        }
        for (k, c) in curves.iter().enumerate() {
            let col = color(k);
            for a in &c.truth_az_deg {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(0.0, 0.0), polar(*a, r_max)],
                        6,
                        4,
                        col.stroke_width(1),
                    ))
                    .map_err(e2s)?;
            }
            let mut pts: Vec<(f64, f64)> = c
                .az_deg
                .iter()
                .zip(&c.gain_db)
                .map(|(a, db)| polar(*a, (db - FLOOR_DB).max(0.0)))
                .collect();
            if let Some(first) = pts.first().copied() {
                pts.push(first);
            }
            chart
                .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                .map_err(e2s)?
                .label(c.name.clone())
                .legend(legend_key(col));
            chart
                .draw_series(c.estimated.iter().map(|(a, g)| {
                    TriangleMarker::new(polar(*a, (g - FLOOR_DB).max(0.0)), 7, col.filled())
                }))
                .map_err(e2s)?;
            chart
                .draw_series(
                    c.leader_az_deg
                        .map(|a| Circle::new(polar(a, -FLOOR_DB), 6, col.filled())),
                )
                .map_err(e2s)?;
            chart
                .draw_series(c.estimated.iter().map(|(a, g)| {
                    Text::new(
                        if *g <= FLOOR_DB {
                            format!("{a:.0}°: < {FLOOR_DB:.0} dB")
                        } else {
                            format!("{a:.0}°: {g:.0} dB")
                        },
                        polar(*a, 0.55 * r_max),
                        ("sans-serif", 13).into_font().color(&col),
                    )
                }))
                .map_err(e2s)?;
        }
        beam_mark_legend(&mut chart, false)?;
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}
