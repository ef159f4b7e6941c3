//! The per-frame direction-finding chain with preallocated buffers:
//! covariance → source count → 2-D MUSIC with refinement → source powers, and, when a
//! leader's code is expected, the code-aided leader (see [`super::coded`]): every
//! code of the family acquired, the present ones' signatures estimated jointly, the
//! leader's direction by the known-waveform ML estimator, its beam adapted to
//! everything but it. At a sample rate that is not a whole number of samples per
//! chip the leader is instead identified among the MUSIC sources by its code
//! (see [`super::identify`]).

use super::coded::{CodeAided, CodedBeacon};
use super::covariance::{CovarianceWorkspace, centro_symmetric_exchange, forward_backward};
use super::detect::{SourceCount, count_sources, max_resolvable};
use super::eig::HermitianEigen;
use super::identify::{
    CodeCorrelator, IdentifyConfig, LeaderEstimate, LeaderSearch, identify_with,
};
use super::music::{Music2d, MusicConfig};
use super::mvdr::{lcmv_weights_with, loaded_cholesky};
use super::{CMatrix, CVector, DfError, Snapshots, sample_covariance_into};
use rf_model::{ArrayGeometry, C64, Direction, IfcId};

/// Settings of the per-frame pipeline.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DfConfig {
    /// How many sources: `Auto(Mdl|Aic)` or `Fixed(n)` (n < elements).
    pub sources: SourceCount,
    /// Cap on an automatic count (also capped at elements − 1).
    pub max_sources: usize,
    /// MUSIC search region and resolution.
    pub music: MusicConfig,
    /// Diagonal loading of the beamformers, fraction of the mean element power
    /// (tr R / M); 0.01 = 1 %.
    pub loading_rel: f64,
    /// Forward–backward averaging of the covariance (centro-symmetric arrays only):
    /// decorrelates coherent pairs such as a direct path and its ground reflection.
    pub forward_backward: bool,
    /// The leader's code; `None` skips identification.
    pub expected_ifc: Option<IfcId>,
    /// Receiver sample rate over the IFC chip rate, samples per chip (≥ 1).
    pub samples_per_chip: f64,
    /// False-alarm probability of leader detection on noise alone.
    pub false_alarm_prob: f64,
    /// Find the leader code-aided (see [`super::coded`]) when a code is expected and
    /// the sample rate is a whole number of samples per chip; `false` keeps the
    /// MUSIC-first identification (cheaper: see docs/direction-finding.md, Speed).
    #[serde(default = "code_aided_default")]
    pub code_aided: bool,
}

fn code_aided_default() -> bool {
    true
}

impl Default for DfConfig {
    fn default() -> Self {
        Self {
            sources: SourceCount::default(),
            max_sources: 6,
            music: MusicConfig::default(),
            loading_rel: 0.01,
            forward_backward: false,
            expected_ifc: None,
            samples_per_chip: 1.0,
            false_alarm_prob: 1e-6,
            code_aided: true,
        }
    }
}

/// Which estimator produced a direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Estimator {
    /// The known-waveform ML estimate from the beacon's code (`"code-aided"`).
    CodeAided,
    /// The same with the beacon's ground reflection fitted as a second path
    /// (`"code-aided-two-ray"`, see `df::ground`).
    CodeAidedTwoRay,
    /// A 2-D MUSIC peak (`"music"`).
    Music,
}

/// One estimated source.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SourceEstimate {
    /// Direction of arrival, body frame.
    #[serde(flatten)]
    pub dir: Direction,
    /// Where `dir` comes from: MUSIC, or the code-aided leader estimate that took the
    /// place of the MUSIC peak nearest it (or was added when none was near).
    pub estimator: Estimator,
    /// MUSIC pseudo-spectrum at the peak, dB (fit to the signal subspace, not power).
    pub spectrum_db: f64,
    /// Least-squares power per element, dBm when samples are scaled so that |x|² is
    /// milliwatts (as rf_model::synth makes them); otherwise dB of the sample scale.
    pub power_dbm: f64,
}

