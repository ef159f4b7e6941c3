//! MAVLink 2 signing: frames this crate signs verify with rust-mavlink's verifier
//! (and pymavlink's, when installed) and fail with another key or a flipped byte;
//! frames signed elsewhere verify here; a signed link reports each frame's check.

mod link_common;

use std::io::Write;
use std::process::{Command, Stdio};

use companion::link::{
    Address, LinkConfig, LinkEvent, MavLink, Parser, SignatureCheck, Signer, SigningConfig,
    SigningKey, Verifier, encode_v2,
};
use link_common::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader};
use tokio::io::AsyncWriteExt;
use tokio::net::TcpListener;

fn key_a() -> SigningKey {
    SigningKey::from_passphrase("swarm-alpha")
}

fn key_b() -> SigningKey {
    SigningKey::from_passphrase("swarm-bravo")
}

fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: seq,
    }
}

/// rust-mavlink's own verifier (fresh state: any recent timestamp is accepted).
fn crate_verifies(key: &SigningKey, frame: &[u8]) -> bool {
    let data =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new(key.0, 0, false, false));
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
    data.verify_signature(&raw)
}

/// A frame signed by rust-mavlink's writer.
fn crate_signed(key: &SigningKey, link_id: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    let data =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new(key.0, link_id, true, false));
    let mut out = Vec::new();
    mavlink::write_v2_msg_signed(&mut out, header(seq), msg, Some(&data)).expect("encode");
    out
}

#[test]
fn our_signature_verifies_with_the_crate_and_fails_with_another_key_or_a_flipped_byte() {
    let mut signer = Signer::new(key_a(), 3);
    let frame = encode_v2(header(0), &command(1.0), Some(&mut signer));
    assert_eq!(frame[2] & 0x01, 0x01, "signed flag set");
    assert_eq!(frame[frame.len() - 13], 3, "link id");
    // The CRC covers the flag: the frame parses.
    let mut p = Parser::new();
    p.push(&frame);
    assert!(p.next_frame().unwrap().unwrap().signed);

    assert!(crate_verifies(&key_a(), &frame));
    assert!(!crate_verifies(&key_b(), &frame));
    for i in [4, 12, frame.len() - 8, frame.len() - 1] {
        let mut flipped = frame.clone();
        flipped[i] ^= 0x20;
        assert!(!crate_verifies(&key_a(), &flipped), "byte {i} flipped");
    }

    let mut ours = Verifier::new(key_a());
    assert_eq!(ours.check(&frame), SignatureCheck::Valid);
    assert_eq!(
        ours.check(&frame),
        SignatureCheck::Invalid,
        "a replay is refused"
    );
    let next = encode_v2(header(1), &command(1.0), Some(&mut signer));
    assert_eq!(ours.check(&next), SignatureCheck::Valid, "newer timestamp");
    assert_eq!(Verifier::new(key_b()).check(&next), SignatureCheck::Invalid);
    let unsigned = encode_v2(header(2), &command(1.0), None);
    assert_eq!(ours.check(&unsigned), SignatureCheck::Unsigned);
}

#[test]
fn frames_signed_by_the_crate_verify_here() {
    let a = crate_signed(&key_a(), 5, 0, &heartbeat(0));
    assert_eq!(Verifier::new(key_a()).check(&a), SignatureCheck::Valid);
    assert_eq!(Verifier::new(key_b()).check(&a), SignatureCheck::Invalid);
}

#[test]
fn timestamps_are_monotonic_per_link() {
    let mut signer = Signer::new(key_a(), 0);
    let ts = |f: &[u8]| {
        let n = f.len();
        let mut b = [0u8; 8];
        b[..6].copy_from_slice(&f[n - 12..n - 6]);
        u64::from_le_bytes(b)
    };
    let mut last = 0;
    for seq in 0..100 {
        let f = encode_v2(header(seq), &heartbeat(0), Some(&mut signer));
        assert!(ts(&f) > last, "frame {seq}: {} after {last}", ts(&f));
        last = ts(&f);
    }
    // Near now on the signing clock (10 µs since 2015), not a counter from zero.
    let now = companion::link::signing_timestamp_now();
    assert!(now.abs_diff(last) < 100_000, "{last} vs {now}");
}

/// pymavlink as the independent implementation, when it is installed.
fn pymavlink() -> bool {
    Command::new("python3")
        .args(["-c", "import pymavlink.dialects.v20.ardupilotmega"])
        .status()
        .is_ok_and(|s| s.success())
}

const PY: &str = r#"
import sys, io, time
from pymavlink.dialects.v20 import ardupilotmega as mav
key = bytes.fromhex(sys.argv[1])
frames = [bytes.fromhex(l) for l in sys.stdin.read().split()]
rx = mav.MAVLink(None)
rx.signing.secret_key = key
for f in frames:
    try:
        m = rx.decode(bytearray(f))
        print("ok", m.get_type())
    except mav.MAVError as e:
        print("bad", str(e).replace(" ", "_"))
