//! The runner starts each companion when the scenario says
//! (`[[vehicle]] companion_start_s`): a stand-in companion records the wall time
//! it was started; in real time at 2× the late one must start 1.5 s of wall time
//! (3 s simulated) after the first, and the script log notes it at 3 s.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use sitl_bridge::clock::ClockMode;
use sitl_bridge::scenario::Scenario;
use sitl_bridge::scenario::runner::{Guidance, RunOptions, fly};

const SCENARIO: &str = r#"
name = "late-start"
description = "two vehicles, the follower's companion 3 s late"
duration_s = 6.0
seed = 1
settle_s = 1.0
takeoff_alt_m = 10.0
airframe = "AIRFRAME"
gps = "default"
min_separation_m = 1.0
[home]
lat_deg = -35.363261
lon_deg = 149.165230
alt_m = 584.0
yaw_deg = 0.0
[[vehicle]]
ifc = "1.0"
spawn_ned_m = [0.0, 0.0, 0.0]
[[vehicle]]
ifc = "2.1"
offset = [-2.0, 2.0, 0.0]
spawn_ned_m = [-2.0, 2.0, 0.0]
companion_start_s = 3.0
"#;

/// Writes the wall time it started to `<--telemetry>/started`, then waits to be
/// stopped, as a companion would.
const FAKE_COMPANION: &str = r#"#!/bin/sh
tdir=""
while [ $# -gt 0 ]; do
  case "$1" in
    --telemetry) tdir="$2"; shift ;;
  esac
  shift
done
date +%s.%N > "$tdir/started"
exec sleep 120
"#;

fn started_at(dir: &Path, i: usize) -> f64 {
    let p = dir.join("companions").join(i.to_string()).join("started");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    text.trim()
        .parse()
        .unwrap_or_else(|e| panic!("{text:?}: {e}"))
}

#[test]
fn late_companion_starts_at_its_companion_start_s() {
    let root = std::env::temp_dir().join(format!("sitl-late-start-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let scenario_path = root.join("late-start.toml");
    let airframe = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    );
    std::fs::write(&scenario_path, SCENARIO.replace("AIRFRAME", airframe)).unwrap();
    let companion = root.join("fake-companion.sh");
    std::fs::write(&companion, FAKE_COMPANION).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&companion, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let sc = Scenario::from_file(&scenario_path).expect("scenario");
    assert_eq!(sc.vehicles[1].companion_start_s, 3.0);
    assert_eq!(sc.vehicles[0].companion_start_s, 0.0);
    let out = root.join("run");
    let opts = RunOptions {
        out_dir: out.clone(),
        clock: ClockMode::real_time(2.0).unwrap(),
        baseline: false,
        external: false,
        companion: Some(companion),
        base_port: 0,
        progress: false,
        gcs_udp: None,
    };
    let interrupt = Arc::new(AtomicBool::new(false));
    fly(&sc, &opts, &out, Guidance::Doa, &interrupt).expect("run");
    let dt = started_at(&out, 1) - started_at(&out, 0);
    // 3 s simulated at 2× = 1.5 s of wall time; the runner polls every 0.1 s.
    assert!(
        (1.4..=2.2).contains(&dt),
        "second companion started {dt:.2} s after the first"
    );
    let log = std::fs::read_to_string(out.join("script.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("starting vehicle 1's companion"))
        .unwrap_or_else(|| panic!("{log}"));
    let t: f64 = line.split_whitespace().next().unwrap().parse().unwrap();
    assert!((3.0..3.05).contains(&t), "{line}");
    let _ = std::fs::remove_dir_all(&root);
}
