//! Sample covariance of array snapshots, forward–backward averaging and spatial
//! smoothing.
//!
//! `R = X·Xᴴ/K` from `Cf32` samples, computed in `f64`.

use super::ula::UlaLayout;
use super::{CMatrix, DfError, Snapshots, validate_snapshots};
use nalgebra::DMatrix;
use rf_model::{ArrayGeometry, C64};

/// Relative tolerance (in wavelengths) for matching element positions.
const POSITION_TOL_WAVELENGTHS: f64 = 1e-6;

/// Reusable buffers for [`sample_covariance_into`], sized for one array and block
/// length so a frame loop allocates nothing.
#[derive(Debug, Clone)]
pub struct CovarianceWorkspace {
    /// The block as real time series, K × 2M: column i is Re x_i(t), column M + i is
    /// Im x_i(t). Beamformers reuse it (see `identify`).
    pub series: DMatrix<f64>,
    series_t: DMatrix<f64>,
    gram: DMatrix<f64>,
}

impl CovarianceWorkspace {
    /// Buffers for `elements` channels and blocks of `snapshots` snapshots (they are
    /// resized if another block length arrives).
    pub fn new(elements: usize, snapshots: usize) -> Self {
        Self {
            series: DMatrix::zeros(snapshots, 2 * elements),
            series_t: DMatrix::zeros(2 * elements, snapshots),
            gram: DMatrix::zeros(2 * elements, 2 * elements),
        }
    }

    /// Fill `series` from a block (no validation).
    pub fn load(&mut self, x: &Snapshots) {
        let (m, k) = x.shape();
        if self.series.shape() != (k, 2 * m) {
            self.series = DMatrix::zeros(k, 2 * m);
        }
        let src = x.as_slice();
        let data = self.series.as_mut_slice();
        let (re, im) = data.split_at_mut(m * k);
        // Contiguous writes, strided reads (element i of snapshot t is src[t·M + i]).
        for i in 0..m {
            let (re_i, im_i) = (&mut re[i * k..(i + 1) * k], &mut im[i * k..(i + 1) * k]);
            for (t, (r, j)) in re_i.iter_mut().zip(im_i.iter_mut()).enumerate() {
                let s = src[t * m + i];
                *r = s.re as f64;
                *j = s.im as f64;
            }
        }
    }
}

/// Sample covariance `X·Xᴴ/K` of a validated block (M × M).
pub fn sample_covariance(x: &Snapshots) -> Result<CMatrix, DfError> {
    let mut ws = CovarianceWorkspace::new(x.nrows(), x.ncols());
    let mut r = CMatrix::zeros(x.nrows(), x.nrows());
    sample_covariance_into(x, &mut ws, &mut r)?;
    Ok(r)
}

/// Sample covariance into `out` (M × M), using `ws` for scratch. Validates the block
/// first: non-finite samples, no snapshots or fewer snapshots than elements are errors.
///
/// With `S = [Xrᵀ Xiᵀ]` (K × 2M) the product is one real GEMM, `G = Sᵀ·S` (optimised
/// matrixmultiply kernels), reassembled
/// as `Re R = XrXrᵀ + XiXiᵀ`, `Im R = XiXrᵀ − XrXiᵀ`.
pub fn sample_covariance_into(
    x: &Snapshots,
    ws: &mut CovarianceWorkspace,
    out: &mut CMatrix,
) -> Result<(), DfError> {
    let (m, k) = x.shape();
    validate_snapshots(x, m)?;
    ws.load(x);
    if ws.gram.shape() != (2 * m, 2 * m) {
        ws.gram = DMatrix::zeros(2 * m, 2 * m);
    }
    if out.shape() != (m, m) {
        *out = CMatrix::zeros(m, m);
    }
    if ws.series_t.shape() != (2 * m, k) {
        ws.series_t = DMatrix::zeros(2 * m, k);
    }
    ws.series.transpose_to(&mut ws.series_t);
    ws.gram.gemm(1.0 / k as f64, &ws.series_t, &ws.series, 0.0);
    let g = &ws.gram;
    for c in 0..m {
        for r in 0..m {
            let re = g[(r, c)] + g[(m + r, m + c)];
            let im = g[(m + r, c)] - g[(r, m + c)];
            out[(r, c)] = C64::new(re, im);
        }
    }
    Ok(())
}

