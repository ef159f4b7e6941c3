//! Uniform linear arrays: 1-D MUSIC with its cone ambiguity, and the gridless
//! root-MUSIC (Barabell 1983) and LS-ESPRIT (Roy & Kailath 1989).
//!
//! A ULA measures only the cone angle θ between its axis `d` and the direction `u`
//! (`d·u = cos θ`): every direction on that cone gives the same steering vector. The
//! paper's eq. 4, `ψ = (2πf/c)·δ·sin θ·sin φ`, is one such case (axis along body y,
//! with θ, φ spherical angles measured from the vertical). Estimates here are cone
//! angles from the axis, in [0°, 180°], with the cone described by [`ConeEstimate`].

use super::{CMatrix, DfError};
use nalgebra::{DMatrix, Vector3};
use rf_model::{ArrayGeometry, C64, Direction};

/// The elements of a ULA in order along its axis.
#[derive(Debug, Clone, PartialEq)]
pub struct UlaLayout {
    /// Element indices sorted along the axis.
    pub order: Vec<usize>,
    /// Unit vector along the axis (from the first to the last element), body FRD.
    pub axis: Vector3<f64>,
    /// Distance between neighbours, metres.
    pub spacing_m: f64,
    /// Wavenumber 2π/λ, rad/m.
    pub wavenumber: f64,
}

