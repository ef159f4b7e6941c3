//! 2-D MUSIC (Schmidt, "Multiple emitter location and signal parameter estimation",
//! IEEE Trans. AP 34(3), 1986) in azimuth and elevation, on any geometry.
//!
//! The pseudo-spectrum `P = 1/(aᴴ·En·Enᴴ·a)` is evaluated as
//! `‖a‖²/(‖a‖² − ‖Esᴴa‖²)` (normalised so a direction entirely in the noise subspace is
//! 0 dB), which needs only the few signal eigenvectors. The manifold on the coarse grid
//! is precomputed once, stored as the real matrix `[Re A; Im A]`, so the grid
//! evaluation is a blocked real matrix product with the few signal eigenvectors. Each local maximum of the grid is then refined by
//! Newton's method on the true (continuous) spectrum with exact first and second
//! derivatives of the steering vector, to a step below 1e-5°.

use super::{CMatrix, DfError};
use nalgebra::{DMatrix, Matrix2, Vector2, Vector3};
use rf_model::{ArrayGeometry, C64, Direction};

/// Grid points per block of the grid kernel (the grid is padded to a multiple).
const GRID_LANES: usize = 16;

/// Search region and resolution of 2-D MUSIC.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MusicConfig {
    /// Lowest azimuth searched, degrees (body frame, clockwise from +x).
    pub az_min_deg: f64,
    /// Highest azimuth searched, degrees; `az_max_deg − az_min_deg = 360` is the full
    /// circle (wrapping, no edge).
    pub az_max_deg: f64,
    /// Lowest elevation searched, degrees, ≥ −90.
    pub el_min_deg: f64,
    /// Highest elevation searched, degrees, ≤ 90.
    pub el_max_deg: f64,
    /// Coarse grid step in azimuth, degrees.
    pub az_step_deg: f64,
    /// Coarse grid step in elevation, degrees.
    pub el_step_deg: f64,
    /// Newton refinement stops when a step is smaller than this, degrees.
    pub refine_tol_deg: f64,
    /// Refinement gives up after this many Newton steps.
    pub max_refine_iter: usize,
}

impl Default for MusicConfig {
    /// Full azimuth circle, elevation ±60° (followers see leaders near the horizon),
    /// a 4° × 6° coarse grid: fine against the ≈ 68° (azimuth) null-to-null
    /// beamwidth of the default array and its wider elevation beam, coarse enough for
    /// the frame budget; the refinement does the rest.
    fn default() -> Self {
        Self {
            az_min_deg: 0.0,
            az_max_deg: 360.0,
            el_min_deg: -60.0,
            el_max_deg: 60.0,
            az_step_deg: 4.0,
            el_step_deg: 6.0,
            refine_tol_deg: 1e-5,
            max_refine_iter: 40,
        }
    }
}

impl MusicConfig {
    /// Check ranges; errors name the field and the accepted range.
    pub fn validate(&self) -> Result<(), DfError> {
        let bad = |name, value: f64, expected| {
            Err(DfError::Config {
                name,
                value: value.to_string(),
                expected,
            })
        };
        let span = self.az_max_deg - self.az_min_deg;
        if !(span > 0.0 && span <= 360.0) {
            return bad(
                "az_max_deg",
                self.az_max_deg,
                "az_min_deg < az_max_deg <= az_min_deg + 360",
            );
        }
        if !(-90.0..=90.0).contains(&self.el_min_deg) {
            return bad("el_min_deg", self.el_min_deg, "-90..=90 degrees");
        }
        if !(-90.0..=90.0).contains(&self.el_max_deg) || self.el_max_deg < self.el_min_deg {
            return bad("el_max_deg", self.el_max_deg, "el_min_deg..=90 degrees");
        }
        if !(self.az_step_deg > 0.0 && self.az_step_deg <= 30.0) {
            return bad("az_step_deg", self.az_step_deg, "0 < step <= 30 degrees");
        }
        if !(self.el_step_deg > 0.0 && self.el_step_deg <= 30.0) {
            return bad("el_step_deg", self.el_step_deg, "0 < step <= 30 degrees");
        }
        if !(self.refine_tol_deg > 0.0 && self.refine_tol_deg <= 0.01) {
            return bad(
                "refine_tol_deg",
                self.refine_tol_deg,
                "0 < tol <= 0.01 degrees",
            );
        }
        Ok(())
    }

