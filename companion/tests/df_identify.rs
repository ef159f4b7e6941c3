//! Leader identification: a source that does not carry the expected code is never
//! named leader; the one that does is. Random directions (separated by 70° in
//! azimuth, elevations within ±30°), random codes, fixed seed.

mod df_common;

use companion::df::{DfConfig, DfPipeline};
use df_common::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rf_model::geometry::wrap_deg_180;
use rf_model::{Direction, IfcId, Source, Waveform};

const TRIALS: u64 = 150;

fn expected() -> IfcId {
    IfcId::new(2, 1).unwrap()
}

fn pipeline() -> DfPipeline {
    DfPipeline::new(
        &default_array(),
        DfConfig {
            expected_ifc: Some(expected()),
            ..DfConfig::default()
        },
    )
    .unwrap()
}

fn random_dirs(rng: &mut ChaCha8Rng, n: usize) -> Vec<Direction> {
    loop {
        let d: Vec<Direction> = (0..n)
            .map(|_| Direction::new(rng.random_range(0.0..360.0), rng.random_range(-30.0..30.0)))
            .collect();
        let ok = (0..n)
            .all(|i| (i + 1..n).all(|j| wrap_deg_180(d[i].az_deg - d[j].az_deg).abs() >= 70.0));
        if ok {
            return d;
        }
    }
}

/// A code of the family other than the expected one.
fn other_code(rng: &mut ChaCha8Rng) -> Waveform {
    loop {
        let id = IfcId::from_code_index(rng.random_range(0..rf_model::ifc::FAMILY_SIZE))
            .expect("index inside the family");
        if id != expected() {
            return Waveform::Ifc { id };
        }
    }
}

#[test]
fn sources_without_the_expected_code_are_never_named_leader() {
    let array = default_array();
    let mut p = pipeline();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut max_corr = 0.0f64;
    for trial in 0..TRIALS {
        let n = 1 + (trial % 3) as usize;
        let dirs = random_dirs(&mut rng, n);
        // Other codes, or no code at all (noise-like and tone transmitters).
        let sources: Vec<Source> = dirs
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let w = match (trial + i as u64) % 4 {
                    0 => Waveform::Gaussian,
                    1 => Waveform::Tone {
                        freq_offset_hz: 1.0e4,
                    },
                    _ => other_code(&mut rng),
                };
                Source::new(d, rng.random_range(10.0..25.0), w)
            })
            .collect();
        let frame = p
            .process(&snapshots(&array, &sources, 256, 9000 + trial))
            .unwrap();
        assert!(
            frame.leader.is_none(),
            "trial {trial}: {:?} named leader",
            frame.leader
        );
        max_corr = frame.correlations.iter().copied().fold(max_corr, f64::max);
    }
    println!("highest correlation of a source without the code: {max_corr:.3}");
}

#[test]
fn noise_alone_names_no_leader() {
    let array = default_array();
    let mut p = pipeline();
    for seed in 0..50 {
        let frame = p.process(&snapshots(&array, &[], 256, seed)).unwrap();
        assert!(
            frame.leader.is_none() && frame.sources.is_empty(),
            "seed {seed}: {frame:?}"
        );
    }
}

#[test]
fn the_source_with_the_code_is_named_among_other_codes() {
    let array = default_array();
    let mut p = pipeline();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (mut min_corr, mut min_conf) = (1.0f64, 1.0f64);
    for trial in 0..TRIALS {
        let n = 1 + (trial % 3) as usize;
        let dirs = random_dirs(&mut rng, n);
        let leader = rng.random_range(0..n);
        let sources: Vec<Source> = dirs
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let w = if i == leader {
                    Waveform::Ifc { id: expected() }
                } else {
                    other_code(&mut rng)
                };
                Source::new(d, rng.random_range(10.0..20.0), w)
            })
            .collect();
        let frame = p
            .process(&snapshots(&array, &sources, 256, 20_000 + trial))
            .unwrap();
        let named = frame
            .leader
            .unwrap_or_else(|| panic!("trial {trial}: no leader among {sources:?}"));
        assert!(
            named.dir.angle_to_deg(&dirs[leader]) < 1.0,
            "trial {trial}: named {:?}, leader at {:?}",
            named.dir,
            dirs[leader]
        );
        assert_eq!(named.ifc, expected());
        assert!((0.0..=1.0).contains(&named.confidence));
        assert!((0.0..127.0).contains(&named.code_phase));
        min_corr = min_corr.min(named.correlation);
        min_conf = min_conf.min(named.confidence);
    }
    println!("leader correlation >= {min_corr:.3}, confidence >= {min_conf:.3}");
}
