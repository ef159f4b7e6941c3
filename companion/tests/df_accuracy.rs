//! Accuracy against the stochastic Cramér–Rao bound: 1 to 3 uncorrelated sources at
//! random directions, separated by at least the array's null-to-null beamwidth in
//! azimuth, SNR 10 dB per element, 256 snapshots, 200 trials per case, fixed seed.

mod df_common;

use companion::df::crb::{null_to_null_beamwidth_deg, stochastic_crb};
use companion::df::detect::{Criterion, SourceCount, count_sources};
use companion::df::{DfConfig, DfPipeline};
use df_common::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rf_model::geometry::wrap_deg_180;
use rf_model::{Direction, Source, Waveform};

const TRIALS: usize = 200;
const SNAPSHOTS: usize = 256;
const SNR_DB: f64 = 10.0;
/// Field of view drawn from: all azimuths, elevations within ±40°.
const EL_MAX_DEG: f64 = 40.0;

struct CaseResult {
    rmse_az: Vec<f64>,
    rmse_el: Vec<f64>,
    crb_az: Vec<f64>,
    crb_el: Vec<f64>,
    mdl_right: usize,
    aic_right: usize,
}

/// Null-to-null azimuth beamwidth of the default array, tabulated every 5° of
/// elevation (the worst over azimuths 0, 11.25 and 22.5°: the octagons repeat every
/// 45° and mirror at 22.5°).
struct BeamwidthTable {
    el_deg: Vec<f64>,
    az_width_deg: Vec<f64>,
}

impl BeamwidthTable {
    fn new() -> Self {
        let array = default_array();
        let el_deg: Vec<f64> = (0..=16).map(|i| -EL_MAX_DEG + 5.0 * i as f64).collect();
        let az_width_deg = el_deg
            .iter()
            .map(|&el| {
                [0.0, 11.25, 22.5]
                    .iter()
                    .map(|&az| null_to_null_beamwidth_deg(&array, &Direction::new(az, el)).az_deg)
                    .fold(0.0, f64::max)
            })
            .collect();
        Self {
            el_deg,
            az_width_deg,
        }
    }

    /// The wider of the two tabulated widths around `el` (conservative).
    fn az_width(&self, el: f64) -> f64 {
        let i = (((el + EL_MAX_DEG) / 5.0).floor() as usize).min(self.el_deg.len() - 2);
        self.az_width_deg[i].max(self.az_width_deg[i + 1])
    }
}

fn draw_directions(rng: &mut ChaCha8Rng, n: usize, table: &BeamwidthTable) -> Vec<Direction> {
    loop {
        let dirs: Vec<Direction> = (0..n)
            .map(|_| {
                Direction::new(
                    rng.random_range(0.0..360.0),
                    rng.random_range(-EL_MAX_DEG..EL_MAX_DEG),
                )
            })
            .collect();
        let separated = dirs.iter().enumerate().all(|(i, a)| {
            dirs[i + 1..].iter().all(|b| {
                let bw = table.az_width(a.el_deg).max(table.az_width(b.el_deg));
                wrap_deg_180(a.az_deg - b.az_deg).abs() >= bw
            })
        });
        if separated {
            return dirs;
        }
    }
}