    fn full_circle(&self) -> bool {
        self.az_max_deg - self.az_min_deg >= 360.0 - 1e-9
    }
}

/// One refined spectrum peak.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MusicPeak {
    /// Refined direction.
    #[serde(flatten)]
    pub dir: Direction,
    /// Pseudo-spectrum at the peak, dB over a direction in the noise subspace. Its
    /// height says how well the direction fits the signal subspace, not how strong
    /// the source is.
    pub spectrum_db: f64,
}

/// 2-D MUSIC over a precomputed coarse grid of one array.
#[derive(Debug, Clone)]
pub struct Music2d {
    config: MusicConfig,
    positions_m: Vec<Vector3<f64>>,
    gains: Vec<f64>,
    phases_rad: Vec<f64>,
    wavenumber: f64,
    az_deg: Vec<f64>,
    el_deg: Vec<f64>,
    /// `[Re A; Im A]` transposed, G × 2M (column k contiguous over the grid points),
    /// grid point g = el_index·n_az + az_index.
    /// Single precision: the grid only has to rank neighbouring points, and f32
    /// doubles the lanes per instruction; the refinement runs in f64.
    manifold_t: DMatrix<f32>,
    norm2: f64,
    /// Real form of Esᴴ, 2P × 2M (capacity P = M − 1).
    es_real: DMatrix<f64>,
    /// Real form of Esᴴ, row-major 2P × 2M.
    w_rows: Vec<f32>,
    /// `‖Esᴴa‖²/‖a‖²` on the grid.
    fit: Vec<f64>,
    candidates: Vec<(usize, f64)>,
}

impl Music2d {
    /// Precompute the manifold of `geometry` on the grid of `config`.
    pub fn new(geometry: &ArrayGeometry, config: MusicConfig) -> Result<Self, DfError> {
        config.validate()?;
        let m = geometry.len();
        if m < 2 {
            return Err(DfError::Geometry {
                operation: "MUSIC",
                needed: "at least 2 elements",
                reason: format!("the array has {m}"),
            });
        }
        let span = config.az_max_deg - config.az_min_deg;
        let n_az = if config.full_circle() {
            (360.0 / config.az_step_deg).round().max(1.0) as usize
        } else {
            (span / config.az_step_deg).floor() as usize + 1
        };
        let az_step = if config.full_circle() {
            360.0 / n_az as f64
        } else {
            config.az_step_deg
        };
        let az_deg: Vec<f64> = (0..n_az)
            .map(|i| config.az_min_deg + i as f64 * az_step)
            .collect();
        let n_el =
            ((config.el_max_deg - config.el_min_deg) / config.el_step_deg).floor() as usize + 1;
        let el_deg: Vec<f64> = (0..n_el)
            .map(|i| config.el_min_deg + i as f64 * config.el_step_deg)
            .collect();
        let g = n_az * n_el;
        // Padded to whole kernel blocks with zero columns (their fit is 0, never a peak).
        let padded = g.div_ceil(GRID_LANES) * GRID_LANES;
        let mut manifold_t = DMatrix::zeros(padded, 2 * m);
        let mut a = vec![C64::new(0.0, 0.0); m];
        for (ie, &el) in el_deg.iter().enumerate() {
            for (ia, &az) in az_deg.iter().enumerate() {
                geometry.steering_into(&Direction::new(az, el).unit_vector(), &mut a);
                let col = ie * n_az + ia;
                for (k, v) in a.iter().enumerate() {
                    manifold_t[(col, k)] = v.re as f32;
                    manifold_t[(col, m + k)] = v.im as f32;
                }
            }
        }
        let norm2 = geometry.elements.iter().map(|e| e.gain * e.gain).sum();
        let p_max = m - 1;
        Ok(Self {
            config,
            positions_m: geometry.elements.iter().map(|e| e.pos_m).collect(),
            gains: geometry.elements.iter().map(|e| e.gain).collect(),
            phases_rad: geometry.elements.iter().map(|e| e.phase_rad).collect(),
            wavenumber: geometry.wavenumber(),
            az_deg,
            el_deg,
            manifold_t,
            norm2,
            es_real: DMatrix::zeros(2 * p_max, 2 * m),
            w_rows: Vec::with_capacity(4 * p_max * m),
            fit: vec![0.0; padded],
            candidates: Vec::with_capacity(64),
        })
    }

