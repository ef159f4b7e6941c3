//! Compares candidate airframe arrays by the stochastic CRB of one source and by the
//! conventional beam's null-to-null width; prints the Markdown table of the README.
//!
//! `cargo run -p rf-model --example crb_table`

use nalgebra::Vector3;
use rf_model::{ArrayGeometry, Direction, null_to_null_beamwidth_deg, stochastic_crb};
use std::f64::consts::{PI, TAU};

const F_HZ: f64 = 2.4e9;

fn ring(n: usize, chord_wl: f64, z_wl: f64, lambda: f64) -> Vec<Vector3<f64>> {
    let r = chord_wl * lambda / (2.0 * (PI / n as f64).sin());
    (0..n)
        .map(|k| {
            let a = TAU * k as f64 / n as f64;
            Vector3::new(r * a.cos(), r * a.sin(), z_wl * lambda)
        })
        .collect()
}

fn main() {
    let lambda = rf_model::SPEED_OF_LIGHT_MPS / F_HZ;
    let mut ura = Vec::new();
    for r in 0..4 {
        for c in 0..4 {
            ura.push(Vector3::new(
                (r as f64 - 1.5) * lambda / 2.0,
                (c as f64 - 1.5) * lambda / 2.0,
                0.0,
            ));
        }
    }
    let uca_plus_axis = {
        let mut p = ring(8, 0.5, 0.0, lambda);
        p.push(Vector3::new(0.0, 0.0, -0.5 * lambda));
        p.push(Vector3::new(0.0, 0.0, 0.5 * lambda));
        p
    };
    let stacked = {
        let mut p = ring(8, 0.5, -0.25, lambda);
        p.extend(ring(8, 0.5, 0.25, lambda));
        p
    };
    let stacked_wide = {
        let mut p = ring(8, 0.5, -0.5, lambda);
        p.extend(ring(8, 0.5, 0.5, lambda));
        p
    };
    let stacked3 = {
        let mut p = ring(6, 0.5, -0.5, lambda);
        p.extend(ring(6, 0.5, 0.0, lambda));
        p.extend(ring(6, 0.5, 0.5, lambda));
        p
    };
    let candidates = [
        ("planar UCA, 8 el., λ/2 chord", ring(8, 0.5, 0.0, lambda)),
        ("planar UCA, 16 el., λ/2 chord", ring(16, 0.5, 0.0, lambda)),
        ("planar URA 4×4, λ/2", ura),
        ("UCA 8 + 2 on the axis at ±λ/2 (10 el.)", uca_plus_axis),
        (
            "2 stacked rings of 8, λ/2 chord, λ/2 apart (16 el.)",
            stacked,
        ),
        (
            "2 stacked rings of 8, λ/2 chord, λ apart (16 el.)",
            stacked_wide,
        ),
        (
            "3 stacked rings of 6, λ/2 chord, λ/2 apart (18 el.)",
            stacked3,
        ),
    ];
    let snr = 10.0; // 10 dB per element, noise power 1
    let k = 256;
    println!("| geometry | size (m) | el | CRB az (°) | CRB el (°) | null-to-null az × el (°) |");
    println!("|---|---|---|---|---|---|");
    for (name, pos) in &candidates {
        let arr = ArrayGeometry::from_positions(pos, F_HZ);
        let (w, h) = extent(&arr);
        for el in [0.0, 10.0, 30.0] {
            // Worst case over azimuth (5° steps): a follower sees its leader anywhere.
            let (mut az_b, mut el_b, mut bw_az, mut bw_el) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            for step in 0..72 {
                let dir = Direction::new(step as f64 * 5.0, el);
                let c = stochastic_crb(&arr, &[(dir, snr)], 1.0, k).expect("one source is bounded");
                az_b = az_b.max(c[0].az_std_deg);
                el_b = el_b.max(c[0].el_std_deg);
                let bw = null_to_null_beamwidth_deg(&arr, &dir);
                bw_az = bw_az.max(bw.az_deg);
                bw_el = bw_el.max(bw.el_deg);
            }
            println!(
                "| {name} | ⌀{w:.3} × {h:.3} | {el:.0}° | {} | {} | {} × {} |",
                fmt(az_b),
                fmt(el_b),
                fmt1(bw_az),
                fmt1(bw_el)
            );
        }
    }
}

fn extent(arr: &ArrayGeometry) -> (f64, f64) {
    let horiz = arr
        .elements
        .iter()
        .map(|e| (e.pos_m.x.powi(2) + e.pos_m.y.powi(2)).sqrt())
        .fold(0.0, f64::max);
    let zs: Vec<f64> = arr.elements.iter().map(|e| e.pos_m.z).collect();
    let h =
        zs.iter().cloned().fold(f64::MIN, f64::max) - zs.iter().cloned().fold(f64::MAX, f64::min);
    (2.0 * horiz, h)
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "∞".into()
    }
}

fn fmt1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.0}")
    } else {
        "none".into()
    }
}
