//! 2-D MUSIC search and refinement on the default array, from exact (asymptotic)
//! covariances, so the only error left is the search's own.

mod df_common;

use companion::df::{CMatrix, HermitianEigen, Music2d, MusicConfig};
use df_common::default_array;
use rf_model::{ArrayGeometry, C64, Direction};

/// `R = Σ p_i·a_i·a_iᴴ + I` for sources `(direction, linear power)`.
fn exact_covariance(array: &ArrayGeometry, sources: &[(Direction, f64)]) -> CMatrix {
    let m = array.len();
    let mut r = CMatrix::identity(m, m);
    for (d, p) in sources {
        let a = array.steering(d);
        r += &a * a.adjoint() * C64::new(*p, 0.0);
    }
    r
}

fn signal_subspace(r: &CMatrix, n: usize) -> CMatrix {
    HermitianEigen::new(r)
        .unwrap()
        .vectors
        .columns(0, n)
        .into_owned()
}

#[test]
fn refined_peaks_land_within_a_thousandth_of_a_degree_off_the_grid() {
    let array = default_array();
    // Off-grid directions (grid 4° × 6°), one near the +60° elevation edge.
    let truth = [
        (Direction::new(47.37, 1.81), 30.0),
        (Direction::new(163.91, -12.34), 10.0),
        (Direction::new(281.13, 57.7), 20.0),
    ];
    let es = signal_subspace(&exact_covariance(&array, &truth), 3);
    let mut music = Music2d::new(&array, MusicConfig::default()).unwrap();
    let peaks = music.search(&es, 3).unwrap();
    assert_eq!(peaks.len(), 3);
    for (t, _) in &truth {
        let err = peaks
            .iter()
            .map(|p| p.dir.angle_to_deg(t))
            .fold(f64::INFINITY, f64::min);
        // The issue asks for better than 0.01°.
        assert!(err < 1e-3, "{t:?}: off by {err:.2e} deg in {peaks:?}");
    }
}

#[test]
fn full_hemisphere_search_finds_a_source_near_the_zenith() {
    let array = default_array();
    let truth = Direction::new(200.0, 78.0);
    let es = signal_subspace(&exact_covariance(&array, &[(truth, 10.0)]), 1);
    let config = MusicConfig {
        el_min_deg: -90.0,
        el_max_deg: 90.0,
        ..MusicConfig::default()
    };
    let mut music = Music2d::new(&array, config).unwrap();
    let peaks = music.search(&es, 1).unwrap();
    assert!(peaks[0].dir.angle_to_deg(&truth) < 1e-3, "{peaks:?}");
}

#[test]
fn a_restricted_azimuth_sector_reports_only_its_own_source() {
    let array = default_array();
    let truth = [
        (Direction::new(20.0, 0.0), 10.0),
        (Direction::new(200.0, 0.0), 10.0),
    ];
    let es = signal_subspace(&exact_covariance(&array, &truth), 2);
    let config = MusicConfig {
        az_min_deg: -90.0,
        az_max_deg: 90.0,
        ..MusicConfig::default()
    };
    let mut music = Music2d::new(&array, config).unwrap();
    let peaks = music.search(&es, 2).unwrap();
    assert!(peaks[0].dir.angle_to_deg(&truth[0].0) < 1e-3, "{peaks:?}");
    assert!(
        peaks.iter().all(|p| p.dir.angle_to_deg(&truth[1].0) > 30.0),
        "{peaks:?}"
    );
}
