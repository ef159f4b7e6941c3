//! `companion run` with a signing key, against a fake autopilot and a fake radio
//! (plain TCP listeners): a signed PARAM_SET captured in one run and replayed to
//! the restarted companion is refused, because each stream's last timestamp was
//! persisted beside the params file (issue 12 §3).

mod app_common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use app_common::{Kill, accept, autopilot_heartbeat};
use companion::link::{Parser, Signer, SigningKey, encode_v2};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavMessage, MavParamType, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};

fn key() -> SigningKey {
    SigningKey::from_passphrase("replay-test")
}

fn gcs(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: seq,
    }
}

fn param_id(name: &str) -> mavlink::types::CharArray<16> {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id.into()
}

fn set_ofs_x(signer: &mut Signer, seq: u8, value: f32) -> Vec<u8> {
    encode_v2(
        gcs(seq),
        &MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 191,
            param_id: param_id("FOLL_OFS_X"),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
        Some(signer),
    )
}

fn read_ofs_x(signer: &mut Signer, seq: u8) -> Vec<u8> {
    encode_v2(
        gcs(seq),
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 191,
            param_id: param_id("FOLL_OFS_X"),
        }),
        Some(signer),
    )
}

struct Run {
    _child: Kill,
    _ap: TcpStream,
    radio: TcpStream,
    parser: Parser,
}

fn start(dir: &Path, log: &str) -> Run {
    let ap = TcpListener::bind("127.0.0.1:0").expect("bind");
    let radio = TcpListener::bind("127.0.0.1:0").expect("bind");
    let child = Command::new(env!("CARGO_BIN_EXE_companion"))
        .args(["run", "--sysid", "1", "--ifc", "2.1", "--rf", "none"])
        .args(["--signing-key", "passphrase:replay-test"])
        .arg("--autopilot")
        .arg(format!("tcp:{}", ap.local_addr().expect("addr")))
        .arg("--radio")
        .arg(format!("tcp:{}", radio.local_addr().expect("addr")))
        .arg("--params-file")
        .arg(dir.join("p.toml"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join(log)).expect("log"))
        .spawn()
        .expect("start companion");
    let child = Kill(child);
    let mut ap_sock = accept(&ap, Duration::from_secs(10));
    ap_sock.write_all(&autopilot_heartbeat(0)).expect("write");
    let radio = accept(&radio, Duration::from_secs(10));
    radio
        .set_read_timeout(Some(Duration::from_millis(100)))
        .expect("timeout");
    Run {
        _child: child,
        _ap: ap_sock,
        radio,
        parser: Parser::new(),
    }
}

/// The next FOLL_OFS_X the companion reports on the radio within `within`.
fn ofs_x_reply(r: &mut Run, within: Duration) -> Option<f32> {
    let deadline = Instant::now() + within;
    let mut buf = [0u8; 4096];
    while Instant::now() < deadline {
        if let Ok(n) = r.radio.read(&mut buf) {
            r.parser.push(&buf[..n]);
        }
        while let Some(f) = r.parser.next_frame() {
            if let Ok(MavMessage::PARAM_VALUE(v)) = f.and_then(|f| f.decode())
                && v.param_id.to_str().unwrap_or("") == "FOLL_OFS_X"
            {
                return Some(v.param_value);
            }
        }
    }
    None
}

#[test]
fn a_signed_param_set_replayed_after_a_restart_is_refused() {
    let d = std::env::temp_dir().join(format!("companion-replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let mut signer = Signer::new(key(), 0);

    // Run 1: the ground station sets FOLL_OFS_X = 4; an attacker records the frame.
    let captured = set_ofs_x(&mut signer, 0, 4.0);
    {
        let mut r = start(&d, "run1.log");
        r.radio.write_all(&captured).expect("write");
        assert_eq!(ofs_x_reply(&mut r, Duration::from_secs(10)), Some(4.0));
        // The ground station moves it on to 7.
        r.radio
            .write_all(&set_ofs_x(&mut signer, 1, 7.0))
            .expect("write");
        assert_eq!(ofs_x_reply(&mut r, Duration::from_secs(10)), Some(7.0));
    } // killed (SIGKILL: nothing is flushed at exit)
    assert!(
        d.join("p.toml.signing").exists(),
        "no stream file beside the params file"
    );

    // Run 2: the recorded frame is replayed.
    let mut r = start(&d, "run2.log");
    r.radio.write_all(&captured).expect("write");
    assert_eq!(
        ofs_x_reply(&mut r, Duration::from_secs(2)),
        None,
        "the replayed PARAM_SET was answered"
    );
    r.radio
        .write_all(&read_ofs_x(&mut signer, 2))
        .expect("write");
    assert_eq!(
        ofs_x_reply(&mut r, Duration::from_secs(10)),
        Some(7.0),
        "the replay changed FOLL_OFS_X; log:\n{}",
        std::fs::read_to_string(d.join("run2.log")).unwrap_or_default()
    );
    let log = std::fs::read_to_string(d.join("run2.log")).unwrap_or_default();
    assert!(log.contains("wrongly signed frame PARAM_SET"), "{log}");
    let _ = std::fs::remove_dir_all(&d);
}