    /// The search configuration.
    pub fn config(&self) -> &MusicConfig {
        &self.config
    }

    /// Number of elements.
    pub fn elements(&self) -> usize {
        self.positions_m.len()
    }

    /// Grid azimuths and elevations, degrees.
    pub fn grid_axes(&self) -> (&[f64], &[f64]) {
        (&self.az_deg, &self.el_deg)
    }

    /// Pseudo-spectrum in dB on the coarse grid for the signal subspace `es` (M × P,
    /// orthonormal columns), indexed `[el_index · n_az + az_index]`.
    pub fn grid_spectrum_db(&mut self, es: &CMatrix) -> Vec<f64> {
        self.evaluate_grid(es);
        let g = self.az_deg.len() * self.el_deg.len();
        self.fit[..g].iter().map(|&f| fit_to_db(f)).collect()
    }

    /// Pseudo-spectrum at one direction, dB.
    pub fn spectrum_db_at(&self, es: &CMatrix, dir: &Direction) -> f64 {
        let mut a = vec![C64::new(0.0, 0.0); self.elements()];
        self.steering(dir, &mut a);
        let mut h = 0.0;
        for p in 0..es.ncols() {
            let b: C64 = es.column(p).iter().zip(&a).map(|(e, x)| e.conj() * x).sum();
            h += b.norm_sqr();
        }
        fit_to_db(h / self.norm2)
    }

    /// The `n` highest peaks of the spectrum for signal subspace `es` (M × P), each
    /// refined on the continuous spectrum, highest first. Fewer are returned when the
    /// spectrum has fewer distinct maxima in the search region.
    pub fn search(&mut self, es: &CMatrix, n: usize) -> Result<Vec<MusicPeak>, DfError> {
        if es.nrows() != self.elements() || es.ncols() >= self.elements() {
            return Err(DfError::TooManySources {
                requested: es.ncols(),
                elements: self.elements(),
                max: self.elements() - 1,
            });
        }
        if n == 0 || es.ncols() == 0 {
            return Ok(Vec::new());
        }
        self.evaluate_grid(es);
        self.find_local_maxima();
        // Refine a few more candidates than needed: two grid maxima may climb to the
        // same peak.
        let take = self.candidates.len().min(n + 2);
        let mut peaks: Vec<MusicPeak> = Vec::with_capacity(take);
        for c in 0..take {
            let g = self.candidates[c].0;
            let n_az = self.az_deg.len();
            let start = Direction::new(self.az_deg[g % n_az], self.el_deg[g / n_az]);
            let dir = self.refine(es, start);
            let spectrum_db = self.spectrum_db_at(es, &dir);
            let duplicate = peaks.iter().any(|p| {
                p.dir.angle_to_deg(&dir)
                    < 0.5 * self.config.az_step_deg.min(self.config.el_step_deg)
            });
            if !duplicate {
                peaks.push(MusicPeak { dir, spectrum_db });
            }
        }
        peaks.sort_by(|a, b| b.spectrum_db.total_cmp(&a.spectrum_db));
        peaks.truncate(n);
        Ok(peaks)
    }

