//! Helpers shared by the link tests: messages, a frame reader for the far end, and
//! event waits with timeouts so a broken link fails a test instead of hanging it.
#![allow(dead_code)]

use std::time::Duration;

use companion::link::{Frame, LinkEvent, MavLink, Parser, encode_v2};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState,
    MavType,
};
use tokio::io::AsyncReadExt;

pub const WAIT: Duration = Duration::from_secs(5);

pub fn heartbeat(custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

pub fn command(param1: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 2,
        target_component: 191,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        param1,
        ..Default::default()
    })
}

/// An autopilot-like frame: system 1, component 1.
pub fn autopilot_frame(seq: u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    };
    encode_v2(header, msg, None)
}

/// The next event, or a panic naming what was awaited.
pub async fn next_event(link: &mut MavLink, what: &str) -> LinkEvent {
    match tokio::time::timeout(WAIT, link.recv()).await {
        Ok(Some(ev)) => ev,
        Ok(None) => panic!("link task ended while waiting for {what}"),
        Err(_) => panic!("no event within {WAIT:?} while waiting for {what}"),
    }
}

/// The next event that is not a frame (frames in between are returned too).
pub async fn next_state_event(link: &mut MavLink, what: &str) -> (LinkEvent, Vec<LinkEvent>) {
    let mut frames = Vec::new();
    loop {
        let ev = next_event(link, what).await;
        if matches!(ev, LinkEvent::Frame(_)) {
            frames.push(ev);
        } else {
            return (ev, frames);
        }
    }
}

/// Reads until `n` frames parsed from `r`, within [`WAIT`].
pub async fn read_frames<R: tokio::io::AsyncRead + Unpin>(r: &mut R, n: usize) -> Vec<Frame> {
    let mut parser = Parser::new();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = tokio::time::Instant::now() + WAIT;
    while out.len() < n {
        let got = tokio::time::timeout_at(deadline, r.read(&mut buf))
            .await
            .unwrap_or_else(|_| panic!("only {} of {n} frames arrived", out.len()))
            .expect("read");
        assert!(got > 0, "stream closed after {} of {n} frames", out.len());
        parser.push(&buf[..got]);
        while let Some(f) = parser.next_frame() {
            out.push(f.expect("a valid frame"));
        }
    }
    out
}

/// Polls `cond` every 10 ms until true, within [`WAIT`].
pub async fn eventually(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + WAIT;
    while !cond() {
        assert!(tokio::time::Instant::now() < deadline, "timed out: {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
