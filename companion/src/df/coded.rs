//! Code-aided direction finding: the leader found by its spreading code *before* any
//! subspace processing, so that it is found however many beacons share the band.
//!
//! Model of a block of K snapshots (M elements), with the beacons' known ±1 code
//! waveforms s_k(n) (the IFC Gold family, at an unknown code phase each):
//!
//! `x(n) = Σ_k h_k·s_k(n) + e(n)`, e ~ CN(0, Q) (noise and uncoded interference),
//!
//! h_k the k-th beacon's spatial signature (amplitude × steering vector, ground image
//! and element errors included). The steps, per frame:
//!
//! 1. **Acquisition.** Whitened by the sample covariance R = LLᴴ, the statistic of
//!    code c at phase j is `T = ‖L⁻¹X·s‖²/K² ∈ [0, 1]`, the share of the code's energy
//!    in the row space of X (the GLRT of a known waveform with an unknown signature in
//!    unknown Gaussian noise). Every code at every phase (sub-chip included, one per
//!    sample) comes from one pass of the fast m-sequence transform ([`super::gold`]).
//!    On noise alone T is Beta(M, K − M); the threshold is its upper quantile at
//!    `P_fa / (129 · phases)` (Bonferroni over all cells), so P_fa bounds the chance of
//!    any false code in a frame of noise.
//! 2. **Joint estimate and pruning.** The codes above the threshold are regressed
//!    jointly: `Ĥ = X·S·(SᵀS)⁻¹` (S the K × d waveform matrix). Each code's share of a
//!    weaker beacon's signature through the family's cross-correlation (≤ 17/127 per
//!    period) is thereby removed, not left to leak. A code that passed acquisition only
//!    by such leakage is then tested given the others: `u = β/(1 + β)`,
//!    `β = b_kᴴE⁻¹b_k`, `b_k = ĥ_k/√[(SᵀS)⁻¹]_kk`, E the residual scatter matrix, is
//!    Beta(M, K − d − M + 1) when code k is absent (a complex Wilks test of one
//!    regressor); codes below that threshold are dropped and the regression redone.
//! 3. **Direction.** With Q the residual (interference-plus-noise) covariance after
//!    removing every detected code, the known-waveform ML direction of the leader
//!    (Li & Compton, IEEE TSP 41(9), 1993) maximises
//!    `f(θ) = |a(θ)ᴴQ⁻¹ĥ|² / (a(θ)ᴴQ⁻¹a(θ))` — started from the few highest maxima of
//!    the conventional beam on ĥ (coarse grid of [`Music2d`]) and from the mirror
//!    (az, −el) of the best one (the ground image, see `identify`), each refined by
//!    Newton's method with exact derivatives; the highest f wins.
//! 4. **Accuracy.** The Fisher information of (az, el) for this model, with the
//!    leader's complex amplitude and the other codes' signatures as nuisance,
//!    `J = 2|α|²·K_eff·Re[DᴴQ⁻¹D − DᴴQ⁻¹a(aᴴQ⁻¹a)⁻¹aᴴQ⁻¹D]`, D = [∂a/∂az, ∂a/∂el],
//!    `K_eff = 1/[(SᵀS)⁻¹]_LL` (the leader's code energy left after the others'
//!    codes are projected out), gives the reported standard deviations √diag J⁻¹.
//!
//! The interference-plus-noise covariance of the leader's beam (every beacon but the
//! leader) is `R_in = (X − ĥ_L s_Lᵀ)(X − ĥ_L s_Lᵀ)ᴴ/K`.

use super::gold::{GoldBank, LANES};
use super::music::{Music2d, NewtonAscent};
use super::{CMatrix, CVector, DfError};
use nalgebra::{DMatrix, Matrix2, Vector2, Vector3};
use rf_model::ifc::{CODE_LEN, FAMILY_SIZE, gold_code};
use rf_model::{ArrayGeometry, C64, Direction, IfcId};