    fn evaluate_grid(&mut self, es: &CMatrix) {
        let (m, p) = (self.elements(), es.ncols());
        // Rows of Esᴴ·a: Re = ErᵀAr + EiᵀAi, Im = ErᵀAi − EiᵀAr.
        let w = &mut self.es_real;
        for q in 0..p {
            for k in 0..m {
                let e = es[(k, q)];
                w[(q, k)] = e.re;
                w[(q, m + k)] = e.im;
                w[(p + q, k)] = -e.im;
                w[(p + q, m + k)] = e.re;
            }
        }
        // Register-blocked: 16 grid points × up to 8 rows of Esᴴ·a in registers, one load
        // of the manifold per 8 row updates. Rows go in groups of 8, then the rest.
        let inv = 1.0 / self.norm2;
        let total = self.fit.len();
        let m2 = 2 * m;
        let w = &mut self.w_rows;
        w.clear();
        for r in 0..2 * p {
            for k in 0..m2 {
                w.push(self.es_real[(r, k)] as f32);
            }
        }
        self.fit.fill(0.0);
        let man = self.manifold_t.as_slice();
        let mut r0 = 0;
        while r0 < 2 * p {
            let rows = (2 * p - r0).min(8);
            let wr = &w[r0 * m2..(r0 + rows) * m2];
            fit_rows_dispatch(rows, wr, m2, man, total, &mut self.fit);
            r0 += rows;
        }
        for f in self.fit.iter_mut() {
            *f *= inv;
        }
    }

    fn find_local_maxima(&mut self) {
        let (n_az, n_el) = (self.az_deg.len(), self.el_deg.len());
        let wrap = self.config.full_circle();
        self.candidates.clear();
        for ie in 0..n_el {
            for ia in 0..n_az {
                let v = self.fit[ie * n_az + ia];
                let mut is_max = true;
                'nb: for de in -1i64..=1 {
                    for da in -1i64..=1 {
                        if de == 0 && da == 0 {
                            continue;
                        }
                        let je = ie as i64 + de;
                        if je < 0 || je >= n_el as i64 {
                            continue;
                        }
                        let mut ja = ia as i64 + da;
                        if wrap {
                            ja = ja.rem_euclid(n_az as i64);
                        } else if ja < 0 || ja >= n_az as i64 {
                            continue;
                        }
                        let u = self.fit[je as usize * n_az + ja as usize];
                        // Ties go to the earlier grid point so a plateau yields one.
                        let earlier = (de, da) < (0, 0);
                        if u > v || (earlier && u == v) {
                            is_max = false;
                            break 'nb;
                        }
                    }
                }
                if is_max {
                    self.candidates.push((ie * n_az + ia, v));
                }
            }
        }
        self.candidates.sort_by(|a, b| b.1.total_cmp(&a.1));
    }

    fn steering(&self, dir: &Direction, out: &mut [C64]) {
        let u = dir.unit_vector();
        for (k, o) in out.iter_mut().enumerate() {
            let ph = self.wavenumber * self.positions_m[k].dot(&u) + self.phases_rad[k];
            *o = C64::from_polar(self.gains[k], ph);
        }
    }

    /// Fit `h = ‖Esᴴa‖²` with its gradient and Hessian in (az, el) radians.
    fn fit_derivatives(&self, es: &CMatrix, az: f64, el: f64) -> (f64, Vector2<f64>, Matrix2<f64>) {
        let [u, u_a, u_e, u_aa, u_ae, u_ee] = unit_derivatives(az, el);
        let k = self.wavenumber;
        let j = C64::new(0.0, 1.0);
        let (mut h, mut g, mut hess) = (0.0, Vector2::zeros(), Matrix2::zeros());
        let m = self.positions_m.len();
        // Per element: a_i, and the phase derivatives k·p·u_x (steering computed once).
        let mut a = [C64::default(); 64];
        let mut d = [[0.0f64; 5]; 64];
        let big = m > 64;
        let mut a_vec = Vec::new();
        let mut d_vec = Vec::new();
        let (a, d): (&mut [C64], &mut [[f64; 5]]) = if big {
            a_vec.resize(m, C64::default());
            d_vec.resize(m, [0.0; 5]);
            (&mut a_vec, &mut d_vec)
        } else {
            (&mut a[..m], &mut d[..m])
        };
        for (i, p) in self.positions_m.iter().enumerate() {
            a[i] = C64::from_polar(self.gains[i], k * p.dot(&u) + self.phases_rad[i]);
            d[i] = [
                k * p.dot(&u_a),
                k * p.dot(&u_e),
                k * p.dot(&u_aa),
                k * p.dot(&u_ae),
                k * p.dot(&u_ee),
            ];
        }
        for q in 0..es.ncols() {
            let (mut b, mut ba, mut be) = (C64::default(), C64::default(), C64::default());
            let (mut baa, mut bae, mut bee) = (C64::default(), C64::default(), C64::default());
            for i in 0..m {
                let e = es[(i, q)].conj() * a[i];
                let [pa, pe, paa, pae, pee] = d[i];
                b += e;
                ba += e * j * pa;
                be += e * j * pe;
                baa += e * (j * paa - pa * pa);
                bae += e * (j * pae - pa * pe);
                bee += e * (j * pee - pe * pe);
            }
            h += b.norm_sqr();
            g[0] += 2.0 * (b.conj() * ba).re;
            g[1] += 2.0 * (b.conj() * be).re;
            hess[(0, 0)] += 2.0 * (ba.norm_sqr() + (b.conj() * baa).re);
            hess[(1, 1)] += 2.0 * (be.norm_sqr() + (b.conj() * bee).re);
            let off = 2.0 * ((ba.conj() * be).re + (b.conj() * bae).re);
            hess[(0, 1)] += off;
            hess[(1, 0)] += off;
        }
        (h, g, hess)
    }

    /// Newton ascent of `‖Esᴴa‖²` from a grid point (see [`newton_ascent`]).
    fn refine(&self, es: &CMatrix, start: Direction) -> Direction {
        let max_step = self
            .config
            .az_step_deg
            .max(self.config.el_step_deg)
            .to_radians();
        let ascent = NewtonAscent {
            el_range_rad: (
                self.config.el_min_deg.to_radians(),
                self.config.el_max_deg.to_radians(),
            ),
            max_step_rad: max_step,
            tol_rad: self.config.refine_tol_deg.to_radians(),
            max_iter: self.config.max_refine_iter,
        };
        ascent
            .run(start, |az, el| self.fit_derivatives(es, az, el))
            .0
    }
}

