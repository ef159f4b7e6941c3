//! Directions, array element positions and the narrowband array manifold.
//!
//! Conventions (docs/conventions.md, a contract): element positions are metres in the body frame
//! FRD (x forward, y right, z down). A direction is seen from the receiving array:
//! azimuth in degrees clockwise from body +x towards +y, in [0, 360); elevation in
//! degrees above the body x–y plane, in [−90, 90]. The unit vector towards the source
//! is `u = (cos el·cos az, cos el·sin az, −sin el)` and the steering vector element k is
//! `a_k = g_k·exp(j·φ_k)·exp(+j·2π·(p_k·u)/λ)` with λ = c/f_c.

use crate::C64;
use nalgebra::{DVector, Vector3};

/// Carrier frequency of the default airframe array, Hz.
pub const DEFAULT_CARRIER_HZ: f64 = 2.4e9;

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// A direction of arrival as seen from the receiving array (body frame).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Direction {
    /// Degrees clockwise from body +x towards +y, normalised to [0, 360).
    pub az_deg: f64,
    /// Degrees above the body x–y plane, in [−90, 90].
    pub el_deg: f64,
}

impl Direction {
    /// A direction with the azimuth wrapped into [0, 360). Elevation is taken as given.
    pub fn new(az_deg: f64, el_deg: f64) -> Self {
        Self {
            az_deg: wrap_deg_360(az_deg),
            el_deg,
        }
    }

    /// Unit vector towards the source in body FRD.
    pub fn unit_vector(&self) -> Vector3<f64> {
        let (az, el) = (self.az_deg.to_radians(), self.el_deg.to_radians());
        Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
    }

    /// The direction of a (non-zero) vector in body FRD.
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        let horiz = (v.x * v.x + v.y * v.y).sqrt();
        let el_deg = (-v.z).atan2(horiz).to_degrees();
        Self::new(v.y.atan2(v.x).to_degrees(), el_deg)
    }

    /// Great-circle angle between two directions, degrees: `atan2(|u×v|, u·v)`, exact
    /// to rounding at every angle (`acos(u·v)` loses half the digits near 0° and 180°:
    /// 1e-6° of noise for equal directions).
    pub fn angle_to_deg(&self, other: &Direction) -> f64 {
        let (u, v) = (self.unit_vector(), other.unit_vector());
        u.cross(&v).norm().atan2(u.dot(&v)).to_degrees()
    }
}

/// Wrap an angle in degrees into [0, 360).
pub fn wrap_deg_360(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    if w >= 360.0 { 0.0 } else { w }
}

/// Signed difference `a − b` in degrees, wrapped into (−180, 180].
pub fn wrap_deg_180(deg: f64) -> f64 {
    let w = wrap_deg_360(deg);
    if w > 180.0 { w - 360.0 } else { w }
}

/// One antenna element: its position and its (calibration) error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Element {
    /// Phase-centre position, metres, body FRD.
    pub pos_m: Vector3<f64>,
    /// Linear amplitude gain relative to nominal (1.0 = nominal).
    pub gain: f64,
    /// Phase error, radians.
    pub phase_rad: f64,
}

impl Element {
    /// An ideal element (unit gain, no phase error) at `pos_m`.
    pub fn ideal(pos_m: Vector3<f64>) -> Self {
        Self {
            pos_m,
            gain: 1.0,
            phase_rad: 0.0,
        }
    }
}

/// An antenna array: element positions and errors at a carrier frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayGeometry {
    /// Elements in channel order.
    pub elements: Vec<Element>,
    /// Carrier frequency, Hz.
    pub freq_hz: f64,
}

impl ArrayGeometry {
    /// An ideal array with elements at `positions_m` (body FRD, metres).
    pub fn from_positions(positions_m: &[Vector3<f64>], freq_hz: f64) -> Self {
        Self {
            elements: positions_m.iter().copied().map(Element::ideal).collect(),
            freq_hz,
        }
    }

    /// The default airframe array (`config/airframes/default.toml`): two stacked
    /// uniform circular rings of 8 elements about the body z axis, λ/2 between
    /// neighbours on a ring and λ/2 between the rings, at 2.4 GHz; element 0 of each
    /// ring at azimuth 0, ring 0 on top, channels ring by ring. See the crate README
    /// for why this geometry (CRB table).
    pub fn default_airframe() -> Self {
        let freq_hz = DEFAULT_CARRIER_HZ;
        let lambda = SPEED_OF_LIGHT_MPS / freq_hz;
        let per_ring = 8;
        let radius_m = 0.5 * lambda / (2.0 * (std::f64::consts::PI / per_ring as f64).sin());
        let ring_spacing_m = 0.5 * lambda;
        let mut pos = Vec::with_capacity(2 * per_ring);
        for ring in 0..2 {
            let z = (ring as f64 - 0.5) * ring_spacing_m;
            for k in 0..per_ring {
                let a = std::f64::consts::TAU * k as f64 / per_ring as f64;
                pos.push(Vector3::new(radius_m * a.cos(), radius_m * a.sin(), z));
            }
        }
        Self::from_positions(&pos, freq_hz)
    }

    /// Number of elements (channels).
    pub fn len(&self) -> usize {
        self.elements.len()
    }