/// What one block of snapshots says.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameResult {
    /// Number of sources reported (the length of `sources`).
    pub num_sources: usize,
    /// The sources, strongest (by estimated power) first.
    pub sources: Vec<SourceEstimate>,
    /// The leader, when a code is expected and a source carries it.
    pub leader: Option<LeaderEstimate>,
    /// The beacons the code-aided pass confirmed (every code of the family is
    /// searched), strongest first; empty without an expected code.
    pub beacons: Vec<CodedBeacon>,
    /// The count the criterion (or the fixed setting) gave; `sources` can hold fewer
    /// when the spectrum has fewer distinct peaks in the search region.
    #[serde(skip)]
    pub detected_sources: usize,
    /// Covariance eigenvalues, largest first.
    #[serde(skip)]
    pub eigenvalues: Vec<f64>,
    /// Noise power per element (mean of the noise eigenvalues), sample units.
    #[serde(skip)]
    pub noise_power: f64,
    /// Per-source peak correlation with the expected code, in `sources` order.
    #[serde(skip)]
    pub correlations: Vec<f64>,
    /// The LCMV weights on the leader (unit gain on it, nulls on the others).
    #[serde(skip)]
    pub leader_weights: Option<CVector>,
}

/// The per-frame pipeline for one array, reusing its buffers across frames.
#[derive(Debug, Clone)]
pub struct DfPipeline {
    geometry: ArrayGeometry,
    config: DfConfig,
    exchange: Option<Vec<usize>>,
    cov_ws: CovarianceWorkspace,
    r: CMatrix,
    music: Music2d,
    correlator: Option<CodeCorrelator>,
    coded: Option<CodeAided>,
}

/// The code-aided leader, the beacons found by code, the leader's beam.
type CodeAidedLeader = (Option<LeaderEstimate>, Vec<CodedBeacon>, Option<CVector>);

/// A MUSIC source this close to the code-aided leader is the leader: it takes the
/// leader's direction and gets no null, deg.
const LEADER_MATCH_DEG: f64 = 5.0;