/// Damped Newton ascent over (azimuth, elevation) in radians, shared by the MUSIC
/// peak refinement and the code-aided ML refinement: a step that does not improve
/// the objective is halved, a non-concave Hessian falls back to a scaled gradient
/// step, elevation is clamped to its range, and the ascent stops once a step moves
/// less than the tolerance.
pub(super) struct NewtonAscent {
    pub el_range_rad: (f64, f64),
    pub max_step_rad: f64,
    pub tol_rad: f64,
    pub max_iter: usize,
}

impl NewtonAscent {
    /// Ascend from `start`; `f(az, el)` gives the objective, its gradient and its
    /// Hessian. Returns the direction reached and the objective there.
    pub fn run(
        &self,
        start: Direction,
        mut f: impl FnMut(f64, f64) -> (f64, Vector2<f64>, Matrix2<f64>),
    ) -> (Direction, f64) {
        let (lo, hi) = self.el_range_rad;
        let (max_step, tol) = (self.max_step_rad, self.tol_rad);
        let mut x = Vector2::new(start.az_deg.to_radians(), start.el_deg.to_radians());
        let (mut h, mut g, mut hess) = f(x[0], x[1]);
        for _ in 0..self.max_iter {
            let mut step = match (-hess).cholesky() {
                Some(ch) => ch.solve(&g),
                None => g * (max_step * 0.25 / g.norm().max(1e-300)),
            };
            if step.norm() > max_step {
                step *= max_step / step.norm();
            }
            let mut accepted = false;
            for _ in 0..20 {
                let mut trial = x + step;
                trial[1] = trial[1].clamp(lo, hi);
                let (ht, gt, hesst) = f(trial[0], trial[1]);
                if ht >= h {
                    let moved = (trial - x).norm();
                    x = trial;
                    (h, g, hess) = (ht, gt, hesst);
                    accepted = true;
                    if moved < tol {
                        return (to_direction(x), h);
                    }
                    break;
                }
                step *= 0.5;
                if step.norm() < tol * 1e-3 {
                    break;
                }
            }
            if !accepted {
                break;
            }
        }
        (to_direction(x), h)
    }
}