out = io.BytesIO()
tx = mav.MAVLink(out, srcSystem=255, srcComponent=190)
tx.signing.secret_key = key
tx.signing.sign_outgoing = True
tx.signing.link_id = 9
tx.signing.timestamp = int((time.time() - 1420070400) * 100000)
tx.heartbeat_send(6, 8, 0, 0, 4)
print("signed", out.getvalue().hex())
"#;

#[test]
fn pymavlink_verifies_our_signatures_and_we_verify_its() {
    if !pymavlink() {
        eprintln!("pymavlink not installed: interop not checked");
        return;
    }
    let mut signer = Signer::new(key_a(), 1);
    let good = encode_v2(header(0), &command(1.0), Some(&mut signer));
    let other_key = encode_v2(header(1), &command(1.0), Some(&mut Signer::new(key_b(), 1)));
    let mut flipped = encode_v2(header(2), &command(1.0), Some(&mut signer));
    let n = flipped.len();
    flipped[n - 1] ^= 1;
    let good2 = encode_v2(header(3), &heartbeat(1), Some(&mut signer));
    let input: String = [&good, &other_key, &flipped, &good2]
        .iter()
        .map(|f| f.iter().map(|b| format!("{b:02x}")).collect::<String>() + "\n")
        .collect();
    let mut child = Command::new("python3")
        .args(["-c", PY, &key_a().to_hex()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().expect("python3 output");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "ok COMMAND_LONG", "{text}");
    assert!(lines[1].starts_with("bad Invalid_signature"), "{text}");
    assert!(lines[2].starts_with("bad Invalid_signature"), "{text}");
    assert_eq!(lines[3], "ok HEARTBEAT", "{text}");

    let hex = lines[4].strip_prefix("signed ").expect("a signed frame");
    let theirs: Vec<u8> = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect();
    let mut p = Parser::new();
    p.push(&theirs);
    let f = p.next_frame().unwrap().expect("pymavlink's frame parses");
    assert!(f.signed);
    assert!(matches!(f.decode(), Ok(MavMessage::HEARTBEAT(_))));
    assert_eq!(Verifier::new(key_a()).check(&theirs), SignatureCheck::Valid);
    assert_eq!(
        Verifier::new(key_b()).check(&theirs),
        SignatureCheck::Invalid
    );
}

#[tokio::test]
async fn a_signed_link_reports_each_frames_check_and_signs_what_it_sends() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let signing = SigningConfig {
        key: key_a(),
        link_id: 2,
        sign_outgoing: true,
        accept_unsigned: false,
        streams: None,
    };
    let mut link = MavLink::spawn(LinkConfig {
        name: "radio",
        address: Address::Tcp {
            host: "127.0.0.1".into(),
            port,
        },
        sysid: 2,
        compid: 191,
        signing: Some(signing.clone()),
    });
    let (mut sock, _) = tokio::time::timeout(WAIT, l.accept())
        .await
        .unwrap()
        .unwrap();
    next_event(&mut link, "connect").await;

    let good = crate_signed(&key_a(), 0, 0, &command(4.0));
    let wrong_key = crate_signed(&key_b(), 0, 1, &command(4.0));
    let unsigned = encode_v2(header(2), &command(4.0), None);
    for f in [&good, &wrong_key, &unsigned, &good] {
        sock.write_all(f).await.unwrap();
    }
    let mut checks = Vec::new();
    while checks.len() < 4 {
        if let LinkEvent::Frame(f) = next_event(&mut link, "signed frames").await {
            checks.push(f.signature);
        }
    }
    use SignatureCheck::*;
    assert_eq!(
        checks,
        vec![Valid, Invalid, Unsigned, Invalid],
        "the last is a replay"
    );
    assert_eq!(
        checks
            .iter()
            .map(|c| signing.accepts(*c))
            .collect::<Vec<_>>(),
        vec![true, false, false, false]
    );
    let s = link.stats();
    assert_eq!((s.signature_invalid, s.unsigned, s.frames_in), (2, 1, 4));

    for i in 0..3 {
        assert!(link.send(&heartbeat(i)));
    }
    let sent = read_frames(&mut sock, 3).await;
    let data =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new(key_a().0, 0, false, false));
    for f in &sent {
        assert!(f.signed);
        assert_eq!(f.raw[f.raw.len() - 13], 2, "link id");
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..f.raw.len()].copy_from_slice(&f.raw);
        // One verifier across the three: their timestamps must increase.
        assert!(data.verify_signature(&raw), "frame {}", f.header.sequence);
    }
}
