//! The leader's beam pattern in the arrow formation's geometry (paper fig. 8/9), as the
//! scenario report draws it: the leader 2.8 m away at 45°, the neighbouring groups'
//! leaders 12 m away at 60° and 150° (12.6 dB weaker by path loss), SNR as in the
//! simulator (leader 56 dB per element), ground reflection from 10 m up, two samples
//! per chip. Over 10 fixed seeds the pattern must be 0 dB at the look direction,
//! at most −30 dB at every identified interferer's estimated direction and at both
//! interferers' TRUE directions (detected or not), and the leader itself must not be
//! cancelled (within 1 dB of 0 dB at its true direction).

mod df_common;

use companion::app::telemetry::{SourceRecord, spectrum_record};
use companion::df::mvdr::gain_db;
use companion::df::{DfConfig, DfPipeline};
use df_common::default_array;
use rf_model::synth::{GroundReflection, Polarization, Reflectivity};
use rf_model::{Direction, IfcId, Noise, Source, SynthConfig, Waveform, synthesize};

const SEEDS: u64 = 10;
/// Pattern level required at an interferer, dB relative to the look direction.
const NULL_DB: f64 = -30.0;

fn beacon(t: u8, g: u8, dir: Direction, power_dbm: f64, range_m: f64) -> Source {
    Source {
        range_m: Some(range_m),
        ..Source::new(
            dir,
            power_dbm,
            Waveform::Ifc {
                id: IfcId::new(t, g).expect("valid IFC"),
            },
        )
    }
}

#[test]
fn arrow_leader_beam_is_0_db_on_the_leader_and_nulls_every_interferer() {
    let array = default_array();
    let leader = Direction::new(45.0, 0.0);
    let interferers = [Direction::new(60.0, 0.0), Direction::new(150.0, 0.0)];
    // Noise 0 dBm per element, so powers are SNRs: the simulator's −49 dBm leader
    // and −61.6 dBm neighbours over its −105 dBm noise floor.
    let sources = [
        beacon(1, 0, leader, 56.0, 2.83),
        beacon(2, 3, interferers[0], 43.4, 12.0),
        beacon(2, 4, interferers[1], 43.4, 12.0),
    ];
    let ground = GroundReflection {
        array_height_m: 10.0,
        reflectivity: Reflectivity::Fresnel {
            rel_permittivity: 15.0,
            conductivity_s_per_m: 0.005,
            polarization: Polarization::Vertical,
        },
    };
    let synth = SynthConfig {
        ground: Some(ground),
        ..SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0))
    };
    let config = DfConfig {
        expected_ifc: Some(IfcId::new(1, 0).expect("valid IFC")),
        samples_per_chip: 2.0,
        ..DfConfig::default()
    };
    let mut pipeline = DfPipeline::new(&array, config).expect("valid pipeline");
    let (mut worst_true_null, mut worst_est_null, mut worst_leader) =
        (f64::NEG_INFINITY, f64::NEG_INFINITY, 0.0f64);
    for seed in 0..SEEDS {
        let x = synthesize(&array, &sources, &synth, 256, 900 + seed).expect("synthesis");
        let frame = pipeline.process(&x).expect("frame");
        let l = frame
            .leader
            .unwrap_or_else(|| panic!("seed {seed}: no leader in {:?}", frame.sources));
        // The ground image and the neighbour 15° away pull the estimate by a degree
        // or two; the beam is judged below, at the true directions.
        assert!(
            l.dir.angle_to_deg(&leader) < 3.0,
            "seed {seed}: leader named at {:?}",
            l.dir
        );
        let w = frame.leader_weights.clone().expect("leader beam");
        let look_db = gain_db(&w, &array.steering(&l.dir));
        let rel = |d: &Direction| gain_db(&w, &array.steering(d)) - look_db;
        assert!(
            look_db.abs() < 1e-6,
            "seed {seed}: {look_db} dB at the look"
        );
        let at_leader = rel(&leader);
        worst_leader = worst_leader.min(at_leader);
        assert!(
            at_leader > -1.0,
            "seed {seed}: the leader itself is {at_leader:.1} dB down (cancelled)"
        );
        // Each interferer arrives as its direct path plus its ground image (coherent,
        // the same code): the beam must take the sum out, whether MUSIC resolved the
        // source or not.
        let lambda_m = rf_model::SPEED_OF_LIGHT_MPS / array.freq_hz;
        for (d, src) in interferers.iter().zip(&sources[1..]) {
            let mut arrival = array.steering(d);
            if let Some((img, gain, _)) = ground.image(d, src.range_m.unwrap_or(1.0), lambda_m) {
                arrival += array.steering(&img) * gain;
            }
            let g = gain_db(&w, &arrival) - look_db;
            worst_true_null = worst_true_null.max(g);
            println!(
                "seed {seed}: {g:.1} dB for the interferer at {d:?}, {:.1} dB at its direct path",
                rel(d)
            );
            assert!(
                g <= NULL_DB,
                "seed {seed}: {g:.1} dB for the interferer at {d:?}; sources {:?}",
                frame.sources
            );
        }
        for (i, s) in frame.sources.iter().enumerate() {
            if i == l.source_index {
                continue;
            }
            let g = rel(&s.dir);
            worst_est_null = worst_est_null.max(g);
            assert!(g <= NULL_DB, "seed {seed}: {g:.1} dB at source {s:?}");
        }

        // The report's record: its track through the sources and its per-source gains
        // show the same.
        let recs: Vec<SourceRecord> = frame
            .sources
            .iter()
            .map(|s| SourceRecord {
                az_deg: s.dir.az_deg,
                el_deg: s.dir.el_deg,
                power_dbm: s.power_dbm,
            })
            .collect();
        let rec = spectrum_record(
            &array,
            pipeline.covariance(),
            frame.detected_sources,
            25.0,
            recs,
            l.source_index,
            &w,
        )
        .expect("spectrum record");
        for (i, g) in rec.beam_at_sources_db.iter().enumerate() {
            if i == l.source_index {
                assert!(g.abs() < 1e-6, "seed {seed}: look at {g} dB");
            } else {
                assert!(*g <= NULL_DB, "seed {seed}: record has {g:.1} dB at {i}");
            }
        }
        for s in &rec.sources {
            let k = rec
                .beam_track_az_deg
                .iter()
                .position(|a| (a - s.az_deg).abs() < 1e-9)
                .expect("the track passes every source's azimuth");
            assert!((rec.beam_track_el_deg[k] - s.el_deg).abs() < 1e-9);
        }
        let peak = rec
            .beam_track_db
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(peak.is_finite() && peak >= 0.0, "seed {seed}: peak {peak}");
    }
    println!(
        "worst: leader {worst_leader:.2} dB at its true direction; \
         {worst_true_null:.1} dB at a true interferer; {worst_est_null:.1} dB at an estimated one"
    );
}
