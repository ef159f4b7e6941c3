//! A role change by PARAM_SET on IFC_TG through the vehicle's GCS port: the new
//! leader is followed and the new code announced at once, and it is persisted.

mod companion_common;

use std::time::{Duration, Instant};

use companion::atcc::Atcc;
use companion_common::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use rf_model::IfcId;

fn atcc_of(r: &Rx, sysid: u8) -> Option<Atcc> {
    if r.header.system_id != u32::from(sysid) || r.header.component_id != 191 {
        return None;
    }
    match &r.msg {
        MavMessage::FOLLOW_TARGET(ft) => Atcc::from_follow_target(sysid, ft).ok(),
        _ => None,
    }
}

/// The text without terminal colour sequences (ESC [ … m).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

fn ifc(s: &str) -> IfcId {
    s.parse().expect("IFC")
}

#[test]
fn param_set_ifc_tg_changes_the_role_in_flight_and_persists_it() {
    let d = dir("companion-roles");
    let ports = Ports { base: 16300 };
    let radio = RadioGcs::bind(ports.gcs_udp());
    let bridge = start_bridge("bridge", &d, ports, 2, &[]);
    let _leader = start_companion(&d, ports, 0, &["--ifc", "1.0"]);
    let follower = start_companion(&d, ports, 1, &["--ifc", "2.1", "--offset", "-2,2,0"]);

    // Before: 2.1 following 1.0, as its ATCC on the radio says.
    let before = radio
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(20), |r| {
            atcc_of(r, 2).is_some_and(|a| a.ifc == ifc("2.1") && a.follow == Some(ifc("1.0")))
        });
    assert!(
        before.is_some(),
        "no ATCC from 2.1; log:\n{}",
        follower.log_text()
    );
    // The swarm leader's beacon is on (tier 1), as its ATCC flags say.
    let leader = radio
        .inbox
        .wait_for(Instant::now(), Duration::from_secs(5), |r| {
            atcc_of(r, 1)
                .is_some_and(|a| a.ifc == ifc("1.0") && a.follow.is_none() && a.flags.beacon_on)
        });
    assert!(leader.is_some(), "no ATCC with the beacon on from 1.0");

    let mut gcs = Gcs::connect(ports.gcs(1));
    let t_set = Instant::now();
    gcs.param_set(2, "IFC_TG", 302.0);
    let echo = gcs.inbox.wait_for(t_set, Duration::from_secs(5), |r| {
        r.header.system_id == 2
            && r.header.component_id == 191
            && matches!(&r.msg, MavMessage::PARAM_VALUE(v)
                if v.param_id.to_str().unwrap_or("") == "IFC_TG" && v.param_value == 302.0)
    });
    assert!(
        echo.is_some(),
        "no PARAM_VALUE IFC_TG 302 echo; log:\n{}",
        follower.log_text()
    );
    // At once (within two ATCC periods): 3.2, following 2.2.
    let after = radio.inbox.wait_for(t_set, Duration::from_secs(2), |r| {
        atcc_of(r, 2).is_some_and(|a| a.ifc == ifc("3.2") && a.follow == Some(ifc("2.2")))
    });
    assert!(
        after.is_some(),
        "the ATCC does not show 3.2 following 2.2; log:\n{}",
        follower.log_text()
    );
    let log = follower.log_text();
    assert!(log.contains("role 3.2 (was 2.1), following 2.2"), "{log}");
    // The beacon's code changed with the role (BCN_ENABLE auto: off, nobody follows 3.2).
    assert!(log.contains("beacon 3.2 off"), "{log}");

    // The RF front-end got the new code: the bridge logs each beacon setting.
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let text = strip_ansi(&bridge.log_text());
        if text.contains("beacon set vehicle=1 ifc=3.2") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the bridge never got beacon 3.2 from vehicle 1:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }

    // Persisted, atomically written.
    let state = d.join("companion1.params.toml");
    let text = std::fs::read_to_string(&state).expect("parameter file written");
    assert!(
        text.lines()
            .any(|l| l.replace(' ', "") == "IFC_TG=302.0" || l.replace(' ', "") == "IFC_TG=302"),
        "{text}"
    );

    // A value with no code is refused: the current value is answered, with a reason.
    let t_bad = Instant::now();
    gcs.param_set(2, "IFC_TG", 150.0);
    let current = gcs.inbox.wait_for(t_bad, Duration::from_secs(5), |r| {
        r.header.system_id == 2
            && matches!(&r.msg, MavMessage::PARAM_VALUE(v)
                if v.param_id.to_str().unwrap_or("") == "IFC_TG" && v.param_value == 302.0)
    });
    assert!(
        current.is_some(),
        "a refused set is answered with the value in force"
    );
    let why = gcs.inbox.wait_for(t_bad, Duration::from_secs(5), |r| {
        r.header.system_id == 2
            && r.header.component_id == 191
            && matches!(&r.msg, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").starts_with("IFC_TG = 150"))
    });
    assert!(why.is_some(), "no STATUSTEXT saying why");
}
