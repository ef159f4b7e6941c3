//! Offline direction finding: the per-frame pipeline run block by block over a SigMF
//! recording (`companion doa`). The recording is streamed, so its length is bounded
//! by the disk, not by memory.

use crate::df::{DfConfig, DfError, DfPipeline, Estimator, FrameResult};
use rf_model::ArrayGeometry;
use rf_model::sigmf::{SigmfError, SigmfReader};
use std::io::Write;
use std::path::Path;

/// Why the offline run could not go on.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The recording could not be opened or read.
    #[error(transparent)]
    Sigmf(#[from] SigmfError),
    /// The pipeline refused its configuration or the array.
    #[error("direction finding: {0}")]
    Df(#[from] DfError),
    /// The recording has no element geometry and no airframe array was given.
    #[error(
        "{file}: the recording has no spatial:element_geometry; give --airframe FILE with an [array] section"
    )]
    NoArray { file: String },
    /// The recording's channel count does not match the airframe's array.
    #[error(
        "{file}: core:num_channels is {channels} but the airframe's array has {elements} elements"
    )]
    ChannelMismatch {
        file: String,
        channels: usize,
        elements: usize,
    },
    /// Writing the results failed (e.g. a closed pipe).
    #[error("writing the results: {0}")]
    Output(#[from] std::io::Error),
}

/// Where the array came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArraySource {
    /// The recording's `spatial:element_geometry` (it overrides the airframe's).
    Recording,
    /// The airframe file's `[array]`.
    Airframe,
}

/// What a whole run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStats {
    /// Blocks processed.
    pub blocks: u64,
    /// Blocks the pipeline refused (each reported in the output).
    pub refused: u64,
    /// Blocks in which the expected leader was named.
    pub leader_blocks: u64,
    /// Snapshots at the end of the recording too few to form a block, skipped.
    pub tail_skipped: u64,
}

/// One output line.
#[derive(Debug, serde::Serialize)]
struct Line<'a> {
    sample_start: u64,
    #[serde(flatten)]
    result: &'a FrameResult,
}

/// One refused block.
#[derive(Debug, serde::Serialize)]
struct ErrorLine {
    sample_start: u64,
    error: String,
}

/// Options of an offline run.
#[derive(Debug, Clone)]
pub struct OfflineOptions {
    /// Snapshots per block.
    pub block: usize,
    /// Pipeline settings. `samples_per_chip` is replaced by the recording's when it
    /// states its chip rate and `chip_rate_hz` is `None`.
    pub df: DfConfig,
    /// IFC chip rate, chips/s, overriding the recording's.
    pub chip_rate_hz: Option<f64>,
    /// JSON lines (the format of docs/conventions.md) instead of text.
    pub json: bool,
}

/// Open a recording and choose its array: the recording's element geometry if it has
/// one, otherwise the airframe's.
pub fn open_recording(
    path: &Path,
    airframe_array: Option<ArrayGeometry>,
) -> Result<(SigmfReader, ArrayGeometry, ArraySource), OfflineError> {
    // Non-finite samples reach the pipeline, which refuses that block only.
    let reader = SigmfReader::open(path)?.allow_non_finite();
    let file = reader.meta_path().display().to_string();
    let channels = reader.meta().num_channels;
    let (array, source) = match (reader.array_geometry()?, airframe_array) {
        (Some(a), _) => (a, ArraySource::Recording),
        (None, Some(a)) => (a, ArraySource::Airframe),
        (None, None) => return Err(OfflineError::NoArray { file }),
    };
    if array.len() != channels {
        return Err(OfflineError::ChannelMismatch {
            file,
            channels,
            elements: array.len(),
        });
    }
    Ok((reader, array, source))
}

/// Run the pipeline over every block of `reader`, writing one line per block to `out`.
pub fn run(
    reader: &mut SigmfReader,
    array: &ArrayGeometry,
    opts: &OfflineOptions,
    out: &mut impl Write,
) -> Result<RunStats, OfflineError> {
    let mut df = opts.df;
    let sample_rate = reader.meta().sample_rate_hz;
    if let Some(chip_rate) = opts.chip_rate_hz.or(reader.meta().ifc_chip_rate_hz) {
        df.samples_per_chip = sample_rate / chip_rate;
    }
    let mut pipeline = DfPipeline::new(array, df)?;
    let mut stats = RunStats::default();
    let block = opts.block.max(1);
    loop {
        let sample_start = reader.position();
        let Some(x) = reader.read_block(block)? else {
            break;
        };
        if x.ncols() < block && sample_start > 0 {
            stats.tail_skipped = x.ncols() as u64;
            break;
        }
        stats.blocks += 1;
        match pipeline.process(&x) {
            Ok(result) => {
                if result.leader.is_some() {
                    stats.leader_blocks += 1;
                }
                if opts.json {
                    json_line(
                        out,
                        &Line {
                            sample_start,
                            result: &result,
                        },
                    )?;
                } else {
                    writeln!(
                        out,
                        "{}",
                        text_line(sample_start, &result, df.expected_ifc.is_some())
                    )?;
                }
            }
            Err(e) => {
                stats.refused += 1;
                if opts.json {
                    json_line(
                        out,
                        &ErrorLine {
                            sample_start,
                            error: e.to_string(),
                        },
                    )?;
                } else {
                    writeln!(out, "sample {sample_start:>10}: refused: {e}")?;
                }
            }
        }
    }
    out.flush()?;
    Ok(stats)
}

fn estimator_name(e: Estimator) -> &'static str {
    match e {
        Estimator::CodeAided => "code-aided",
        Estimator::CodeAidedTwoRay => "code-aided-two-ray",
        Estimator::Music => "music",
    }
}

fn json_line(out: &mut impl Write, value: &impl serde::Serialize) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, value).map_err(std::io::Error::from)?;
    writeln!(out)
}

fn text_line(sample_start: u64, r: &FrameResult, expected: bool) -> String {
    let mut s = format!("sample {sample_start:>10}: {} source(s)", r.num_sources);
    for src in &r.sources {
        s += &format!(
            "  az {:7.2}° el {:6.2}° ({:5.1} dB, {:6.1} dBm)",
            src.dir.az_deg, src.dir.el_deg, src.spectrum_db, src.power_dbm
        );
    }
    match &r.leader {
        Some(l) => {
            s += &format!(
                "  | leader IFC {} at az {:.2}° ± {:.2}° el {:.2}° ± {:.2}° ({}): ρ {:.3}, SINR {:.1} dB, confidence {:.2}",
                l.ifc,
                l.dir.az_deg,
                l.az_std_deg,
                l.dir.el_deg,
                l.el_std_deg,
                estimator_name(l.estimator),
                l.correlation,
                l.sinr_db,
                l.confidence
            );
            if !r.beacons.is_empty() {
                s += &format!(", {} beacon(s) by code", r.beacons.len());
            }
        }
        None if !expected => {}
        None => s += "  | no leader",
    }
    s
}
