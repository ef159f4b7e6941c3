//! The leader's ground reflection fitted as a second path of its signature.
//!
//! Over flat ground a beacon arrives twice: directly, and from its mirror image
//! below the ground (rf_model::synth's two-ray model). The two paths carry the
//! same code within a fraction of a chip (metres of extra path against 300 m per
//! chip), so the code cannot separate them: the leader's jointly estimated
//! signature is
//!
//! `ĥ = α₁·a(az, el₁) + α₂·a(az, el₂) + noise`, noise ~ CN(0, Q/K_eff),
//!
//! the image at the same azimuth (a vertical plane of incidence; exact for a level
//! array, within the tilt for a tilted one) and below the direct path, `|α₂| <
//! |α₁|` (a reflection loses power: |Γ| ≤ 1 and the longer path). Fitting one
//! plane wave to it (the known-waveform ML of `coded`) leaves the azimuth right
//! but pulls the elevation towards the image, by how much depends on the two
//! paths' phase difference: with the default two-ring array (6 cm of vertical
//! aperture), leader 30–50 m away at the follower's height, 15 m above ground,
//! the single-path elevation was off by ±7° while its Fisher σ said 0.04°. That
//! is the elevation error that kept the `scale` group leaders on GPS.
//!
//! The fit: maximise the concentrated likelihood
//! `J(az, el₁, el₂) = bᴴG⁻¹b`, `b = Aᴴ·Q⁻¹·ĥ`, `G = Aᴴ·Q⁻¹·A`, `A = [a₁ a₂]`,
//! on a 2° grid of (el₁, el₂) at the single-path azimuth, then by a pattern
//! search in all three. It is kept when it explains significantly more than one
//! path, `K_eff·(J₂ − J₁) ≥` [`MIN_GAIN`] (twice that is χ² with 3 degrees of
//! freedom when there is no second path: P ≈ 10⁻³), and the image is weaker than
//! the direct path. Its accuracy: the Fisher information of (az, el₁) with el₂
//! and both amplitudes as nuisance parameters.

use super::coded::Manifold;
use super::{CMatrix, CVector};
use nalgebra::{Matrix2, Matrix3, Vector2};
use rf_model::{C64, Direction};

/// Below this gain in log-likelihood the second path is not believed.
pub const MIN_GAIN: f64 = 10.0;
/// The image lies at least this far below the direct path, deg: closer, the two
/// steering vectors are nearly parallel and the fit is ill-conditioned.
const MIN_SEPARATION_DEG: f64 = 10.0;
/// Grid step of the coarse search, deg.
const GRID_DEG: f64 = 2.0;
/// Pattern search: first and last step, deg, and an evaluation cap.
const FIRST_STEP_DEG: f64 = 1.0;
const LAST_STEP_DEG: f64 = 2e-3;
const MAX_EVALS: usize = 400;

/// A two-path fit of the leader's signature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoRayFit {
    /// The direct path's direction.
    pub direct: Direction,
    /// The image's elevation (same azimuth), deg.
    pub image_el_deg: f64,
    /// Standard deviations of the direct direction (az, el), deg.
    pub az_std_deg: f64,
    pub el_std_deg: f64,
    /// The direct path's complex amplitude.
    pub amplitude: C64,
    /// `K_eff·(J₂ − J₁)`: how much better two paths explain the signature.
    pub gain: f64,
}

/// The two paths' steering vectors and the quantities of `J` at one point.
struct Eval {
    j: f64,
    alpha: [C64; 2],
}

struct Problem<'a> {
    manifold: &'a Manifold,
    w: &'a CMatrix,
    z: CVector,
}

impl Problem<'_> {
    fn eval(&self, az_deg: f64, el1_deg: f64, el2_deg: f64) -> Option<Eval> {
        let a1 = self
            .manifold
            .steering(az_deg.to_radians(), el1_deg.to_radians());
        let a2 = self
            .manifold
            .steering(az_deg.to_radians(), el2_deg.to_radians());
        let wa1 = self.w * &a1;
        let wa2 = self.w * &a2;
        two_path(&a1, &wa1, &a2, &wa2, &self.z)
    }
}

/// `J` and the amplitudes from two steering vectors and their whitened copies.
fn two_path(a1: &CVector, wa1: &CVector, a2: &CVector, wa2: &CVector, z: &CVector) -> Option<Eval> {
    let g11 = a1.dotc(wa1).re;
    let g22 = a2.dotc(wa2).re;
    let g12 = a1.dotc(wa2);
    let det = g11 * g22 - g12.norm_sqr();
    if det.is_nan() || det <= 1e-9 * g11 * g22 {
        return None;
    }
    let (b1, b2) = (a1.dotc(z), a2.dotc(z));
    let j = (g22 * b1.norm_sqr() + g11 * b2.norm_sqr() - 2.0 * (b1.conj() * g12 * b2).re) / det;
    // α = G⁻¹b.
    let alpha = [
        (b1 * g22 - g12 * b2) / det,
        (b2 * g11 - g12.conj() * b1) / det,
    ];
    Some(Eval { j, alpha })
}

/// The leader's signature as the code-aided pass estimated it.
#[derive(Debug, Clone, Copy)]
pub struct Signature<'a> {
    /// ĥ, the leader's jointly estimated signature.
    pub h: &'a CVector,
    /// Q⁻¹, the inverse interference-plus-noise covariance.
    pub w: &'a CMatrix,
    /// The code's effective energy (ĥ's noise is CN(0, Q/K_eff)).
    pub k_eff: f64,
}

