//! Helpers shared by the direction-finding tests: the default array, synthesis at a
//! given SNR, matching estimates to the truth.
#![allow(dead_code)]

use rf_model::geometry::wrap_deg_180;
use rf_model::{ArrayGeometry, Direction, Noise, Snapshots, Source, SynthConfig, synthesize};

/// Noise power per element used throughout, dBm (so a source's power in dBm is its
/// SNR per element in dB).
pub const NOISE_DBM: f64 = 0.0;

pub fn default_array() -> ArrayGeometry {
    ArrayGeometry::default_airframe()
}

/// One sample per chip, 0 dBm noise per element.
pub fn synth_config() -> SynthConfig {
    SynthConfig::new(1.0e6, 1.0e6, Noise::PowerDbm(NOISE_DBM))
}

pub fn snapshots(array: &ArrayGeometry, sources: &[Source], k: usize, seed: u64) -> Snapshots {
    synthesize(array, sources, &synth_config(), k, seed).expect("valid synthesis request")
}

/// Azimuth and elevation errors (degrees) of the best assignment of estimates to
/// truths (all permutations; n ≤ 4). `None` when there are fewer estimates.
pub fn match_errors(truth: &[Direction], est: &[Direction]) -> Option<Vec<(f64, f64)>> {
    if est.len() < truth.len() {
        return None;
    }
    let n = truth.len();
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut perm: Vec<usize> = (0..est.len()).collect();
    permute(&mut perm, 0, n, &mut |p| {
        let cost: f64 = (0..n).map(|i| truth[i].angle_to_deg(&est[p[i]])).sum();
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, p[..n].to_vec()));
        }
    });
    let (_, p) = best?;
    Some(
        (0..n)
            .map(|i| {
                let e = est[p[i]];
                (
                    wrap_deg_180(e.az_deg - truth[i].az_deg),
                    e.el_deg - truth[i].el_deg,
                )
            })
            .collect(),
    )
}

fn permute(v: &mut Vec<usize>, k: usize, n: usize, f: &mut dyn FnMut(&[usize])) {
    if k == n {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, n, f);
        v.swap(k, i);
    }
}
