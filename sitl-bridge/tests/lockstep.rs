//! The lockstep clock through a running bridge: a participant holds the world
//! at the steps it allows; without participants it free-runs.

mod common;

use std::time::Duration;

use common::TestWorld;
use sitl_bridge::clock::ClockMode;

#[test]
fn a_participant_gates_every_step_of_a_running_bridge() {
    let world = TestWorld::start_with(2, ClockMode::Lockstep, None);
    let gate = world.bridge().gate();
    let p = gate.join();
    // The world may finish the step it was in, then holds.
    std::thread::sleep(Duration::from_millis(100));
    let held = p.steps_done();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(p.steps_done(), held, "steps ran without being allowed");

    p.allow_through(held + 400);
    assert!(
        gate.wait_done(held + 400, Duration::from_secs(20)),
        "allowed steps did not run"
    );
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(p.steps_done(), held + 400, "ran past the allowed step");

    // Leaving the gate lets it free-run.
    drop(p);
    assert!(
        gate.wait_done(held + 4000, Duration::from_secs(30)),
        "no free-run after leaving"
    );
}

#[test]
fn lockstep_with_a_duration_ends_at_that_simulated_time() {
    let mut world = TestWorld::start_with(3, ClockMode::Lockstep, Some(5.0));
    let bridge = world.bridge.take().expect("bridge");
    let summary = bridge.join().expect("clean end");
    assert_eq!(summary.steps, 2000, "5 s at 400 Hz");
    assert!((summary.sim_time_s - 5.0).abs() < 1e-9);
    assert_eq!(summary.tlogs.len(), 3);
    for log in &summary.tlogs {
        let len = std::fs::metadata(log).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{} has {len} bytes", log.display());
    }
}
