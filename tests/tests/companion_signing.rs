//! Radio security: with a signing key, everything the companion sends on the radio
//! is signed, and a role change over the radio is applied only when signed with the
//! key (the test is the ground station on UDP).

mod companion_common;

use std::time::{Duration, Instant};

use companion::link::SigningKey;
use companion_common::*;
use mavlink::dialects::ardupilotmega::MavMessage;

fn ofs_x_echo(r: &Rx, value: f32) -> bool {
    r.header.system_id == 1
        && r.header.component_id == 191
        && matches!(&r.msg, MavMessage::PARAM_VALUE(v)
            if v.param_id.to_str().unwrap_or("") == "FOLL_OFS_X" && v.param_value == value)
}

#[test]
fn a_signed_param_set_is_applied_and_unsigned_or_wrongly_signed_ones_are_refused() {
    let d = dir("companion-signing");
    let ports = Ports { base: 16400 };
    let mut radio = RadioGcs::bind(ports.gcs_udp());
    let _bridge = start_bridge("bridge", &d, ports, 1, &[]);
    let comp = start_companion(
        &d,
        ports,
        0,
        &["--ifc", "2.1", "--signing-key", "passphrase:swarm-test"],
    );

    // Everything from the vehicle on the radio is signed: the companion's own
    // frames and the autopilot's it forwards.
    let own = radio
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(20), |r| {
            r.header.system_id == 1
                && r.header.component_id == 191
                && matches!(r.msg, MavMessage::HEARTBEAT(_))
        });
    let own = own.unwrap_or_else(|| {
        panic!(
            "no companion heartbeat on the radio; log:\n{}",
            comp.log_text()
        )
    });
    assert!(
        own.signed,
        "the companion's heartbeat on the radio is not signed"
    );
    let fwd = radio
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(5), |r| {
            r.header.system_id == 1
                && r.header.component_id == 1
                && matches!(r.msg, MavMessage::HEARTBEAT(_))
        });
    assert!(
        fwd.expect("the autopilot's heartbeat is forwarded").signed,
        "forwarded frames are signed too"
    );
    assert!(radio
        .inbox
        .all()
        .iter()
        .filter(|r| r.header.system_id == 1)
        .all(|r| r.signed));

    // Unsigned: refused.
    let t0 = Instant::now();
    radio.send(&param_set_msg(1, "FOLL_OFS_X", -5.0));
    assert!(
        radio
            .inbox
            .wait_for(t0, Duration::from_secs(2), |r| ofs_x_echo(r, -5.0))
            .is_none(),
        "an unsigned PARAM_SET was applied"
    );
    // Signed with another key: refused.
    radio.sign_with(Some(SigningKey::from_passphrase("not-the-key")));
    radio.send(&param_set_msg(1, "FOLL_OFS_X", -6.0));
    assert!(
        radio
            .inbox
            .wait_for(t0, Duration::from_secs(2), |r| ofs_x_echo(r, -6.0))
            .is_none(),
        "a wrongly signed PARAM_SET was applied"
    );
    let log = comp.log_text();
    assert!(
        log.contains("refused unsigned command PARAM_SET from 255.190"),
        "{log}"
    );

    // Signed with the key: applied, and the echo is signed.
    radio.sign_with(Some(SigningKey::from_passphrase("swarm-test")));
    let t1 = Instant::now();
    radio.send(&param_set_msg(1, "FOLL_OFS_X", -5.0));
    let echo = radio
        .inbox
        .wait_for(t1, Duration::from_secs(5), |r| ofs_x_echo(r, -5.0));
    let echo = echo.unwrap_or_else(|| {
        panic!(
            "the signed PARAM_SET was not applied; log:\n{}",
            comp.log_text()
        )
    });
    assert!(echo.signed);
}
