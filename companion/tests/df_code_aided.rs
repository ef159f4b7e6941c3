//! The code-aided leader among more beacons than the array has elements: 20 beacons
//! of distinct IFC codes at 0–10 dB per element (uniform in dB), random directions
//! (azimuth uniform, elevation uniform −20°..30°), default 16-element array,
//! K = 256 snapshots at 2 samples per chip, the leader one of them at random. The
//! truth's known-waveform CRB (rf_model::known_waveform_crb, the other beacons'
//! amplitudes as nuisance) is computed per frame from the very code phases drawn.
//!
//! Tolerances: ≥ 99 % of frames name the leader within 1° (great circle); azimuth
//! and elevation RMSE ≤ 1.5 × the RMS of the per-frame CRB; the reported standard
//! deviations within 0.7–1.4 × the CRB on average (they are estimated from the same
//! frame). Seeds 40 000 + trial.

use companion::df::{DfConfig, DfPipeline, Estimator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rf_model::geometry::wrap_deg_180;
use rf_model::ifc::{CODE_LEN, FAMILY_SIZE, gold_code};
use rf_model::synth::{SynthConfig, draw_phases, synthesize_block};
use rf_model::{
    ArrayGeometry, C64, Direction, IfcId, KnownSource, Noise, Source, Waveform, known_waveform_crb,
};

const BEACONS: usize = 20;
const K: usize = 256;
const TRIALS: u64 = 300;

struct Trial {
    err_deg: f64,
    az_err: f64,
    el_err: f64,
    crb_az: f64,
    crb_el: f64,
    std_az: f64,
    std_el: f64,
}

fn run_trial(array: &ArrayGeometry, seed: u64) -> Option<Trial> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Distinct codes: a random subset of the family.
    let mut codes: Vec<usize> = (0..FAMILY_SIZE).collect();
    for i in 0..BEACONS {
        let j = rng.random_range(i..FAMILY_SIZE);
        codes.swap(i, j);
    }
    let sources: Vec<Source> = (0..BEACONS)
        .map(|i| {
            let dir = Direction::new(rng.random_range(0.0..360.0), rng.random_range(-20.0..30.0));
            let id = IfcId::from_code_index(codes[i]).expect("family index");
            Source::new(dir, rng.random_range(0.0..10.0), Waveform::Ifc { id })
        })
        .collect();
    let leader = rng.random_range(0..BEACONS);
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
    let phases = draw_phases(BEACONS, &mut rng);
    let x = synthesize_block(array, &sources, &phases, &cfg, 0, K, &mut rng).expect("synthesis");

    let known: Vec<KnownSource> = sources
        .iter()
        .zip(&phases)
        .zip(&codes)
        .map(|((s, ph), &c)| {
            let chips = gold_code(c).expect("code");
            KnownSource {
                dir: s.dir,
                power: 10f64.powf(s.power_dbm / 10.0),
                waveform: (0..K)
                    .map(|n| {
                        let t = (n as f64 * 0.5 + ph.code_chips).floor() as usize % CODE_LEN;
                        C64::new(f64::from(chips[t]), 0.0)
                    })
                    .collect(),
            }
        })
        .collect();
    let crb = known_waveform_crb(array, &known, 1.0, leader).expect("bound");

    let config = DfConfig {
        expected_ifc: Some(IfcId::from_code_index(codes[leader]).expect("family index")),
        samples_per_chip: 2.0,
        ..DfConfig::default()
    };
    let mut df = DfPipeline::new(array, config).expect("pipeline");
    let frame = df.process(&x).expect("frame");
    let l = frame.leader?;
    assert_eq!(l.estimator, Estimator::CodeAided);
    assert_eq!(
        frame.sources[l.source_index].estimator,
        Estimator::CodeAided
    );
    let truth = sources[leader].dir;
    Some(Trial {
        err_deg: l.dir.angle_to_deg(&truth),
        az_err: wrap_deg_180(l.dir.az_deg - truth.az_deg),
        el_err: l.dir.el_deg - truth.el_deg,
        crb_az: crb.az_std_deg,
        crb_el: crb.el_std_deg,
        std_az: l.az_std_deg,
        std_el: l.el_std_deg,
    })
}

