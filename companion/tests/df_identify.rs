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

/// The pipeline with the elevation sector of a stacked formation (±85°).
fn steep_pipeline() -> DfPipeline {
    let mut config = DfConfig {
        expected_ifc: Some(expected()),
        ..DfConfig::default()
    };
    config.music.el_min_deg = -85.0;
    config.music.el_max_deg = 85.0;
    DfPipeline::new(&default_array(), config).unwrap()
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

/// A stacked follower (paper §5.2 flown in tiers) sees the vehicle it follows and,
/// twice as far and in line with it, that vehicle's own leader: one direction, two
/// codes, the far one 6 dB weaker. The source MUSIC finds there carries both; the
/// leader's power (for its RSSI range) must be its code's alone. Seeds 30 000–30 019;
/// bound 0.8 dB: over 256 chips (two periods and two chips) the other code leaks at
/// most (2·17 + 2)/256 = 0.14 of its amplitude, half the leader's, so ±0.6 dB; noise
/// adds about 0.1 dB.
#[test]
fn the_leader_power_leaves_out_a_beacon_in_line_with_it() {
    let array = default_array();
    let mut p = steep_pipeline();
    let dir = Direction::new(2.0, -63.0);
    let leader_dbm = 30.0;
    let (mut worst_db, mut code_sum_db, mut source_sum_db) = (0.0f64, 0.0, 0.0);
    let trials = 20;
    for trial in 0..trials {
        let sources = [
            Source::new(dir, leader_dbm, Waveform::Ifc { id: expected() }),
            Source::new(
                dir,
                leader_dbm - 6.0,
                Waveform::Ifc {
                    id: IfcId::new(1, 0).unwrap(),
                },
            ),
        ];
        let frame = p
            .process(&snapshots(&array, &sources, 256, 30_000 + trial))
            .unwrap();
        let l = frame
            .leader
            .unwrap_or_else(|| panic!("trial {trial}: no leader"));
        assert!(l.dir.angle_to_deg(&dir) < 1.0, "trial {trial}: {:?}", l.dir);
        let code_db = 10.0 * l.code_power.log10() - leader_dbm;
        worst_db = worst_db.max(code_db.abs());
        code_sum_db += code_db;
        source_sum_db += frame.sources[l.source_index].power_dbm - leader_dbm;
    }
    let (code_mean_db, source_excess_db) =
        (code_sum_db / trials as f64, source_sum_db / trials as f64);
    assert!(worst_db < 0.8, "leader code power off by {worst_db:.2} dB");
    assert!(
        code_mean_db.abs() < 0.2,
        "leader code power biased {code_mean_db:+.2} dB"
    );
    // The source's own power counts both beacons: +0.97 dB for a quarter more.
    assert!(
        (source_excess_db - 0.97).abs() < 0.3,
        "the source power includes the in-line beacon: {source_excess_db:+.2} dB"
    );
    println!(
        "code power within {worst_db:.2} dB (mean {code_mean_db:+.2}); source power {source_excess_db:+.2} dB"
    );
}

/// On two rings half a wavelength apart a steep source and its mirror through the
/// array plane, (az, −el), differ by a fraction of a turn between the rings. Given
/// the mirror as the source's direction (as MUSIC sometimes returns it), the leader's
/// own despread signature puts it back; given the right one, it stays. Elevations
/// ±20° to ±80°, 50 dB per element as in close formation, seeds 31 000–31 007; bound
/// 1° (the estimate given is exact).
#[test]
fn the_leaders_code_tells_a_steep_source_from_its_mirror() {
    use companion::df::{IdentifyConfig, identify_leader, sample_covariance};
    let array = default_array();
    let elevations = [-80.0, -63.0, -40.0, -20.0, 20.0, 40.0, 63.0, 80.0];
    for (trial, el) in (0u64..).zip(elevations) {
        let truth = Direction::new(10.0 + 40.0 * trial as f64, el);
        let mirror = Direction::new(truth.az_deg, -el);
        let other = Direction::new(truth.az_deg + 150.0, 5.0);
        let sources = [
            Source::new(truth, 50.0, Waveform::Ifc { id: expected() }),
            Source::new(
                other,
                40.0,
                Waveform::Ifc {
                    id: IfcId::new(2, 3).unwrap(),
                },
            ),
        ];
        let x = snapshots(&array, &sources, 256, 31_000 + trial);
        let r = sample_covariance(&x).unwrap();
        for (given, want_mirrored) in [(mirror, true), (truth, false)] {
            let id = identify_leader(
                IdentifyConfig::new(expected()),
                &array,
                &x,
                &r,
                &[given, other],
            )
            .unwrap();
            let l = id
                .leader
                .unwrap_or_else(|| panic!("el {el}: no leader {:?}", id.matches));
            assert!(
                l.dir.angle_to_deg(&truth) < 1.0 && l.mirrored == want_mirrored,
                "el {el}, given {given:?}: {:?} (mirrored {})",
                l.dir,
                l.mirrored
            );
        }
    }
}
