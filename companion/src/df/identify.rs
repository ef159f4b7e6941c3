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
    /// The power of the leader's code per element, linear (the sources' power unit):
    /// `|aᴴh|²/|a|⁴`, its despread signature h projected on its steering vector a.
    /// Unlike a source's least-squares power it leaves out whatever else arrives from
    /// the leader's direction: another vehicle's beacon in line with it counts in the
    /// source power but not here. (Not `ρ²·wᴴRw`: the adaptive beam cancels part of
    /// a strong leader through the small error of its estimated direction.)
    pub code_power: f64,
    /// The leader's code fits the mirror (az, −el) of its MUSIC source better than the
    /// source itself, and `dir` is that mirror (see [`identify_with`]).
    pub mirrored: bool,
    /// `(ρ − max(threshold, ρ_runner_up)) / (1 − threshold)`, clamped to [0, 1]: 0 at
    /// the threshold or when another source correlates as well, 1 for a perfect,
    /// unique match. Code-aided: `(T − threshold)/(1 − threshold)` of its acquisition
    /// statistic T (see `coded`).
    pub confidence: f64,
    /// Which estimator gave `dir`.
    pub estimator: super::pipeline::Estimator,
    /// Standard deviations of `dir` from the Fisher information of the leader's known
    /// waveform against the interference-plus-noise covariance, degrees (infinite
    /// when the array cannot see that angle).
    pub az_std_deg: f64,
    pub el_std_deg: f64,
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
    /// Samples per code period, when an integer (then the data is folded first and
    /// correlated circularly by FFT).
    period: Option<PeriodCorrelator>,
}

/// The circular correlation over one code period, by FFT: for the folded output z,
/// `corr[j] = Σᵢ z[i]·ref[i + j]` has the transform `REF[k]·Σᵢ z[i]·e^{+2πjik/P}`,
/// and the second factor is `Z[(P − k) mod P]`. Two transforms of P points instead of
/// P² multiply-adds (P = 254 at two samples per chip: 33 µs → a few µs per source).
#[derive(Clone)]
struct PeriodCorrelator {
    len: usize,
    /// FFT of one period of the ±1 reference, in samples.
    reference_f: Vec<C64>,
    forward: std::sync::Arc<dyn rustfft::Fft<f64>>,
    inverse: std::sync::Arc<dyn rustfft::Fft<f64>>,
    folded: Vec<C64>,
    product: Vec<C64>,
    scratch: Vec<C64>,
}