/// Below this elevation a direction and its mirror are too close to tell apart, deg.
const MIRROR_MIN_EL_DEG: f64 = 5.0;
/// Conventional-beam maxima refined as ML starting points.
const STARTS: usize = 2;
/// Newton's method on the ML criterion: step tolerance (deg) and iteration cap.
const REFINE_TOL_DEG: f64 = 1e-5;
const MAX_REFINE_ITER: usize = 30;
/// Pruning passes of the joint regression.
const MAX_PRUNE_PASSES: usize = 8;
/// False-alarm probability per frame of noise of the acquisition's candidate list.
const CANDIDATE_PFA: f64 = 0.1;
/// At most this many candidates enter the joint test (strongest first).
const MAX_CANDIDATES: usize = 48;

/// A code found in acquisition: (family index, statistic T, phase in samples).
type Candidate = (usize, f64, usize);

/// A beacon found by its code.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CodedBeacon {
    /// Its code.
    pub ifc: IfcId,
    /// Code phase at the block's first sample, chips in [0, 127).
    pub code_phase: f64,
    /// Acquisition statistic T ∈ [0, 1] (module docs).
    pub detection: f64,
    /// Its signature's power per element, `‖ĥ‖²/M`, dB of the sample scale (dBm as
    /// rf_model::synth scales samples).
    pub power_dbm: f64,
}

/// The leader as the code-aided estimator sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderFit {
    /// ML direction.
    pub dir: Direction,
    /// Standard deviations from the Fisher information, degrees.
    pub az_std_deg: f64,
    pub el_std_deg: f64,
    /// Code phase, chips in [0, 127).
    pub code_phase: f64,
    /// Acquisition statistic T and the threshold it passed.
    pub detection: f64,
    pub threshold: f64,
    /// Its jointly estimated signature ĥ_L.
    pub signature: CVector,
    /// Its complex amplitude on a(dir): `aᴴQ⁻¹ĥ / aᴴQ⁻¹a`.
    pub amplitude: C64,
    /// The winning start was the mirror (az, −el) of the conventional beam's peak.
    pub mirrored: bool,
    /// The ground image's elevation (deg) when the signature was fitted as two
    /// paths (see [`super::ground`]), else `None`.
    pub image_el_deg: Option<f64>,
    /// Interference-plus-noise covariance of the leader (every beacon but it).
    pub r_in: CMatrix,
}

/// What one frame's code-aided pass found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CodeAidedResult {
    /// Every code confirmed by the joint test, strongest signature first.
    pub beacons: Vec<CodedBeacon>,
    /// The expected code's beacon, if among them.
    pub leader: Option<LeaderFit>,
}

/// The code-aided estimator for one array and sample rate, with its buffers.
#[derive(Debug, Clone)]
pub struct CodeAided {
    expected: usize,
    pfa: f64,
    bank: GoldBank,
    codes: Vec<Vec<i8>>,
    manifold: Manifold,
    /// Chip sums of the raw block, `[(q·127 + m)·M + i]`.
    sums_x: Vec<C64>,
    /// The same whitened, as transform lanes (re of every element, then im).
    sums_w: Vec<f32>,
    /// Beta upper quantiles already computed: ((a, b), p) → t.
    quantiles: Vec<((usize, usize), f64)>,
}

impl CodeAided {
    /// An estimator looking for `expected` at `samples_per_chip` (an integer) with
    /// false-alarm probability `false_alarm_prob` per frame of noise.
    pub fn new(
        geometry: &ArrayGeometry,
        expected: IfcId,
        samples_per_chip: usize,
        false_alarm_prob: f64,
    ) -> Result<Self, DfError> {
        if !(false_alarm_prob > 0.0 && false_alarm_prob < 1.0) {
            return Err(DfError::Config {
                name: "false_alarm_prob",
                value: false_alarm_prob.to_string(),
                expected: "0 < probability < 1",
            });
        }
        let expected = expected.code_index().map_err(|_| DfError::Config {
            name: "expected IFC",
            value: expected.to_string(),
            expected: "an IFC with a code in the family (see rf_model::ifc)",
        })?;
        let codes = (0..FAMILY_SIZE)
            .map(|i| gold_code(i).expect("every family index has a code"))
            .collect();
        Ok(Self {
            expected,
            pfa: false_alarm_prob,
            bank: GoldBank::new(samples_per_chip)?,
            codes,
            manifold: Manifold::new(geometry),
            sums_x: Vec::new(),
            sums_w: Vec::new(),
            quantiles: Vec::new(),
        })
    }

