//! Leader identification by its IFC spreading code.
//!
//! For each estimated source the array is steered at it (LCMV: unit gain on it, nulls
//! on the other estimated sources, diagonal loading), and the beamformed output
//! `y(n) = wᴴx(n)` is correlated with the expected code at every code phase. Code
//! phase and carrier phase are unknown, so the statistic is the normalised magnitude
//!
//! `ρ(τ) = |Σₙ y(n)·c_τ(n)| / sqrt(Σₙ|y(n)|² · Σₙ c_τ(n)²)` ∈ [0, 1]
//!
//! with `c_τ(n)` the ±1 chip active at sample n for code phase τ (chips), as the beacon
//! transmits it (rf_model::synth: chip ⌊n·R_c/f_s + τ⌋ mod 127).
//!
//! Threshold. On noise alone `y` is white circular Gaussian and `ρ²` for one phase is
//! Beta(1, K−1): `P(ρ > r) = (1 − r²)^(K−1)`. Over N_τ phases the false-alarm
//! probability is at most `N_τ·(1 − r²)^(K−1)`, so `r_noise = sqrt(1 − (P_fa/N_τ)^(1/(K−1)))`.
//! A source that carries another Gold code correlates at most `17/127` per full
//! period (rf_model::ifc::CROSS_CORRELATION_BOUND) and at most one per chip over a
//! partial period: `g = (⌊K/P⌋·17·s + (K mod P))/K` with P the code period in samples
//! and s samples per chip. A mix of such a source and noise is bounded, by
//! Cauchy–Schwarz, by `sqrt(g² + r_noise²)`: that is the threshold. For K = 256, one
//! sample per chip and P_fa = 1e-6 it is 0.30, while the leader at 0 dB output SINR
//! already correlates at 0.71.

use super::mvdr::{lcmv_weights_with, loaded_cholesky};
use super::{CMatrix, CVector, DfError, Snapshots};
use rf_model::ifc::{CODE_LEN, CROSS_CORRELATION_BOUND};
use rf_model::{C64, Direction, IfcId};

/// What the identifier looks for and how sure it must be.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifyConfig {
    /// The leader's code.
    pub expected: IfcId,
    /// Receiver sample rate over the IFC chip rate (≥ 1), samples per chip.
    pub samples_per_chip: f64,
    /// False-alarm probability on noise alone per identification (0 < p < 1).
    pub false_alarm_prob: f64,
    /// Diagonal loading of the per-source beamformers, fraction of the mean element
    /// power.
    pub loading_rel: f64,
}

impl IdentifyConfig {
    /// One sample per chip, P_fa = 1e-6, 1 % loading.
    pub fn new(expected: IfcId) -> Self {
        Self {
            expected,
            samples_per_chip: 1.0,
            false_alarm_prob: 1e-6,
            loading_rel: 0.01,
        }
    }

    fn validate(&self) -> Result<(), DfError> {
        if !(self.samples_per_chip >= 1.0 && self.samples_per_chip <= 64.0) {
            return Err(DfError::Config {
                name: "samples_per_chip",
                value: self.samples_per_chip.to_string(),
                expected: "1..=64 samples per chip",
            });
        }
        if !(self.false_alarm_prob > 0.0 && self.false_alarm_prob < 1.0) {
            return Err(DfError::Config {
                name: "false_alarm_prob",
                value: self.false_alarm_prob.to_string(),
                expected: "0 < probability < 1",
            });
        }
        Ok(())
    }
}

/// The source named leader.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LeaderEstimate {
    /// Index into the frame's sources (strongest first).
    pub source_index: usize,
    /// Its direction.
    #[serde(flatten)]
    pub dir: Direction,
    /// The code it carries.
    pub ifc: IfcId,
    /// Peak normalised correlation with the code, [0, 1].
    pub correlation: f64,
    /// Code phase at the block's first sample, chips in [0, 127).
    pub code_phase: f64,
    /// Output SINR of the leader beamformer, dB, from the despread correlation
    /// `ρ²/(1 − ρ²)` (the code's share of the output power against the rest).
    pub sinr_db: f64,
    /// `(ρ − max(threshold, ρ_runner_up)) / (1 − threshold)`, clamped to [0, 1]: 0 at
    /// the threshold or when another source correlates as well, 1 for a perfect,
    /// unique match.
    pub confidence: f64,
}