#[test]
fn twenty_beacons_the_leader_within_one_degree_and_near_the_crb() {
    let array = ArrayGeometry::default_airframe();
    let mut trials = Vec::new();
    let mut missed = 0;
    for t in 0..TRIALS {
        match run_trial(&array, 40_000 + t) {
            Some(tr) => trials.push(tr),
            None => missed += 1,
        }
    }
    let n = TRIALS as f64;
    let within = trials.iter().filter(|t| t.err_deg < 1.0).count() as f64 / n;
    let rms = |f: &dyn Fn(&Trial) -> f64| {
        (trials.iter().map(|t| f(t).powi(2)).sum::<f64>() / trials.len() as f64).sqrt()
    };
    let (rmse_az, rmse_el) = (rms(&|t| t.az_err), rms(&|t| t.el_err));
    let (crb_az, crb_el) = (rms(&|t| t.crb_az), rms(&|t| t.crb_el));
    let (std_az, std_el) = (rms(&|t| t.std_az), rms(&|t| t.std_el));
    let worst = trials.iter().map(|t| t.err_deg).fold(0.0, f64::max);
    println!(
        "{TRIALS} frames: leader named in {}, within 1° in {:.1} %, worst {worst:.2}°; \
         RMSE az {rmse_az:.3}° el {rmse_el:.3}°, CRB az {crb_az:.3}° el {crb_el:.3}° \
         (ratio {:.2}, {:.2}); reported std az {std_az:.3}° el {std_el:.3}°",
        TRIALS - missed,
        100.0 * within,
        rmse_az / crb_az,
        rmse_el / crb_el
    );
    assert!(within >= 0.99, "within 1° in {:.1} %", 100.0 * within);
    assert!(rmse_az <= 1.5 * crb_az, "az RMSE {rmse_az} vs CRB {crb_az}");
    assert!(rmse_el <= 1.5 * crb_el, "el RMSE {rmse_el} vs CRB {crb_el}");
    for (s, c) in [(std_az, crb_az), (std_el, crb_el)] {
        assert!(s > 0.7 * c && s < 1.4 * c, "reported {s} vs CRB {c}");
    }
}

/// Every beacon the code-aided pass confirms carries a code that is on the air, and
/// nearly all that are on the air are confirmed (20 beacons, the frames above).
#[test]
fn the_confirmed_codes_are_the_ones_on_the_air() {
    let array = ArrayGeometry::default_airframe();
    let (mut false_codes, mut found, mut total) = (0, 0, 0);
    for t in 0..40u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(50_000 + t);
        let mut codes: Vec<usize> = (0..FAMILY_SIZE).collect();
        for i in 0..BEACONS {
            let j = rng.random_range(i..FAMILY_SIZE);
            codes.swap(i, j);
        }
        let sources: Vec<Source> = (0..BEACONS)
            .map(|i| {
                let dir =
                    Direction::new(rng.random_range(0.0..360.0), rng.random_range(-20.0..30.0));
                let id = IfcId::from_code_index(codes[i]).expect("family index");
                Source::new(dir, rng.random_range(0.0..10.0), Waveform::Ifc { id })
            })
            .collect();
        let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
        let phases = draw_phases(BEACONS, &mut rng);
        let x = synthesize_block(&array, &sources, &phases, &cfg, 0, K, &mut rng).expect("synth");
        let config = DfConfig {
            expected_ifc: Some(IfcId::from_code_index(codes[0]).expect("index")),
            samples_per_chip: 2.0,
            ..DfConfig::default()
        };
        let frame = DfPipeline::new(&array, config)
            .expect("pipeline")
            .process(&x)
            .expect("frame");
        total += BEACONS;
        for b in &frame.beacons {
            let c = b.ifc.code_index().expect("index");
            match codes[..BEACONS].iter().position(|&x| x == c) {
                Some(i) => {
                    found += 1;
                    // The phase found is the one drawn, to the sample (half a chip).
                    let d = (phases[i].code_chips - b.code_phase).rem_euclid(CODE_LEN as f64);
                    assert!(d < 0.5 + 1e-9, "trial {t}: code {c} phase off by {d} chips");
                }
                None => false_codes += 1,
            }
        }
    }
    println!("confirmed {found} of {total} beacons, {false_codes} false codes");
    assert_eq!(false_codes, 0);
    assert!(found as f64 >= 0.95 * total as f64, "{found} of {total}");
}