    /// One frame: `series` the block as real time series (K × 2M, see
    /// `CovarianceWorkspace::series`), `r` its plain sample covariance `XXᴴ/K`,
    /// `music` the coarse grid for the starting points, elevations searched
    /// `el_min_deg ..= el_max_deg`.
    pub fn process(
        &mut self,
        series: &DMatrix<f64>,
        r: &CMatrix,
        music: &mut Music2d,
        el_min_deg: f64,
        el_max_deg: f64,
    ) -> Result<CodeAidedResult, DfError> {
        let (k, m2) = series.shape();
        let m = m2 / 2;
        if m != self.manifold.pos.len() || r.nrows() != m {
            return Err(DfError::ChannelMismatch {
                got: m,
                expected: self.manifold.pos.len(),
            });
        }
        // Fewer snapshots than twice the elements leave no degrees of freedom for the
        // joint test: no code is confirmed.
        if k < 2 * m + 1 {
            return Ok(CodeAidedResult::default());
        }
        let s = self.bank.samples_per_chip();
        let phases = self.bank.num_phases();
        let cells = (FAMILY_SIZE * phases) as f64;
        let p_cell = self.pfa / cells;

        // 1. Chip sums, whitened, all codes at all phases.
        self.sums_x.clear();
        self.sums_x.resize(s * CODE_LEN * m, C64::default());
        for i in 0..m {
            let (re, im) = (series.column(i), series.column(m + i));
            for q in 0..s {
                let base = q * CODE_LEN;
                for n in 0..k {
                    let idx = (base + ((n + q) / s) % CODE_LEN) * m + i;
                    self.sums_x[idx] += C64::new(re[n], im[n]);
                }
            }
        }
        let t_acq = self.quantile(m, k - m, p_cell);
        let sums_x = std::mem::take(&mut self.sums_x);
        let found = self.acquire(&sums_x, r, k as f64 * k as f64, m, k - m, &[]);
        self.sums_x = sums_x;
        let found = found?;
        let mut confirmed = self.confirm(found, r, k, p_cell)?;
        // The leader not among them: look again on the residual, whitened by what
        // is left once the confirmed codes are removed (successive cancellation: a
        // weak beacon among strong ones has little of its energy in the row space of
        // the whole block, much in the residual's).
        if let Some((cand, fit)) = &confirmed {
            let d = cand.len();
            let residual = self.residual_sums(cand, &fit.h, m, k);
            let q = &fit.e / C64::new((k - d) as f64, 0.0);
            let more = self.acquire(&residual, &q, ((k - d) * k) as f64, m, k - d - m, cand)?;
            if !more.is_empty() {
                let mut all = cand.clone();
                all.extend(more);
                all.truncate((k - 2 * m).min(MAX_CANDIDATES));
                if let Some(c) = self.confirm(all, r, k, p_cell)? {
                    confirmed = Some(c);
                }
            }
        }
        let Some((cand, fit)) = confirmed else {
            return Ok(CodeAidedResult::default());
        };
        let mut beacons: Vec<CodedBeacon> = cand
            .iter()
            .enumerate()
            .map(|(i, &(c, t, j))| CodedBeacon {
                ifc: IfcId::from_code_index(c).expect("family index"),
                code_phase: j as f64 / s as f64,
                detection: t,
                power_dbm: 10.0
                    * (fit.h.column(i).norm_squared() / m as f64)
                        .max(1e-30)
                        .log10(),
            })
            .collect();
        beacons.sort_by(|a, b| b.power_dbm.total_cmp(&a.power_dbm));
        let Some(li) = cand.iter().position(|c| c.0 == self.expected) else {
            return Ok(CodeAidedResult {
                beacons,
                leader: None,
            });
        };

        // 3. ML direction against the residual covariance.
        let dof = (k - cand.len()) as f64;
        let q = &fit.e / C64::new(dof, 0.0);
        let q_inv = q
            .clone()
            .cholesky()
            .ok_or(DfError::SingularCovariance {
                min_eig: 0.0,
                max_eig: q.trace().re,
            })?
            .inverse();
        let h: CVector = fit.h.column(li).into_owned();
        let z = &q_inv * &h;
        let e = CMatrix::from_column_slice(m, 1, (&h / C64::new(h.norm(), 0.0)).as_slice());
        let mut starts: Vec<(Direction, bool)> = music
            .search(&e, STARTS)?
            .iter()
            .map(|p| (p.dir, false))
            .collect();
        if let Some(&(best, _)) = starts.first() {
            let mirror = Direction::new(best.az_deg, -best.el_deg);
            if best.el_deg.abs() > MIRROR_MIN_EL_DEG
                && (el_min_deg..=el_max_deg).contains(&mirror.el_deg)
            {
                starts.push((mirror, true));
            }
        }
        let mut best: Option<(f64, Direction, bool)> = None;
        for (start, mirrored) in starts {
            let (dir, phi) = self.refine(&q_inv, &z, start, el_min_deg, el_max_deg);
            if best.is_none_or(|b| phi > b.0) {
                best = Some((phi, dir, mirrored));
            }
        }
        let Some((phi, dir, mirrored)) = best else {
            return Ok(CodeAidedResult {
                beacons,
                leader: None,
            });
        };

        // 4. Accuracy, amplitude, the leader's interference-plus-noise covariance.
        let k_eff = 1.0 / fit.g_inv[(li, li)];
        let (mut az_std_deg, mut el_std_deg, mut amplitude) =
            fisher_std_deg(&self.manifold, &dir, &h, &q_inv, k_eff);
        // The ground image as a second path, when it explains the signature better.
        let sig = super::ground::Signature {
            h: &h,
            w: &q_inv,
            k_eff,
        };
        let (dir, image_el_deg) = match super::ground::fit(
            &self.manifold,
            sig,
            &dir,
            phi.exp(),
            (el_min_deg, el_max_deg),
        ) {
            Some(t) => {
                (az_std_deg, el_std_deg, amplitude) = (t.az_std_deg, t.el_std_deg, t.amplitude);
                (t.direct, Some(t.image_el_deg))
            }
            None => (dir, None),
        };
        let zl: CVector = fit.z.column(li).into_owned();
        let kf = C64::new(k as f64, 0.0);
        let r_in = r - (&zl * h.adjoint() + &h * zl.adjoint()) / kf + &h * h.adjoint();
        let (_, t, j) = cand[li];
        Ok(CodeAidedResult {
            beacons,
            leader: Some(LeaderFit {
                dir,
                az_std_deg,
                el_std_deg,
                code_phase: j as f64 / s as f64,
                detection: t,
                threshold: t_acq,
                signature: h,
                amplitude,
                mirrored,
                image_el_deg,
                r_in,
            }),
        })
    }

