//! How many sources: information-theoretic criteria on the covariance eigenvalues
//! (Wax & Kailath, "Detection of signals by information theoretic criteria", IEEE
//! Trans. ASSP 33(2), 1985), or a count the user fixes.
//!
//! For a candidate count k the noise eigenvalues λ_{k+1..M} should be equal; the
//! log-likelihood term is `K·(M−k)·ln(a/g)` with a and g their arithmetic and geometric
//! means. AIC adds `k(2M−k)` (it over-counts a little at any K); MDL adds
//! `½·k(2M−k)·ln K` (consistent: right with probability → 1 as K grows).

use super::DfError;

/// The information-theoretic criterion for [`SourceCount::Auto`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Criterion {
    /// Minimum description length (Rissanen; Wax–Kailath).
    Mdl,
    /// Akaike information criterion.
    Aic,
}

/// How the number of sources is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SourceCount {
    /// Estimated from the eigenvalues.
    Auto(Criterion),
    /// Given.
    Fixed(usize),
}

impl Default for SourceCount {
    fn default() -> Self {
        SourceCount::Auto(Criterion::Mdl)
    }
}

impl std::str::FromStr for SourceCount {
    type Err = String;

    /// `auto` (= MDL), `mdl`, `aic`, or a non-negative integer.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" | "mdl" => Ok(SourceCount::Auto(Criterion::Mdl)),
            "aic" => Ok(SourceCount::Auto(Criterion::Aic)),
            n => n.parse::<usize>().map(SourceCount::Fixed).map_err(|_| {
                format!("'{s}' is not a source count; expected auto, mdl, aic or a number")
            }),
        }
    }
}

/// The most sources an M-element array resolves with a subspace method: M − 1 (the
/// noise subspace must not be empty).
pub fn max_resolvable(elements: usize) -> usize {
    elements.saturating_sub(1)
}

/// Criterion value for each candidate count k = 0..=max_k (lower is better).
/// `values` are eigenvalues sorted descending, `snapshots` the K behind them.
pub fn criterion_values(
    values: &[f64],
    snapshots: usize,
    criterion: Criterion,
    max_k: usize,
) -> Vec<f64> {
    let m = values.len();
    let kf = snapshots as f64;
    // Floor keeps ln finite if rounding left a tiny negative eigenvalue.
    let floor = values.first().copied().unwrap_or(1.0).abs() * 1e-15 + f64::MIN_POSITIVE;
    (0..=max_k.min(m.saturating_sub(1)))
        .map(|k| {
            let noise = &values[k..];
            let n = noise.len() as f64;
            let arith = noise.iter().map(|&v| v.max(floor)).sum::<f64>() / n;
            let log_geo = noise.iter().map(|&v| v.max(floor).ln()).sum::<f64>() / n;
            let loglik = kf * n * (arith.ln() - log_geo);
            let params = (k * (2 * m - k)) as f64;
            match criterion {
                Criterion::Aic => 2.0 * loglik + 2.0 * params,
                Criterion::Mdl => loglik + 0.5 * params * kf.ln(),
            }
        })
        .collect()
}

/// Number of sources from descending eigenvalues of a K-snapshot covariance.
/// `max_sources` caps an automatic count (it is also capped at M − 1). A fixed count
/// of M or more is an error: the array cannot resolve it.
pub fn count_sources(
    values: &[f64],
    snapshots: usize,
    count: SourceCount,
    max_sources: usize,
) -> Result<usize, DfError> {
    let m = values.len();
    let max = max_resolvable(m);
    match count {
        SourceCount::Fixed(n) if n > max => Err(DfError::TooManySources {
            requested: n,
            elements: m,
            max,
        }),
        SourceCount::Fixed(n) => Ok(n),
        SourceCount::Auto(criterion) => {
            let scores = criterion_values(values, snapshots, criterion, max_sources.min(max));
            Ok(scores
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |(k, _)| k))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_strong_eigenvalues_over_a_flat_floor_count_two() {
        let mut v = vec![50.0, 20.0];
        v.extend((0..14).map(|i| 1.0 + 0.01 * i as f64));
        v.sort_by(|a, b| b.total_cmp(a));
        for c in [Criterion::Mdl, Criterion::Aic] {
            assert_eq!(count_sources(&v, 256, SourceCount::Auto(c), 15), Ok(2));
        }
    }

    #[test]
    fn a_fixed_count_of_m_is_refused() {
        let v = vec![1.0; 16];
        let e = count_sources(&v, 256, SourceCount::Fixed(16), 15).unwrap_err();
        assert_eq!(
            e,
            DfError::TooManySources {
                requested: 16,
                elements: 16,
                max: 15
            }
        );
        assert!(e.to_string().contains("more than the array can resolve"));
    }

    #[test]
    fn parses_the_command_line_forms() {
        assert_eq!("auto".parse(), Ok(SourceCount::Auto(Criterion::Mdl)));
        assert_eq!("AIC".parse(), Ok(SourceCount::Auto(Criterion::Aic)));
        assert_eq!("3".parse(), Ok(SourceCount::Fixed(3)));
        assert!("three".parse::<SourceCount>().is_err());
    }
}