/// The paper's Table 1 array, a 4-element half-wavelength ULA along body y, with 6
/// beacons (leader included) of distinct codes at 0–10 dB per element, random
/// directions as above: a ULA measures only the cone angle around its axis
/// (acos(u·ŷ)), and front/back and elevation not at all, so that is what is checked:
/// the leader's cone angle within 1° in ≥ 90 % of frames (94.5 % measured: the rest
/// are near end-fire, where the cone angle's bound grows as 1/sin, and frames where
/// 6 beacons on 4 elements leave the leader's residual covariance poorly
/// conditioned), its RMS error printed.
/// Seeds 60 000 + trial.
#[test]
fn paper_ula_with_six_beacons_measures_the_leaders_cone_angle() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/airframes/paper-table1.toml");
    let array = rf_model::load_airframe_array(&path).expect("paper-table1 array");
    let cone = |d: &Direction| d.unit_vector().y.clamp(-1.0, 1.0).acos().to_degrees();
    let trials = 200u64;
    let (mut within, mut named, mut sq) = (0usize, 0usize, 0.0f64);
    for t in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(60_000 + t);
        let mut codes: Vec<usize> = (0..FAMILY_SIZE).collect();
        for i in 0..6 {
            let j = rng.random_range(i..FAMILY_SIZE);
            codes.swap(i, j);
        }
        let sources: Vec<Source> = (0..6)
            .map(|i| {
                let dir =
                    Direction::new(rng.random_range(0.0..360.0), rng.random_range(-20.0..30.0));
                let id = IfcId::from_code_index(codes[i]).expect("family index");
                Source::new(dir, rng.random_range(0.0..10.0), Waveform::Ifc { id })
            })
            .collect();
        let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0));
        let phases = draw_phases(6, &mut rng);
        let x = synthesize_block(&array, &sources, &phases, &cfg, 0, K, &mut rng).expect("synth");
        let config = DfConfig {
            expected_ifc: Some(IfcId::from_code_index(codes[0]).expect("index")),
            samples_per_chip: 2.0,
            ..DfConfig::default()
        };
        let frame = DfPipeline::new(&array, config)
            .expect("pipeline")
            .process(&x)
            .expect("frame");
        if let Some(l) = frame.leader {
            named += 1;
            let e = cone(&l.dir) - cone(&sources[0].dir);
            sq += e * e;
            if e.abs() < 1.0 {
                within += 1;
            }
        }
    }
    let frac = within as f64 / trials as f64;
    println!(
        "ULA: leader named in {named}/{trials}, cone angle within 1° in {:.1} %, RMS {:.3}°",
        100.0 * frac,
        (sq / named.max(1) as f64).sqrt()
    );
    assert!(frac >= 0.90, "{:.1} %", 100.0 * frac);
}

