//! A bad scenario file is refused before anything flies, with the file, the key,
//! the line and what is accepted (exit code 2).

mod scenario_common;

use scenario_common::{run, scenario, temp_dir};
use swarm_e2e::workspace_root;

/// The shipped arrow scenario with `edit` applied, written beside a copy of the
/// airframe reference made absolute (so it loads from the temp dir).
fn variant(
    dir: &std::path::Path,
    name: &str,
    edit: impl Fn(String) -> String,
) -> std::path::PathBuf {
    variant_of("arrow", dir, name, edit)
}

/// The shipped scenario `base` with `edit` applied (see [`variant`]).
fn variant_of(
    base: &str,
    dir: &std::path::Path,
    name: &str,
    edit: impl Fn(String) -> String,
) -> std::path::PathBuf {
    let text = std::fs::read_to_string(scenario(base)).expect("shipped scenario");
    let af = workspace_root().join("config/airframes/default.toml");
    let text = text.replace(
        "airframe = \"default\"",
        &format!("airframe = \"{}\"", af.display()),
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, edit(text)).expect("write scenario");
    path
}

fn refused(path: &std::path::Path) -> String {
    let out = temp_dir("refused-out");
    let o = run(path, &out, 0, &[]);
    assert_eq!(o.status.code(), Some(2), "a bad file exits 2: {o:?}");
    assert!(!out.join("summary.json").exists(), "nothing was flown");
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// The last line holding `needle` in the file, 1-based.
fn line_of(path: &std::path::Path, needle: &str) -> usize {
    let text = std::fs::read_to_string(path).expect("read back");
    let lines: Vec<&str> = text.lines().collect();
    lines
        .iter()
        .rposition(|l| l.contains(needle))
        .expect("needle in file")
        + 1
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let dir = temp_dir("unknown-key");
    let p = variant(&dir, "typo", |t| t.replace("seed = 1 ", "seeed = 1 "));
    let err = refused(&p);
    let line = line_of(&p, "seeed");
    assert!(
        err.contains(&format!("typo.toml:{line}")),
        "file and line: {err}"
    );
    assert!(err.contains("seeed"), "the key: {err}");
}

#[test]
fn a_value_out_of_range_says_what_is_accepted() {
    let dir = temp_dir("range");
    let p = variant(&dir, "range", |t| t.replace("loss = 0.01", "loss = 1.5"));
    let err = refused(&p);
    let line = line_of(&p, "loss = 1.5");
    assert!(err.contains(&format!("range.toml:{line}")), "{err}");
    assert!(
        err.contains("`radio.loss` = 1.5") && err.contains("expected 0 ..= 1"),
        "{err}"
    );

    let p = variant(&dir, "gps", |t| {
        t.replace("gps = \"default\"", "gps = \"rtk-ish\"")
    });
    let err = refused(&p);
    assert!(
        err.contains("`gps`") && err.contains("expected \"default\" or \"rtk\""),
        "{err}"
    );
}

#[test]
fn a_follower_parameter_the_controller_refuses_is_named_with_its_line() {
    let dir = temp_dir("follower-params");
    for (name, from, to, says) in [
        (
            "param-typo",
            "PSC_JERK_XY = 20.0",
            "PSC_JERK_XX = 20.0",
            "no parameter named `PSC_JERK_XX`",
        ),
        (
            "param-range",
            "PSC_JERK_XY = 20.0",
            "PSC_JERK_XY = 99.0",
            "expected 1 ..= 50 m/s/s/s",
        ),
    ] {
        let p = variant(&dir, name, |t| t.replace(from, to));
        let err = refused(&p);
        let line = line_of(&p, to);
        let key = to.split(' ').next().expect("key");
        assert!(
            err.contains(&format!("{name}.toml:{line}"))
                && err.contains(&format!("`follower_params.{key}`"))
                && err.contains(says),
            "{err}"
        );
    }
}

#[test]
fn a_missing_key_is_named() {
    let dir = temp_dir("missing");
    let p = variant(&dir, "missing", |t| t.replace("settle_s = 25.0", ""));
    let err = refused(&p);
    assert!(err.contains("missing") && err.contains("settle_s"), "{err}");
}

#[test]
fn a_formation_closer_than_the_minimum_separation_is_refused() {
    let dir = temp_dir("spacing");
    // 0.8 m between the followers' slots with a 1.5 m minimum.
    let p = variant(&dir, "close", |t| {
        t.replace(
            "preset = { distance_m = 2.8284271, az_deg = 315.0, el_deg = 0.0 }",
            "offset = [-2.0, -1.2, 0.0]",
        )
    });
    let err = refused(&p);
    assert!(
        err.contains("vehicles 1 and 2 would fly 0.80 m apart")
            && err.contains("min_separation_m = 1.5"),
        "{err}"
    );
    // A minimum below the airframe's rotor span (0.70 m tip to tip) is refused too.
    let p = variant(&dir, "span", |t| {
        t.replace("min_separation_m = 1.5", "min_separation_m = 0.5")
    });
    let err = refused(&p);
    assert!(
        err.contains("`min_separation_m` = 0.5") && err.contains("rotor span 0.70 m"),
        "{err}"
    );
}

#[test]
fn an_event_with_keys_of_another_action_is_refused() {
    let dir = temp_dir("event");
    let p = variant(&dir, "event", |t| {
        t + "\n[[event]]\nat_s = 30.0\naction = \"radio_outage\"\nduration_s = 2.0\nvehicle = 1\n"
    });
    let err = refused(&p);
    let line = line_of(&p, "vehicle = 1");
    assert!(err.contains(&format!("event.toml:{line}")), "{err}");
    assert!(
        err.contains("`event[0].vehicle` = 1") && err.contains("takes only duration_s"),
        "{err}"
    );
}

#[test]
fn every_shipped_scenario_loads() {
    for name in [
        "arrow",
        "straight-follow",
        "tiers",
        "role-change",
        "faults",
        "scale",
    ] {
        let bridge = swarm_e2e::workspace_bin("sitl-bridge", "sitl-bridge");
        let o = std::process::Command::new(bridge)
            .args(["run", "--check"])
            .arg(scenario(name))
            .output()
            .expect("run");
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(text.starts_with(&format!("{name}:")), "{text}");
    }
}

/// `sitl-bridge run --check FILE`, expected to refuse it with exit status 2; stderr.
fn check_refused(path: &std::path::Path) -> String {
    let bridge = swarm_e2e::workspace_bin("sitl-bridge", "sitl-bridge");
    let o = std::process::Command::new(bridge)
        .args(["run", "--check"])
        .arg(path)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "a bad file exits 2: {err}");
    err
}

