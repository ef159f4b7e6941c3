//! Adaptive beamformers: MVDR (Capon, "High-resolution frequency-wavenumber spectrum
//! analysis", Proc. IEEE 57(8), 1969) and LCMV with explicit nulls (Frost 1972), both
//! with diagonal loading; beam patterns and output SINR.
//!
//! Diagonal loading adds `δ·I` with `δ = loading_rel · tr(R)/M` before inverting: it
//! keeps the beam robust to steering-vector errors and to the few-snapshot noise in
//! `R` (Carlson 1988) at the price of slightly shallower nulls on weak interferers.

use super::{CMatrix, CVector, DfError};
use rf_model::{ArrayGeometry, C64, Direction};

/// `R + δ·I` with `δ = loading_rel · tr(R)/M`.
pub fn loaded(r: &CMatrix, loading_rel: f64) -> Result<CMatrix, DfError> {
    if !(loading_rel >= 0.0 && loading_rel.is_finite()) {
        return Err(DfError::Config {
            name: "loading_rel",
            value: loading_rel.to_string(),
            expected: "a finite number >= 0 (fraction of the mean element power)",
        });
    }
    let m = r.nrows();
    let mean_power = r.trace().re / m as f64;
    let mut out = r.clone();
    for i in 0..m {
        out[(i, i)] += C64::new(loading_rel * mean_power, 0.0);
    }
    Ok(out)
}

fn cholesky(r: &CMatrix) -> Result<nalgebra::Cholesky<C64, nalgebra::Dyn>, DfError> {
    let trace = r.trace().re;
    r.clone().cholesky().ok_or(DfError::SingularCovariance {
        min_eig: 0.0,
        max_eig: trace,
    })
}

/// MVDR weights `w = R̃⁻¹a / (aᴴR̃⁻¹a)` with `R̃` the loaded covariance: unit gain
/// towards `a`, least output power otherwise.
pub fn mvdr_weights(r: &CMatrix, a: &CVector, loading_rel: f64) -> Result<CVector, DfError> {
    let chol = cholesky(&loaded(r, loading_rel)?)?;
    let ri_a = chol.solve(a);
    let denom = a.dotc(&ri_a);
    Ok(ri_a / denom)
}

/// LCMV weights with unit gain towards `leader` and zero gain towards each of
/// `nulls`: `w = R̃⁻¹C·(CᴴR̃⁻¹C)⁻¹·f`, `C = [leader, nulls…]`, `f = [1, 0, …]`.
/// Fails when a null direction's steering vector is (nearly) that of the leader or
/// when there are as many constraints as elements.
pub fn lcmv_weights(
    r: &CMatrix,
    leader: &CVector,
    nulls: &[CVector],
    loading_rel: f64,
) -> Result<CVector, DfError> {
    lcmv_weights_with(&loaded_cholesky(r, loading_rel)?, leader, nulls)
}

/// Cholesky factor of the loaded covariance `R + δ·I`, to share between several
/// beamformers of one frame.
pub fn loaded_cholesky(r: &CMatrix, loading_rel: f64) -> Result<LoadedCholesky, DfError> {
    Ok(LoadedCholesky(cholesky(&loaded(r, loading_rel)?)?))
}

/// The Cholesky factor of a loaded covariance (see [`loaded_cholesky`]).
#[derive(Debug, Clone)]
pub struct LoadedCholesky(nalgebra::Cholesky<C64, nalgebra::Dyn>);

impl LoadedCholesky {
    /// `(R + δI)⁻¹·b`.
    pub fn solve(&self, b: &CVector) -> CVector {
        self.0.solve(b)
    }
}

/// [`lcmv_weights`] from a precomputed [`loaded_cholesky`].
pub fn lcmv_weights_with(
    chol: &LoadedCholesky,
    leader: &CVector,
    nulls: &[CVector],
) -> Result<CVector, DfError> {
    let m = leader.len();
    let n = 1 + nulls.len();
    if n > m {
        return Err(DfError::TooManySources {
            requested: n,
            elements: m,
            max: m - 1,
        });
    }
    let mut c = CMatrix::zeros(m, n);
    c.set_column(0, leader);
    for (i, v) in nulls.iter().enumerate() {
        c.set_column(i + 1, v);
    }
    let ri_c = chol.0.solve(&c);
    let gram = c.adjoint() * &ri_c;
    let mut f = CVector::zeros(n);
    f[0] = C64::new(1.0, 0.0);
    let g = gram
        .cholesky()
        .ok_or(DfError::Geometry {
            operation: "LCMV",
            needed: "constraint directions with independent steering vectors",
            reason: "a null direction is indistinguishable from the leader or another null".into(),
        })?
        .solve(&f);
    Ok(ri_c * g)
}

/// Power gain `|wᴴa|²` of weights `w` towards steering vector `a`.
pub fn gain(w: &CVector, a: &CVector) -> f64 {
    w.dotc(a).norm_sqr()
}

/// `|wᴴa|²` in dB (floored at −300 dB).
pub fn gain_db(w: &CVector, a: &CVector) -> f64 {
    10.0 * gain(w, a).max(1e-30).log10()
}

