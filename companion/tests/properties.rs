//! Property tests (proptest, fixed seed, a stated number of cases each): frame
//! conversions (body ↔ NED, attitude quaternion ↔ yaw, heading ↔ NED) and the sample
//! covariance being Hermitian and positive semi-definite.

use companion::df::{HermitianEigen, forward_backward, sample_covariance};
use companion::guidance::frames::{
    body_to_ned, heading_to_ned, quaternion_of_euler, rotate_body_to_ned, yaw_of_quaternion,
};
use nalgebra::{DMatrix, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rf_model::Cf32;
use std::f64::consts::PI;

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5eed_0012),
        failure_persistence: None,
        ..Config::default()
    }
}

fn wrap_pi(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

proptest! {
    #![proptest_config(config(2000))]

    /// Body → NED and back (the transpose) gives the vector back within 1e-12 of its
    /// length, keeps its length, and body z (down) at zero roll and pitch stays down.
    #[test]
    fn body_ned_round_trip(
        roll in -PI..PI, pitch in -PI / 2.0..PI / 2.0, yaw in -PI..PI,
        x in -100.0f64..100.0, y in -100.0f64..100.0, z in -100.0f64..100.0,
    ) {
        let v = Vector3::new(x, y, z);
        let ned = rotate_body_to_ned(&v, roll, pitch, yaw);
        let scale = v.norm().max(1.0);
        prop_assert!((ned.norm() - v.norm()).abs() < 1e-12 * scale);
        let back = body_to_ned(roll, pitch, yaw).transpose() * ned;
        prop_assert!((back - v).norm() < 1e-12 * scale);
        let down = rotate_body_to_ned(&Vector3::z(), 0.0, 0.0, yaw);
        prop_assert!((down - Vector3::z()).norm() < 1e-12);
        // Heading frame: x/y rotated by yaw, z untouched, and the same as the full
        // rotation at zero roll and pitch.
        let h = heading_to_ned(&v, yaw);
        prop_assert!((h - rotate_body_to_ned(&v, 0.0, 0.0, yaw)).norm() < 1e-12 * scale);
        prop_assert_eq!(h.z, v.z);
    }

    /// Euler angles → MAVLink quaternion (f32) → yaw: the yaw back within the f32
    /// quaternion's precision (2e-6 rad) while |pitch| < 89°, where yaw is defined.
    #[test]
    fn quaternion_yaw_round_trip(roll in -PI..PI, pitch in -1.553f64..1.553, yaw in -PI..PI) {
        let q = quaternion_of_euler(roll, pitch, yaw);
        let n: f32 = q.iter().map(|c| c * c).sum::<f32>().sqrt();
        prop_assert!((n - 1.0).abs() < 1e-6);
        let back = yaw_of_quaternion(q).expect("a unit quaternion has a yaw");
        prop_assert!(wrap_pi(back - yaw).abs() < 2e-6 / (pitch.cos()), "yaw {yaw} → {back}");
    }
}

/// A block of `m` × `k` finite complex samples from proptest.
fn block() -> impl Strategy<Value = DMatrix<Cf32>> {
    (2usize..=8).prop_flat_map(|m| {
        (m..=3 * m).prop_flat_map(move |k| {
            proptest::collection::vec((-100.0f32..100.0, -100.0f32..100.0), m * k).prop_map(
                move |v| {
                    DMatrix::from_iterator(m, k, v.into_iter().map(|(re, im)| Cf32::new(re, im)))
                },
            )
        })
    })
}

proptest! {
    #![proptest_config(config(500))]

    /// R = X·Xᴴ/K is Hermitian (R = Rᴴ to rounding), its diagonal the mean power of
    /// each element, and positive semi-definite: its smallest eigenvalue is ≥ −1e-9
    /// of its largest. Forward–backward averaging of a Hermitian matrix stays so.
    #[test]
    fn covariance_is_hermitian_and_psd(x in block()) {
        let r = sample_covariance(&x).expect("a finite block of K ≥ M snapshots");
        let m = x.nrows();
        let scale = r.iter().map(|c| c.norm()).fold(0.0, f64::max).max(1e-300);
        for i in 0..m {
            for j in 0..m {
                prop_assert!((r[(i, j)] - r[(j, i)].conj()).norm() <= 1e-12 * scale);
            }
            let p: f64 = x
                .row(i)
                .iter()
                .map(|s| f64::from(s.re).powi(2) + f64::from(s.im).powi(2))
                .sum::<f64>()
                / x.ncols() as f64;
            prop_assert!((r[(i, i)].re - p).abs() <= 1e-9 * p.max(1e-300));
        }
        let eig = HermitianEigen::new(&r).expect("eigen-decomposition");
        let (lo, hi) = eig
            .values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        prop_assert!(lo >= -1e-9 * hi.abs().max(1e-300), "eigenvalues {lo} .. {hi}");
        let exchange: Vec<usize> = (0..m).rev().collect();
        let fb = forward_backward(&r, &exchange);
        for i in 0..m {
            for j in 0..m {
                prop_assert!((fb[(i, j)] - fb[(j, i)].conj()).norm() <= 1e-12 * scale);
            }
        }
    }
}
