//! The report a user reads: `summary.json` (schema in sitl-bridge/README.md
//! "Scenario report") and `summary.md` (a table per vehicle, the ratio to the
//! baseline, the plots linked).
//!
//! Everything outside `run` depends only on the scenario and its seed, so a
//! lockstep run repeats it exactly; `run` holds what the machine decides
//! (wall time, speed, the build).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::metrics::{Latency, Separation, VehicleMetrics};

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: ScenarioInfo,
    /// Simulated time flown, s.
    pub sim_time_s: f64,
    /// Guidance the companions flew: "doa" or "gps-only".
    pub guidance: String,
    pub vehicles: Vec<VehicleMetrics>,
    /// True separation over the whole flight: the closest pass and the near misses
    /// (pairs below the scenario's `min_separation_m`).
    #[serde(default)]
    pub separation: Option<Separation>,
    /// The same scenario flown with `gps-only` guidance (`--baseline`).
    pub baseline: Option<Baseline>,
    /// Per follower: rms_offset_error_m / the baseline's (with `--baseline`).
    pub ratio_to_baseline: Vec<Ratio>,
    /// Plots written beside the summary (file names).
    pub plots: Vec<String>,
    /// What varies from run to run of the same scenario and seed.
    pub run: RunInfo,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioInfo {
    pub name: String,
    pub description: String,
    pub file: String,
    pub seed: u64,
    pub duration_s: f64,
    pub settle_s: f64,
    pub vehicles: usize,
    pub airframe: String,
    pub gps: String,
    pub min_separation_m: f64,
    pub rf_frame_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    pub guidance: String,
    pub sim_time_s: f64,
    pub vehicles: Vec<VehicleMetrics>,
    #[serde(default)]
    pub separation: Option<Separation>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ratio {
    pub vehicle: usize,
    pub rms_offset_error_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// "lockstep" or "realtime".
    pub clock: String,
    /// Wall-clock length of the run (the flown scenario, not the baseline), s.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second.
    pub speed_factor: f64,
    /// `git describe --always --dirty` of the checkout, if available.
    pub git_describe: Option<String>,
    /// Frames through the bridge's MAVLink ports, the rejected ones, and
    /// lockstep acks that timed out.
    pub frames_in: u64,
    pub frames_out: u64,
    pub bad_frames: u64,
    pub baseline_wall_time_s: Option<f64>,
    /// Per vehicle: frame decoded → setpoint written inside the companion.
    pub latency: Vec<Latency>,
}

/// Per-vehicle ratio of the DoA run's RMS offset error to the baseline's.
pub fn ratios(doa: &[VehicleMetrics], base: &[VehicleMetrics]) -> Vec<Ratio> {
    doa.iter()
        .filter(|v| v.rms_offset_error_m.is_some())
        .map(|v| Ratio {
            vehicle: v.vehicle,
            rms_offset_error_m: match (
                v.rms_offset_error_m,
                base.get(v.vehicle).and_then(|b| b.rms_offset_error_m),
            ) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            },
        })
        .collect()
}

/// The report could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {message}")]
pub struct ReportError {
    pub path: PathBuf,
    pub message: String,
}

