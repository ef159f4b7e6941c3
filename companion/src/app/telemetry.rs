//! `--telemetry DIR`: one JSON line per processed array frame (`frames.jsonl`) and one
//! MUSIC spectrum with the leader's beam cuts (`spectrum.json`), as v4-contracts.md
//! describes; the scenario report reads them.

use std::fs::File;
use std::io::{LineWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::df::mvdr::gain_db;
use crate::df::{BeamPattern, CVector, Estimator, HermitianEigen, Music2d, MusicConfig};
use crate::guidance::SeparationShift;
use rf_model::{ArrayGeometry, Direction};

/// One source in a frame line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SourceRecord {
    pub az_deg: f64,
    pub el_deg: f64,
    pub power_dbm: f64,
}

/// The leader in a frame line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LeaderRecord {
    /// Body frame.
    pub az_deg: f64,
    pub el_deg: f64,
    /// Rotated into NED by the vehicle's attitude at the frame.
    pub az_ned_deg: Option<f64>,
    pub el_ned_deg: Option<f64>,
    pub ifc: String,
    pub sinr_db: f64,
    pub correlation: f64,
    /// Which estimator gave the direction (`"code-aided"`, `"code-aided-two-ray"` or `"music"`).
    pub estimator: Estimator,
    /// The direction's standard deviations from the Fisher information, degrees
    /// (body frame; null when the array cannot see that angle).
    pub az_std_deg: f64,
    pub el_std_deg: f64,
    /// Range the guidance took for this fix (RSSI / GPS fusion), m; none when the
    /// fix was not used (gated, or no leader track yet).
    pub range_m: Option<f64>,
}

/// One line of frames.jsonl.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameRecord {
    pub t_s: f64,
    pub seq: u32,
    pub latency_us: u64,
    pub num_sources: usize,
    pub sources: Vec<SourceRecord>,
    pub leader: Option<LeaderRecord>,
    pub expected_ifc: Option<String>,
    pub state: &'static str,
    pub guidance: &'static str,
    /// Where the last setpoint's relative vector came from: "doa" (array fused with
    /// GPS), "gps", "gps-fallback" (the array's fixes refused as inconsistent);
    /// none before the first.
    pub fusion: Option<&'static str>,
    pub setpoint: bool,
    /// The separation guard's move of the last setpoint; absent when it did not
    /// move it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub separation: Option<SeparationShift>,
    pub ifc: String,
}

/// spectrum.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpectrumRecord {
    pub t_s: f64,
    pub az_deg: Vec<f64>,
    pub el_deg: Vec<f64>,
    /// `[el row][az column]`.
    pub music_db: Vec<Vec<f64>>,
    pub sources: Vec<SourceRecord>,
    pub leader_index: usize,
    /// The leader beam's gain per azimuth degree at the leader's elevation, dB
    /// relative to the look direction (as every beam field here).
    pub beam_az_cut_db: Vec<f64>,
    /// Per elevation degree (−90..=90) at the leader's azimuth.
    pub beam_el_cut_db: Vec<f64>,
    /// The gain at each source's estimated direction, in `sources` order: 0 at the
    /// leader, the null depth at the others.
    pub beam_at_sources_db: Vec<f64>,
    /// The pattern over azimuth along the sources' elevations: every azimuth degree
    /// plus each source's own azimuth, the elevation interpolated linearly (around the
    /// circle) between the neighbouring sources' so that the cut passes through
    /// every source (a cut at one elevation misses a null a degree above or below).
    pub beam_track_az_deg: Vec<f64>,
    pub beam_track_el_deg: Vec<f64>,
    pub beam_track_db: Vec<f64>,
}

/// Why telemetry could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    #[error("telemetry {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("telemetry spectrum: {0}")]
    Df(#[from] crate::df::DfError),
}

/// The writer of `DIR/frames.jsonl` and `DIR/spectrum.json`.
pub struct Telemetry {
    dir: PathBuf,
    frames: LineWriter<File>,
    spectrum_at_s: f64,
    spectrum_written: bool,
}

impl Telemetry {
    /// Create DIR (and parents) and a new frames.jsonl. A frames.jsonl left by an
    /// earlier run is never truncated: it is renamed to `frames.jsonl.N`, N the
    /// first number not taken (so `frames.jsonl` is always this run's, and every
    /// earlier run is kept).
    pub fn create(dir: &Path, spectrum_at_s: f64) -> Result<Self, TelemetryError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TelemetryError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join("frames.jsonl");
        if std::fs::metadata(&path).is_ok_and(|m| m.len() > 0) {
            let kept = (1u32..)
                .map(|n| dir.join(format!("frames.jsonl.{n}")))
                .find(|p| !p.exists())
                .unwrap_or_else(|| dir.join("frames.jsonl.old"));
            std::fs::rename(&path, &kept).map_err(io(&path))?;
            tracing::info!(
                "telemetry: the earlier run's frames.jsonl kept as {}",
                kept.display()
            );
        }
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            frames: LineWriter::new(f),
            spectrum_at_s,
            spectrum_written: false,
        })
    }

    /// Append one frame line (a whole line per write, so a killed process leaves
    /// complete lines).
    pub fn frame(&mut self, rec: &FrameRecord) -> Result<(), TelemetryError> {
        let mut line = serde_json::to_vec(rec).map_err(|e| TelemetryError::Io {
            path: self.dir.join("frames.jsonl"),
            source: e.into(),
        })?;
        line.push(b'\n');
        self.frames
            .write_all(&line)
            .map_err(|source| TelemetryError::Io {
                path: self.dir.join("frames.jsonl"),
                source,
            })
    }

    /// Whether a frame at `t_s` with a leader should produce spectrum.json.
    pub fn wants_spectrum(&self, t_s: f64) -> bool {
        !self.spectrum_written && t_s >= self.spectrum_at_s
    }

    /// Write spectrum.json (once).
    pub fn spectrum(&mut self, rec: &SpectrumRecord) -> Result<(), TelemetryError> {
        let path = self.dir.join("spectrum.json");
        let tmp = self.dir.join("spectrum.json.tmp");
        let text = serde_json::to_vec(rec).map_err(|e| TelemetryError::Io {
            path: path.clone(),
            source: e.into(),
        })?;
        std::fs::write(&tmp, text)
            .and_then(|_| std::fs::rename(&tmp, &path))
            .map_err(|source| TelemetryError::Io { path, source })?;
        self.spectrum_written = true;
        Ok(())
    }

    /// Flush what is buffered.
    pub fn flush(&mut self) {
        let _ = self.frames.flush();
    }
}

