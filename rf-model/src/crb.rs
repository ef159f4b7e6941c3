//! The stochastic (unconditional) Cramér–Rao bound on azimuth and elevation.
//!
//! For d uncorrelated sources with powers p_i (matrix S = diag p), noise power σ² per
//! element and K snapshots, with A = [a(θ_1) … a(θ_d)], R = A·S·Aᴴ + σ²·I,
//! P⊥ = I − A(AᴴA)⁻¹Aᴴ and D = [∂a/∂az_1 … ∂a/∂az_d, ∂a/∂el_1 … ∂a/∂el_d] (per radian),
//! the Fisher information of the 2d angles is (Stoica & Nehorai 1990; Stoica, Larsson
//! & Gershman 2001 for several parameters per source)
//!
//! FIM = (2K/σ²)·Re{ (Dᴴ·P⊥·D) ⊙ (𝟙₂ₓ₂ ⊗ (S·Aᴴ·R⁻¹·A·S))ᵀ }
//!
//! and CRB = FIM⁻¹. A parameter the array cannot see at all (its FIM row is zero, e.g.
//! the elevation of a source in the plane of a planar array, or the azimuth of a
//! source at the zenith) gets an infinite bound; the rest are bounded with it removed.

use crate::C64;
use crate::geometry::{ArrayGeometry, Direction};
use nalgebra::{DMatrix, DVector};

/// Standard deviations bounding any unbiased estimator, for one source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrbEntry {
    /// Azimuth bound, degrees (infinite when unidentifiable).
    pub az_std_deg: f64,
    /// Elevation bound, degrees (infinite when unidentifiable).
    pub el_std_deg: f64,
}

/// Why a bound could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CrbError {
    /// No sources given.
    #[error("CRB: no sources given")]
    NoSources,
    /// The stochastic bound needs fewer sources than elements.
    #[error("CRB: {sources} sources need more than {elements} elements (at most elements − 1)")]
    TooManySources { sources: usize, elements: usize },
    /// A power, the noise or the snapshot count is not positive and finite.
    #[error("CRB: {what} = {value} is out of range; expected a finite number > 0")]
    OutOfRange { what: &'static str, value: f64 },
    /// The Fisher information is singular beyond unidentifiable parameters: e.g. two
    /// sources in the same direction, or ambiguous steering vectors.
    #[error("CRB: the Fisher information matrix is singular (coincident or ambiguous sources)")]
    Singular,
}

/// Relative size below which a Fisher-information diagonal entry counts as zero.
const UNIDENTIFIABLE_REL: f64 = 1e-12;

