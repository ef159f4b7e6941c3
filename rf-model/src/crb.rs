//! Cramér–Rao bounds on azimuth and elevation: the stochastic (unconditional) bound
//! for sources of unknown waveform ([`stochastic_crb`]), and the deterministic bound
//! for a source of known waveform among others of known waveform
//! ([`known_waveform_crb`], the code-aided leader's).
//!
//! Stochastic bound:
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

/// A source of known waveform for [`known_waveform_crb`].
#[derive(Debug, Clone, PartialEq)]
pub struct KnownSource {
    /// Direction of arrival.
    pub dir: Direction,
    /// Received power per unit-gain element, linear (the noise power's unit).
    pub power: f64,
    /// Its baseband waveform over the block, unit modulus (a ±1 spreading code as
    /// received: chip ⌊n·R_c/f_s + φ⌋ of the code at sample n), K samples.
    pub waveform: Vec<C64>,
}

/// Deterministic Cramér–Rao bound on the direction of `sources[target]` when every
/// source's waveform is known and its complex amplitude is not, in white noise of
/// `noise_power` per element:
///
/// `x(n) = Σ_k α_k·a(θ_k)·s_k(n) + w(n)`, w ~ CN(0, σ²I), |α_k|² = power_k.
///
/// Unknowns: the target's (az, el) and every source's complex amplitude (the others'
/// directions are taken as known: a looser bound would let them move too; their
/// amplitudes are nuisance parameters, and since x is linear in them their powers do
/// not enter, only their waveforms' correlation with the target's and their steering
/// vectors). With D = [vec(∂a/∂az·s_T), vec(∂a/∂el·s_T)] over the K·M samples and
/// B = [vec(a_k·s_k)]_k,
///
/// `FIM = (2·|α_T|²/σ²)·Re{Dᴴ·(I − B(BᴴB)⁻¹Bᴴ)·D}`,
///
/// every inner product a steering-vector product times the waveforms' Gram entry
/// `G_kl = Σₙ s̄_k(n)·s_l(n)`. For one source it is the single-snapshot-model bound
/// `2K·p/σ²·Re{∂aᴴ(I − aaᴴ/‖a‖²)∂a}`; for waveforms orthogonal over the block the
/// others drop out (Li & Compton, "Maximum likelihood angle estimation for signals
/// with known waveforms", IEEE TSP 41(9), 1993).
pub fn known_waveform_crb(
    array: &ArrayGeometry,
    sources: &[KnownSource],
    noise_power: f64,
    target: usize,
) -> Result<CrbEntry, CrbError> {
    if sources.is_empty() {
        return Err(CrbError::NoSources);
    }
    positive("noise power", noise_power)?;
    if target >= sources.len() {
        return Err(CrbError::OutOfRange {
            what: "target index",
            value: target as f64,
        });
    }
    let k = sources[target].waveform.len();
    positive("snapshots", k as f64)?;
    for s in sources {
        positive("source power", s.power)?;
        if s.waveform.len() != k {
            return Err(CrbError::OutOfRange {
                what: "waveform length (all must match the target's)",
                value: s.waveform.len() as f64,
            });
        }
    }
    let n = sources.len();
    let gram = DMatrix::<C64>::from_fn(n, n, |i, j| {
        sources[i]
            .waveform
            .iter()
            .zip(&sources[j].waveform)
            .map(|(a, b)| a.conj() * b)
            .sum()
    });
    let steer: Vec<DVector<C64>> = sources.iter().map(|s| array.steering(&s.dir)).collect();
    let (da, de) = array.steering_derivatives(&sources[target].dir);
    let d = [da, de];
    let gtt = gram[(target, target)];
    // BᴴB, DᴴB, DᴴD.
    let bb = DMatrix::<C64>::from_fn(n, n, |i, j| steer[i].dotc(&steer[j]) * gram[(i, j)]);
    let db = DMatrix::<C64>::from_fn(2, n, |p, j| d[p].dotc(&steer[j]) * gram[(target, j)]);
    let dd = DMatrix::<C64>::from_fn(2, 2, |p, q| d[p].dotc(&d[q]) * gtt);
    let bb_inv = bb.try_inverse().ok_or(CrbError::Singular)?;
    let schur = &dd - &db * bb_inv * db.adjoint();
    let scale = 2.0 * sources[target].power / noise_power;
    let fim = DMatrix::<f64>::from_fn(2, 2, |i, j| scale * schur[(i, j)].re);
    let max_diag = fim[(0, 0)].max(fim[(1, 1)]);
    let seen: Vec<usize> = (0..2)
        .filter(|&i| fim[(i, i)] > UNIDENTIFIABLE_REL * max_diag)
        .collect();
    let mut var = [f64::INFINITY; 2];
    if !seen.is_empty() {
        let sub = DMatrix::from_fn(seen.len(), seen.len(), |i, j| fim[(seen[i], seen[j])]);
        let inv = sub.cholesky().ok_or(CrbError::Singular)?.inverse();
        for (c, &i) in seen.iter().enumerate() {
            let v = inv[(c, c)];
            if !(v.is_finite() && v > 0.0) {
                return Err(CrbError::Singular);
            }
            var[i] = v;
        }
    }
    Ok(CrbEntry {
        az_std_deg: var[0].sqrt().to_degrees(),
        el_std_deg: var[1].sqrt().to_degrees(),
    })
}

