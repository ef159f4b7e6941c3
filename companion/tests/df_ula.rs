//! Uniform linear arrays: 1-D MUSIC with the cone ambiguity, root-MUSIC, ESPRIT and
//! spatial smoothing for coherent sources. An 8-element half-wavelength ULA along
//! body y, SNR 10 dB per element, 256 snapshots, fixed seeds.

mod df_common;

use companion::df::covariance::Smoothing;
use companion::df::ula::{UlaLayout, esprit, music_1d, root_music};
use companion::df::{HermitianEigen, sample_covariance};
use df_common::snapshots;
use nalgebra::Vector3;
use rf_model::{ArrayGeometry, Direction, SPEED_OF_LIGHT_MPS, Source, Waveform};

fn ula(m: usize) -> ArrayGeometry {
    let lambda = SPEED_OF_LIGHT_MPS / 2.4e9;
    let pos: Vec<_> = (0..m)
        .map(|k| Vector3::new(0.0, (k as f64 - 3.5) * lambda / 2.0, 0.0))
        .collect();
    ArrayGeometry::from_positions(&pos, 2.4e9)
}

/// Cone angle from the +y axis of a direction: acos(u·ŷ).
fn cone_deg(d: &Direction) -> f64 {
    d.unit_vector().y.clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn three_methods_agree_on_two_sources_and_report_the_cone() {
    let array = ula(8);
    let truth = [Direction::new(30.0, 0.0), Direction::new(110.0, 10.0)];
    let sources: Vec<Source> = truth
        .iter()
        .map(|&d| Source::new(d, 10.0, Waveform::Gaussian))
        .collect();
    let layout = UlaLayout::detect(&array).unwrap();
    let mut want: Vec<f64> = truth.iter().map(cone_deg).collect();
    want.sort_by(f64::total_cmp);
    for seed in 0..20 {
        let x = snapshots(&array, &sources, 256, seed);
        let r = sample_covariance(&x).unwrap();
        let es = HermitianEigen::new(&r)
            .unwrap()
            .vectors
            .columns(0, 2)
            .into_owned();
        let mut grid: Vec<f64> = music_1d(&layout, &es, 2, 1.0)
            .unwrap()
            .iter()
            .map(|c| c.cone_deg)
            .collect();
        grid.sort_by(f64::total_cmp);
        let roots: Vec<f64> = root_music(&layout, &es)
            .unwrap()
            .iter()
            .map(|c| c.cone_deg)
            .collect();
        let esp: Vec<f64> = esprit(&layout, &es)
            .unwrap()
            .iter()
            .map(|c| c.cone_deg)
            .collect();
        for (name, got) in [("MUSIC", &grid), ("root-MUSIC", &roots), ("ESPRIT", &esp)] {
            assert_eq!(got.len(), 2, "{name} seed {seed}: {got:?}");
            for (g, w) in got.iter().zip(&want) {
                // Single-source CRB here is ≈ 0.2° of cone angle; 1° is ≥ 4σ.
                assert!(
                    (g - w).abs() < 1.0,
                    "{name} seed {seed}: {got:?} vs {want:?}"
                );
            }
        }
    }
    // The ambiguity: a cone of 60° around +y holds az 30° and its mirror 150° at el 0.
    let x = snapshots(&array, &sources[..1], 256, 99);
    let es = HermitianEigen::new(&sample_covariance(&x).unwrap())
        .unwrap()
        .vectors
        .columns(0, 1)
        .into_owned();
    let est = music_1d(&layout, &es, 1, 1.0).unwrap()[0];
    let mut az: Vec<f64> = est
        .directions_at_elevation(0.0)
        .iter()
        .map(|d| d.az_deg)
        .collect();
    az.sort_by(f64::total_cmp);
    assert!(
        (az[0] - 30.0).abs() < 1.0 && (az[1] - 150.0).abs() < 1.0,
        "{az:?}"
    );
    assert!(est.description().contains("cone"), "{}", est.description());
}

#[test]
fn spatial_smoothing_separates_two_coherent_sources() {
    let array = ula(8);
    // The same tone from two directions: fully coherent (a direct path and its echo).
    let tone = Waveform::Tone {
        freq_offset_hz: 1.0e4,
    };
    let truth = [Direction::new(-20.0, 0.0), Direction::new(35.0, 0.0)];
    let sources: Vec<Source> = truth.iter().map(|&d| Source::new(d, 10.0, tone)).collect();
    let mut want: Vec<f64> = truth.iter().map(cone_deg).collect();
    want.sort_by(f64::total_cmp);
    let x = snapshots(&array, &sources, 256, 5);
    let r = sample_covariance(&x).unwrap();

    // Unsmoothed: the coherent pair collapses to one signal eigenvalue.
    let plain = HermitianEigen::new(&r).unwrap();
    assert!(
        plain.values[1] < 2.0 * plain.values[2],
        "{:?}",
        plain.values
    );

    let smoothing = Smoothing::ula(&array, 6).unwrap();
    let sub = smoothing.subarray_geometry(&array);
    let rs = smoothing.apply(&r);
    let eig = HermitianEigen::new(&rs).unwrap();
    assert!(eig.values[1] > 10.0 * eig.values[2], "{:?}", eig.values);
    let layout = UlaLayout::detect(&sub).unwrap();
    let es = eig.vectors.columns(0, 2).into_owned();
    let got: Vec<f64> = root_music(&layout, &es)
        .unwrap()
        .iter()
        .map(|c| c.cone_deg)
        .collect();
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1.0, "{got:?} vs {want:?}");
    }
}

#[test]
fn ula_methods_refuse_a_ring() {
    let ring = rf_model::ArrayGeometry::default_airframe();
    let e = UlaLayout::detect(&ring).unwrap_err();
    assert!(e.to_string().contains("uniform linear array"), "{e}");
    assert!(Smoothing::ula(&ring, 4).is_err());
}