impl UlaLayout {
    /// Detect a ULA: collinear, equally spaced elements (tolerance 1e-6 λ).
    pub fn detect(geometry: &ArrayGeometry) -> Result<Self, DfError> {
        let not_ula = |reason: String| DfError::Geometry {
            operation: "ULA method",
            needed: "a uniform linear array (collinear, equally spaced elements)",
            reason,
        };
        let m = geometry.len();
        if m < 2 {
            return Err(not_ula(format!("the array has {m} element(s)")));
        }
        let p0 = geometry.elements[0].pos_m;
        let (far, _) = geometry
            .elements
            .iter()
            .enumerate()
            .map(|(i, e)| (i, (e.pos_m - p0).norm()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let axis0 = geometry.elements[far].pos_m - p0;
        let tol = 1e-6 * geometry.wavelength_m();
        if axis0.norm() <= tol {
            return Err(not_ula("all elements coincide".into()));
        }
        // Canonical orientation: the largest component of the axis is positive, so a
        // ULA along body y runs towards +y whatever the channel order.
        let mut axis0 = axis0.normalize();
        if axis0[axis0.iamax()] < 0.0 {
            axis0 = -axis0;
        }
        let mut proj: Vec<(usize, f64)> = geometry
            .elements
            .iter()
            .enumerate()
            .map(|(i, e)| (i, (e.pos_m - p0).dot(&axis0)))
            .collect();
        for (i, e) in geometry.elements.iter().enumerate() {
            let off = (e.pos_m - p0) - axis0 * (e.pos_m - p0).dot(&axis0);
            if off.norm() > tol {
                return Err(not_ula(format!(
                    "element {i} is {:.3e} m off the axis",
                    off.norm()
                )));
            }
        }
        proj.sort_by(|a, b| a.1.total_cmp(&b.1));
        let spacing_m = (proj[m - 1].1 - proj[0].1) / (m - 1) as f64;
        for (n, &(i, s)) in proj.iter().enumerate() {
            if (s - proj[0].1 - n as f64 * spacing_m).abs() > tol {
                return Err(not_ula(format!(
                    "element {i} is not on the {spacing_m:.4} m spacing"
                )));
            }
        }
        let first = geometry.elements[proj[0].0].pos_m;
        let last = geometry.elements[proj[m - 1].0].pos_m;
        Ok(Self {
            order: proj.iter().map(|p| p.0).collect(),
            axis: (last - first).normalize(),
            spacing_m,
            wavenumber: geometry.wavenumber(),
        })
    }

    /// Electrical phase step between neighbours for cone angle θ: `k·δ·cos θ`.
    pub fn phase_step(&self, cone_deg: f64) -> f64 {
        self.wavenumber * self.spacing_m * cone_deg.to_radians().cos()
    }

    /// Cone angle (degrees) for an electrical phase step, if one exists.
    fn cone_from_phase(&self, psi: f64) -> Option<f64> {
        let c = psi / (self.wavenumber * self.spacing_m);
        (c.abs() <= 1.0 + 1e-9).then(|| c.clamp(-1.0, 1.0).acos().to_degrees())
    }

    /// The rows of `es` (element order) reordered along the axis.
    fn reorder(&self, es: &CMatrix) -> CMatrix {
        CMatrix::from_fn(es.nrows(), es.ncols(), |r, c| es[(self.order[r], c)])
    }

    fn require_half_wavelength(&self, operation: &'static str) -> Result<(), DfError> {
        let half = std::f64::consts::PI / self.wavenumber;
        if self.spacing_m > half * (1.0 + 1e-6) {
            return Err(DfError::Geometry {
                operation,
                needed: "element spacing of at most half a wavelength",
                reason: format!(
                    "spacing is {:.4} m, half a wavelength is {half:.4} m: the phase step would be ambiguous",
                    self.spacing_m
                ),
            });
        }
        Ok(())
    }
}

/// A cone-angle estimate from a ULA and the set of directions it stands for.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ConeEstimate {
    /// Angle between the array axis and the direction of the source, degrees in
    /// [0, 180]. 90° is broadside.
    pub cone_deg: f64,
    /// Pseudo-spectrum at the estimate, dB (root-MUSIC and ESPRIT: NaN).
    pub spectrum_db: f64,
    /// The array axis (unit vector, body FRD): the source is anywhere on the cone of
    /// half-angle `cone_deg` around it.
    pub axis: [f64; 3],
}

impl ConeEstimate {
    /// The directions at elevation `el_deg` on this cone (0, 1 or 2 azimuths): the
    /// ambiguity a ULA cannot resolve (e.g. front/back for an axis along body y).
    pub fn directions_at_elevation(&self, el_deg: f64) -> Vec<Direction> {
        let d = Vector3::new(self.axis[0], self.axis[1], self.axis[2]);
        let (se, ce) = el_deg.to_radians().sin_cos();
        let rho = d.x.hypot(d.y);
        if ce.abs() < 1e-12 || rho < 1e-12 {
            // Looking straight up/down, or a vertical axis: every azimuth or none.
            let on_cone = ((-d.z * se) - self.cone_deg.to_radians().cos()).abs() < 1e-9;
            return if on_cone {
                vec![Direction::new(0.0, el_deg)]
            } else {
                Vec::new()
            };
        }
        let c = (self.cone_deg.to_radians().cos() + d.z * se) / (ce * rho);
        if c.abs() > 1.0 {
            return Vec::new();
        }
        let phi0 = d.y.atan2(d.x);
        let delta = c.acos();
        let mut out = vec![Direction::new((phi0 + delta).to_degrees(), el_deg)];
        if delta > 1e-9 && (std::f64::consts::PI - delta) > 1e-9 {
            out.push(Direction::new((phi0 - delta).to_degrees(), el_deg));
        }
        out
    }