/// Peak correlation of one source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CodeMatch {
    /// Peak normalised correlation, [0, 1].
    pub correlation: f64,
    /// Code phase of the peak, chips.
    pub code_phase: f64,
}

/// Correlates beamformed outputs with one code at every code phase, reusing its
/// buffers from frame to frame.
#[derive(Debug, Clone)]
pub struct CodeCorrelator {
    config: IdentifyConfig,
    chips: Vec<f64>,
    out_re: Vec<f64>,
    out_im: Vec<f64>,
    folded_re: Vec<f64>,
    folded_im: Vec<f64>,
    corr_re: Vec<f64>,
    corr_im: Vec<f64>,
    /// One period of the reference in samples, twice over (for circular indexing).
    reference2: Vec<f64>,
    /// Samples per code period, when an integer (then the data is folded first).
    period: Option<usize>,
}

impl CodeCorrelator {
    /// A correlator for `config.expected`.
    pub fn new(config: IdentifyConfig) -> Result<Self, DfError> {
        config.validate()?;
        let code = config.expected.code().map_err(|e| DfError::Config {
            name: "expected IFC",
            value: config.expected.to_string(),
            expected: static_ifc_hint(&e),
        })?;
        let chips: Vec<f64> = code.chips.iter().map(|&c| f64::from(c)).collect();
        let period_f = CODE_LEN as f64 * config.samples_per_chip;
        let period =
            ((period_f - period_f.round()).abs() < 1e-9).then(|| period_f.round() as usize);
        let mut reference2 = Vec::new();
        if let Some(p) = period {
            let rho = 1.0 / config.samples_per_chip;
            reference2 = (0..2 * p)
                .map(|n| chips[((n % p) as f64 * rho + 1e-9).floor() as usize % CODE_LEN])
                .collect();
        }
        Ok(Self {
            config,
            chips,
            out_re: Vec::new(),
            out_im: Vec::new(),
            folded_re: Vec::new(),
            folded_im: Vec::new(),
            corr_re: Vec::new(),
            corr_im: Vec::new(),
            reference2,
            period,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IdentifyConfig {
        &self.config
    }

    /// Number of code phases searched (one per sample of a code period).
    pub fn num_phases(&self) -> usize {
        (CODE_LEN as f64 * self.config.samples_per_chip).ceil() as usize
    }

    /// The detection threshold on ρ for blocks of `snapshots` samples (module docs).
    pub fn threshold(&self, snapshots: usize) -> f64 {
        detection_threshold(
            snapshots,
            self.config.samples_per_chip,
            self.config.false_alarm_prob,
        )
    }

    /// Peak correlation of `w`'s output over the block `x`.
    pub fn correlate(&mut self, x: &Snapshots, w: &CVector) -> CodeMatch {
        let mut ws = super::covariance::CovarianceWorkspace::new(x.nrows(), x.ncols());
        ws.load(x);
        self.correlate_series(&ws.series, w)
    }

    /// Peak correlation of `w`'s output over a block given as real time series
    /// (K × 2M, see `CovarianceWorkspace::series`).
    pub fn correlate_series(&mut self, series: &nalgebra::DMatrix<f64>, w: &CVector) -> CodeMatch {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { self.correlate_series_avx2(series, w) };
            }
        }
        self.correlate_series_impl(series, w)
    }

    /// The same loops compiled for AVX2 (4 lanes instead of SSE2's 2).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn correlate_series_avx2(
        &mut self,
        series: &nalgebra::DMatrix<f64>,
        w: &CVector,
    ) -> CodeMatch {
        self.correlate_series_impl(series, w)
    }