impl std::fmt::Debug for PeriodCorrelator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodCorrelator")
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl PeriodCorrelator {
    fn new(reference: &[f64]) -> Self {
        let len = reference.len();
        let mut planner = rustfft::FftPlanner::new();
        let forward = planner.plan_fft_forward(len);
        let inverse = planner.plan_fft_inverse(len);
        let scratch_len = forward
            .get_inplace_scratch_len()
            .max(inverse.get_inplace_scratch_len());
        let mut scratch = vec![C64::default(); scratch_len];
        let mut reference_f: Vec<C64> = reference.iter().map(|&c| C64::new(c, 0.0)).collect();
        forward.process_with_scratch(&mut reference_f, &mut scratch);
        Self {
            len,
            reference_f,
            forward,
            inverse,
            folded: vec![C64::default(); len],
            product: vec![C64::default(); len],
            scratch,
        }
    }

    /// Folds `(re, im)` onto one period and returns the code phase (samples) with the
    /// highest `|corr|²`, and that value.
    fn best(&mut self, re: &[f64], im: &[f64]) -> (usize, f64) {
        let p = self.len;
        self.folded.fill(C64::default());
        for (n, (&a, &b)) in re.iter().zip(im).enumerate() {
            self.folded[n % p] += C64::new(a, b);
        }
        self.forward
            .process_with_scratch(&mut self.folded, &mut self.scratch);
        for k in 0..p {
            self.product[k] = self.reference_f[k] * self.folded[(p - k) % p];
        }
        self.inverse
            .process_with_scratch(&mut self.product, &mut self.scratch);
        // The inverse transform is unnormalised: corr = product / P.
        let scale = 1.0 / (p as f64 * p as f64);
        let (mut best, mut best_j) = (0.0f64, 0usize);
        for (j, v) in self.product.iter().enumerate() {
            let v = v.norm_sqr() * scale;
            if v > best {
                best = v;
                best_j = j;
            }
        }
        (best_j, best)
    }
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
        let period = ((period_f - period_f.round()).abs() < 1e-9).then(|| {
            let p = period_f.round() as usize;
            let rho = 1.0 / config.samples_per_chip;
            let reference: Vec<f64> = (0..p)
                .map(|n| chips[(n as f64 * rho + 1e-9).floor() as usize % CODE_LEN])
                .collect();
            PeriodCorrelator::new(&reference)
        });
        Ok(Self {
            config,
            chips,
            out_re: Vec::new(),
            out_im: Vec::new(),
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
        match self.period.as_mut() {
            Some(pc) => {
                // Σₙ y(n)·c(n + j) folds to a circular correlation over one period.
                (best_j, best) = pc.best(&self.out_re, &self.out_im);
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
    /// The LCMV weights on each source (unit gain on it, nulls on the others); the
    /// leader's adapted to the covariance without the leader's code (see
    /// [`identify_with`]).
    pub weights: Vec<CVector>,
    /// Detection threshold used.
    pub threshold: f64,
    /// The leader, if a source's peak correlation passes the threshold.
    pub leader: Option<LeaderEstimate>,
}

/// Where the leader may be: the array, to steer at a candidate direction, and the
/// elevation sector searched (a mirrored candidate outside it is not considered).
#[derive(Debug, Clone, Copy)]
pub struct LeaderSearch<'a> {
    pub geometry: &'a rf_model::ArrayGeometry,
    pub el_min_deg: f64,
    pub el_max_deg: f64,
}

/// Beamform at each of `dirs` (steering vectors `steering`, nulls on the others) from
/// covariance `r`, correlate the block (as real time series, K × 2M: see
/// `CovarianceWorkspace::series`) with the expected code and name the leader.
///
/// The leader's direction is then checked against its mirror through the array's
/// x–y plane, (az, −el), by the leader's own despread signature h (see
/// [`code_signature`]): the direction whose steering vector a explains h better,
/// `|aᴴ R_in⁻¹ h|² / aᴴ R_in⁻¹ a` with `R_in = R − hhᴴ`, wins. For an array with
/// little vertical aperture (two stacked rings half a wavelength apart) a steep
/// source and its mirror differ by a fraction of a turn of phase between the rings,
/// and a source in line with the leader, or a ground image, can tip MUSIC to the
/// wrong one; h carries the leader's code only, so the others do not.
pub fn identify_with(
    correlator: &mut CodeCorrelator,
    series: &nalgebra::DMatrix<f64>,
    r: &CMatrix,
    dirs: &[Direction],
    steering: &[CVector],
    search: LeaderSearch<'_>,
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
            code_power: 0.0, // from its signature, below
            mirrored: false,
            confidence,
            estimator: super::pipeline::Estimator::Music,
            az_std_deg: f64::INFINITY,
            el_std_deg: f64::INFINITY,
        })
    });
    // The leader's beam as reported: the same constraints, adapted to interference and
    // noise only. With the leader (tens of dB above the noise) in R the loading must
    // be a fraction of ITS power to stop the beam cancelling it through the small
    // steering error of its estimate, and that loading hides every interferer below
    // it (an undetected one gets no null). Its despread signature h (direct path,
    // ground image and element errors alike) removes it exactly: R − hhᴴ is the
    // covariance of x(n) − h·c(n).
    let mut leader = leader;
    if let Some(l) = &mut leader {
        let h = code_signature(series, &correlator.chips, correlator.config, l.code_phase);
        let r_in = r - &h * h.adjoint();
        // Not positive definite (forward–backward averaging can make it so): the
        // mirror check goes unwhitened and identification's weights stay.
        let chol_in = loaded_cholesky(&r_in, loading).ok();
        let mut a = steering[l.source_index].clone();
        let mirror = Direction::new(l.dir.az_deg, -l.dir.el_deg);
        if l.dir.el_deg.abs() > MIRROR_MIN_EL_DEG
            && (search.el_min_deg..=search.el_max_deg).contains(&mirror.el_deg)
        {
            let a_m = search.geometry.steering(&mirror);
            if signature_fit(chol_in.as_ref(), &a_m, &h) > signature_fit(chol_in.as_ref(), &a, &h) {
                l.dir = mirror;
                l.mirrored = true;
                a = a_m;
            }
        }
        l.code_power = a.dotc(&h).norm_sqr() / a.norm_squared().powi(2).max(1e-300);
        if let Some(w_inv) = r_in.clone().try_inverse() {
            let manifold = super::coded::Manifold::new(search.geometry);
            let k = series.nrows() as f64;
            (l.az_std_deg, l.el_std_deg, _) =
                super::coded::fisher_std_deg(&manifold, &l.dir, &h, &w_inv, k);
        }
        nulls.clear();
        nulls.extend(
            steering
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != l.source_index)
                .map(|(_, a)| a.clone()),
        );
        if let Some(w) = chol_in
            .as_ref()
            .and_then(|c| lcmv_weights_with(c, &a, &nulls).ok())
        {
            weights[l.source_index] = w;
        }
    }
    Ok(Identification {
        matches,
        weights,
        threshold,
        leader,
    })
}