/// Stochastic CRB for `sources` (direction and linear power, in the same unit as
/// `noise_power`), `noise_power` per element and `snapshots` snapshots.
pub fn stochastic_crb(
    array: &ArrayGeometry,
    sources: &[(Direction, f64)],
    noise_power: f64,
    snapshots: usize,
) -> Result<Vec<CrbEntry>, CrbError> {
    let (m, d) = (array.len(), sources.len());
    if d == 0 {
        return Err(CrbError::NoSources);
    }
    if d >= m {
        return Err(CrbError::TooManySources {
            sources: d,
            elements: m,
        });
    }
    let positive = |what, value: f64| {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(CrbError::OutOfRange { what, value })
        }
    };
    positive("noise power", noise_power)?;
    positive("snapshots", snapshots as f64)?;
    for (_, p) in sources {
        positive("source power", *p)?;
    }

    let mut a = DMatrix::<C64>::zeros(m, d);
    let mut dm = DMatrix::<C64>::zeros(m, 2 * d);
    for (i, (dir, _)) in sources.iter().enumerate() {
        a.set_column(i, &array.steering(dir));
        let (da, de) = array.steering_derivatives(dir);
        dm.set_column(i, &da);
        dm.set_column(d + i, &de);
    }
    let s = DMatrix::from_diagonal(&DVector::from_iterator(
        d,
        sources.iter().map(|(_, p)| C64::new(*p, 0.0)),
    ));
    let ah = a.adjoint();
    let r = &a * &s * &ah + DMatrix::<C64>::identity(m, m) * C64::new(noise_power, 0.0);
    let r_inv = r.try_inverse().ok_or(CrbError::Singular)?;
    let aha_inv = (&ah * &a).try_inverse().ok_or(CrbError::Singular)?;
    let p_perp = DMatrix::<C64>::identity(m, m) - &a * aha_inv * &ah;
    let h = dm.adjoint() * p_perp * &dm;
    let g = &s * &ah * r_inv * &a * &s;
    let scale = 2.0 * snapshots as f64 / noise_power;
    let fim = DMatrix::<f64>::from_fn(2 * d, 2 * d, |i, j| {
        scale * (h[(i, j)] * g[(j % d, i % d)]).re
    });

    // Drop parameters the array cannot see; bound the rest.
    let max_diag = (0..2 * d).map(|i| fim[(i, i)]).fold(0.0, f64::max);
    let seen: Vec<usize> = (0..2 * d)
        .filter(|&i| fim[(i, i)] > UNIDENTIFIABLE_REL * max_diag)
        .collect();
    let mut var = vec![f64::INFINITY; 2 * d];
    if !seen.is_empty() {
        let sub = DMatrix::from_fn(seen.len(), seen.len(), |i, j| fim[(seen[i], seen[j])]);
        let chol = sub.cholesky().ok_or(CrbError::Singular)?;
        let inv = chol.inverse();
        for (k, &i) in seen.iter().enumerate() {
            let v = inv[(k, k)];
            if !(v.is_finite() && v > 0.0) {
                return Err(CrbError::Singular);
            }
            var[i] = v;
        }
    }
    Ok((0..d)
        .map(|i| CrbEntry {
            az_std_deg: var[i].sqrt().to_degrees(),
            el_std_deg: var[d + i].sqrt().to_degrees(),
        })
        .collect())
}

/// Null-to-null widths of the conventional (phased-sum) beam steered at `dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beamwidth {
    /// Width in azimuth at the beam's elevation, degrees of azimuth.
    pub az_deg: f64,
    /// Width in elevation along the vertical great circle through the beam, degrees.
    pub el_deg: f64,
}

impl Beamwidth {
    /// The larger of the two widths, degrees.
    pub fn max_deg(&self) -> f64 {
        self.az_deg.max(self.el_deg)
    }
}

/// Search step of the beamwidth, degrees.
const BEAM_STEP_DEG: f64 = 0.02;

