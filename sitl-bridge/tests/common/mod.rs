//! Helpers for the end-to-end tests: an in-process bridge on free ports and a
//! small blocking MAVLink client over real TCP. Every wait is bounded by a
//! wall-clock deadline so a failing test fails instead of hanging.

// Each test binary uses a part of the helpers; REQUEST_DATA_STREAM is deprecated
// yet what MAVProxy and ArduPilot still use.
#![allow(dead_code, deprecated)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavDataStream,
    MavMessage, MavModeFlag, MavResult, MavState, MavType, REQUEST_DATA_STREAM_DATA,
};
use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig};
use sitl_bridge::net::endpoint::EndpointConfig;
use sitl_bridge::net::frame::{Frame, FrameDecoder, encode_v2};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{Home, World, WorldConfig};

/// Simulated seconds per wall second in the tests: quick, yet slow enough that
/// a client's reaction time is a small part of a simulated second.
pub const SPEEDUP: f64 = 10.0;

/// ArduCopter custom modes.
pub const STABILIZE: u32 = 0;
pub const AUTO: u32 = 3;
pub const GUIDED: u32 = 4;
pub const LOITER: u32 = 5;
pub const LAND: u32 = 9;
pub const BRAKE: u32 = 17;

pub fn airframe() -> Airframe {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    );
    Airframe::from_file(path).expect("the default airframe loads")
}

/// A running bridge with its log directory (removed on drop).
pub struct TestWorld {
    pub bridge: Option<Bridge>,
    pub logs: PathBuf,
}

impl TestWorld {
    pub fn start(vehicles: usize) -> Self {
        Self::start_with(vehicles, ClockMode::RealTime { speedup: SPEEDUP }, None)
    }

    pub fn start_with(vehicles: usize, clock: ClockMode, duration_s: Option<f64>) -> Self {
        let world = World::new(&WorldConfig::new(vehicles, Home::default(), airframe()))
            .expect("world builds");
        let logs = std::env::temp_dir().join(format!(
            "sitl-bridge-test-{}-{}",
            std::process::id(),
            unique()
        ));
        let cfg = BridgeConfig {
            logs_dir: Some(logs.clone()),
            duration_s,
            ..BridgeConfig::new(
                EndpointConfig {
                    bind: "127.0.0.1".parse().expect("address"),
                    base_port: 0,
                    vehicles,
                },
                clock,
            )
        };
        let bridge = Bridge::start(world, &cfg).expect("bridge starts");
        Self {
            bridge: Some(bridge),
            logs,
        }
    }

    pub fn bridge(&self) -> &Bridge {
        self.bridge.as_ref().expect("bridge running")
    }

    pub fn gcs(&self, vehicle: usize) -> SocketAddr {
        self.bridge().ports()[vehicle].gcs
    }

    pub fn companion(&self, vehicle: usize) -> SocketAddr {
        self.bridge().ports()[vehicle].companion
    }
}

impl Drop for TestWorld {
    fn drop(&mut self) {
        if let Some(b) = self.bridge.take() {
            b.stop();
            let _ = b.join();
        }
        let _ = std::fs::remove_dir_all(&self.logs);
    }
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

/// A blocking MAVLink 2 client (a GCS, 255/190, by default).
pub struct Client {
    pub stream: TcpStream,
    decoder: FrameDecoder,
    pub sysid: u8,
    pub compid: u8,
    seq: u8,
    /// Frames read but not yet consumed by a wait.
    backlog: std::collections::VecDeque<Frame>,
}

impl Client {
    pub fn connect(addr: SocketAddr) -> Self {
        Self::connect_as(addr, 255, 190)
    }

    pub fn connect_as(addr: SocketAddr, sysid: u8, compid: u8) -> Self {
        let deadline = Instant::now() + Duration::from_secs(10);
        let stream = loop {
            match TcpStream::connect_timeout(&addr, Duration::from_secs(2)) {
                Ok(s) => break s,
                Err(e) if Instant::now() < deadline => {
                    eprintln!("connect {addr}: {e}; retrying");
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("cannot connect to {addr}: {e}"),
            }
        };
        stream
            .set_read_timeout(Some(Duration::from_millis(20)))
            .expect("read timeout");
        stream.set_nodelay(true).expect("nodelay");
        Self {
            stream,
            decoder: FrameDecoder::new(),
            sysid,
            compid,
            seq: 0,
            backlog: Default::default(),
        }
    }

    pub fn header(&mut self) -> MavHeader {
        let h = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: self.compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        h
    }

    pub fn send(&mut self, msg: &MavMessage) {
        let h = self.header();
        self.send_raw(&encode_v2(h, msg));
    }

    pub fn send_raw(&mut self, bytes: &[u8]) {
        self.stream.write_all(bytes).expect("send");
    }

    /// Reads what is available (waiting at most the socket's read timeout).
    fn pump(&mut self) -> bool {
        let mut buf = [0u8; 8192];
        match self.stream.read(&mut buf) {
            Ok(0) => false,
            Ok(n) => {
                self.decoder.push(&buf[..n]);
                while let Some(f) = self.decoder.next_frame() {
                    self.backlog.push_back(f);
                }
                true
            }
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut =>
            {
                true
            }
            Err(e) => panic!("read: {e}"),
        }
    }

    /// Waits up to `timeout` (wall clock) for a frame for which `f` gives a
    /// value; frames before it are consumed.
    pub fn wait_for<T>(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&Frame) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(frame) = self.backlog.pop_front() {
                if let Some(v) = f(&frame) {
                    return Some(v);
                }
            }
            if Instant::now() >= deadline {
                return None;
            }
            if !self.pump() {
                return None;
            }
        }
    }