/// Over flat ground every beacon arrives twice (rf_model::synth's two-ray model):
/// the leader at the follower's height 10–50 m away, 15 m above average ground
/// (ε_r 15, σ 0.005 S/m, vertical elements), with five other beacons at random
/// directions and ranges. One plane wave fitted to the leader's signature put its
/// elevation 1–8° off, the sign and size set by the two paths' phase difference
/// (the default array has 6 cm of vertical aperture), while its Fisher σ said
/// 0.04°; the two-path fit (df::ground) must find it within 0.5° RMS and say how
/// well it did (reported σ within 0.5–2× the error's RMS over the frames).
/// 40 frames per range, seeds 50 000 + frame.
#[test]
fn the_ground_reflection_is_fitted_as_a_second_path() {
    use rf_model::synth::{GroundReflection, Polarization, Reflectivity};
    let array = ArrayGeometry::default_airframe();
    let ground = GroundReflection {
        array_height_m: 15.0,
        reflectivity: Reflectivity::Fresnel {
            rel_permittivity: 15.0,
            conductivity_s_per_m: 0.005,
            polarization: Polarization::Vertical,
        },
    };
    let leader_id = IfcId::new(1, 0).expect("valid");
    for range_m in [10.0, 20.0, 30.0, 40.0, 50.0] {
        let (mut sq_el, mut sq_az, mut sq_std, mut two_ray) = (0.0, 0.0, 0.0, 0);
        let frames = 40;
        for f in 0..frames {
            let mut rng = ChaCha8Rng::seed_from_u64(50_000 + f);
            let truth = Direction::new(rng.random_range(0.0..360.0), 0.0);
            let mut sources = vec![Source {
                range_m: Some(range_m),
                ..Source::new(truth, 20.0, Waveform::Ifc { id: leader_id })
            }];
            for g in 1..=5u8 {
                let dir =
                    Direction::new(rng.random_range(0.0..360.0), rng.random_range(-10.0..10.0));
                sources.push(Source {
                    range_m: Some(rng.random_range(5.0..60.0)),
                    ..Source::new(
                        dir,
                        rng.random_range(5.0..25.0),
                        Waveform::Ifc {
                            id: IfcId::new(2, g).expect("valid"),
                        },
                    )
                });
            }
            let cfg = SynthConfig {
                ground: Some(ground),
                ..SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(0.0))
            };
            let phases = draw_phases(sources.len(), &mut rng);
            let x = synthesize_block(&array, &sources, &phases, &cfg, 0, K, &mut rng)
                .expect("synthesis");
            let config = DfConfig {
                expected_ifc: Some(leader_id),
                samples_per_chip: 2.0,
                ..DfConfig::default()
            };
            let mut df = DfPipeline::new(&array, config).expect("pipeline");
            let l = df.process(&x).expect("frame").leader.expect("leader named");
            if l.estimator == Estimator::CodeAidedTwoRay {
                two_ray += 1;
            }
            sq_el += (l.dir.el_deg - truth.el_deg).powi(2);
            sq_az += wrap_deg_180(l.dir.az_deg - truth.az_deg).powi(2);
            sq_std += l.el_std_deg.powi(2);
        }
        let n = frames as f64;
        let (rms_el, rms_az, std_el) =
            ((sq_el / n).sqrt(), (sq_az / n).sqrt(), (sq_std / n).sqrt());
        println!(
            "{range_m} m: el RMSE {rms_el:.3}°, az RMSE {rms_az:.3}°, reported el σ {std_el:.3}°, two-ray in {two_ray}/{frames}"
        );
        assert!(rms_el <= 0.5, "{range_m} m: elevation RMSE {rms_el}°");
        assert!(rms_az <= 0.5, "{range_m} m: azimuth RMSE {rms_az}°");
        assert!(
            std_el >= 0.5 * rms_el && std_el <= 2.0 * rms_el.max(0.02),
            "{range_m} m: reported σ {std_el}° against an RMSE of {rms_el}°"
        );
        assert!(
            two_ray * 10 >= frames * 9,
            "{range_m} m: two-ray in {two_ray}/{frames}"
        );
    }
}