    /// One line saying what the estimate means.
    pub fn description(&self) -> String {
        format!(
            "cone of half-angle {:.3} deg around the array axis ({:.3}, {:.3}, {:.3}) body FRD: every direction on it fits",
            self.cone_deg, self.axis[0], self.axis[1], self.axis[2]
        )
    }
}

/// 1-D MUSIC over the cone angle: a grid of `step_deg` over [0°, 180°], then golden-
/// section refinement of each local maximum to 1e-6°. `es` is the signal subspace in
/// element order (M × P). Returns at most `n` peaks, highest first.
pub fn music_1d(
    layout: &UlaLayout,
    es: &CMatrix,
    n: usize,
    step_deg: f64,
) -> Result<Vec<ConeEstimate>, DfError> {
    check_subspace(layout, es)?;
    if !(step_deg > 0.0 && step_deg <= 10.0) {
        return Err(DfError::Config {
            name: "step_deg",
            value: step_deg.to_string(),
            expected: "0 < step <= 10 degrees",
        });
    }
    let es = layout.reorder(es);
    let m = es.nrows();
    let fit = |cone: f64| -> f64 {
        let psi = layout.phase_step(cone);
        let mut h = 0.0;
        for q in 0..es.ncols() {
            let b: C64 = (0..m)
                .map(|i| es[(i, q)].conj() * C64::from_polar(1.0, psi * i as f64))
                .sum();
            h += b.norm_sqr();
        }
        h / m as f64
    };
    let n_grid = (180.0 / step_deg).round() as usize + 1;
    let grid: Vec<f64> = (0..n_grid)
        .map(|i| (i as f64 * step_deg).min(180.0))
        .collect();
    let vals: Vec<f64> = grid.iter().map(|&c| fit(c)).collect();
    let mut peaks = Vec::new();
    for i in 0..n_grid {
        let left = if i > 0 {
            vals[i - 1]
        } else {
            f64::NEG_INFINITY
        };
        let right = if i + 1 < n_grid {
            vals[i + 1]
        } else {
            f64::NEG_INFINITY
        };
        if vals[i] > left && vals[i] >= right {
            let (lo, hi) = (
                (grid[i] - step_deg).max(0.0),
                (grid[i] + step_deg).min(180.0),
            );
            let cone = golden_max(&fit, lo, hi, 1e-6);
            peaks.push(ConeEstimate {
                cone_deg: cone,
                spectrum_db: -10.0 * (1.0 - fit(cone)).max(1e-15).log10(),
                axis: layout.axis.into(),
            });
        }
    }
    peaks.sort_by(|a, b| b.spectrum_db.total_cmp(&a.spectrum_db));
    peaks.truncate(n);
    Ok(peaks)
}

/// Root-MUSIC: the roots of `aᴴ(z)·En·Enᴴ·a(z)` nearest the unit circle give the
/// phase steps directly (no grid). `es` is the signal subspace in element order.
pub fn root_music(layout: &UlaLayout, es: &CMatrix) -> Result<Vec<ConeEstimate>, DfError> {
    let Some(es) = gridless_subspace(layout, es, "root-MUSIC")? else {
        return Ok(Vec::new());
    };
    let (m, p) = es.shape();
    let c = CMatrix::identity(m, m) - &es * es.adjoint();
    // D(z) = Σ_l c_l z^l, c_l = Σ_{j−i=l} C_ij; times z^(M−1): degree 2M−2,
    // coefficient of z^(l+M−1) is c_l.
    let deg = 2 * m - 2;
    let mut coef = vec![C64::default(); deg + 1];
    for i in 0..m {
        for j in 0..m {
            coef[j + m - 1 - i] += c[(i, j)];
        }
    }
    let roots = polynomial_roots(&coef)?;
    let mut inside: Vec<C64> = roots
        .into_iter()
        .filter(|z| z.norm() <= 1.0 + 1e-9)
        .collect();
    inside.sort_by(|a, b| (1.0 - a.norm()).abs().total_cmp(&(1.0 - b.norm()).abs()));
    Ok(cones_from_roots(layout, inside.iter(), p))
}

/// LS-ESPRIT on the two maximally overlapping subarrays (elements 0..M−1 and 1..M):
/// the eigenvalues of `Φ = Es1⁺·Es2` are `exp(jψ_p)`. `es` is in element order.
pub fn esprit(layout: &UlaLayout, es: &CMatrix) -> Result<Vec<ConeEstimate>, DfError> {
    let Some(es) = gridless_subspace(layout, es, "ESPRIT")? else {
        return Ok(Vec::new());
    };
    let (m, p) = es.shape();
    let e1 = es.rows(0, m - 1).into_owned();
    let e2 = es.rows(1, m - 1).into_owned();
    let normal = e1.adjoint() * &e1;
    let rhs = e1.adjoint() * &e2;
    let phi = normal.lu().solve(&rhs).ok_or(DfError::NoConvergence {
        method: "ESPRIT least squares",
    })?;
    let eig = eigenvalues_general(phi)?;
    Ok(cones_from_roots(layout, eig.iter(), p))
}

/// The checked signal subspace in array order for a gridless method, or `None`
/// when there are no sources.
fn gridless_subspace(
    layout: &UlaLayout,
    es: &CMatrix,
    method: &'static str,
) -> Result<Option<CMatrix>, DfError> {
    check_subspace(layout, es)?;
    layout.require_half_wavelength(method)?;
    let es = layout.reorder(es);
    Ok((es.ncols() > 0).then_some(es))
}

/// Cone angles from at most `p` phase steps `exp(jψ)` (the first that map to a
/// real cone), in increasing cone angle. Gridless methods have no spectrum height.
fn cones_from_roots<'a>(
    layout: &UlaLayout,
    roots: impl Iterator<Item = &'a C64>,
    p: usize,
) -> Vec<ConeEstimate> {
    let mut out: Vec<ConeEstimate> = roots
        .filter_map(|z| layout.cone_from_phase(z.arg()))
        .take(p)
        .map(|cone_deg| ConeEstimate {
            cone_deg,
            spectrum_db: f64::NAN,
            axis: layout.axis.into(),
        })
        .collect();
    out.sort_by(|a, b| a.cone_deg.total_cmp(&b.cone_deg));
    out
}

