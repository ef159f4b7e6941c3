//! A signing key kept in a file (`--signing-key file:PATH`, or a config file with
//! `radio.signing_key`) is refused when group or others can read the file, with a
//! message naming the file and the fix (issue 12 §3).

#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use companion::config::{Config, ConfigError, RunArgs};
use companion::link::SigningKey;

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

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("dir");
    d
}

fn write_mode(path: &Path, text: &str, mode: u32) {
    std::fs::write(path, text).expect("write");
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).expect("chmod");
}

#[test]
fn a_key_file_others_can_read_is_refused_with_the_file_and_the_fix() {
    let d = dir("companion-key-file");
    let key = d.join("radio.key");
    let hex = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff";
    write_mode(&key, &format!("# radio key\n{hex}\n"), 0o644);
    let opt = format!("file:{}", key.display());
    let e = Config::from_args(&args(&["--signing-key", &opt])).unwrap_err();
    assert!(
        matches!(e, ConfigError::KeyFilePermissions { mode: 0o644, .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(msg.contains(&key.display().to_string()), "{msg}");
    assert!(msg.contains("chmod 600"), "{msg}");
    assert!(!msg.contains(hex), "never echoes the key: {msg}");

    // Group-readable only is refused too; private is taken.
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o640)).expect("chmod");
    assert!(Config::from_args(&args(&["--signing-key", &opt])).is_err());
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let c = Config::from_args(&args(&["--signing-key", &opt])).expect("a private key file");
    assert_eq!(c.signing_key, Some(SigningKey::from_hex(hex).expect("hex")));

    // A passphrase in a key file.
    write_mode(&key, "passphrase:swarm\n", 0o600);
    let c = Config::from_args(&args(&["--signing-key", &opt])).expect("passphrase file");
    assert_eq!(c.signing_key, Some(SigningKey::from_passphrase("swarm")));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_config_file_holding_the_key_must_be_private_too() {
    let d = dir("companion-key-config");
    let cfg = d.join("companion.toml");
    write_mode(&cfg, "[radio]\nsigning_key = \"passphrase:swarm\"\n", 0o644);
    let p = cfg.display().to_string();
    let e = Config::from_args(&args(&["--config", &p])).unwrap_err();
    assert!(e.to_string().contains("chmod 600"), "{e}");
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    assert!(Config::from_args(&args(&["--config", &p])).is_ok());
    // Without a key in it, a config file may be readable.
    write_mode(&cfg, "[radio]\naccept_unsigned_telemetry = true\n", 0o644);
    assert!(Config::from_args(&args(&["--config", &p])).is_ok());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_binary_exits_2_and_names_the_key_file() {
    let d = dir("companion-key-bin");
    let key = d.join("radio.key");
    write_mode(&key, "passphrase:swarm\n", 0o604);
    let out = Command::new(env!("CARGO_BIN_EXE_companion"))
        .args(["run", "--radio", "none", "--autopilot", "tcp:127.0.0.1:9"])
        .arg("--signing-key")
        .arg(format!("file:{}", key.display()))
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&key.display().to_string()) && err.contains("chmod 600"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