fn run_case(n: usize, seed: u64) -> CaseResult {
    let array = default_array();
    let mut pipeline = DfPipeline::new(
        &array,
        DfConfig {
            sources: SourceCount::Fixed(n),
            ..DfConfig::default()
        },
    )
    .unwrap();
    let table = BeamwidthTable::new();
    println!(
        "null-to-null azimuth beamwidth by elevation: {:?}",
        table
            .el_deg
            .iter()
            .zip(&table.az_width_deg)
            .map(|(e, w)| format!("{e}:{w:.1}"))
            .collect::<Vec<_>>()
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut se_az, mut se_el) = (vec![0.0; n], vec![0.0; n]);
    let (mut var_az, mut var_el) = (vec![0.0; n], vec![0.0; n]);
    let (mut mdl_right, mut aic_right) = (0, 0);
    for trial in 0..TRIALS {
        let dirs = draw_directions(&mut rng, n, &table);
        let sources: Vec<Source> = dirs
            .iter()
            .map(|&d| Source::new(d, SNR_DB + NOISE_DBM, Waveform::Gaussian))
            .collect();
        let x = snapshots(&array, &sources, SNAPSHOTS, seed * 1000 + trial as u64);
        let frame = pipeline.process(&x).unwrap();
        let est: Vec<Direction> = frame.sources.iter().map(|s| s.dir).collect();
        let errs = match_errors(&dirs, &est)
            .unwrap_or_else(|| panic!("trial {trial}: {} peaks for {n} sources", est.len()));
        let crb = stochastic_crb(
            &array,
            &dirs
                .iter()
                .map(|&d| (d, 10f64.powf(SNR_DB / 10.0)))
                .collect::<Vec<_>>(),
            1.0,
            SNAPSHOTS,
        )
        .unwrap();
        for i in 0..n {
            se_az[i] += errs[i].0.powi(2);
            se_el[i] += errs[i].1.powi(2);
            var_az[i] += crb[i].az_std_deg.powi(2);
            var_el[i] += crb[i].el_std_deg.powi(2);
        }
        let auto = |c| count_sources(&frame.eigenvalues, SNAPSHOTS, SourceCount::Auto(c), 6);
        mdl_right += usize::from(auto(Criterion::Mdl).unwrap() == n);
        aic_right += usize::from(auto(Criterion::Aic).unwrap() == n);
    }
    let t = TRIALS as f64;
    CaseResult {
        rmse_az: se_az.iter().map(|s| (s / t).sqrt()).collect(),
        rmse_el: se_el.iter().map(|s| (s / t).sqrt()).collect(),
        crb_az: var_az.iter().map(|v| (v / t).sqrt()).collect(),
        crb_el: var_el.iter().map(|v| (v / t).sqrt()).collect(),
        mdl_right,
        aic_right,
    }
}

fn check(n: usize, seed: u64) {
    let r = run_case(n, seed);
    for i in 0..n {
        println!(
            "{n} source(s), source {i}: RMSE az {:.4} deg (CRB {:.4}, ratio {:.2}), el {:.4} deg (CRB {:.4}, ratio {:.2})",
            r.rmse_az[i],
            r.crb_az[i],
            r.rmse_az[i] / r.crb_az[i],
            r.rmse_el[i],
            r.crb_el[i],
            r.rmse_el[i] / r.crb_el[i]
        );
    }
    println!(
        "{n} source(s): count right MDL {}/{TRIALS}, AIC {}/{TRIALS}",
        r.mdl_right, r.aic_right
    );
    for i in 0..n {
        // The bound: RMSE within 1.5 × sqrt(mean CRB variance), per source.
        assert!(
            r.rmse_az[i] <= 1.5 * r.crb_az[i],
            "az source {i}: {} > 1.5 × {}",
            r.rmse_az[i],
            r.crb_az[i]
        );
        assert!(
            r.rmse_el[i] <= 1.5 * r.crb_el[i],
            "el source {i}: {} > 1.5 × {}",
            r.rmse_el[i],
            r.crb_el[i]
        );
    }
    // MDL is the pipeline's default criterion: right in at least 95 % of trials.
    assert!(
        r.mdl_right * 100 >= 95 * TRIALS,
        "MDL right {}/{TRIALS}",
        r.mdl_right
    );
}

#[test]
fn one_source_is_within_the_crb_bound() {
    check(1, 11);
}

#[test]
fn two_sources_are_within_the_crb_bound() {
    check(2, 22);
}

#[test]
fn three_sources_are_within_the_crb_bound() {
    check(3, 33);
}