    /// Candidates from chip sums `sums` (`[(q·127 + m)·M + i]`) whitened by `cov`:
    /// every code not in `exclude` whose statistic `energy/norm` passes the loose
    /// Beta(a, b) threshold, strongest first, at most [`MAX_CANDIDATES`].
    fn acquire(
        &mut self,
        sums: &[C64],
        cov: &CMatrix,
        norm: f64,
        a: usize,
        b: usize,
        exclude: &[Candidate],
    ) -> Result<Vec<Candidate>, DfError> {
        let m = cov.nrows();
        let blocks = (2 * m).div_ceil(LANES);
        let stride = blocks * LANES;
        let s = self.bank.samples_per_chip();
        let chol = cov.clone().cholesky().ok_or(DfError::SingularCovariance {
            min_eig: 0.0,
            max_eig: cov.trace().re,
        })?;
        let l = chol.l();
        self.sums_w.clear();
        self.sums_w.resize(s * CODE_LEN * stride, 0.0);
        let mut w = vec![C64::default(); m];
        for col in 0..s * CODE_LEN {
            let x = &sums[col * m..(col + 1) * m];
            for i in 0..m {
                let mut acc = x[i];
                for j in 0..i {
                    acc -= l[(i, j)] * w[j];
                }
                w[i] = acc / l[(i, i)];
            }
            let out = &mut self.sums_w[col * stride..(col + 1) * stride];
            for i in 0..m {
                out[i] = w[i].re as f32;
                out[m + i] = w[i].im as f32;
            }
        }
        let cells = (FAMILY_SIZE * self.bank.num_phases()) as f64;
        let t_loose = self.quantile(a, b, CANDIDATE_PFA / cells);
        let mut cand: Vec<Candidate> = self
            .bank
            .search(&self.sums_w, blocks)
            .iter()
            .enumerate()
            .map(|(c, p)| (c, p.energy / norm, p.phase_samples))
            .filter(|p| p.1 > t_loose && !exclude.iter().any(|e| e.0 == p.0))
            .collect();
        cand.sort_by(|a, b| b.1.total_cmp(&a.1));
        cand.truncate(MAX_CANDIDATES);
        Ok(cand)
    }

