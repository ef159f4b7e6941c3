//! Property tests (proptest, fixed seed, a stated number of cases): the motor
//! mixer's saturation handling on the shipped airframes.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use sitl_bridge::control::{ControlParams, Mixer};
use sitl_bridge::sim::Airframe;

fn airframes() -> Vec<Airframe> {
    ["default", "paper-table1", "heavy-3kg"]
        .iter()
        .map(|n| {
            Airframe::from_file(format!(
                "{}/../config/airframes/{n}.toml",
                env!("CARGO_MANIFEST_DIR")
            ))
            .expect("shipped airframe")
        })
        .collect()
}

fn config() -> Config {
    Config {
        cases: 3000,
        rng_seed: RngSeed::Fixed(0x5eed_0012),
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// Any demand, however far out of range: every motor's thrust fraction and
    /// output is within [0, 1]. A demand that fits is mixed exactly, with no limit
    /// flagged. Roll and pitch keep priority over yaw (ArduPilot's order): when their
    /// spread fits the motors' range they are never scaled, and with no yaw demand
    /// the motors' differences are exactly theirs (only the collective moves).
    #[test]
    fn mixer_saturation_keeps_outputs_in_range_and_priority(
        which in 0usize..3,
        roll in -3.0f64..3.0, pitch in -3.0f64..3.0, yaw in -3.0f64..3.0,
        throttle in -0.5f64..1.5,
    ) {
        let af = &airframes()[which];
        let mixer = Mixer::new(af);
        let (t, lim) = mixer.mix_thrust(roll, pitch, yaw, throttle);
        prop_assert!(t.iter().all(|x| (0.0..=1.0).contains(x)), "{t:?}");
        let (out, _) = mixer.mix(&ControlParams::for_airframe(af), roll, pitch, yaw, throttle);
        prop_assert!(out.iter().all(|x| (0.0..=1.0).contains(x)), "{out:?}");

        // Per-motor roll/pitch part and the naive mix, from the motors' factors.
        let m = af.motors();
        let rp: Vec<f64> = m.iter().map(|m| roll * m.roll_factor + pitch * m.pitch_factor).collect();
        let thr = throttle.clamp(0.0, 1.0);
        let naive: Vec<f64> = m
            .iter()
            .zip(&rp)
            .map(|(m, r)| thr + r + yaw * m.yaw_factor)
            .collect();
        if naive.iter().all(|x| (0.0..=1.0).contains(x)) {
            for (a, b) in t.iter().zip(&naive) {
                prop_assert!((a - b).abs() < 1e-12);
            }
            prop_assert!(!lim.yaw && !lim.roll_pitch && !lim.throttle, "{lim:?}");
        }
        let span = rp.iter().cloned().fold(f64::MIN, f64::max) - rp.iter().cloned().fold(f64::MAX, f64::min);
        prop_assert_eq!(lim.roll_pitch, span > 1.0);
        if span <= 1.0 {
            let (t0, _) = mixer.mix_thrust(roll, pitch, 0.0, throttle);
            for i in 0..4 {
                for j in 0..4 {
                    prop_assert!(((t0[i] - t0[j]) - (rp[i] - rp[j])).abs() < 1e-12);
                }
            }
        }
    }
}