    /// Waits for a message from the vehicle's autopilot (`sysid`, component 1).
    pub fn wait_msg<T>(
        &mut self,
        sysid: u8,
        timeout: Duration,
        mut f: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        self.wait_for(timeout, |fr| {
            if fr.header.system_id == u32::from(sysid) && fr.header.component_id == 1 {
                f(&fr.message)
            } else {
                None
            }
        })
    }

    pub fn heartbeat(&mut self, sysid: u8) -> HEARTBEAT_DATA {
        self.wait_msg(sysid, Duration::from_secs(10), |m| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .expect("a heartbeat within 10 s")
    }

    /// Sends our own heartbeat, as a GCS does.
    pub fn send_heartbeat(&mut self, mavtype: MavType) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
    }

    /// Asks for every stream at `hz`.
    pub fn request_streams(&mut self, sysid: u8, hz: u16) {
        self.send(&MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
            req_message_rate: hz,
            target_system: sysid,
            target_component: 1,
            req_stream_id: MavDataStream::MAV_DATA_STREAM_ALL,
            start_stop: 1,
        }));
    }

    /// Sends COMMAND_LONG and returns its COMMAND_ACK result.
    pub fn command(&mut self, sysid: u8, command: MavCmd, params: [f32; 7]) -> MavResult {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command,
            target_system: sysid,
            target_component: 1,
            confirmation: 0,
        }));
        self.wait_msg(sysid, Duration::from_secs(10), |m| match m {
            MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c, result, ..
            }) if *c == command => Some(*result),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no COMMAND_ACK for {command:?} within 10 s"))
    }

    /// Sets an ArduCopter mode by MAV_CMD_DO_SET_MODE and waits until the
    /// heartbeat shows it.
    pub fn set_mode(&mut self, sysid: u8, custom_mode: u32) {
        let r = self.command(
            sysid,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, custom_mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "mode {custom_mode}");
        let seen = self.wait_msg(sysid, Duration::from_secs(10), |m| match m {
            MavMessage::HEARTBEAT(h) if h.custom_mode == custom_mode => Some(()),
            _ => None,
        });
        assert!(seen.is_some(), "heartbeat never showed mode {custom_mode}");
    }

    /// Arms, retrying while the autopilot refuses: as ArduCopter, it has no
    /// position to arm on until its EKF origin is set (7.5 s of simulated time
    /// after boot by default).
    pub fn arm(&mut self, sysid: u8) {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let r = self.command(
                sysid,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            if r == MavResult::MAV_RESULT_ACCEPTED {
                return;
            }
            assert!(Instant::now() < deadline, "arming refused: {r:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Waits until LOCAL_POSITION_NED reports a height within `tol_m` of
    /// `down_m` for `hold_s` simulated seconds (by time_boot_ms); returns the
    /// last position. Panics after `timeout`.
    pub fn wait_down(
        &mut self,
        sysid: u8,
        down_m: f32,
        tol_m: f32,
        hold_s: f32,
        timeout: Duration,
    ) -> [f32; 3] {
        let mut inside_since_ms: Option<u32> = None;
        let mut last = [f32::NAN; 3];
        let found = self.wait_msg(sysid, timeout, |m| match m {
            MavMessage::LOCAL_POSITION_NED(p) => {
                last = [p.x, p.y, p.z];
                if (p.z - down_m).abs() <= tol_m {
                    let since = *inside_since_ms.get_or_insert(p.time_boot_ms);
                    if (p.time_boot_ms - since) as f32 >= hold_s * 1000.0 {
                        return Some(last);
                    }
                } else {
                    inside_since_ms = None;
                }
                None
            }
            _ => None,
        });
        found.unwrap_or_else(|| {
            panic!("never held within {tol_m} m of down = {down_m} m for {hold_s} s; last {last:?}")
        })
    }

    /// Waits until LOCAL_POSITION_NED reports a position within `tol_m` of
    /// `target` for `hold_s` simulated seconds (by the messages' time_boot_ms);
    /// returns the last position. Panics after `timeout`.
    pub fn wait_position(
        &mut self,
        sysid: u8,
        target: [f32; 3],
        tol_m: f32,
        hold_s: f32,
        timeout: Duration,
    ) -> [f32; 3] {
        let mut inside_since_ms: Option<u32> = None;
        let mut last = [f32::NAN; 3];
        let found = self.wait_msg(sysid, timeout, |m| match m {
            MavMessage::LOCAL_POSITION_NED(p) => {
                last = [p.x, p.y, p.z];
                let err = ((p.x - target[0]).powi(2)
                    + (p.y - target[1]).powi(2)
                    + (p.z - target[2]).powi(2))
                .sqrt();
                if err <= tol_m {
                    let since = *inside_since_ms.get_or_insert(p.time_boot_ms);
                    if (p.time_boot_ms - since) as f32 >= hold_s * 1000.0 {
                        return Some(last);
                    }
                } else {
                    inside_since_ms = None;
                }
                None
            }
            _ => None,
        });
        found.unwrap_or_else(|| {
            panic!("never held within {tol_m} m of {target:?} for {hold_s} s; last {last:?}")
        })
    }
}