/// Null-to-null beamwidth of the conventional beam B(θ) = |a(dir)ᴴ·a(θ)|² at `dir`: on
/// each side of the main lobe the first local minimum of the pattern, in an azimuth cut
/// and in an elevation cut. A side with no minimum within 180° gives an infinite width.
pub fn null_to_null_beamwidth_deg(array: &ArrayGeometry, dir: &Direction) -> Beamwidth {
    let w = array.steering(dir);
    let gain = |u: &nalgebra::Vector3<f64>| {
        let mut a = vec![C64::new(0.0, 0.0); array.len()];
        array.steering_into(u, &mut a);
        w.iter()
            .zip(&a)
            .map(|(wi, ai)| wi.conj() * ai)
            .sum::<C64>()
            .norm_sqr()
    };
    let (az0, el0) = (dir.az_deg, dir.el_deg);
    let az_cut = |t: f64| Direction::new(az0 + t, el0).unit_vector();
    let el_cut = |t: f64| {
        // Past the zenith the great circle continues on the far side (az + 180°).
        let (az, el) = (az0.to_radians(), (el0 + t).to_radians());
        nalgebra::Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
    };
    let peak = gain(&dir.unit_vector());
    let side = |cut: &dyn Fn(f64) -> nalgebra::Vector3<f64>, sign: f64| {
        let mut prev = peak;
        let mut t = BEAM_STEP_DEG;
        while t <= 180.0 {
            let g = gain(&cut(sign * t));
            // A tolerance keeps rounding on a flat pattern from posing as a minimum.
            if g > prev + 1e-9 * peak {
                return t - BEAM_STEP_DEG;
            }
            prev = g;
            t += BEAM_STEP_DEG;
        }
        f64::INFINITY
    };
    Beamwidth {
        az_deg: side(&az_cut, 1.0) + side(&az_cut, -1.0),
        el_deg: side(&el_cut, 1.0) + side(&el_cut, -1.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::SPEED_OF_LIGHT_MPS;
    use nalgebra::Vector3;

    fn ula(m: usize) -> ArrayGeometry {
        let f = 2.4e9;
        let lambda = SPEED_OF_LIGHT_MPS / f;
        let pos: Vec<_> = (0..m)
            .map(|k| Vector3::new(0.0, k as f64 * lambda / 2.0, 0.0))
            .collect();
        ArrayGeometry::from_positions(&pos, f)
    }

    #[test]
    fn single_source_ula_matches_the_closed_form() {
        // Half-wavelength ULA, angle θ from broadside (here az with the array on body y):
        // CRB(θ) = 6·(1 + M·SNR) / (K·M²·(M²−1)·SNR²·π²·cos²θ).
        for &(m, snr_db, k, az) in &[(4usize, 10.0, 256usize, 30.0), (8, 0.0, 100, -10.0)] {
            let snr: f64 = 10f64.powf(snr_db / 10.0);
            let mf = m as f64;
            let theta = f64::to_radians(az);
            let closed = 6.0 * (1.0 + mf * snr)
                / (k as f64
                    * mf
                    * mf
                    * (mf * mf - 1.0)
                    * snr
                    * snr
                    * (std::f64::consts::PI * theta.cos()).powi(2));
            let crb = stochastic_crb(&ula(m), &[(Direction::new(az, 0.0), snr)], 1.0, k).unwrap();
            let want_deg = closed.sqrt().to_degrees();
            assert!(
                (crb[0].az_std_deg - want_deg).abs() < 1e-9 * want_deg,
                "{crb:?} vs {want_deg}"
            );
            // A line array sees no elevation at el = 0.
            assert!(crb[0].el_std_deg.is_infinite());
        }
    }

    #[test]
    fn bound_falls_with_snapshots_as_one_over_root_k() {
        let arr = ula(6);
        let src = [
            (Direction::new(20.0, 0.0), 10.0),
            (Direction::new(60.0, 0.0), 10.0),
        ];
        let a = stochastic_crb(&arr, &src, 1.0, 100).unwrap();
        let b = stochastic_crb(&arr, &src, 1.0, 400).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x.az_std_deg / y.az_std_deg - 2.0).abs() < 1e-9);
        }
    }

    #[test]
    fn planar_array_cannot_bound_elevation_at_the_horizon() {
        let lambda = SPEED_OF_LIGHT_MPS / 2.4e9;
        let r = lambda / (4.0 * (std::f64::consts::PI / 8.0).sin());
        let pos: Vec<_> = (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 8.0;
                Vector3::new(r * a.cos(), r * a.sin(), 0.0)
            })
            .collect();
        let uca = ArrayGeometry::from_positions(&pos, 2.4e9);
        let at0 = stochastic_crb(&uca, &[(Direction::new(45.0, 0.0), 10.0)], 1.0, 256).unwrap();
        assert!(at0[0].el_std_deg.is_infinite() && at0[0].az_std_deg.is_finite());
        let at10 = stochastic_crb(&uca, &[(Direction::new(45.0, 10.0), 10.0)], 1.0, 256).unwrap();
        let at30 = stochastic_crb(&uca, &[(Direction::new(45.0, 30.0), 10.0)], 1.0, 256).unwrap();
        assert!(
            at10[0].el_std_deg > 2.5 * at30[0].el_std_deg,
            "∝ 1/sin el near 0"
        );
    }

    #[test]
    fn bad_requests_are_errors() {
        let arr = ula(4);
        let d = Direction::new(0.0, 0.0);
        assert_eq!(stochastic_crb(&arr, &[], 1.0, 10), Err(CrbError::NoSources));
        assert!(matches!(
            stochastic_crb(&arr, &[(d, 1.0); 4], 1.0, 10),
            Err(CrbError::TooManySources {
                sources: 4,
                elements: 4
            })
        ));
        assert!(matches!(
            stochastic_crb(&arr, &[(d, 1.0)], 0.0, 10),
            Err(CrbError::OutOfRange { .. })
        ));
        assert!(matches!(
            stochastic_crb(&arr, &[(d, 1.0)], 1.0, 0),
            Err(CrbError::OutOfRange { .. })
        ));
        assert_eq!(
            stochastic_crb(&arr, &[(d, 1.0), (d, 1.0)], 1.0, 10),
            Err(CrbError::Singular)
        );
    }

    #[test]
    fn ula_beamwidth_matches_the_first_nulls() {
        // Half-wavelength ULA of M elements at broadside: nulls at sin θ = ±2/M.
        let m = 8;
        let bw = null_to_null_beamwidth_deg(&ula(m), &Direction::new(0.0, 0.0));
        let want = 2.0 * (2.0 / m as f64).asin().to_degrees();
        assert!(
            (bw.az_deg - want).abs() < 2.0 * BEAM_STEP_DEG,
            "{bw:?} vs {want}"
        );
    }

    fn stacked_rings(ring_spacing_wl: f64) -> ArrayGeometry {
        let lambda = SPEED_OF_LIGHT_MPS / 2.4e9;
        let r = lambda / (4.0 * (std::f64::consts::PI / 8.0).sin());
        let mut pos = Vec::new();
        for z in [-0.5, 0.5] {
            for k in 0..8 {
                let a = std::f64::consts::TAU * k as f64 / 8.0;
                pos.push(Vector3::new(
                    r * a.cos(),
                    r * a.sin(),
                    z * ring_spacing_wl * lambda,
                ));
            }
        }
        ArrayGeometry::from_positions(&pos, 2.4e9)
    }

    /// |a(d1)ᴴ·a(d2)| / M: 1 means the array cannot tell d1 from d2.
    fn similarity(arr: &ArrayGeometry, d1: Direction, d2: Direction) -> f64 {
        arr.steering(&d1).dotc(&arr.steering(&d2)).norm() / arr.len() as f64
    }

    #[test]
    fn default_array_tells_elevation_from_its_mirror_image() {
        // A ground reflection arrives at about −el: the array must not confuse them.
        // (Towards the zenith and nadir the rings' phase difference π·sin(el) nears ±π
        // and the two meet: the array is for directions near the horizon.)
        let arr = ArrayGeometry::default_airframe();
        assert_eq!(arr, stacked_rings(0.5));
        for el in [5.0, 10.0, 30.0, 45.0, 60.0] {
            let s = similarity(&arr, Direction::new(40.0, el), Direction::new(40.0, -el));
            assert!(s < 0.99, "el ±{el}: {s}");
        }
    }

    #[test]
    fn rings_a_wavelength_apart_confuse_plus_and_minus_thirty_degrees() {
        // Why the rings are λ/2 apart, not λ: at λ the two rings' phase difference
        // 2π·sin(el) wraps, and ±30° give the same steering vector up to a sign.
        let arr = stacked_rings(1.0);
        let s = similarity(
            &arr,
            Direction::new(40.0, 30.0),
            Direction::new(40.0, -30.0),
        );
        assert!((s - 1.0).abs() < 1e-9, "{s}");
    }
}
