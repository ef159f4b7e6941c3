//! What the `companion run` process tests share: the process killed on drop, a
//! listener's one connection with a deadline, and a fake autopilot's heartbeat.

#![allow(dead_code)] // each test binary uses its own part

use std::net::{TcpListener, TcpStream};
use std::process::Child;
use std::time::{Duration, Instant};

use companion::link::encode_v2;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};

/// A child process killed (and reaped) when dropped, so a failing test leaves
/// no companion behind.
pub struct Kill(pub Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The companion's connection to listener `l`, within `within`.
pub fn accept(l: &TcpListener, within: Duration) -> TcpStream {
    l.set_nonblocking(true).expect("nonblocking");
    let deadline = Instant::now() + within;
    loop {
        match l.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).expect("blocking");
                return s;
            }
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("the companion did not connect: {e}"),
        }
    }
}

/// An ArduCopter heartbeat from system 1 (GUIDED, standby), sequence `seq`.
pub fn autopilot_heartbeat(seq: u8) -> Vec<u8> {
    encode_v2(
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        }),
        None,
    )
}