    /// Joint regression and pruning: drops the candidates whose joint statistic
    /// fails its threshold and regresses again, until all pass.
    fn confirm(
        &mut self,
        mut cand: Vec<Candidate>,
        r: &CMatrix,
        k: usize,
        p_cell: f64,
    ) -> Result<Option<(Vec<Candidate>, Joint)>, DfError> {
        let m = r.nrows();
        cand.truncate(k - 2 * m);
        for _ in 0..MAX_PRUNE_PASSES {
            if cand.is_empty() {
                return Ok(None);
            }
            let j = self.joint(&cand, r, k)?;
            let t_ver = self.quantile(m, k - cand.len() - m + 1, p_cell);
            let keep: Vec<bool> = j.stat.iter().map(|&u| u > t_ver).collect();
            if keep.iter().all(|&x| x) {
                return Ok(Some((cand, j)));
            }
            cand = cand
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(c, _)| *c)
                .collect();
        }
        Ok(None)
    }

    /// Chip sums of the block minus the candidates' estimated contributions
    /// `ĥ_k·s_k(n)`.
    fn residual_sums(&self, cand: &[Candidate], h: &CMatrix, m: usize, k: usize) -> Vec<C64> {
        let s = self.bank.samples_per_chip();
        let mut out = self.sums_x.clone();
        let mut cs = vec![0f64; s * CODE_LEN];
        for (c, &(code, _, j)) in cand.iter().enumerate() {
            let chips = &self.codes[code];
            cs.fill(0.0);
            for q in 0..s {
                for n in 0..k {
                    cs[q * CODE_LEN + ((n + q) / s) % CODE_LEN] +=
                        f64::from(chips[((n + j) / s) % CODE_LEN]);
                }
            }
            for (col, &v) in cs.iter().enumerate() {
                if v != 0.0 {
                    for i in 0..m {
                        out[col * m + i] -= h[(i, c)] * v;
                    }
                }
            }
        }
        out
    }

    /// Joint regression of the block on the candidates' waveforms.
    fn joint(&self, cand: &[Candidate], r: &CMatrix, k: usize) -> Result<Joint, DfError> {
        let m = r.nrows();
        let d = cand.len();
        let s = self.bank.samples_per_chip();
        // Z = X·S from the chip sums (exact, f64); S's Gram from packed sign bits.
        let mut z = CMatrix::zeros(m, d);
        let words = k.div_ceil(64);
        let mut bits = vec![0u64; d * words];
        for (c, &(code, _, j)) in cand.iter().enumerate() {
            let chips = &self.codes[code];
            let (l, q) = (j / s, j % s);
            for mm in 0..CODE_LEN {
                let g = f64::from(chips[(mm + l) % CODE_LEN]);
                let col = &self.sums_x[(q * CODE_LEN + mm) * m..(q * CODE_LEN + mm + 1) * m];
                for i in 0..m {
                    z[(i, c)] += col[i] * g;
                }
            }
            for n in 0..k {
                if chips[((n + j) / s) % CODE_LEN] < 0 {
                    bits[c * words + n / 64] |= 1 << (n % 64);
                }
            }
        }
        let mut g = DMatrix::<f64>::zeros(d, d);
        for a in 0..d {
            for b in a..d {
                let diff: u32 = (0..words)
                    .map(|w| (bits[a * words + w] ^ bits[b * words + w]).count_ones())
                    .sum();
                let v = k as f64 - 2.0 * f64::from(diff);
                g[(a, b)] = v;
                g[(b, a)] = v;
            }
        }
        let g_inv = g
            .cholesky()
            .ok_or(DfError::Geometry {
                operation: "code-aided joint estimate",
                needed: "linearly independent code waveforms",
                reason: "two detected codes coincide over the block".into(),
            })?
            .inverse();
        let g_inv_c = g_inv.map(|v| C64::new(v, 0.0));
        let h = &z * &g_inv_c;
        let e = r * C64::new(k as f64, 0.0) - &h * z.adjoint();
        let e = (&e + e.adjoint()) * C64::new(0.5, 0.0);
        let e_chol = e.clone().cholesky().ok_or(DfError::SingularCovariance {
            min_eig: 0.0,
            max_eig: e.trace().re,
        })?;
        let stat = (0..d)
            .map(|c| {
                let b: CVector = h.column(c) / C64::new(g_inv[(c, c)].sqrt(), 0.0);
                let beta = b.dotc(&e_chol.solve(&b)).re.max(0.0);
                beta / (1.0 + beta)
            })
            .collect();
        Ok(Joint {
            z,
            g_inv,
            h,
            e,
            stat,
        })
    }

    /// Upper `p` quantile of Beta(a, b), cached.
    fn quantile(&mut self, a: usize, b: usize, p: f64) -> f64 {
        if let Some(&(_, t)) = self.quantiles.iter().find(|(key, _)| *key == (a, b)) {
            return t;
        }
        let t = beta_upper_quantile(a, b.max(1), p);
        self.quantiles.push(((a, b), t));
        t
    }

    /// Newton ascent of `φ = ln f` from `start` (see [`NewtonAscent`]); returns the
    /// direction and φ there.
    fn refine(
        &self,
        q_inv: &CMatrix,
        z: &CVector,
        start: Direction,
        el_min_deg: f64,
        el_max_deg: f64,
    ) -> (Direction, f64) {
        let ascent = NewtonAscent {
            el_range_rad: (el_min_deg.to_radians(), el_max_deg.to_radians()),
            max_step_rad: 4f64.to_radians(),
            tol_rad: REFINE_TOL_DEG.to_radians(),
            max_iter: MAX_REFINE_ITER,
        };
        ascent.run(start, |az, el| {
            ml_derivatives(&self.manifold, q_inv, z, az, el)
        })
    }
}

