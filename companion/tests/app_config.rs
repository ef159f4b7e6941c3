//! `companion run`'s configuration: TOML keys, command-line precedence, SITL
//! instance defaults and the errors a user sees (file, key, line, accepted range).

use std::path::PathBuf;
use std::process::Command;

use clap::Parser;
use companion::config::{Config, ConfigError, OffsetSpec, RunArgs};
use companion::link::Address;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    run: RunArgs,
}

fn args(list: &[&str]) -> RunArgs {
    let mut v = vec!["companion"];
    v.extend_from_slice(list);
    Cli::try_parse_from(v).expect("command line parses").run
}

fn resolve(toml: &str, list: &[&str]) -> Result<Config, ConfigError> {
    Config::from_text_and_args(toml, "test.toml", &args(list))
}

fn tcp(port: u16) -> Address {
    Address::Tcp {
        host: "127.0.0.1".into(),
        port,
    }
}

#[test]
fn instance_sets_the_sitl_endpoints_and_system_id() {
    let c = resolve("", &["--instance", "2"]).unwrap();
    assert_eq!(c.sysid, 3);
    assert_eq!(c.autopilot, tcp(5782));
    assert_eq!(c.rf, Some(tcp(5786)));
    assert_eq!(c.radio, Some(tcp(5788)));
    assert_eq!(c.params_file, PathBuf::from("companion-3.params.toml"));
    // Explicit endpoints win; `none` turns a link off.
    let c = resolve(
        "",
        &[
            "--instance",
            "2",
            "--autopilot",
            "udpin:0.0.0.0:14551",
            "--rf",
            "none",
            "--radio",
            "serial:/dev/ttyUSB0:57600",
        ],
    )
    .unwrap();
    assert_eq!(c.autopilot.to_string(), "udpin:0.0.0.0:14551");
    assert_eq!(c.rf, None);
    assert_eq!(c.radio.unwrap().to_string(), "serial:/dev/ttyUSB0:57600");
}

#[test]
fn every_section_is_read_and_the_command_line_wins() {
    let toml = r#"
[autopilot]
instance = 1
sysid = 7
[radio]
address = "none"
signing_key = "passphrase:swarm"
accept_unsigned_telemetry = true
atcc_rate_hz = 10
latency_s = 0.05
position_rate_hz = 1
[rf]
address = "tcp:10.0.0.2:5766"
chip_rate_hz = 2e6
[follow]
ifc = "3.2"
follow = "2.1"
preset = { distance_m = 2.8284271247461903, az_deg = 135, el_deg = 0 }
guidance = "gps-only"
setpoint_rate_hz = 25
timeout_s = 2
fs_timeout_s = 8
fs_action = "land"
min_separation_m = 1.5
range_weight = 0.25
params_file = "state.toml"
[beacon]
mode = "on"
power_dbm = 3
[df]
sources = 3
el_min_deg = -30
el_max_deg = 60
loading_rel = 0.02
forward_backward = false
false_alarm_prob = 1e-5
code_aided = false
[log]
level = "debug"
telemetry_dir = "tele"
spectrum_at_s = 5
"#;
    let c = resolve(toml, &[]).unwrap();
    assert_eq!((c.instance, c.sysid), (1, 7));
    assert_eq!(c.autopilot, tcp(5772));
    assert_eq!(c.radio, None);
    assert_eq!(c.rf.as_ref().unwrap().to_string(), "tcp:10.0.0.2:5766");
    assert!(c.signing_key.is_some() && c.accept_unsigned_telemetry);
    assert_eq!(c.chip_rate_hz, 2e6);
    assert_eq!(c.link_latency_s, 0.05);
    assert_eq!(c.radio_position_rate_hz, 1.0);
    assert_eq!(c.params_file, PathBuf::from("state.toml"));
    assert_eq!(c.telemetry_dir, Some(PathBuf::from("tele")));
    assert_eq!(c.spectrum_at_s, 5.0);
    assert_eq!(c.df.sources, Some(3));
    assert_eq!((c.df.el_min_deg, c.df.el_max_deg), (-30.0, 60.0));
    assert!(!c.df.code_aided, "df.code_aided = false read");
    assert!(
        resolve("", &[]).unwrap().df.code_aided,
        "code-aided by default"
    );
    let p = &c.params;
    assert_eq!(p.get("IFC_TG"), Some(302.0));
    assert_eq!(p.get("FOLL_TG"), Some(201.0));
    // The paper's 2√2 m at 135°: (2, −2, 0) in the leader's heading frame.
    assert!((p.get("FOLL_OFS_X").unwrap() - 2.0).abs() < 1e-5);
    assert!((p.get("FOLL_OFS_Y").unwrap() + 2.0).abs() < 1e-5);
    assert!(p.get("FOLL_OFS_Z").unwrap().abs() < 1e-5);
    assert_eq!(p.get("FOLL_GUIDANCE"), Some(1.0));
    assert_eq!(p.get("FOLL_SP_RATE"), Some(25.0));
    assert_eq!(p.get("FOLL_FS_ACTION"), Some(2.0));
    assert_eq!(p.get("BCN_ENABLE"), Some(1.0));
    assert_eq!(p.get("BCN_POWER"), Some(3.0));
    assert_eq!(p.get("ATCC_RATE"), Some(10.0));
    assert_eq!(p.get("FOLL_RANGE_W"), Some(0.25));

    let c = resolve(
        toml,
        &[
            "--sysid",
            "9",
            "--ifc",
            "2.4",
            "--offset",
            "-2,2,0",
            "--guidance",
            "doa",
            "--spectrum-at",
            "30",
        ],
    )
    .unwrap();
    assert_eq!(c.sysid, 9);
    assert_eq!(c.params.get("IFC_TG"), Some(204.0));
    assert_eq!(c.offset, Some(OffsetSpec::Frd([-2.0, 2.0, 0.0])));
    assert_eq!(c.params.get("FOLL_OFS_Y"), Some(2.0));
    assert_eq!(c.params.get("FOLL_GUIDANCE"), Some(0.0));
    assert_eq!(c.spectrum_at_s, 30.0);
}

