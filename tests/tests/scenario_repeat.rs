//! Lockstep repeatability: the same scenario and seed, flown twice, give the same
//! summary.json except its `run` object (wall time, speed, latency, build), even
//! when one companion starts late. About 30 s of wall time on 2 cores (30 s
//! simulated, twice).

mod scenario_common;

use scenario_common::{run_ok, run_ok_with, temp_dir};
use swarm_e2e::{workspace_bin, workspace_root};

/// Issue 5: lockstep runs repeat exactly, on a quiet machine and under load (CI
/// runs tests side by side on 2 cores). What makes it hold: every companion frame
/// takes effect at an array-frame boundary, exactly as many as the companion's
/// acknowledgement counts (the bridge holds the rest for the next boundary), and
/// the companion acts only on array frames: its clock is the frames' time from
/// the first frame to the end of the RF connection, and MAVLink frames are
/// handled at the next array frame in a fixed order.
#[test]
fn two_lockstep_runs_of_one_seed_give_the_same_summary() {
    let dir = temp_dir("repeat");
    // A short arrow: 30 s, judged from 20 s.
    let text = std::fs::read_to_string(workspace_root().join("config/scenarios/arrow.toml"))
        .expect("arrow");
    let af = workspace_root().join("config/airframes/default.toml");
    let text = text
        .replace(
            "airframe = \"default\"",
            &format!("airframe = \"{}\"", af.display()),
        )
        .replace("duration_s = 80.0", "duration_s = 30.0")
        .replace("settle_s = 25.0", "settle_s = 20.0");
    let file = dir.join("short-arrow.toml");
    std::fs::write(&file, text).expect("write");
    let mut a = run_ok(&file, &dir.join("a"), 19760, &[]);
    // The second run's last companion starts 7 s late, as on a loaded machine:
    // the others must not start on the wall clock meanwhile (they did after 5 s).
    let late = dir.join("late-companion.sh");
    std::fs::write(
        &late,
        format!(
            "#!/bin/sh\ncase \"$*\" in *companions/2/*) sleep 7;; esac\nexec '{}' \"$@\"\n",
            workspace_bin("companion", "companion").display()
        ),
    )
    .expect("wrapper");
    make_executable(&late);
    let mut b = run_ok_with(&file, &dir.join("b"), 19760, &late, &[]);
    for s in [&mut a, &mut b] {
        s.as_object_mut().expect("object").remove("run");
    }
    assert_eq!(a, b, "same seed, same summary");
    let _ = std::fs::remove_dir_all(&dir);
}

fn make_executable(p: &std::path::Path) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755)).expect("chmod");
}