/// The joint regression of one candidate set.
struct Joint {
    /// X·S, M × d.
    z: CMatrix,
    /// (SᵀS)⁻¹.
    g_inv: DMatrix<f64>,
    /// Signatures Ĥ = X·S·(SᵀS)⁻¹, M × d.
    h: CMatrix,
    /// Residual scatter matrix K·R − Ĥ·(XS)ᴴ.
    e: CMatrix,
    /// Each candidate's joint test statistic u.
    stat: Vec<f64>,
}

/// The array's steering vector with its derivatives in azimuth and elevation.
#[derive(Debug, Clone)]
pub struct Manifold {
    pos: Vec<Vector3<f64>>,
    gain: Vec<f64>,
    phase: Vec<f64>,
    k: f64,
}

/// `a` and its first (az, el) and second (az az, az el, el el) derivatives, per radian.
pub struct SteeringDerivs {
    pub a: CVector,
    pub d: [CVector; 2],
    pub dd: [CVector; 3],
}

impl Manifold {
    /// The manifold of `geometry`.
    pub fn new(geometry: &ArrayGeometry) -> Self {
        Self {
            pos: geometry.elements.iter().map(|e| e.pos_m).collect(),
            gain: geometry.elements.iter().map(|e| e.gain).collect(),
            phase: geometry.elements.iter().map(|e| e.phase_rad).collect(),
            k: geometry.wavenumber(),
        }
    }

    /// Steering vector at (az, el), radians.
    pub fn steering(&self, az: f64, el: f64) -> CVector {
        let u = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
        CVector::from_iterator(
            self.pos.len(),
            (0..self.pos.len()).map(|i| {
                C64::from_polar(self.gain[i], self.k * self.pos[i].dot(&u) + self.phase[i])
            }),
        )
    }