/// The spectrum of one frame on the contract's grid (azimuth 0..360 step 1°,
/// elevation −90..90 step 2°) and the leader beam's cuts through the leader.
pub fn spectrum_record(
    geometry: &ArrayGeometry,
    covariance: &crate::df::CMatrix,
    signal_dim: usize,
    t_s: f64,
    sources: Vec<SourceRecord>,
    leader_index: usize,
    leader_weights: &CVector,
) -> Result<SpectrumRecord, TelemetryError> {
    let cfg = MusicConfig {
        az_min_deg: 0.0,
        az_max_deg: 360.0,
        el_min_deg: -90.0,
        el_max_deg: 90.0,
        az_step_deg: 1.0,
        el_step_deg: 2.0,
        ..MusicConfig::default()
    };
    let mut music = Music2d::new(geometry, cfg)?;
    let eig = HermitianEigen::new(covariance)?;
    let p = signal_dim.clamp(1, geometry.len().saturating_sub(1).max(1));
    let es = eig.vectors.columns(0, p).into_owned();
    let flat = music.grid_spectrum_db(&es);
    let (az, el) = music.grid_axes();
    let (az, el) = (az.to_vec(), el.to_vec());
    let music_db = flat.chunks(az.len()).map(|row| row.to_vec()).collect();
    let leader = sources.get(leader_index).copied();
    let (laz, lel) = leader.map_or((0.0, 0.0), |s| (s.az_deg, s.el_deg));
    // 0 dB at the look direction: LCMV gives it unit gain already; dividing makes it
    // exact and holds for any weights passed in.
    let look_db = gain_db(
        leader_weights,
        &geometry.steering(&Direction::new(laz, lel)),
    );
    let rel = |v: Vec<f64>| v.into_iter().map(|g| g - look_db).collect::<Vec<_>>();
    let az_cut = BeamPattern::azimuth_cut(geometry, leader_weights, lel, 1.0);
    let el_cut = BeamPattern::elevation_cut(geometry, leader_weights, laz, 1.0);
    let at = |az: f64, el: f64| {
        gain_db(leader_weights, &geometry.steering(&Direction::new(az, el))) - look_db
    };
    let beam_at_sources_db = sources.iter().map(|s| at(s.az_deg, s.el_deg)).collect();
    let (track_az, track_el) = source_track(&sources);
    let beam_track_db = track_az
        .iter()
        .zip(&track_el)
        .map(|(&a, &e)| at(a, e))
        .collect();
    Ok(SpectrumRecord {
        t_s,
        az_deg: az,
        el_deg: el,
        music_db,
        sources,
        leader_index,
        beam_az_cut_db: rel(az_cut.gain_db.into_iter().next().unwrap_or_default()),
        beam_el_cut_db: rel(el_cut.gain_db.into_iter().flatten().collect()),
        beam_at_sources_db,
        beam_track_az_deg: track_az,
        beam_track_el_deg: track_el,
        beam_track_db,
    })
}

/// Azimuths 0..360 every degree plus each source's, sorted, with elevations linear in
/// azimuth between consecutive sources (around the circle; the one source's elevation
/// everywhere when there is one; the horizon when there are none).
fn source_track(sources: &[SourceRecord]) -> (Vec<f64>, Vec<f64>) {
    let mut pts: Vec<(f64, f64)> = sources
        .iter()
        .filter(|s| s.az_deg.is_finite() && s.el_deg.is_finite())
        .map(|s| (s.az_deg.rem_euclid(360.0), s.el_deg))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut az: Vec<f64> = (0..360).map(f64::from).collect();
    az.extend(pts.iter().map(|p| p.0));
    az.sort_by(f64::total_cmp);
    az.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let el = az
        .iter()
        .map(|&a| {
            // A source's own azimuth gets its own elevation exactly.
            if let Some(p) = pts.iter().find(|p| (p.0 - a).abs() < 1e-9) {
                return p.1;
            }
            match pts.len() {
                0 => 0.0,
                1 => pts[0].1,
                n => {
                    // The source before `a` (cyclically) and the next one after it.
                    let i = pts.iter().rposition(|p| p.0 <= a).unwrap_or(n - 1);
                    let (a0, e0) = pts[i];
                    let (a1, e1) = pts[(i + 1) % n];
                    let span = (a1 - a0).rem_euclid(360.0);
                    if span < 1e-9 {
                        e0
                    } else {
                        e0 + (e1 - e0) * (a - a0).rem_euclid(360.0) / span
                    }
                }
            }
        })
        .collect();
    (az, el)
}