    /// True when the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.elements.is_empty()
    }

    /// Wavelength λ = c/f_c, metres.
    pub fn wavelength_m(&self) -> f64 {
        SPEED_OF_LIGHT_MPS / self.freq_hz
    }

    /// Wavenumber 2π/λ, rad/m.
    pub fn wavenumber(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.wavelength_m()
    }

    /// The same array with every element's gain and phase error removed: the
    /// manifold an estimator assumes when it has no calibration table.
    pub fn ideal(&self) -> Self {
        Self {
            elements: self
                .elements
                .iter()
                .map(|e| Element::ideal(e.pos_m))
                .collect(),
            freq_hz: self.freq_hz,
        }
    }

    /// Steering vector towards `dir`, including element gain and phase errors.
    pub fn steering(&self, dir: &Direction) -> DVector<C64> {
        let mut a = DVector::zeros(self.len());
        self.steering_into(&dir.unit_vector(), a.as_mut_slice());
        a
    }

    /// Steering vector for unit vector `u` written into `out` (length = elements).
    pub fn steering_into(&self, u: &Vector3<f64>, out: &mut [C64]) {
        let k = self.wavenumber();
        for (o, e) in out.iter_mut().zip(&self.elements) {
            let phase = k * e.pos_m.dot(u) + e.phase_rad;
            *o = C64::from_polar(e.gain, phase);
        }
    }

    /// Derivatives of the steering vector with respect to azimuth and elevation
    /// (per radian), for the Cramér–Rao bound and Newton refinement.
    pub fn steering_derivatives(&self, dir: &Direction) -> (DVector<C64>, DVector<C64>) {
        let (az, el) = (dir.az_deg.to_radians(), dir.el_deg.to_radians());
        let du_daz = Vector3::new(-el.cos() * az.sin(), el.cos() * az.cos(), 0.0);
        let du_del = Vector3::new(-el.sin() * az.cos(), -el.sin() * az.sin(), -el.cos());
        let a = self.steering(dir);
        let k = self.wavenumber();
        let mut d_az = DVector::zeros(self.len());
        let mut d_el = DVector::zeros(self.len());
        for (i, e) in self.elements.iter().enumerate() {
            let j = C64::new(0.0, k);
            d_az[i] = a[i] * j * e.pos_m.dot(&du_daz);
            d_el[i] = a[i] * j * e.pos_m.dot(&du_del);
        }
        (d_az, d_el)
    }

    /// Largest distance between two elements, metres.
    pub fn aperture_m(&self) -> f64 {
        let mut best: f64 = 0.0;
        for (i, a) in self.elements.iter().enumerate() {
            for b in &self.elements[i + 1..] {
                best = best.max((a.pos_m - b.pos_m).norm());
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_vector_follows_the_design_convention() {
        let fwd = Direction::new(0.0, 0.0).unit_vector();
        assert!((fwd - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let right = Direction::new(90.0, 0.0).unit_vector();
        assert!((right - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        let up = Direction::new(0.0, 90.0).unit_vector();
        assert!((up - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn from_vector_inverts_unit_vector() {
        for &(az, el) in &[(0.0, 0.0), (45.0, 10.0), (300.0, -30.0), (179.0, 80.0)] {
            let d = Direction::new(az, el);
            let back = Direction::from_vector(&d.unit_vector());
            assert!(d.angle_to_deg(&back) < 1e-6, "{d:?} vs {back:?}");
        }
        assert_eq!(Direction::new(-90.0, 0.0).az_deg, 270.0);
    }

    #[test]
    fn ula_steering_matches_the_papers_phase_progression() {
        // Elements along body +y at half-wavelength spacing: the phase step between
        // neighbours is π·sin(az)·cos(el) for a source at (az, el).
        let f = 2.4e9;
        let lambda = SPEED_OF_LIGHT_MPS / f;
        let pos: Vec<_> = (0..4)
            .map(|k| Vector3::new(0.0, k as f64 * lambda / 2.0, 0.0))
            .collect();
        let arr = ArrayGeometry::from_positions(&pos, f);
        let dir = Direction::new(30.0, 20.0);
        let a = arr.steering(&dir);
        let psi = std::f64::consts::PI * 30f64.to_radians().sin() * 20f64.to_radians().cos();
        for k in 1..4 {
            let step = (a[k] / a[k - 1]).arg();
            assert!((step - psi).abs() < 1e-9);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let pos = [
            Vector3::new(0.03, 0.01, 0.0),
            Vector3::new(-0.02, 0.05, 0.02),
            Vector3::new(0.0, -0.04, -0.03),
        ];
        let arr = ArrayGeometry::from_positions(&pos, 2.4e9);
        let d = Direction::new(40.0, 15.0);
        let (daz, del) = arr.steering_derivatives(&d);
        let h = 1e-6;
        let fd_az = (arr.steering(&Direction::new(40.0 + h, 15.0)) - arr.steering(&d))
            / C64::new(h.to_radians(), 0.0);
        let fd_el = (arr.steering(&Direction::new(40.0, 15.0 + h)) - arr.steering(&d))
            / C64::new(h.to_radians(), 0.0);
        assert!((daz - fd_az).norm() < 1e-4);
        assert!((del - fd_el).norm() < 1e-4);
    }
}