    /// Steering vector and derivatives at (az, el), radians.
    pub fn derivs(&self, az: f64, el: f64) -> SteeringDerivs {
        let [u, u_a, u_e, u_aa, u_ae, u_ee] = super::music::unit_derivatives(az, el);
        let m = self.pos.len();
        let j = C64::new(0.0, 1.0);
        let mut out = SteeringDerivs {
            a: CVector::zeros(m),
            d: [CVector::zeros(m), CVector::zeros(m)],
            dd: [CVector::zeros(m), CVector::zeros(m), CVector::zeros(m)],
        };
        for i in 0..m {
            let p = &self.pos[i];
            let a = C64::from_polar(self.gain[i], self.k * p.dot(&u) + self.phase[i]);
            let (pa, pe) = (self.k * p.dot(&u_a), self.k * p.dot(&u_e));
            let (paa, pae, pee) = (
                self.k * p.dot(&u_aa),
                self.k * p.dot(&u_ae),
                self.k * p.dot(&u_ee),
            );
            out.a[i] = a;
            out.d[0][i] = a * j * pa;
            out.d[1][i] = a * j * pe;
            out.dd[0][i] = a * (j * paa - pa * pa);
            out.dd[1][i] = a * (j * pae - pa * pe);
            out.dd[2][i] = a * (j * pee - pe * pe);
        }
        out
    }
}

/// `φ = ln(|aᴴz|²) − ln(aᴴWa)` (z = Wĥ, W = Q⁻¹) with its gradient and Hessian in
/// (az, el) radians.
fn ml_derivatives(
    manifold: &Manifold,
    w: &CMatrix,
    z: &CVector,
    az: f64,
    el: f64,
) -> (f64, Vector2<f64>, Matrix2<f64>) {
    let sd = manifold.derivs(az, el);
    let c = sd.a.dotc(z);
    let cp = [sd.d[0].dotc(z), sd.d[1].dotc(z)];
    let cpq = [sd.dd[0].dotc(z), sd.dd[1].dotc(z), sd.dd[2].dotc(z)];
    let wa = w * &sd.a;
    let wd = [w * &sd.d[0], w * &sd.d[1]];
    let n = c.norm_sqr().max(1e-300);
    let d = sd.a.dotc(&wa).re.max(1e-300);
    let np = [2.0 * (c.conj() * cp[0]).re, 2.0 * (c.conj() * cp[1]).re];
    let dp = [2.0 * sd.d[0].dotc(&wa).re, 2.0 * sd.d[1].dotc(&wa).re];
    let idx = |p: usize, q: usize| if p == q { 2 * p } else { 1 };
    let mut g = Vector2::zeros();
    let mut hess = Matrix2::zeros();
    for p in 0..2 {
        g[p] = np[p] / n - dp[p] / d;
        for q in 0..2 {
            let npq = 2.0 * (cp[q].conj() * cp[p] + c.conj() * cpq[idx(p, q)]).re;
            let dpq = 2.0 * (sd.d[p].dotc(&wd[q]) + sd.dd[idx(p, q)].dotc(&wa)).re;
            hess[(p, q)] = npq / n - np[p] * np[q] / (n * n) - dpq / d + dp[p] * dp[q] / (d * d);
        }
    }
    (n.ln() - d.ln(), g, hess)
}

/// Standard deviations (az, el, degrees) from the Fisher information of a known
/// waveform's direction (module docs), with the amplitude `aᴴWh/aᴴWa` used in it:
/// signature `h`, `w_inv` = Q⁻¹, `k_eff` the code's effective energy.
pub fn fisher_std_deg(
    manifold: &Manifold,
    dir: &Direction,
    h: &CVector,
    w_inv: &CMatrix,
    k_eff: f64,
) -> (f64, f64, C64) {
    let sd = manifold.derivs(dir.az_deg.to_radians(), dir.el_deg.to_radians());
    let wa = w_inv * &sd.a;
    let aw_a = sd.a.dotc(&wa).re.max(1e-300);
    let alpha = wa.dotc(h) / aw_a;
    let wd = [w_inv * &sd.d[0], w_inv * &sd.d[1]];
    let mut j = Matrix2::zeros();
    for p in 0..2 {
        for q in 0..2 {
            let v = sd.d[p].dotc(&wd[q]) - sd.d[p].dotc(&wa) * wa.dotc(&sd.d[q]) / aw_a;
            j[(p, q)] = 2.0 * alpha.norm_sqr() * k_eff * v.re;
        }
    }
    let std = |v: f64| {
        if v.is_finite() && v > 0.0 {
            v.sqrt().to_degrees()
        } else {
            f64::INFINITY
        }
    };
    match j.try_inverse() {
        Some(inv) => (std(inv[(0, 0)]), std(inv[(1, 1)]), alpha),
        None => (f64::INFINITY, f64::INFINITY, alpha),
    }
}