impl DfPipeline {
    /// Build the pipeline: validates the configuration, precomputes the MUSIC
    /// manifold and the code reference.
    pub fn new(geometry: &ArrayGeometry, config: DfConfig) -> Result<Self, DfError> {
        let m = geometry.len();
        if let SourceCount::Fixed(n) = config.sources
            && n > max_resolvable(m)
        {
            return Err(DfError::TooManySources {
                requested: n,
                elements: m,
                max: max_resolvable(m),
            });
        }
        if !(config.loading_rel >= 0.0 && config.loading_rel <= 10.0) {
            return Err(DfError::Config {
                name: "loading_rel",
                value: config.loading_rel.to_string(),
                expected: "0..=10 (fraction of the mean element power)",
            });
        }
        let exchange = if config.forward_backward {
            Some(centro_symmetric_exchange(geometry)?)
        } else {
            None
        };
        let correlator = match config.expected_ifc {
            Some(id) => Some(CodeCorrelator::new(IdentifyConfig {
                expected: id,
                samples_per_chip: config.samples_per_chip,
                false_alarm_prob: config.false_alarm_prob,
                loading_rel: config.loading_rel,
            })?),
            None => None,
        };
        // Code-aided at a whole number of samples per chip (the chip sums of
        // `gold` need it); MUSIC-first identification otherwise.
        let spc = config.samples_per_chip.round();
        let coded = match config.expected_ifc {
            Some(id) if config.code_aided && (config.samples_per_chip - spc).abs() < 1e-9 => Some(
                CodeAided::new(geometry, id, spc as usize, config.false_alarm_prob)?,
            ),
            _ => None,
        };
        Ok(Self {
            geometry: geometry.clone(),
            config,
            exchange,
            cov_ws: CovarianceWorkspace::new(m, 256),
            r: CMatrix::zeros(m, m),
            music: Music2d::new(geometry, config.music)?,
            correlator,
            coded,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DfConfig {
        &self.config
    }

    /// The array.
    pub fn geometry(&self) -> &ArrayGeometry {
        &self.geometry
    }

    /// The covariance of the last block processed (after forward–backward averaging).
    pub fn covariance(&self) -> &CMatrix {
        &self.r
    }

    /// Run the chain on one block of snapshots (elements × snapshots).
    pub fn process(&mut self, x: &Snapshots) -> Result<FrameResult, DfError> {
        let m = self.geometry.len();
        if x.nrows() != m {
            return Err(DfError::ChannelMismatch {
                got: x.nrows(),
                expected: m,
            });
        }
        sample_covariance_into(x, &mut self.cov_ws, &mut self.r)?;
        // The code-aided pass whitens by the plain sample covariance.
        let plain_r = self.exchange.as_ref().map(|_| self.r.clone());
        if let Some(j) = &self.exchange {
            self.r = forward_backward(&self.r, j);
        }
        let eig = HermitianEigen::new(&self.r)?;
        eig.check_nonsingular()?;
        let count = count_sources(
            &eig.values,
            x.ncols(),
            self.config.sources,
            self.config.max_sources,
        )?;
        let noise_power = if count < m {
            eig.values[count..].iter().sum::<f64>() / (m - count) as f64
        } else {
            0.0
        };
        let es = eig.vectors.columns(0, count).into_owned();
        let peaks = self.music.search(&es, count)?;

        let steering: Vec<CVector> = peaks
            .iter()
            .map(|p| self.geometry.steering(&p.dir))
            .collect();
        let powers = ls_powers(&self.r, &steering, noise_power);
        let mut order: Vec<usize> = (0..peaks.len()).collect();
        order.sort_by(|&a, &b| powers[b].total_cmp(&powers[a]));
        let mut sources: Vec<SourceEstimate> = order
            .iter()
            .map(|&i| SourceEstimate {
                dir: peaks[i].dir,
                estimator: Estimator::Music,
                spectrum_db: peaks[i].spectrum_db,
                power_dbm: 10.0 * powers[i].max(1e-30).log10(),
            })
            .collect();
        if self.coded.is_some() {
            let r = plain_r.as_ref().unwrap_or(&self.r).clone();
            let (leader, beacons, leader_weights) = self.code_aided(&r, &es, &mut sources)?;
            return Ok(FrameResult {
                num_sources: sources.len(),
                sources,
                leader,
                beacons,
                detected_sources: count,
                eigenvalues: eig.values,
                noise_power,
                correlations: Vec::new(),
                leader_weights,
            });
        }
        let steering: Vec<CVector> = order.iter().map(|&i| steering[i].clone()).collect();
        let dirs: Vec<Direction> = sources.iter().map(|s| s.dir).collect();

        let (leader, correlations, leader_weights) = match self.correlator.as_mut() {
            Some(corr) if !sources.is_empty() => {
                let search = LeaderSearch {
                    geometry: &self.geometry,
                    el_min_deg: self.config.music.el_min_deg,
                    el_max_deg: self.config.music.el_max_deg,
                };
                let id =
                    identify_with(corr, &self.cov_ws.series, &self.r, &dirs, &steering, search)?;
                let weights = id.leader.map(|l| id.weights[l.source_index].clone());
                let c = id.matches.iter().map(|m| m.correlation).collect();
                (id.leader, c, weights)
            }
            _ => (None, Vec::new(), None),
        };
        Ok(FrameResult {
            num_sources: sources.len(),
            sources,
            leader,
            beacons: Vec::new(),
            detected_sources: count,
            eigenvalues: eig.values,
            noise_power,
            correlations,
            leader_weights,
        })
    }
}

impl DfPipeline {
    /// The code-aided leader (see [`super::coded`]), merged into `sources`: the MUSIC
    /// source nearest it (within [`LEADER_MATCH_DEG`]) takes its direction, or it is
    /// added; its beam has unit gain on it and nulls on the other sources, adapted to
    /// the covariance of everything but the leader.
    fn code_aided(
        &mut self,
        r: &CMatrix,
        es: &CMatrix,
        sources: &mut Vec<SourceEstimate>,
    ) -> Result<CodeAidedLeader, DfError> {
        let coded = self.coded.as_mut().expect("code-aided pipeline");
        let res = coded.process(
            &self.cov_ws.series,
            r,
            &mut self.music,
            self.config.music.el_min_deg,
            self.config.music.el_max_deg,
        )?;
        let Some(fit) = res.leader else {
            return Ok((None, res.beacons, None));
        };
        let estimator = if fit.image_el_deg.is_some() {
            Estimator::CodeAidedTwoRay
        } else {
            Estimator::CodeAided
        };
        let a = self.geometry.steering(&fit.dir);
        // The direct path's power: with the ground image fitted, its own amplitude
        // (the two paths' sum fades by several dB as their phase difference turns,
        // which a range from the power must not see); else the signature's
        // projection on the direction.
        let code_power = if fit.image_el_deg.is_some() {
            fit.amplitude.norm_sqr()
        } else {
            a.dotc(&fit.signature).norm_sqr() / a.norm_squared().powi(2).max(1e-300)
        };
        let power_dbm = 10.0 * code_power.max(1e-30).log10();
        let nearest = sources
            .iter()
            .enumerate()
            .map(|(i, s)| (i, s.dir.angle_to_deg(&fit.dir)))
            .filter(|&(_, d)| d < LEADER_MATCH_DEG)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        // A matched MUSIC source keeps its least-squares power (everything arriving
        // from there, a beacon in line with the leader included); an added one gets
        // the leader's code power.
        let spectrum_db = self.music.spectrum_db_at(es, &fit.dir);
        let at = match nearest {
            Some(i) => {
                sources[i].dir = fit.dir;
                sources[i].estimator = estimator;
                sources[i].spectrum_db = spectrum_db;
                i
            }
            None => {
                let at = sources
                    .iter()
                    .position(|s| s.power_dbm < power_dbm)
                    .unwrap_or(sources.len());
                sources.insert(
                    at,
                    SourceEstimate {
                        dir: fit.dir,
                        estimator,
                        spectrum_db,
                        power_dbm,
                    },
                );
                at
            }
        };
        let nulls: Vec<CVector> = sources
            .iter()
            .enumerate()
            .filter(|&(i, s)| i != at && s.dir.angle_to_deg(&fit.dir) >= LEADER_MATCH_DEG)
            .map(|(_, s)| self.geometry.steering(&s.dir))
            .collect();
        let chol_in = loaded_cholesky(&fit.r_in, self.config.loading_rel)?;
        let weights = match lcmv_weights_with(&chol_in, &a, &nulls) {
            Ok(w) => w,
            Err(_) => {
                // More nulls than the array holds, or a null on the leader: MVDR.
                let ri_a = chol_in.solve(&a);
                let den = a.dotc(&ri_a);
                ri_a / den
            }
        };
        let sinr = fit.amplitude.norm_sqr() * a.dotc(&chol_in.solve(&a)).re.max(0.0);
        let rho2 = sinr / (1.0 + sinr);
        let confidence = ((fit.detection - fit.threshold) / (1.0 - fit.threshold)).clamp(0.0, 1.0);
        let leader = LeaderEstimate {
            source_index: at,
            dir: fit.dir,
            ifc: self.config.expected_ifc.expect("code-aided has a code"),
            correlation: rho2.sqrt(),
            code_phase: fit.code_phase,
            sinr_db: 10.0 * sinr.max(1e-30).log10(),
            code_power,
            mirrored: fit.mirrored,
            confidence,
            estimator,
            az_std_deg: fit.az_std_deg,
            el_std_deg: fit.el_std_deg,
        };
        Ok((Some(leader), res.beacons, Some(weights)))
    }
}

/// Least-squares source powers `diag(A⁺·(R − σ²I)·A⁺ᴴ)`, floored at zero. Unlike the
/// MUSIC peak height this is an estimate of each source's power per element.
pub fn ls_powers(r: &CMatrix, steering: &[CVector], noise_power: f64) -> Vec<f64> {
    let (m, n) = (r.nrows(), steering.len());
    if n == 0 {
        return Vec::new();
    }
    let mut a = CMatrix::zeros(m, n);
    for (i, s) in steering.iter().enumerate() {
        a.set_column(i, s);
    }
    let mut rs = r.clone();
    for i in 0..m {
        rs[(i, i)] -= C64::new(noise_power, 0.0);
    }
    let gram = a.adjoint() * &a;
    match gram.cholesky() {
        Some(ch) => {
            let pinv = ch.solve(&a.adjoint());
            let p = &pinv * rs * pinv.adjoint();
            (0..n).map(|i| p[(i, i)].re.max(0.0)).collect()
        }
        // Coincident estimates: fall back to the single-source (beamformer) power.
        None => steering
            .iter()
            .map(|s| (s.dotc(&(&rs * s)).re / s.norm_squared().powi(2)).max(0.0))
            .collect(),
    }
}
