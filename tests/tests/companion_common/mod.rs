//! Shared pieces of the companion's cross-process tests: a `sitl-bridge serve` and
//! `companion run` processes (killed on drop), a GCS on a vehicle's TCP port, the
//! ground station's UDP side of the radio, and .tlog reading. Every wait is bounded.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use companion::link::{encode_v2, Parser, Signer, SigningKey};
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavModeFlag, MavParamType, COMMAND_LONG_DATA, PARAM_SET_DATA,
};
use mavlink::MavHeader;
use swarm_e2e::{scratch_dir, workspace_bin};

pub const GCS_SYSID: u8 = 255;
pub const GCS_COMPID: u8 = 190;

/// A child process killed and reaped on drop; its stderr goes to a file.
pub struct Proc {
    pub child: Child,
    pub name: String,
    pub log: PathBuf,
}

impl Proc {
    /// SIGTERM, then wait up to 5 s (then SIGKILL), so it can flush its files.
    pub fn terminate(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Its stderr so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Ports of one test's world (each test uses its own base).
#[derive(Debug, Clone, Copy)]
pub struct Ports {
    pub base: u16,
}

impl Ports {
    pub fn gcs(&self, i: u16) -> u16 {
        self.base + 10 * i
    }
    pub fn companion(&self, i: u16) -> u16 {
        self.base + 10 * i + 2
    }
    pub fn rf(&self, i: u16) -> u16 {
        self.base + 10 * i + 6
    }
    pub fn radio(&self, i: u16) -> u16 {
        self.base + 10 * i + 8
    }
    /// The ground station's UDP port (the test listens there).
    pub fn gcs_udp(&self) -> u16 {
        self.base + 9
    }
}

/// `sitl-bridge serve` with RF feed and radio medium on this test's ports; returns
/// once it prints "serving".
pub fn start_bridge(name: &str, dir: &Path, ports: Ports, vehicles: usize, extra: &[&str]) -> Proc {
    let bin = workspace_bin("sitl-bridge", "sitl-bridge");
    let log = dir.join(format!("{name}.log"));
    let mut child = Command::new(bin)
        .args(["serve", "--vehicles", &vehicles.to_string()])
        .args(["--base-port", &ports.base.to_string()])
        .args(["--rf-base-port", &ports.rf(0).to_string()])
        .args(["--radio-base-port", &ports.radio(0).to_string()])
        .args(["--gcs-udp", &format!("127.0.0.1:{}", ports.gcs_udp())])
        .arg("--logs")
        .arg(dir)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("bridge log"))
        .spawn()
        .expect("start sitl-bridge");
    let stdout = child.stdout.take().expect("bridge stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let serving = line.starts_with("serving");
            let _ = tx.send(line);
            if serving {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seen = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(l) if l.starts_with("serving") => break,
            Ok(l) => seen.push(l),
            Err(_) => panic!(
                "sitl-bridge did not start serving; stdout {seen:?}; stderr {}",
                std::fs::read_to_string(&log).unwrap_or_default()
            ),
        }
    }
    Proc {
        child,
        name: name.to_string(),
        log,
    }
}

/// `companion run` for vehicle `i` of `ports`, with its files in `dir`.
pub fn start_companion(dir: &Path, ports: Ports, i: u16, args: &[&str]) -> Proc {
    let bin = workspace_bin("companion", "companion");
    let name = format!("companion{i}");
    let log = dir.join(format!("{name}.log"));
    let child = Command::new(bin)
        .arg("run")
        .args(["--sysid", &(i + 1).to_string()])
        .args([
            "--autopilot",
            &format!("tcp:127.0.0.1:{}", ports.companion(i)),
        ])
        .args(["--rf", &format!("tcp:127.0.0.1:{}", ports.rf(i))])
        .args(["--radio", &format!("tcp:127.0.0.1:{}", ports.radio(i))])
        .arg("--params-file")
        .arg(dir.join(format!("companion{i}.params.toml")))
        .arg("--telemetry")
        .arg(dir.join(format!("telemetry{i}")))
        .args(args)
        .current_dir(dir)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("companion log"))
        .spawn()
        .expect("start companion");
    Proc { child, name, log }
}