#[test]
fn unknown_keys_name_the_file_and_line() {
    let e = resolve("[follow]\nifc = \"2.1\"\nofset_m = [1, 2, 3]\n", &[]).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("test.toml: "), "{msg}");
    assert!(msg.contains("line 3"), "{msg}");
    assert!(msg.contains("ofset_m"), "{msg}");
    let e = resolve("[radoi]\n", &[]).unwrap_err();
    assert!(e.to_string().contains("radoi"), "{e}");
}

#[test]
fn out_of_range_values_name_key_line_and_range() {
    let e = resolve("[beacon]\nmode = \"auto\"\n\npower_dbm = 99\n", &[]).unwrap_err();
    assert_eq!(
        e,
        ConfigError::Value {
            path: "test.toml".into(),
            key: "beacon.power_dbm".into(),
            line: 4,
            value: "99".into(),
            expected: "-40 ..= 30 dBm".into(),
        }
    );
    assert_eq!(
        e.to_string(),
        "test.toml:4: beacon.power_dbm = 99: expected -40 ..= 30 dBm"
    );
    let e = resolve("[radio]\nposition_rate_hz = 60\n", &[])
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "test.toml:2: radio.position_rate_hz = 60: expected 0 ..= 50 Hz"
    );
    let e = resolve("[follow]\nifc = \"1.5\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("test.toml:2: follow.ifc = \"1.5\": expected T.G"),
        "{e}"
    );
    let e = resolve("[autopilot]\naddress = \"tcp:nowhere\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("test.toml:2: autopilot.address"), "{e}");
    let e = resolve("[autopilot]\naddress = \"none\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("autopilot.address = \"none\""),
        "the autopilot link cannot be off: {e}"
    );
    let e = resolve("[df]\nel_min_deg = 10\nel_max_deg = 5\n", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("df.el_max_deg") && e.contains("above df.el_min_deg"),
        "{e}"
    );
    let e = resolve(
        "[follow]\noffset_m = [1, 2, 3]\npreset = { distance_m = 2, az_deg = 0, el_deg = 0 }\n",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not both"), "{e}");
}

#[test]
fn command_line_values_are_checked_too() {
    let e = resolve("", &["--offset", "0,500,0"])
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "--offset 0,500,0: expected each of X, Y, Z in -100 ..= 100 m"
    );
    let e = resolve("", &["--signing-key", "abcd"])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("64") && !e.contains("abcd"),
        "names the form, never echoes the key: {e}"
    );
    let e = resolve("", &["--sysid", "0"]).unwrap_err().to_string();
    assert_eq!(e, "--sysid 0: expected 1 ..= 254");
    let e = resolve("", &["--rf-chip-rate", "0"])
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("--rf-chip-rate 0: expected"), "{e}");
    assert!(Cli::try_parse_from(["companion", "--offset", "1,2"]).is_err());
    assert!(Cli::try_parse_from(["companion", "--guidance", "magic"]).is_err());
    assert!(Cli::try_parse_from(["companion", "--offset", "1,2,3", "--preset", "2,0,0"]).is_err());
}