/// `P(X > t)` for X ~ Beta(a, b), integers a, b ≥ 1: `P(Bin(a + b − 1, t) ≤ a − 1)`.
pub fn beta_upper_tail(a: usize, b: usize, t: f64) -> f64 {
    if t <= 0.0 {
        return 1.0;
    }
    if t >= 1.0 {
        return 0.0;
    }
    let n = (a + b - 1) as f64;
    let (lt, l1t) = (t.ln(), (1.0 - t).ln());
    let mut log_binom = 0.0f64;
    let mut sum = 0.0;
    for i in 0..a {
        if i > 0 {
            log_binom += (n - i as f64 + 1.0).ln() - (i as f64).ln();
        }
        sum += (log_binom + i as f64 * lt + (n - i as f64) * l1t).exp();
    }
    sum.min(1.0)
}

/// The t with `P(X > t) = p` for X ~ Beta(a, b) (bisection, to 1e-12).
pub fn beta_upper_quantile(a: usize, b: usize, p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if beta_upper_tail(a, b, mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The binomial form of the Beta tail against numerical integration of the
    /// density for Beta(3, 5) (to 1e-9), and the quantile inverts it.
    #[test]
    fn beta_tail_matches_the_integrated_density() {
        let (a, b) = (3usize, 5usize);
        // B(3, 5) = 2!·4!/7! = 1/105.
        let pdf = |x: f64| 105.0 * x * x * (1.0 - x).powi(4);
        let t = 0.3;
        let steps = 20_000;
        let h = (1.0 - t) / steps as f64;
        let integral: f64 = (0..steps)
            .map(|i| {
                let x0 = t + i as f64 * h;
                (pdf(x0) + 4.0 * pdf(x0 + 0.5 * h) + pdf(x0 + h)) * h / 6.0
            })
            .sum();
        assert!((beta_upper_tail(a, b, t) - integral).abs() < 1e-9);
        let q = beta_upper_quantile(16, 240, 1e-10);
        assert!(
            (beta_upper_tail(16, 240, q) / 1e-10 - 1.0).abs() < 1e-6,
            "{q}"
        );
    }

    /// The analytic gradient and Hessian of the ML criterion against central
    /// differences, on a random Q and signature.
    #[test]
    fn ml_derivatives_match_finite_differences() {
        let array = ArrayGeometry::default_airframe();
        let man = Manifold::new(&array);
        let m = array.len();
        let b = CMatrix::from_fn(m, m, |i, j| {
            C64::new(
                ((i * 7 + j * 3) % 5) as f64 * 0.1,
                ((i + 2 * j) % 3) as f64 * 0.1,
            )
        });
        let q = &b * b.adjoint() + CMatrix::identity(m, m);
        let w = q.try_inverse().expect("invertible");
        let h = array.steering(&Direction::new(40.0, 10.0)) * C64::new(0.7, 0.2);
        let z = &w * &h;
        let (az, el) = (0.75, 0.2);
        let (_, g, hess) = ml_derivatives(&man, &w, &z, az, el);
        let eps = 1e-5;
        let f = |a: f64, e: f64| ml_derivatives(&man, &w, &z, a, e);
        let ga = (f(az + eps, el).0 - f(az - eps, el).0) / (2.0 * eps);
        let ge = (f(az, el + eps).0 - f(az, el - eps).0) / (2.0 * eps);
        assert!(
            (ga - g[0]).abs() < 1e-5 * (1.0 + g[0].abs()),
            "{ga} {}",
            g[0]
        );
        assert!(
            (ge - g[1]).abs() < 1e-5 * (1.0 + g[1].abs()),
            "{ge} {}",
            g[1]
        );
        let haa = (f(az + eps, el).1[0] - f(az - eps, el).1[0]) / (2.0 * eps);
        let hae = (f(az, el + eps).1[0] - f(az, el - eps).1[0]) / (2.0 * eps);
        let hee = (f(az, el + eps).1[1] - f(az, el - eps).1[1]) / (2.0 * eps);
        for (num, an) in [
            (haa, hess[(0, 0)]),
            (hae, hess[(0, 1)]),
            (hee, hess[(1, 1)]),
        ] {
            assert!((num - an).abs() < 1e-4 * (1.0 + an.abs()), "{num} vs {an}");
        }
    }
}