/// `Ok` for a finite, positive value; otherwise the range error naming it.
fn positive(what: &'static str, value: f64) -> Result<(), CrbError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CrbError::OutOfRange { what, value })
    }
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

    fn code_waveform(index: usize, phase_chips: f64, k: usize) -> Vec<C64> {
        let chips = crate::ifc::gold_code(index).expect("code");
        (0..k)
            .map(|n| {
                let c = (n as f64 * 0.5 + phase_chips).floor() as usize % chips.len();
                C64::new(f64::from(chips[c]), 0.0)
            })
            .collect()
    }

    /// One source on a half-wavelength ULA: `σ²_θ = 1/(2K·SNR·π²cos²θ·M(M²−1)/12)`
    /// (element i has phase π·i·sin θ, so ∂a/∂θ = jπi·cos θ·a; P⊥ removes the mean
    /// of i, leaving Σ(i − ī)² = M(M² − 1)/12); the elevation is unseen.
    #[test]
    fn known_waveform_bound_of_one_source_matches_the_closed_form() {
        let (m, k, snr, az) = (8usize, 256usize, 2.0f64, 25.0f64);
        let src = KnownSource {
            dir: Direction::new(az, 0.0),
            power: snr,
            waveform: code_waveform(5, 3.3, k),
        };
        let crb = known_waveform_crb(&ula(m), &[src], 1.0, 0).expect("bound");
        let mf = m as f64;
        let c = std::f64::consts::PI * az.to_radians().cos();
        let var = 1.0 / (2.0 * k as f64 * snr * c * c * mf * (mf * mf - 1.0) / 12.0);
        let want = var.sqrt().to_degrees();
        assert!(
            (crb.az_std_deg - want).abs() < 1e-9 * want,
            "{crb:?} vs {want}"
        );
        assert!(crb.el_std_deg.is_infinite());
    }

    /// Other coded sources are nuisance: the bound can only grow with them, stays
    /// within a few percent for Gold codes (cross-correlation ≤ 17/127 per period),
    /// and a source with the target's very waveform from another direction costs more.
    #[test]
    fn other_codes_cost_little_and_the_same_code_costs_more() {
        let arr = ArrayGeometry::default_airframe();
        let k = 256;
        let target = KnownSource {
            dir: Direction::new(40.0, 5.0),
            power: 1.0,
            waveform: code_waveform(3, 10.0, k),
        };
        let alone = known_waveform_crb(&arr, std::slice::from_ref(&target), 1.0, 0).unwrap();
        let mut all = vec![target.clone()];
        for i in 0..19 {
            all.push(KnownSource {
                dir: Direction::new(10.0 + 17.0 * i as f64, -15.0 + 2.5 * i as f64),
                power: 10.0,
                waveform: code_waveform(10 + i, 7.7 * i as f64, k),
            });
        }
        let among = known_waveform_crb(&arr, &all, 1.0, 0).unwrap();
        for (a, b) in [
            (alone.az_std_deg, among.az_std_deg),
            (alone.el_std_deg, among.el_std_deg),
        ] {
            assert!(b >= a * (1.0 - 1e-12) && b < 1.1 * a, "{a} → {b}");
        }
        let twin = KnownSource {
            dir: Direction::new(55.0, 5.0),
            power: 1.0,
            waveform: target.waveform.clone(),
        };
        let with_twin = known_waveform_crb(&arr, &[target, twin], 1.0, 0).unwrap();
        assert!(
            with_twin.az_std_deg > 1.2 * alone.az_std_deg,
            "{with_twin:?}"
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