#[test]
fn the_binary_exits_2_on_a_config_with_an_unknown_key() {
    let dir = std::env::temp_dir().join(format!("companion-app-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[follow]\nifc = \"2.1\"\nspeed = 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_companion"))
        .args(["run", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("speed") && err.contains("line 3"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_leader_sysid_is_refused_when_it_is_our_own() {
    // Every ArduCopter SITL is SYSID_THISMAV 1: the leader's id must differ.
    let e = resolve("", &["--sysid", "1", "--leader-sysid", "1"]).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.starts_with(
            "--leader-sysid 1: expected the leader's system id, not this vehicle's own (1)"
        ),
        "{msg}"
    );
    let e = resolve("[follow]\nleader_sysid = 3\n", &["--sysid", "3"]).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.starts_with("test.toml:2: follow.leader_sysid = 3: expected the leader's system id"),
        "{msg}"
    );
    let c = resolve("[follow]\nleader_sysid = 1\n", &["--sysid", "2"]).unwrap();
    assert_eq!(c.params.get("FOLL_SYSID"), Some(1.0));
}

#[test]
fn the_minimum_separation_comes_from_the_command_line_over_the_file() {
    let c = resolve(
        "[follow]\nmin_separation_m = 2.0\n",
        &["--min-separation", "1.5"],
    )
    .unwrap();
    assert_eq!(c.params.get("FOLL_MIN_SEP"), Some(1.5));
    let e = resolve("", &["--min-separation=-1"]).unwrap_err();
    assert!(
        e.to_string().starts_with("--min-separation -1: expected "),
        "{e}"
    );
    let e = resolve("", &["--min-separation", "NaN"]).unwrap_err();
    assert!(e.to_string().starts_with("--min-separation NaN"), "{e}");
}

#[test]
fn the_slot_acceleration_comes_from_the_file_or_the_command_line() {
    let c = resolve("[follow]\nslot_accel_mss = 2.0\n", &[]).unwrap();
    assert_eq!(c.params.get("FOLL_SLOT_ACC"), Some(2.0));
    let c = resolve("[follow]\nslot_accel_mss = 2.0\n", &["--slot-accel", "0"]).unwrap();
    assert_eq!(c.params.get("FOLL_SLOT_ACC"), Some(0.0));
    let e = resolve("", &["--slot-accel=-1"]).unwrap_err();
    assert!(
        e.to_string().starts_with("--slot-accel -1: expected "),
        "{e}"
    );
    let e = resolve("[follow]\nslot_accel_mss = 50\n", &[]).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("test.toml:2: follow.slot_accel_mss = 50"),
        "{e}"
    );
}

#[test]
fn setpoint_frame_takeoff_keys_and_given_endpoints() {
    let c = resolve("", &[]).unwrap();
    assert_eq!(
        c.params.get("FOLL_SP_FRAME"),
        None,
        "the parameter's default"
    );
    assert!(!c.autopilot_given && !c.radio_given && !c.rf_given);
    let c = resolve(
        "[follow]\nsetpoint_frame = \"global-int\"\ntakeoff_alt_m = 4\nauto_takeoff = true\n[radio]\naddress = \"none\"\n",
        &["--autopilot", "serial:/dev/ttyAMA0:921600"],
    )
    .unwrap();
    assert_eq!(c.params.get("FOLL_SP_FRAME"), Some(1.0));
    assert_eq!(c.params.get("FOLL_TKOFF_ALT"), Some(4.0));
    assert_eq!(c.params.get("FOLL_AUTO_TKOFF"), Some(1.0));
    assert!(c.autopilot_given && c.radio_given && !c.rf_given);
    let c = resolve("", &["--setpoint-frame", "local-ned", "--auto-takeoff"]).unwrap();
    assert_eq!(c.params.get("FOLL_SP_FRAME"), Some(0.0));
    assert_eq!(c.params.get("FOLL_AUTO_TKOFF"), Some(1.0));
    let e = resolve("[follow]\ntakeoff_alt_m = 0.1\n", &[]).unwrap_err();
    assert!(e.to_string().contains("follow.takeoff_alt_m = 0.1"), "{e}");
}