/// The exchange permutation of a centro-symmetric array: `J[k]` is the element at the
/// mirror image of element k through the array centroid. Forward–backward averaging
/// is valid only for such arrays (ULA, URA, UCA with an even count, stacked rings with
/// an even count per ring…), with equal gains on mirrored elements and no phase error.
pub fn centro_symmetric_exchange(geometry: &ArrayGeometry) -> Result<Vec<usize>, DfError> {
    let n = geometry.len();
    let centroid = geometry
        .elements
        .iter()
        .fold(nalgebra::Vector3::zeros(), |acc, e| acc + e.pos_m)
        / n.max(1) as f64;
    let tol = POSITION_TOL_WAVELENGTHS * geometry.wavelength_m();
    let mut exchange = Vec::with_capacity(n);
    for (k, e) in geometry.elements.iter().enumerate() {
        let mirror = 2.0 * centroid - e.pos_m;
        let found = geometry.elements.iter().position(|o| {
            (o.pos_m - mirror).norm() <= tol
                && (o.gain - e.gain).abs() <= 1e-9
                && o.phase_rad.abs() <= 1e-9
                && e.phase_rad.abs() <= 1e-9
        });
        match found {
            Some(j) => exchange.push(j),
            None => {
                return Err(DfError::NotCentroSymmetric {
                    element: k,
                    pos_m: [e.pos_m.x, e.pos_m.y, e.pos_m.z],
                });
            }
        }
    }
    Ok(exchange)
}

/// Forward–backward average `(R + J·R*·J)/2` for the exchange permutation `J` of
/// [`centro_symmetric_exchange`]. It decorrelates pairs of coherent sources and
/// doubles the effective snapshot count for the signal subspace.
pub fn forward_backward(r: &CMatrix, exchange: &[usize]) -> CMatrix {
    let m = r.nrows();
    CMatrix::from_fn(m, m, |i, k| {
        (r[(i, k)] + r[(exchange[i], exchange[k])].conj()) * 0.5
    })
}

/// Spatial smoothing: the average of the covariances of identical, translated
/// subarrays. It restores the rank of the source covariance for coherent sources
/// (multipath) at the cost of aperture. Valid for any geometry that contains
/// translated copies of one subarray: a ULA (subarrays of L consecutive elements), a
/// URA (rectangular sub-blocks); not for rings, whose elements are no translates.
#[derive(Debug, Clone, PartialEq)]
pub struct Smoothing {
    /// Element indices of each subarray, in the same order for every subarray.
    pub subarrays: Vec<Vec<usize>>,
}

impl Smoothing {
    /// Forward smoothing of a ULA with subarrays of `l` consecutive elements
    /// (M − L + 1 subarrays). Needs a ULA and 2 ≤ L ≤ M.
    pub fn ula(geometry: &ArrayGeometry, l: usize) -> Result<Self, DfError> {
        let layout = UlaLayout::detect(geometry)?;
        let m = layout.order.len();
        if l < 2 || l > m {
            return Err(DfError::Config {
                name: "subarray size L",
                value: l.to_string(),
                expected: "2 <= L <= number of elements",
            });
        }
        let subarrays = (0..=m - l)
            .map(|s| layout.order[s..s + l].to_vec())
            .collect();
        Ok(Self { subarrays })
    }