/// Fits the ground image to `sig`, starting from the single-path direction
/// `single` whose criterion `|aᴴQ⁻¹ĥ|²/aᴴQ⁻¹a` is `single_j`, the direct path's
/// elevation within `el_range_deg`. `None` when one path explains it as well
/// (module docs).
pub fn fit(
    manifold: &Manifold,
    sig: Signature<'_>,
    single: &Direction,
    single_j: f64,
    el_range_deg: (f64, f64),
) -> Option<TwoRayFit> {
    let Signature { h, w, k_eff } = sig;
    let (el_min_deg, el_max_deg) = el_range_deg;
    let p = Problem {
        manifold,
        w,
        z: w * h,
    };
    let az = single.az_deg;
    // Coarse grid at the single-path azimuth: steering vectors once per elevation.
    let n = (180.0 / GRID_DEG).round() as usize + 1;
    let els: Vec<f64> = (0..n).map(|i| -90.0 + i as f64 * GRID_DEG).collect();
    let vecs: Vec<(CVector, CVector)> = els
        .iter()
        .map(|el| {
            let a = manifold.steering(az.to_radians(), el.to_radians());
            let wa = w * &a;
            (a, wa)
        })
        .collect();
    let mut best: Option<(f64, f64, f64)> = None;
    for (i, e1) in els.iter().enumerate() {
        if *e1 < el_min_deg || *e1 > el_max_deg {
            continue;
        }
        for (j, e2) in els.iter().enumerate().take(i) {
            if *e2 > e1 - MIN_SEPARATION_DEG {
                break;
            }
            let Some(ev) = two_path(&vecs[i].0, &vecs[i].1, &vecs[j].0, &vecs[j].1, &p.z) else {
                continue;
            };
            if best.is_none_or(|b| ev.j > b.0) {
                best = Some((ev.j, *e1, *e2));
            }
        }
    }
    let (_, e1, e2) = best?;
    // Pattern search in (az, el₁, el₂), within the constraints.
    let feasible = |x: &[f64; 3]| {
        (el_min_deg..=el_max_deg).contains(&x[1])
            && x[2] >= -90.0
            && x[2] <= x[1] - MIN_SEPARATION_DEG
    };
    let value = |x: &[f64; 3]| {
        if feasible(x) {
            p.eval(x[0], x[1], x[2]).map_or(f64::NEG_INFINITY, |e| e.j)
        } else {
            f64::NEG_INFINITY
        }
    };
    let mut x = [az, e1, e2];
    let mut fx = value(&x);
    let mut step = FIRST_STEP_DEG;
    let mut evals = 0;
    while step >= LAST_STEP_DEG && evals < MAX_EVALS {
        let mut moved = false;
        for d in 0..3 {
            for s in [step, -step] {
                let mut y = x;
                y[d] += s;
                let fy = value(&y);
                evals += 1;
                if fy > fx {
                    (x, fx) = (y, fy);
                    moved = true;
                    break;
                }
            }
        }
        if !moved {
            step *= 0.5;
        }
    }
    let ev = p.eval(x[0], x[1], x[2])?;
    let gain = k_eff * (ev.j - single_j);
    if gain.is_nan() || gain < MIN_GAIN || ev.alpha[1].norm() >= ev.alpha[0].norm() {
        return None;
    }
    let (az_std_deg, el_std_deg) = fisher_std_deg(manifold, w, &x, &ev.alpha, k_eff);
    Some(TwoRayFit {
        direct: Direction::new(rf_model::geometry::wrap_deg_360(x[0]), x[1]),
        image_el_deg: x[2],
        az_std_deg,
        el_std_deg,
        amplitude: ev.alpha[0],
        gain,
    })
}

/// Standard deviations (az, el₁), deg, from the Fisher information of
/// (az, el₁, el₂) with both complex amplitudes as nuisance:
/// `J = 2·K_eff·Re[DᴴWD − DᴴWA·(AᴴWA)⁻¹·AᴴWD]`, D the model's derivatives.
fn fisher_std_deg(
    manifold: &Manifold,
    w: &CMatrix,
    x: &[f64; 3],
    alpha: &[C64; 2],
    k_eff: f64,
) -> (f64, f64) {
    let (az, e1, e2) = (x[0].to_radians(), x[1].to_radians(), x[2].to_radians());
    let s1 = manifold.derivs(az, e1);
    let s2 = manifold.derivs(az, e2);
    let d = [
        &s1.d[0] * alpha[0] + &s2.d[0] * alpha[1],
        &s1.d[1] * alpha[0],
        &s2.d[1] * alpha[1],
    ];
    let a = [&s1.a, &s2.a];
    let wa = [w * a[0], w * a[1]];
    let wd: Vec<CVector> = d.iter().map(|v| w * v).collect();
    let g = Matrix2::new(
        a[0].dotc(&wa[0]),
        a[0].dotc(&wa[1]),
        a[1].dotc(&wa[0]),
        a[1].dotc(&wa[1]),
    );
    let Some(g_inv) = g.try_inverse() else {
        return (f64::INFINITY, f64::INFINITY);
    };
    let mut fim = Matrix3::zeros();
    for p in 0..3 {
        // AᴴW·D_p
        let adp = Vector2::new(a[0].dotc(&wd[p]), a[1].dotc(&wd[p]));
        for q in 0..3 {
            let adq = Vector2::new(a[0].dotc(&wd[q]), a[1].dotc(&wd[q]));
            let proj = (adp.adjoint() * g_inv * adq)[(0, 0)];
            fim[(p, q)] = 2.0 * k_eff * (d[p].dotc(&wd[q]) - proj).re;
        }
    }
    let std = |v: f64| {
        if v.is_finite() && v > 0.0 {
            v.sqrt().to_degrees()
        } else {
            f64::INFINITY
        }
    };
    match fim.try_inverse() {
        Some(inv) => (std(inv[(0, 0)]), std(inv[(1, 1)])),
        None => (f64::INFINITY, f64::INFINITY),
    }
}