#[test]
fn check_refuses_a_leaders_code_on_two_vehicles_at_the_second() {
    let dir = temp_dir("dup-ifc");
    // Group 2's leader given group 1's code: 2.1 is followed by the 3.1 vehicles.
    let p = variant_of("tiers", &dir, "dup", |t| {
        t.replacen("ifc = \"2.2\"", "ifc = \"2.1\"", 1)
    });
    let err = check_refused(&p);
    let line = line_of(&p, "ifc = \"2.1\"");
    assert!(err.contains(&format!("dup.toml:{line}")), "{err}");
    assert!(
        err.contains("`vehicle[2].ifc` = \"2.1\"")
            && err.contains(
                "a leader's code on one vehicle only: vehicle 1 has IFC 2.1 (vehicle 4 follows it)"
            ),
        "{err}"
    );
    // A second swarm leader, which nobody needs to follow to be on the air.
    let p = variant(&dir, "two-leaders", |t| {
        t + "\n[[vehicle]]\nifc = \"1.0\"\nspawn_ned_m = [30.0, 30.0, 0.0]\n"
    });
    let err = check_refused(&p);
    let line = line_of(&p, "ifc = \"1.0\"");
    assert!(err.contains(&format!("two-leaders.toml:{line}")), "{err}");
    assert!(
        err.contains("`vehicle[3].ifc` = \"1.0\"") && err.contains("the swarm leader's code"),
        "{err}"
    );
}

/// The arrow scenario with one `param_set` event of `name` = `value` appended.
fn with_param_event(
    dir: &std::path::Path,
    file: &str,
    name: &str,
    value: &str,
) -> std::path::PathBuf {
    variant(dir, file, |t| {
        t + &format!(
            "\n[[event]]\nat_s = 30.0\naction = \"param_set\"\nvehicle = 1\nname = \"{name}\"\nvalue = {value}\n"
        )
    })
}

#[test]
fn check_refuses_a_parameter_the_companion_does_not_have() {
    let dir = temp_dir("param-name");
    let p = with_param_event(&dir, "pname", "FOLL_OFS_Q", "1.0");
    let err = check_refused(&p);
    let line = line_of(&p, "FOLL_OFS_Q");
    assert!(err.contains(&format!("pname.toml:{line}")), "{err}");
    assert!(
        err.contains("`event[0].name` = \"FOLL_OFS_Q\"")
            && err.contains("expected one of the companion's parameters: IFC_TG, FOLL_TG"),
        "{err}"
    );
    // Every name the bridge accepts is one of the companion's, and none is missing.
    let mut bridge = sitl_bridge::scenario::spec::COMPANION_PARAMS.to_vec();
    let mut companion: Vec<&str> = companion::params::PARAMS.iter().map(|p| p.name).collect();
    bridge.sort_unstable();
    companion.sort_unstable();
    assert_eq!(bridge, companion);
}

#[test]
fn check_refuses_an_ifc_tg_outside_the_family() {
    let dir = temp_dir("ifc-tg");
    for (value, ok) in [
        ("5000", false),
        ("201.5", false),
        ("117", false),
        ("302", true),
    ] {
        let p = with_param_event(&dir, &format!("tg-{value}"), "IFC_TG", value);
        if ok {
            let bridge = swarm_e2e::workspace_bin("sitl-bridge", "sitl-bridge");
            let o = std::process::Command::new(bridge)
                .args(["run", "--check"])
                .arg(&p)
                .output()
                .expect("run");
            assert!(o.status.success(), "{value}: {o:?}");
            continue;
        }
        let err = check_refused(&p);
        let line = line_of(&p, &format!("value = {value}"));
        assert!(
            err.contains(&format!("tg-{value}.toml:{line}")),
            "{value}: {err}"
        );
        assert!(
            err.contains(&format!("`event[0].value` = {value}"))
                && err.contains("expected tier·100 + group of an IFC code"),
            "{value}: {err}"
        );
    }
}