    /// Smoothing over explicit subarrays, checked to be translates of the first one.
    pub fn from_subarrays(
        geometry: &ArrayGeometry,
        subarrays: Vec<Vec<usize>>,
    ) -> Result<Self, DfError> {
        let first = subarrays.first().ok_or(DfError::Config {
            name: "subarrays",
            value: "[]".into(),
            expected: "at least one subarray",
        })?;
        let tol = POSITION_TOL_WAVELENGTHS * geometry.wavelength_m();
        for sub in &subarrays {
            if sub.len() != first.len() || sub.iter().any(|&i| i >= geometry.len()) {
                return Err(DfError::Config {
                    name: "subarrays",
                    value: format!("{sub:?}"),
                    expected: "subarrays of equal size with valid element indices",
                });
            }
            let shift = geometry.elements[sub[0]].pos_m - geometry.elements[first[0]].pos_m;
            for (&i, &f) in sub.iter().zip(first) {
                let d = geometry.elements[i].pos_m - geometry.elements[f].pos_m - shift;
                if d.norm() > tol {
                    return Err(DfError::Geometry {
                        operation: "spatial smoothing",
                        needed: "subarrays that are translates of one another",
                        reason: format!(
                            "element {i} of subarray {sub:?} is not element {f} shifted by {:?} m",
                            [shift.x, shift.y, shift.z]
                        ),
                    });
                }
            }
        }
        Ok(Self { subarrays })
    }

    /// Subarray size L.
    pub fn subarray_len(&self) -> usize {
        self.subarrays.first().map_or(0, Vec::len)
    }

    /// The smoothed L × L covariance.
    pub fn apply(&self, r: &CMatrix) -> CMatrix {
        let l = self.subarray_len();
        let mut out = CMatrix::zeros(l, l);
        for sub in &self.subarrays {
            for (c, &jc) in sub.iter().enumerate() {
                for (rr, &jr) in sub.iter().enumerate() {
                    out[(rr, c)] += r[(jr, jc)];
                }
            }
        }
        out / C64::new(self.subarrays.len() as f64, 0.0)
    }

    /// The geometry the smoothed covariance belongs to: the first subarray.
    pub fn subarray_geometry(&self, geometry: &ArrayGeometry) -> ArrayGeometry {
        ArrayGeometry {
            elements: self.subarrays[0]
                .iter()
                .map(|&i| geometry.elements[i])
                .collect(),
            freq_hz: geometry.freq_hz,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn covariance_of_a_known_block() {
        let x = Snapshots::from_row_slice(
            2,
            2,
            &[
                rf_model::Cf32::new(1.0, 0.0),
                rf_model::Cf32::new(0.0, 1.0),
                rf_model::Cf32::new(0.0, 1.0),
                rf_model::Cf32::new(1.0, 0.0),
            ],
        );
        let r = sample_covariance(&x).unwrap();
        // R = X Xᴴ / 2 with rows (1, j) and (j, 1): R01 = (1·(−j) + j·1)/2 = 0.
        assert!((r[(0, 0)] - C64::new(1.0, 0.0)).norm() < 1e-12);
        assert!((r[(1, 1)] - C64::new(1.0, 0.0)).norm() < 1e-12);
        assert!(r[(0, 1)].norm() < 1e-12);
    }

    #[test]
    fn octagon_pair_is_centro_symmetric_and_a_shifted_element_is_not() {
        let lambda = rf_model::SPEED_OF_LIGHT_MPS / 2.4e9;
        let mut pos = Vec::new();
        for ring in 0..2 {
            for k in 0..8 {
                let a = k as f64 * std::f64::consts::PI / 4.0;
                pos.push(Vector3::new(a.cos(), a.sin(), ring as f64) * lambda / 2.0);
            }
        }
        let g = ArrayGeometry::from_positions(&pos, 2.4e9);
        let j = centro_symmetric_exchange(&g).unwrap();
        assert_eq!(j[0], 12);
        pos[3].x += 0.01;
        let g = ArrayGeometry::from_positions(&pos, 2.4e9);
        assert!(matches!(
            centro_symmetric_exchange(&g),
            Err(DfError::NotCentroSymmetric { .. })
        ));
    }
}
