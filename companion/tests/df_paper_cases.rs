//! The paper's two formation cases on the default array, with IFC beacons: the
//! leader (IFC 2.1) and two neighbouring group leaders (IFC 2.2, 2.3) near the
//! horizon. Each case runs 20 seeds: every direction within 0.5°, the right source
//! named leader, and the leader's beam at least 30 dB down at both true interferer
//! directions relative to the leader.

mod df_common;

use companion::df::mvdr::gain_db;
use companion::df::{DfConfig, DfPipeline};
use df_common::*;
use rf_model::{Direction, IfcId, Source, Waveform};

const SEEDS: u64 = 20;

fn ifc(t: u8, g: u8) -> Waveform {
    Waveform::Ifc {
        id: IfcId::new(t, g).unwrap(),
    }
}

/// `leader` first in `truth`; powers in dBm over 0 dBm noise (= SNR per element).
fn run(truth: [(Direction, f64); 3]) {
    let array = default_array();
    let config = DfConfig {
        expected_ifc: Some(IfcId::new(2, 1).unwrap()),
        ..DfConfig::default()
    };
    let mut pipeline = DfPipeline::new(&array, config).unwrap();
    let waves = [ifc(2, 1), ifc(2, 2), ifc(2, 3)];
    let sources: Vec<Source> = truth
        .iter()
        .zip(waves)
        .map(|(&(d, p), w)| Source::new(d, p, w))
        .collect();
    let dirs: Vec<Direction> = truth.iter().map(|t| t.0).collect();
    let (mut worst_err, mut worst_null) = (0.0f64, f64::NEG_INFINITY);
    for seed in 0..SEEDS {
        let x = snapshots(&array, &sources, 256, 500 + seed);
        let frame = pipeline.process(&x).unwrap();
        assert_eq!(frame.num_sources, 3, "seed {seed}: {:?}", frame.sources);
        let est: Vec<Direction> = frame.sources.iter().map(|s| s.dir).collect();
        for (i, t) in dirs.iter().enumerate() {
            let nearest = est
                .iter()
                .map(|e| e.angle_to_deg(t))
                .fold(f64::INFINITY, f64::min);
            worst_err = worst_err.max(nearest);
            assert!(
                nearest < 0.5,
                "seed {seed}: source {i} at {t:?} missed by {nearest:.3} deg: {est:?}"
            );
        }
        // Strongest first by estimated power: the 20 dB neighbour leads, every power
        // within 1 dB of the truth (K = 256 gives about ±0.3 dB of scatter).
        let strongest = truth
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("three sources");
        assert!(
            frame.sources[0].dir.angle_to_deg(&strongest.0) < 0.5,
            "seed {seed}: strongest reported first? {:?}",
            frame.sources
        );
        for s in &frame.sources {
            let t = truth
                .iter()
                .min_by(|a, b| {
                    a.0.angle_to_deg(&s.dir)
                        .total_cmp(&b.0.angle_to_deg(&s.dir))
                })
                .expect("three sources");
            assert!(
                (s.power_dbm - t.1).abs() < 1.0,
                "seed {seed}: power {:.2} dBm for a {} dBm source",
                s.power_dbm,
                t.1
            );
        }
        if seed == 0 {
            check_json(&frame);
        }
        let leader = frame
            .leader
            .unwrap_or_else(|| panic!("seed {seed}: no leader named"));
        assert!(
            leader.dir.angle_to_deg(&dirs[0]) < 0.5,
            "seed {seed}: named {:?}, the leader is at {:?}",
            leader.dir,
            dirs[0]
        );
        let w = frame.leader_weights.expect("leader beam");
        let g_leader = gain_db(&w, &array.steering(&dirs[0]));
        for d in &dirs[1..] {
            let rel = gain_db(&w, &array.steering(d)) - g_leader;
            worst_null = worst_null.max(rel);
            assert!(rel <= -30.0, "seed {seed}: only {rel:.1} dB down at {d:?}");
        }
    }
    println!("worst direction error {worst_err:.3} deg, shallowest null {worst_null:.1} dB");
}

/// The `companion doa --json` line format of docs/conventions.md (without `sample_start`,
/// which the command adds).
fn check_json(frame: &companion::df::FrameResult) {
    let v: serde_json::Value = serde_json::to_value(frame).expect("serialisable");
    assert_eq!(v["num_sources"], 3);
    let s0 = &v["sources"][0];
    for key in ["az_deg", "el_deg", "spectrum_db"] {
        assert!(s0[key].is_f64(), "sources[0].{key} in {v}");
    }
    let leader = &v["leader"];
    for key in [
        "az_deg",
        "el_deg",
        "correlation",
        "code_phase",
        "sinr_db",
        "confidence",
    ] {
        assert!(leader[key].is_f64(), "leader.{key} in {v}");
    }
    assert_eq!(leader["ifc"], "2.1");
    assert!(
        v.get("eigenvalues").is_none(),
        "diagnostics stay out of the line: {v}"
    );
}

#[test]
fn case_1_arrow_formation() {
    // Leader at 45°, neighbouring leaders at 60° and 150°; SNR 15–20 dB.
    run([
        (Direction::new(45.0, 2.0), 15.0),
        (Direction::new(60.0, 0.0), 20.0),
        (Direction::new(150.0, 3.0), 15.0),
    ]);
}

#[test]
fn case_2_straight_follow_formation() {
    // Leader ahead at 0°, neighbouring leaders at 30° and 150°.
    run([
        (Direction::new(0.0, 1.0), 15.0),
        (Direction::new(30.0, 0.0), 20.0),
        (Direction::new(150.0, 2.0), 15.0),
    ]);
}