/// Output SINR of `w` for a model: signal of power `signal_power` from steering vector
/// `a_s`, interferers `(steering vector, power)` and white noise of `noise_power` per
/// element (linear ratio).
pub fn sinr_model(
    w: &CVector,
    a_s: &CVector,
    signal_power: f64,
    interferers: &[(CVector, f64)],
    noise_power: f64,
) -> f64 {
    let signal = signal_power * gain(w, a_s);
    let interference: f64 = interferers.iter().map(|(a, p)| p * gain(w, a)).sum();
    signal / (interference + noise_power * w.norm_squared())
}

/// Output SINR of `w` estimated from data: total output power `wᴴRw` minus the
/// signal's share `p_s·|wᴴa_s|²`, with `p_s` the estimated power of the source
/// (linear ratio; infinite if nothing is left).
pub fn sinr_from_covariance(w: &CVector, r: &CMatrix, a_s: &CVector, signal_power: f64) -> f64 {
    let total = w.dotc(&(r * w)).re;
    let signal = signal_power * gain(w, a_s);
    let rest = total - signal;
    if rest > 0.0 {
        signal / rest
    } else {
        f64::INFINITY
    }
}

/// A beam pattern `|wᴴa(az, el)|²` in dB on a grid (0 dB = unit gain, which MVDR and
/// LCMV give the leader).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BeamPattern {
    /// Azimuths, degrees.
    pub az_deg: Vec<f64>,
    /// Elevations, degrees.
    pub el_deg: Vec<f64>,
    /// Gain in dB, `gain_db[el_index][az_index]`.
    pub gain_db: Vec<Vec<f64>>,
}

impl BeamPattern {
    /// The pattern of `w` on `geometry` over the given azimuths and elevations.
    pub fn new(geometry: &ArrayGeometry, w: &CVector, az_deg: Vec<f64>, el_deg: Vec<f64>) -> Self {
        let gain_db = el_deg
            .iter()
            .map(|&el| {
                az_deg
                    .iter()
                    .map(|&az| gain_db(w, &geometry.steering(&Direction::new(az, el))))
                    .collect()
            })
            .collect();
        Self {
            az_deg,
            el_deg,
            gain_db,
        }
    }

    /// Azimuth cut at `el_deg`: azimuths 0..360 in steps of `step_deg`.
    pub fn azimuth_cut(geometry: &ArrayGeometry, w: &CVector, el_deg: f64, step_deg: f64) -> Self {
        let n = (360.0 / step_deg).round().max(1.0) as usize;
        let az = (0..n).map(|i| i as f64 * 360.0 / n as f64).collect();
        Self::new(geometry, w, az, vec![el_deg])
    }

    /// Elevation cut at `az_deg`: elevations −90..=90 in steps of `step_deg`.
    pub fn elevation_cut(
        geometry: &ArrayGeometry,
        w: &CVector,
        az_deg: f64,
        step_deg: f64,
    ) -> Self {
        let n = (180.0 / step_deg).round().max(1.0) as usize;
        let el = (0..=n)
            .map(|i| -90.0 + i as f64 * 180.0 / n as f64)
            .collect();
        Self::new(geometry, w, vec![az_deg], el)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn ula8() -> ArrayGeometry {
        let lambda = rf_model::SPEED_OF_LIGHT_MPS / 2.4e9;
        let pos: Vec<_> = (0..8)
            .map(|k| Vector3::new(0.0, k as f64 * lambda / 2.0, 0.0))
            .collect();
        ArrayGeometry::from_positions(&pos, 2.4e9)
    }

    #[test]
    fn mvdr_keeps_unit_gain_and_nulls_a_strong_interferer() {
        let g = ula8();
        let a_s = g.steering(&Direction::new(10.0, 0.0));
        let a_i = g.steering(&Direction::new(50.0, 0.0));
        // Exact covariance: signal 0 dB, interferer 30 dB, noise 0 dB per element.
        let r = &a_s * a_s.adjoint()
            + &a_i * a_i.adjoint() * C64::new(1000.0, 0.0)
            + CMatrix::identity(8, 8);
        let w = mvdr_weights(&r, &a_s, 0.0).unwrap();
        assert!((gain_db(&w, &a_s)).abs() < 1e-9);
        assert!(gain_db(&w, &a_i) < -40.0, "{}", gain_db(&w, &a_i));
        let sinr = sinr_model(&w, &a_s, 1.0, &[(a_i.clone(), 1000.0)], 1.0);
        // Close to the interference-free optimum M·SNR = 8 (9 dB).
        assert!(10.0 * sinr.log10() > 8.5);
        let est = sinr_from_covariance(&w, &r, &a_s, 1.0);
        assert!((est / sinr - 1.0).abs() < 1e-6);
    }

    #[test]
    fn lcmv_puts_exact_nulls_and_refuses_a_null_on_the_leader() {
        let g = ula8();
        let a_s = g.steering(&Direction::new(0.0, 0.0));
        let a_n = g.steering(&Direction::new(40.0, 0.0));
        let r = CMatrix::identity(8, 8);
        let w = lcmv_weights(&r, &a_s, std::slice::from_ref(&a_n), 0.01).unwrap();
        assert!(gain_db(&w, &a_s).abs() < 1e-9);
        assert!(gain_db(&w, &a_n) < -100.0);
        let e = lcmv_weights(&r, &a_s, std::slice::from_ref(&a_s), 0.01).unwrap_err();
        assert!(e.to_string().contains("LCMV"), "{e}");
    }
}