/// Below this elevation a source and its mirror are too close to tell apart, and
/// to matter, deg.
const MIRROR_MIN_EL_DEG: f64 = 5.0;

/// How well steering vector `a` explains the signature `h`: `|aᴴ R_in⁻¹ h|² / aᴴ R_in⁻¹ a`
/// (whitened by the interference-plus-noise covariance when its factor is given,
/// else `|aᴴh|²/|a|²`).
fn signature_fit(chol_in: Option<&super::mvdr::LoadedCholesky>, a: &CVector, h: &CVector) -> f64 {
    match chol_in {
        Some(c) => {
            let ri_a = c.solve(a);
            let den = a.dotc(&ri_a).re;
            if den > 0.0 {
                ri_a.dotc(h).norm_sqr() / den
            } else {
                0.0
            }
        }
        None => a.dotc(h).norm_sqr() / a.norm_squared().max(1e-300),
    }
}

/// `h = (1/K)·Σₙ x(n)·c_τ(n)`, the array's response to the code at phase
/// `code_phase_chips` (series K × 2M as in [`identify_with`]): the despread signature
/// of the source that carries it (direct path, ground image and element errors
/// alike), with every other code and the noise averaged down by K.
fn code_signature(
    series: &nalgebra::DMatrix<f64>,
    chips: &[f64],
    config: IdentifyConfig,
    code_phase_chips: f64,
) -> CVector {
    let (k, m2) = series.shape();
    let m = m2 / 2;
    let rho = 1.0 / config.samples_per_chip;
    let code: Vec<f64> = (0..k)
        .map(|n| chips[(n as f64 * rho + code_phase_chips + 1e-9).floor() as usize % CODE_LEN])
        .collect();
    let dot = |col: usize| -> f64 {
        series
            .column(col)
            .iter()
            .zip(&code)
            .map(|(x, c)| x * c)
            .sum::<f64>()
            / k.max(1) as f64
    };
    CVector::from_iterator(m, (0..m).map(|i| C64::new(dot(i), dot(m + i))))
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
    let search = LeaderSearch {
        geometry,
        el_min_deg: -90.0,
        el_max_deg: 90.0,
    };
    identify_with(&mut correlator, &ws.series, r, dirs, &steering, search)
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

    /// The FFT correlation over one period against the direct sum at every phase
    /// (`Σₙ y(n)·c(⌊n/s + τ⌋)`), on a beamformed beacon in noise at two samples per
    /// chip: the same peak value (to 1e-9 relative) and the same code phase.
    #[test]
    fn fft_correlation_matches_the_direct_sum() {
        use rf_model::{ArrayGeometry, Noise, Source, SynthConfig, Waveform, synthesize};
        let array = ArrayGeometry::default_airframe();
        let id = IfcId::new(2, 3).expect("IFC 2.3");
        let dir = Direction::new(120.0, 4.0);
        let sources = [Source::new(dir, 3.0, Waveform::Ifc { id })];
        let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
        let x = synthesize(&array, &sources, &cfg, 300, 9).expect("synthesis");
        let w = array.steering(&dir).unscale(16.0);
        let mut corr = CodeCorrelator::new(IdentifyConfig {
            samples_per_chip: 2.0,
            ..IdentifyConfig::new(id)
        })
        .expect("correlator");
        let got = corr.correlate(&x, &w);

        let y: Vec<C64> = (0..x.ncols())
            .map(|n| {
                (0..x.nrows())
                    .map(|i| {
                        w[i].conj() * C64::new(f64::from(x[(i, n)].re), f64::from(x[(i, n)].im))
                    })
                    .sum()
            })
            .collect();
        let energy: f64 = y.iter().map(|v| v.norm_sqr()).sum();
        let chips = id.code().expect("code").chips;
        let (mut best, mut best_j) = (0.0f64, 0usize);
        for j in 0..2 * CODE_LEN {
            let acc: C64 = y
                .iter()
                .enumerate()
                .map(|(n, v)| {
                    v * f64::from(chips[((n + j) as f64 * 0.5 + 1e-9).floor() as usize % CODE_LEN])
                })
                .sum();
            if acc.norm_sqr() > best {
                (best, best_j) = (acc.norm_sqr(), j);
            }
        }
        let want = (best / (energy * y.len() as f64)).sqrt();
        assert!(
            (got.correlation - want).abs() < 1e-9 * want,
            "{} vs {want}",
            got.correlation
        );
        assert!(
            got.correlation > 0.9,
            "a clean beacon correlates: {}",
            got.correlation
        );
        assert_eq!(got.code_phase, best_j as f64 * 0.5);
    }
}