    #[inline(always)]
    fn correlate_series_impl(&mut self, series: &nalgebra::DMatrix<f64>, w: &CVector) -> CodeMatch {
        let (k, m2) = series.shape();
        let m = m2 / 2;
        // y = wᴴx = Σᵢ (wrᵢ·xrᵢ + wiᵢ·xiᵢ) + j·(wrᵢ·xiᵢ − wiᵢ·xrᵢ), one axpy per element
        // over contiguous time.
        self.out_re.clear();
        self.out_re.resize(k, 0.0);
        self.out_im.clear();
        self.out_im.resize(k, 0.0);
        for i in 0..m {
            let (wr, wi) = (w[i].re, w[i].im);
            let xr = series.column(i);
            let xi = series.column(m + i);
            for (((yr, yi), &a), &b) in self
                .out_re
                .iter_mut()
                .zip(self.out_im.iter_mut())
                .zip(xr.as_slice())
                .zip(xi.as_slice())
            {
                *yr += wr * a + wi * b;
                *yi += wr * b - wi * a;
            }
        }
        let energy: f64 = self
            .out_re
            .iter()
            .zip(&self.out_im)
            .map(|(a, b)| a * a + b * b)
            .sum();
        let rho = 1.0 / self.config.samples_per_chip;
        let n_phases = self.num_phases();
        let (mut best, mut best_j) = (0.0f64, 0usize);
        match self.period {
            Some(p) => {
                // Σₙ y(n)·c(n + j) folds to a circular correlation over one period.
                self.folded_re.clear();
                self.folded_re.resize(p, 0.0);
                self.folded_im.clear();
                self.folded_im.resize(p, 0.0);
                for (n, (yr, yi)) in self.out_re.iter().zip(&self.out_im).enumerate() {
                    self.folded_re[n % p] += yr;
                    self.folded_im[n % p] += yi;
                }
                // corr[j] = Σᵢ z[i]·ref[i + j], accumulated as one axpy per i so the
                // inner loop runs over contiguous j (vectorises; a dot-product
                // reduction would not).
                self.corr_re.clear();
                self.corr_re.resize(p, 0.0);
                self.corr_im.clear();
                self.corr_im.resize(p, 0.0);
                for i in 0..p {
                    let (zr, zi) = (self.folded_re[i], self.folded_im[i]);
                    let r = &self.reference2[i..i + p];
                    for ((cr, ci), &c) in
                        self.corr_re.iter_mut().zip(self.corr_im.iter_mut()).zip(r)
                    {
                        *cr += zr * c;
                        *ci += zi * c;
                    }
                }
                for j in 0..p {
                    let v = self.corr_re[j] * self.corr_re[j] + self.corr_im[j] * self.corr_im[j];
                    if v > best {
                        best = v;
                        best_j = j;
                    }
                }
            }
            None => {
                for j in 0..n_phases {
                    let tau = j as f64 * rho;
                    let mut acc = C64::default();
                    for (n, (yr, yi)) in self.out_re.iter().zip(&self.out_im).enumerate() {
                        let chip = (n as f64 * rho + tau + 1e-9).floor() as usize % CODE_LEN;
                        acc += C64::new(*yr, *yi) * self.chips[chip];
                    }
                    if acc.norm_sqr() > best {
                        best = acc.norm_sqr();
                        best_j = j;
                    }
                }
            }
        }
        let correlation = if energy > 0.0 {
            (best / (energy * k as f64)).sqrt().min(1.0)
        } else {
            0.0
        };
        CodeMatch {
            correlation,
            code_phase: (best_j as f64 * rho) % CODE_LEN as f64,
        }
    }
}

fn static_ifc_hint(_e: &rf_model::IfcError) -> &'static str {
    "an IFC with a code in the family (see rf_model::ifc)"
}