/// Runs [`fit_rows`] for `rows` ∈ {2, 4, 6, 8}, with AVX2 + FMA when the CPU has them
/// (checked at run time, so the binary still runs on any x86-64 or other target).
fn fit_rows_dispatch(
    rows: usize,
    w: &[f32],
    m2: usize,
    man: &[f32],
    total: usize,
    fit: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            unsafe { fit_rows_avx2(rows, w, m2, man, total, fit) };
            return;
        }
    }
    match rows {
        8 => fit_rows::<8, false>(w, m2, man, total, fit),
        6 => fit_rows::<6, false>(w, m2, man, total, fit),
        4 => fit_rows::<4, false>(w, m2, man, total, fit),
        _ => fit_rows::<2, false>(w, m2, man, total, fit),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fit_rows_avx2(
    rows: usize,
    w: &[f32],
    m2: usize,
    man: &[f32],
    total: usize,
    fit: &mut [f64],
) {
    match rows {
        8 => fit_rows::<8, true>(w, m2, man, total, fit),
        6 => fit_rows::<6, true>(w, m2, man, total, fit),
        4 => fit_rows::<4, true>(w, m2, man, total, fit),
        _ => fit_rows::<2, true>(w, m2, man, total, fit),
    }
}

/// Adds `Σ_r (w_r·a_g)²` over the `R` rows of `w` (row-major R × m2) to `fit[g]` for
/// every grid point g of `man` (column-major total × m2). Register-blocked: 16 grid
/// points × R rows of accumulators. `FMA` uses fused multiply-adds (only where the
/// CPU has them: without, `mul_add` is a slow library call).
#[inline(always)]
fn fit_rows<const R: usize, const FMA: bool>(
    w: &[f32],
    m2: usize,
    man: &[f32],
    total: usize,
    fit: &mut [f64],
) {
    const L: usize = GRID_LANES;
    debug_assert_eq!(total % L, 0);
    let mut g = 0;
    while g + L <= total {
        let mut acc = [[0.0f32; L]; R];
        for k in 0..m2 {
            let a = &man[k * total + g..k * total + g + L];
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let wk = w[r * m2 + k];
                for l in 0..L {
                    acc_r[l] = if FMA {
                        wk.mul_add(a[l], acc_r[l])
                    } else {
                        acc_r[l] + wk * a[l]
                    };
                }
            }
        }
        for l in 0..L {
            let mut s = 0.0f64;
            for acc_r in &acc {
                s += f64::from(acc_r[l]) * f64::from(acc_r[l]);
            }
            fit[g + l] += s;
        }
        g += L;
    }
}

fn to_direction(x: Vector2<f64>) -> Direction {
    Direction::new(x[0].to_degrees(), x[1].to_degrees().clamp(-90.0, 90.0))
}

/// `fit = ‖Esᴴa‖²/‖a‖²` in [0, 1] → pseudo-spectrum `1/(1 − fit)` in dB.
fn fit_to_db(fit: f64) -> f64 {
    -10.0 * (1.0 - fit).max(1e-15).log10()
}

/// The direction's unit vector (body FRD, docs/conventions.md) at (az, el) radians
/// and its derivatives: `[u, ∂u/∂az, ∂u/∂el, ∂²u/∂az², ∂²u/∂az∂el, ∂²u/∂el²]`, for
/// the Newton steps of the MUSIC peak and of the code-aided ML refinement.
pub(crate) fn unit_derivatives(az: f64, el: f64) -> [Vector3<f64>; 6] {
    let (sa, ca, se, ce) = (az.sin(), az.cos(), el.sin(), el.cos());
    [
        Vector3::new(ce * ca, ce * sa, -se),
        Vector3::new(-ce * sa, ce * ca, 0.0),
        Vector3::new(-se * ca, -se * sa, -ce),
        Vector3::new(-ce * ca, -ce * sa, 0.0),
        Vector3::new(se * sa, -se * ca, 0.0),
        Vector3::new(-ce * ca, -ce * sa, se),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_range_is_refused_with_its_name() {
        let c = MusicConfig {
            el_min_deg: -95.0,
            ..MusicConfig::default()
        };
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains("el_min_deg"), "{e}");
    }
}