impl Summary {
    /// Writes `summary.json` and `summary.md` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), ReportError> {
        let json_path = dir.join("summary.json");
        let json = serde_json::to_string_pretty(self).map_err(|e| ReportError {
            path: json_path.clone(),
            message: e.to_string(),
        })?;
        write_file(&json_path, &(json + "\n"))?;
        write_file(&dir.join("summary.md"), &self.markdown())
    }

    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|e| ReportError {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text).map_err(|e| ReportError {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The Markdown report.
    pub fn markdown(&self) -> String {
        let s = &self.scenario;
        let mut md = String::new();
        let _ = writeln!(md, "# Scenario `{}`\n", s.name);
        let _ = writeln!(md, "{}\n", s.description);
        let _ = writeln!(
            md,
            "{} vehicles, airframe `{}`, GPS `{}`, seed {}, {:.1} s simulated ({} clock, {:.1} s wall, {:.2}× real time); \
             figures from t = {:.0} s on the true simulated state. Guidance: `{}`.\n",
            s.vehicles,
            s.airframe,
            s.gps,
            s.seed,
            self.sim_time_s,
            self.run.clock,
            self.run.wall_time_s,
            self.run.speed_factor,
            s.settle_s,
            self.guidance
        );
        if let Some(sep) = &self.separation {
            md.push_str(&separation_md(sep, &self.guidance));
        }
        if let Some(sep) = self.baseline.as_ref().and_then(|b| b.separation.as_ref()) {
            md.push_str(&separation_md(sep, "gps-only baseline"));
        }
        md.push('\n');
        md.push_str(&table(&self.vehicles, &self.run.latency));
        if let Some(b) = &self.baseline {
            let _ = writeln!(md, "\n## Baseline (`{}` guidance)\n", b.guidance);
            md.push_str(&table(&b.vehicles, &[]));
            let _ = writeln!(
                md,
                "\n## Ratio to the baseline (RMS offset error, DoA ÷ gps-only)\n"
            );
            let _ = writeln!(md, "| vehicle | ratio |\n|---|---|");
            for r in &self.ratio_to_baseline {
                let _ = writeln!(md, "| {} | {} |", r.vehicle, opt(r.rms_offset_error_m, 2));
            }
        }
        if !self.plots.is_empty() {
            let _ = writeln!(md, "\n## Plots\n");
            for p in self.plots.iter().filter(|p| p.ends_with(".png")) {
                let title = p.trim_end_matches(".png").replace('_', " ");
                let _ = writeln!(
                    md,
                    "![{title}]({p}) ([SVG]({}))\n",
                    p.replace(".png", ".svg")
                );
            }
        }
        let _ = writeln!(
            md,
            "\nTelemetry logs (`.tlog`) in `tlogs/`; each companion's `frames.jsonl` and \
             `spectrum.json` in `companions/<vehicle>/`."
        );
        md
    }
}

/// The closest pass and the near misses, one paragraph (the report's first figure).
fn separation_md(sep: &Separation, what: &str) -> String {
    let mut md = String::new();
    let closest = sep.closest.map_or_else(
        || "no pair to measure".to_string(),
        |c| {
            format!(
                "closest pass **{:.2} m** (vehicles {} and {} at t = {:.1} s)",
                c.distance_m, c.vehicles[0], c.vehicles[1], c.t_s
            )
        },
    );
    let verdict = if sep.near_misses.is_empty() {
        "none below".to_string()
    } else {
        format!(
            "**{} near misses** below ({} pairs, {:.1} s pair-time)",
            sep.near_misses.len(),
            sep.near_miss_pairs,
            sep.time_below_s
        )
    };
    let _ = writeln!(
        md,
        "- Separation in truth, whole flight (`{what}`): {closest}; {verdict} min_separation_m = {} m.",
        sep.min_separation_m
    );
    for m in sep.near_misses.iter().take(5) {
        let _ = writeln!(
            md,
            "  - vehicles {} and {}: {:.2} m at t = {:.1} s (below from {:.1} to {:.1} s)",
            m.vehicles[0], m.vehicles[1], m.distance_m, m.t_s, m.from_s, m.to_s
        );
    }
    if sep.near_misses.len() > 5 {
        let _ = writeln!(
            md,
            "  - … {} more in summary.json",
            sep.near_misses.len() - 5
        );
    }
    md
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
}

fn table(vs: &[VehicleMetrics], lat: &[Latency]) -> String {
    let mut md = String::from(
        "| vehicle | IFC | leader | RMS offset err (m) | max (m) | az err (°) | el err (°) | DoA err (°) | leader id | min sep (m) | setpoints (Hz) | latency p50/p99 (µs) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for v in vs {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            v.vehicle,
            v.ifc,
            v.leader.map_or_else(|| "–".to_string(), |l| l.to_string()),
            opt(v.rms_offset_error_m, 3),
            opt(v.max_offset_error_m, 3),
            opt(v.az_err_deg, 2),
            opt(v.el_err_deg, 2),
            opt(v.doa_err_deg, 2),
            v.leader_id_rate
                .map_or_else(|| "–".to_string(), |r| format!("{:.1} %", 100.0 * r)),
            opt(v.min_separation_m, 2),
            opt(v.setpoint_rate_hz, 1),
            match lat
                .iter()
                .find(|l| l.vehicle == v.vehicle)
                .map_or((None, None), |l| (l.latency_p50_us, l.latency_p99_us))
            {
                (Some(a), Some(b)) => format!("{a} / {b}"),
                _ => "–".to_string(),
            }
        );
    }
    md
}

fn write_file(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|e| ReportError {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// `git describe --always --dirty` of the working directory's checkout.
pub fn git_describe() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["describe", "--always", "--dirty"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}