/// A received frame.
#[derive(Debug, Clone)]
pub struct Rx {
    pub at: Instant,
    pub header: MavHeader,
    pub msg: MavMessage,
    pub signed: bool,
}

/// Frames received by a background reader, kept for inspection.
#[derive(Clone, Default)]
pub struct Inbox(Arc<Mutex<Vec<Rx>>>);

impl Inbox {
    fn push(&self, rx: Rx) {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).push(rx);
    }

    /// Everything so far.
    pub fn all(&self) -> Vec<Rx> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Waits up to `timeout` for a frame matching `f` (received at or after `since`).
    pub fn wait_for(
        &self,
        since: Instant,
        timeout: Duration,
        f: impl Fn(&Rx) -> bool,
    ) -> Option<Rx> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(r) = self.all().into_iter().find(|r| r.at >= since && f(r)) {
                return Some(r);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn parse_into(parser: &mut Parser, bytes: &[u8], inbox: &Inbox) {
    parser.push(bytes);
    while let Some(r) = parser.next_frame() {
        if let Ok(frame) = r {
            if let Ok(msg) = frame.decode() {
                inbox.push(Rx {
                    at: Instant::now(),
                    header: frame.header,
                    msg,
                    signed: frame.signed,
                });
            }
        }
    }
}

/// A ground station on a vehicle's GCS TCP port (255/190).
pub struct Gcs {
    stream: TcpStream,
    seq: u8,
    pub inbox: Inbox,
}

impl Gcs {
    /// Connects (retrying up to 10 s) and starts reading.
    pub fn connect(port: u16) -> Gcs {
        let deadline = Instant::now() + Duration::from_secs(10);
        let stream = loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => break s,
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(100));
                }
                Err(e) => panic!("cannot connect to GCS port {port}: {e}"),
            }
        };
        let inbox = Inbox::default();
        let mut reader = stream.try_clone().expect("clone stream");
        let ib = inbox.clone();
        std::thread::spawn(move || {
            let mut parser = Parser::new();
            let mut buf = [0u8; 8192];
            while let Ok(n) = reader.read(&mut buf) {
                if n == 0 {
                    break;
                }
                parse_into(&mut parser, &buf[..n], &ib);
            }
        });
        Gcs {
            stream,
            seq: 0,
            inbox,
        }
    }

    pub fn send(&mut self, msg: &MavMessage) {
        let h = MavHeader {
            system_id: u32::from(GCS_SYSID),
            component_id: GCS_COMPID,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let bytes = encode_v2(h, msg, None);
        self.stream.write_all(&bytes).expect("write to GCS port");
    }

    /// COMMAND_LONG to the autopilot of `sysid`.
    pub fn command(&mut self, sysid: u8, command: MavCmd, p: [f32; 7]) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: sysid,
            target_component: 1,
            confirmation: 0,
        }));
    }

    /// GUIDED, arm, take off to `alt_m`; waits (bounded) until the vehicle is in the air.
    pub fn guided_takeoff(&mut self, sysid: u8, alt_m: f32) {
        let mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
        self.command(
            sysid,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [mode, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        // The autopilot needs a GPS fix to arm: retry for a while.
        let start = Instant::now();
        let armed = loop {
            self.command(
                sysid,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            let ok = self
                .inbox
                .wait_for(Instant::now(), Duration::from_millis(500), |r| {
                    r.header.system_id == u32::from(sysid)
                        && r.header.component_id == 1
                        && matches!(&r.msg, MavMessage::HEARTBEAT(h)
                        if h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
                });
            if ok.is_some() {
                break true;
            }
            if start.elapsed() > Duration::from_secs(30) {
                break false;
            }
        };
        assert!(armed, "vehicle {sysid} did not arm");
        self.command(
            sysid,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt_m],
        );
        let up = self
            .inbox
            .wait_for(Instant::now(), Duration::from_secs(40), |r| {
                r.header.system_id == u32::from(sysid)
                    && matches!(&r.msg, MavMessage::GLOBAL_POSITION_INT(p)
                    if f64::from(p.relative_alt) / 1000.0 > f64::from(alt_m) * 0.8)
            });
        assert!(up.is_some(), "vehicle {sysid} did not climb to {alt_m} m");
    }

    /// PARAM_SET on the companion (component 191) of `sysid`.
    pub fn param_set(&mut self, sysid: u8, name: &str, value: f32) {
        self.send(&param_set_msg(sysid, name, value));
    }
}

pub fn param_set_msg(sysid: u8, name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: sysid,
        target_component: 191,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// The ground station's side of the radio: listens where the bridge sends (UDP), and
/// answers to the bridge's socket.
pub struct RadioGcs {
    socket: UdpSocket,
    peer: Arc<Mutex<Option<std::net::SocketAddr>>>,
    seq: u8,
    signer: Option<Signer>,
    pub inbox: Inbox,
}

impl RadioGcs {
    pub fn bind(port: u16) -> RadioGcs {
        let socket = UdpSocket::bind(("127.0.0.1", port)).expect("bind the radio GCS port");
        let reader = socket.try_clone().expect("clone socket");
        let inbox = Inbox::default();
        let peer = Arc::new(Mutex::new(None));
        let (ib, pr) = (inbox.clone(), peer.clone());
        std::thread::spawn(move || {
            let mut parser = Parser::new();
            let mut buf = [0u8; 65536];
            while let Ok((n, from)) = reader.recv_from(&mut buf) {
                *pr.lock().unwrap_or_else(|p| p.into_inner()) = Some(from);
                parse_into(&mut parser, &buf[..n], &ib);
            }
        });
        RadioGcs {
            socket,
            peer,
            seq: 0,
            signer: None,
            inbox,
        }
    }

    /// Sign what is sent from now on with this key (None: unsigned).
    pub fn sign_with(&mut self, key: Option<SigningKey>) {
        self.signer = key.map(|k| Signer::new(k, 7));
    }

    /// Waits (bounded) until the bridge's socket has been heard, then sends.
    pub fn send(&mut self, msg: &MavMessage) {
        let deadline = Instant::now() + Duration::from_secs(10);
        let peer = loop {
            if let Some(p) = *self.peer.lock().unwrap_or_else(|p| p.into_inner()) {
                break p;
            }
            assert!(
                Instant::now() < deadline,
                "nothing heard from the radio medium"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        let h = MavHeader {
            system_id: u32::from(GCS_SYSID),
            component_id: GCS_COMPID,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let bytes = encode_v2(h, msg, self.signer.as_mut());
        self.socket
            .send_to(&bytes, peer)
            .expect("send to the radio medium");
    }
}

/// Every frame of a .tlog (8-byte timestamp, then the frame), with its time (µs).
pub fn read_tlog(path: &Path) -> Vec<(u64, MavHeader, MavMessage)> {
    let bytes = std::fs::read(path).unwrap_or_default();
    let mut out = Vec::new();
    let mut pos = 0;
    let mut parser = Parser::new();
    // Each record: timestamp then one frame; parse frame by frame so times line up.
    while pos + 8 < bytes.len() {
        let t = u64::from_be_bytes(bytes[pos..pos + 8].try_into().unwrap_or([0; 8]));
        let start = pos + 8;
        let len = match bytes[start] {
            0xFD if start + 2 < bytes.len() => {
                let signed = bytes[start + 2] & 1 == 1;
                12 + bytes[start + 1] as usize + if signed { 13 } else { 0 }
            }
            0xFE if start + 1 < bytes.len() => 8 + bytes[start + 1] as usize,
            _ => break,
        };
        if start + len > bytes.len() {
            break;
        }
        parser.push(&bytes[start..start + len]);
        while let Some(r) = parser.next_frame() {
            if let Ok(f) = r {
                if let Ok(m) = f.decode() {
                    out.push((t, f.header, m));
                }
            }
        }
        pos = start + len;
    }
    out
}

/// A fresh scratch folder.
pub fn dir(name: &str) -> PathBuf {
    scratch_dir(name)
}