fn check_subspace(layout: &UlaLayout, es: &CMatrix) -> Result<(), DfError> {
    let m = layout.order.len();
    if es.nrows() != m || es.ncols() >= m {
        return Err(DfError::TooManySources {
            requested: es.ncols(),
            elements: m,
            max: m - 1,
        });
    }
    Ok(())
}

/// Roots of `Σ coef[i]·z^i` (highest coefficient last) from the eigenvalues of the
/// companion matrix.
fn polynomial_roots(coef: &[C64]) -> Result<Vec<C64>, DfError> {
    let mut c = coef.to_vec();
    while c.len() > 1 && c.last().is_some_and(|v| v.norm() < 1e-14) {
        c.pop();
    }
    let deg = c.len() - 1;
    if deg == 0 {
        return Ok(Vec::new());
    }
    let lead = c[deg];
    let mut comp = DMatrix::<C64>::zeros(deg, deg);
    for i in 1..deg {
        comp[(i, i - 1)] = C64::new(1.0, 0.0);
    }
    for i in 0..deg {
        comp[(i, deg - 1)] = -c[i] / lead;
    }
    eigenvalues_general(comp)
}

fn eigenvalues_general(m: DMatrix<C64>) -> Result<Vec<C64>, DfError> {
    let schur = nalgebra::Schur::try_new(m, 1e-14, 100_000).ok_or(DfError::NoConvergence {
        method: "complex Schur decomposition",
    })?;
    let (_, t) = schur.unpack();
    Ok((0..t.nrows()).map(|i| t[(i, i)]).collect())
}

fn golden_max(f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64, tol: f64) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > tol {
        if f1 < f2 {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        } else {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ula_along_y(m: usize) -> ArrayGeometry {
        let lambda = rf_model::SPEED_OF_LIGHT_MPS / 2.4e9;
        let pos: Vec<_> = (0..m)
            .map(|k| Vector3::new(0.0, k as f64 * lambda / 2.0, 0.0))
            .collect();
        ArrayGeometry::from_positions(&pos, 2.4e9)
    }

    #[test]
    fn detects_a_ula_in_any_element_order_and_refuses_a_ring() {
        let mut g = ula_along_y(5);
        g.elements.swap(0, 3);
        let l = UlaLayout::detect(&g).unwrap();
        assert_eq!(l.order, vec![3, 1, 2, 0, 4]);
        let ring: Vec<_> = (0..6)
            .map(|k| {
                let a = k as f64;
                Vector3::new(a.cos(), a.sin(), 0.0) * 0.05
            })
            .collect();
        let e = UlaLayout::detect(&ArrayGeometry::from_positions(&ring, 2.4e9)).unwrap_err();
        assert!(e.to_string().contains("uniform linear array"), "{e}");
    }

    #[test]
    fn cone_of_an_axis_along_y_is_the_front_back_pair() {
        let c = ConeEstimate {
            cone_deg: 60.0,
            spectrum_db: 0.0,
            axis: [0.0, 1.0, 0.0],
        };
        let dirs = c.directions_at_elevation(0.0);
        let mut az: Vec<f64> = dirs.iter().map(|d| d.az_deg).collect();
        az.sort_by(f64::total_cmp);
        assert!(
            (az[0] - 30.0).abs() < 1e-9 && (az[1] - 150.0).abs() < 1e-9,
            "{az:?}"
        );
    }
}
