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

/// The leader (az 135°, −50 dBm) on the default array over −105 dBm noise:
/// 256 snapshots at 2 samples per chip, seeded by `seq`.
pub fn leader_samples(seq: u32) -> rf_model::Snapshots {
    use rf_model::{ArrayGeometry, Direction, IfcId, Noise, Source, SynthConfig, Waveform};
    let src = [Source::new(
        Direction::new(135.0, 0.0),
        -50.0,
        Waveform::Ifc {
            id: IfcId::SWARM_LEADER,
        },
    )];
    let cfg = SynthConfig::new(2.0e6, 1.0e6, Noise::PowerDbm(-105.0));
    rf_model::synthesize(
        &ArrayGeometry::default_airframe(),
        &src,
        &cfg,
        256,
        u64::from(seq),
    )
    .expect("synthesis")
}

/// An encoded array frame of the default array carrying `samples`.
pub fn encode_frame(
    seq: u32,
    time_us: u64,
    lockstep: bool,
    samples: rf_model::Snapshots,
) -> Vec<u8> {
    use rf_model::frontend::{self, ArrayFrame, LinkCounts, Message};
    frontend::encode(&Message::Array(ArrayFrame {
        seq,
        time_us,
        sample_rate_hz: 2.0e6,
        freq_hz: rf_model::ArrayGeometry::default_airframe().freq_hz,
        lockstep,
        sent: LinkCounts::default(),
        samples,
    }))
}

/// `companion run` (system `sysid`, IFC 2.1, no radio) against a fake autopilot
/// and a fake RF front-end on loopback listeners, its log in `dir/companion.log`,
/// parameters in `dir/p.toml`, and `extra` arguments; both connections accepted.
pub struct Started {
    pub child: Kill,
    pub ap: TcpStream,
    pub rf: TcpStream,
    pub log: std::path::PathBuf,
}

pub fn start_companion(dir: &std::path::Path, sysid: u8, extra: &[&std::ffi::OsStr]) -> Started {
    let ap = TcpListener::bind("127.0.0.1:0").expect("bind");
    let rf = TcpListener::bind("127.0.0.1:0").expect("bind");
    let log = dir.join("companion.log");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_companion"))
        .args([
            "run",
            "--sysid",
            &sysid.to_string(),
            "--ifc",
            "2.1",
            "--radio",
            "none",
        ])
        .arg("--autopilot")
        .arg(format!("tcp:{}", ap.local_addr().expect("addr")))
        .arg("--rf")
        .arg(format!("tcp:{}", rf.local_addr().expect("addr")))
        .arg("--params-file")
        .arg(dir.join("p.toml"))
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("start companion");
    let child = Kill(child);
    let ap = accept(&ap, Duration::from_secs(10));
    let rf = accept(&rf, Duration::from_secs(10));
    Started { child, ap, rf, log }
}
