//! Hermitian eigendecomposition with eigenvalues sorted in descending order, the
//! order every subspace method here wants (signal subspace first).

use super::{CMatrix, DfError};

/// Eigenvalues (descending, real) and the matching orthonormal eigenvectors (columns).
#[derive(Debug, Clone)]
pub struct HermitianEigen {
    /// Eigenvalues, largest first.
    pub values: Vec<f64>,
    /// Eigenvectors as columns, in the order of `values`.
    pub vectors: CMatrix,
}

impl HermitianEigen {
    /// Decompose the Hermitian matrix `r` (only its Hermitian part is used).
    pub fn new(r: &CMatrix) -> Result<Self, DfError> {
        let m = r.nrows();
        let herm = (r + r.adjoint()) * rf_model::C64::new(0.5, 0.0);
        let eig = nalgebra::SymmetricEigen::try_new(herm, 1e-14, 10_000).ok_or(
            DfError::NoConvergence {
                method: "Hermitian eigendecomposition",
            },
        )?;
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let values = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let vectors = CMatrix::from_fn(m, m, |row, col| eig.eigenvectors[(row, order[col])]);
        Ok(Self { values, vectors })
    }

    /// Refuse a decomposition without a noise floor: the smallest eigenvalue must be
    /// positive and not negligible against the largest (relative `1e-10`).
    pub fn check_nonsingular(&self) -> Result<(), DfError> {
        let max_eig = self.values.first().copied().unwrap_or(0.0);
        let min_eig = self.values.last().copied().unwrap_or(0.0);
        let has_floor = max_eig.is_finite() && max_eig > 0.0 && min_eig > 1e-10 * max_eig;
        if !has_floor {
            return Err(DfError::SingularCovariance { min_eig, max_eig });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rf_model::C64;

    #[test]
    fn reconstructs_a_hermitian_matrix_in_descending_order() {
        let r = CMatrix::from_row_slice(
            2,
            2,
            &[
                C64::new(2.0, 0.0),
                C64::new(0.0, 1.0),
                C64::new(0.0, -1.0),
                C64::new(2.0, 0.0),
            ],
        );
        let e = HermitianEigen::new(&r).unwrap();
        assert!((e.values[0] - 3.0).abs() < 1e-12 && (e.values[1] - 1.0).abs() < 1e-12);
        let v = &e.vectors;
        let d = CMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            2,
            e.values.iter().map(|&x| C64::new(x, 0.0)),
        ));
        assert!((v * d * v.adjoint() - r).norm() < 1e-12);
    }
}