/// Threshold on ρ (module docs): `sqrt(g² + r_noise²)` for blocks of `snapshots`
/// samples at `samples_per_chip`, with false-alarm probability `pfa` on noise.
pub fn detection_threshold(snapshots: usize, samples_per_chip: f64, pfa: f64) -> f64 {
    let k = snapshots.max(2) as f64;
    let n_phases = (CODE_LEN as f64 * samples_per_chip).ceil();
    let r2_noise = 1.0 - (pfa / n_phases).powf(1.0 / (k - 1.0));
    let period = CODE_LEN as f64 * samples_per_chip;
    let full = (k / period).floor();
    let rest = k - full * period;
    let per_period = CROSS_CORRELATION_BOUND as f64 * samples_per_chip;
    let g = ((full * per_period + rest) / k).min(1.0);
    (g * g + r2_noise).sqrt().min(1.0)
}

/// Per-source correlations and the leader among them.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// Correlation of each source with the expected code, in source order.
    pub matches: Vec<CodeMatch>,
    /// The LCMV weights on each source (unit gain on it, nulls on the others).
    pub weights: Vec<CVector>,
    /// Detection threshold used.
    pub threshold: f64,
    /// The leader, if a source's peak correlation passes the threshold.
    pub leader: Option<LeaderEstimate>,
}

/// Beamform at each of `dirs` (steering vectors `steering`, nulls on the others) from
/// covariance `r`, correlate the block (as real time series, K × 2M: see
/// `CovarianceWorkspace::series`) with the expected code and name the leader.
pub fn identify_with(
    correlator: &mut CodeCorrelator,
    series: &nalgebra::DMatrix<f64>,
    r: &CMatrix,
    dirs: &[Direction],
    steering: &[CVector],
) -> Result<Identification, DfError> {
    let loading = correlator.config.loading_rel;
    let chol = loaded_cholesky(r, loading)?;
    let mut matches = Vec::with_capacity(dirs.len());
    let mut weights = Vec::with_capacity(dirs.len());
    let mut nulls: Vec<CVector> = Vec::with_capacity(dirs.len());
    for i in 0..dirs.len() {
        nulls.clear();
        nulls.extend(
            steering
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, a)| a.clone()),
        );
        let w = lcmv_weights_with(&chol, &steering[i], &nulls)?;
        matches.push(correlator.correlate_series(series, &w));
        weights.push(w);
    }
    let threshold = correlator.threshold(series.nrows());
    let mut order: Vec<usize> = (0..matches.len()).collect();
    order.sort_by(|&a, &b| matches[b].correlation.total_cmp(&matches[a].correlation));
    let leader = order.first().and_then(|&best| {
        let m = matches[best];
        if m.correlation <= threshold {
            return None;
        }
        let runner_up = order.get(1).map_or(0.0, |&j| matches[j].correlation);
        let confidence =
            ((m.correlation - threshold.max(runner_up)) / (1.0 - threshold)).clamp(0.0, 1.0);
        let r2 = (m.correlation * m.correlation).min(1.0 - 1e-12);
        Some(LeaderEstimate {
            source_index: best,
            dir: dirs[best],
            ifc: correlator.config.expected,
            correlation: m.correlation,
            code_phase: m.code_phase,
            sinr_db: 10.0 * (r2 / (1.0 - r2)).log10(),
            confidence,
        })
    });
    Ok(Identification {
        matches,
        weights,
        threshold,
        leader,
    })
}

/// One-shot identification: see [`identify_with`].
pub fn identify_leader(
    config: IdentifyConfig,
    geometry: &rf_model::ArrayGeometry,
    x: &Snapshots,
    r: &CMatrix,
    dirs: &[Direction],
) -> Result<Identification, DfError> {
    let mut correlator = CodeCorrelator::new(config)?;
    let steering: Vec<CVector> = dirs.iter().map(|d| geometry.steering(d)).collect();
    let mut ws = super::covariance::CovarianceWorkspace::new(x.nrows(), x.ncols());
    ws.load(x);
    identify_with(&mut correlator, &ws.series, r, dirs, &steering)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_is_above_the_gold_bound_and_below_a_weak_leader() {
        let t = detection_threshold(256, 1.0, 1e-6);
        assert!(t > 17.0 / 127.0 && t < 0.5, "{t}");
        // Longer blocks lower the noise part towards the Gold bound.
        assert!(detection_threshold(4096, 1.0, 1e-6) < t);
    }
}
