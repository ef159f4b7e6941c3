//! The radio medium over real sockets on 127.0.0.1: delivery after the
//! latency (simulated time) byte for byte, range, seeded loss, the ground
//! station on UDP, garbage, reconnecting clients. Every wait is bounded by a
//! wall-clock deadline.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavParamType, MavResult, MavState,
    MavType, PARAM_SET_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, SigningConfig, SigningData};
use nalgebra::Vector3;
use rf_model::frontend::{self, ArrayFrame, LinkCounts};
use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig, HookIo, WorldHook};
use sitl_bridge::net::endpoint::EndpointConfig;
use sitl_bridge::net::frame::{Frame, FrameDecoder, encode_v2, encode_v2_command_ack};
use sitl_bridge::net::radio::{LinkOverride, Member, RadioConfig, RadioMedium};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{Home, World, WorldConfig};

const WAIT: Duration = Duration::from_secs(5);

fn heartbeat(sysid: u32, n: u32) -> Vec<u8> {
    let header = MavHeader {
        system_id: sysid,
        component_id: 191,
        sequence: (n % 256) as u8,
    };
    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        // Distinct payloads, so each frame can be told apart.
        custom_mode: n,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    encode_v2(header, &msg)
}

/// A PARAM_SET signed with `key`, as a ground station changing a role sends it.
fn signed_param_set(key: [u8; 32]) -> Vec<u8> {
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 7,
    };
    let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 201.0,
        target_system: 2,
        target_component: 191,
        param_id: "IFC_TG".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_for_signing(header, &msg);
    SigningData::from_config(SigningConfig::new(key, 3, true, false)).sign_message(&mut raw);
    raw.raw_bytes().to_vec()
}

fn medium(cfg: &RadioConfig, vehicles: usize) -> RadioMedium {
    RadioMedium::bind(cfg, vehicles).expect("the radio medium binds")
}

/// A modem client: the companion's end of a radio port.
struct Client {
    stream: TcpStream,
    decoder: FrameDecoder,
    raw: Vec<u8>,
}

impl Client {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).expect("connect to the radio port");
        stream
            .set_read_timeout(Some(Duration::from_millis(20)))
            .expect("read timeout");
        Self {
            stream,
            decoder: FrameDecoder::new(),
            raw: Vec::new(),
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        self.stream
            .write_all(bytes)
            .expect("write to the radio port");
    }

    /// Reads for up to `wait`, keeping the raw bytes and the frames.
    fn read_for(&mut self, wait: Duration, want: usize) -> Vec<Frame> {
        let deadline = Instant::now() + wait;
        let mut frames = Vec::new();
        let mut buf = [0u8; 4096];
        while frames.len() < want && Instant::now() < deadline {
            match self.stream.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    self.raw.extend_from_slice(&buf[..n]);
                    self.decoder.push(&buf[..n]);
                    frames.extend(std::iter::from_fn(|| self.decoder.next_frame()));
                }
                Err(_) => {}
            }
        }
        frames
    }

    fn frames(&mut self, n: usize) -> Vec<Frame> {
        let frames = self.read_for(WAIT, n);
        assert_eq!(frames.len(), n, "frames received");
        frames
    }

    /// True when nothing arrives for `wait`.
    fn quiet(&mut self, wait: Duration) -> bool {
        let before = self.raw.len();
        self.read_for(wait, 1);
        self.raw.len() == before
    }
}

/// Steps the medium at `now_s` until `cond` holds (bounded wall time).
fn pump_until(
    m: &mut RadioMedium,
    now_s: f64,
    pos: &[Vector3<f64>],
    what: &str,
    cond: impl Fn(&RadioMedium) -> bool,
) {
    let deadline = Instant::now() + WAIT;
    loop {
        m.step(now_s, pos);
        if cond(m) {
            return;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn line(n: usize, spacing_m: f64) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| Vector3::new(i as f64 * spacing_m, 0.0, -10.0))
        .collect()
}

fn connect_all(m: &mut RadioMedium, pos: &[Vector3<f64>]) -> Vec<Client> {
    let clients: Vec<Client> = m.ports().iter().map(|&a| Client::connect(a)).collect();
    let n = clients.len();
    pump_until(m, 0.0, pos, "every client accepted", |m| {
        (0..n).all(|v| m.is_connected(v))
    });
    clients
}

#[test]
fn a_frame_reaches_the_other_member_after_the_latency_byte_for_byte_signed_too() {
    let cfg = RadioConfig {
        latency_s: 0.02,
        ..RadioConfig::ephemeral()
    };
    let pos = line(2, 10.0);
    let mut m = medium(&cfg, 2);
    let mut c = connect_all(&mut m, &pos);
    let plain = heartbeat(1, 42);
    let signed = signed_param_set([7; 32]);
    assert_eq!(signed[2] & 1, 1, "the signed flag is set");
    c[0].send(&plain);
    c[0].send(&signed);
    pump_until(&mut m, 1.0, &pos, "both frames read", |m| {
        m.frames_read(0) == 2
    });

    // 19 ms later: still in the air.
    m.step(1.019, &pos);
    assert_eq!(m.frames_written(1), 0);
    assert!(
        c[1].quiet(Duration::from_millis(100)),
        "nothing before the latency"
    );

    m.step(1.020, &pos);
    assert_eq!(m.frames_written(1), 2);
    let got = c[1].frames(2);
    let mut sent = plain.clone();
    sent.extend_from_slice(&signed);
    assert_eq!(
        c[1].raw, sent,
        "forwarded byte for byte, signature included"
    );
    assert_eq!(got[1].bytes.len(), signed.len());
    assert_eq!(got[1].header.system_id, 255);

    // No echo to the sender; the ground station heard both.
    assert_eq!(m.frames_written(0), 0);
    assert!(c[0].quiet(Duration::from_millis(50)));
    let at_gcs = m.take_gcs_frames();
    assert_eq!(at_gcs.len(), 2);
    assert_eq!(at_gcs[1].bytes, signed);
    let s = m.stats();
    assert_eq!((s.frames_sent, s.delivered), (2, 4));
    assert_eq!(s.bad_bytes, 0);
}

#[test]
fn a_member_out_of_range_gets_nothing_and_the_loss_is_counted() {
    let cfg = RadioConfig {
        range_m: 100.0,
        ..RadioConfig::ephemeral()
    };
    // Vehicle 1 is 60 m from vehicle 0; vehicle 2 is 150 m away.
    let pos = vec![
        Vector3::new(0.0, 0.0, -10.0),
        Vector3::new(60.0, 0.0, -10.0),
        Vector3::new(0.0, 150.0, -10.0),
    ];
    let mut m = medium(&cfg, 3);
    let mut c = connect_all(&mut m, &pos);
    c[0].send(&heartbeat(1, 1));
    pump_until(&mut m, 0.0, &pos, "the frame read", |m| {
        m.frames_read(0) == 1
    });
    m.step(0.05, &pos);
    c[1].frames(1);
    assert!(c[2].quiet(Duration::from_millis(150)), "out of range");
    assert_eq!(m.frames_written(2), 0);
    let s = m.stats();
    assert_eq!(s.lost_range, 1);
    // In range of vehicle 1 and of the ground station (which hears everyone).
    assert_eq!(s.delivered, 2);

    // Vehicle 2 comes within range of vehicle 1 (90 m apart): it hears it.
    let closer = vec![pos[0], pos[1], Vector3::new(60.0, 90.0, -10.0)];
    c[1].send(&heartbeat(2, 2));
    pump_until(&mut m, 0.05, &closer, "the frame read", |m| {
        m.frames_read(1) == 1
    });
    m.step(0.1, &closer);
    assert_eq!(c[2].frames(1)[0].header.system_id, 2);
}

/// 400 frames over a link with loss 0.5: a fair coin per frame, so the
/// delivered count is Binomial(400, 0.5): mean 200, σ = 10; 160–240 is ±4σ.
/// The same seed loses the same frames.
#[test]
fn seeded_loss_delivers_about_half_and_repeats() {
    let run = |seed: u64| -> Vec<u32> {
        let cfg = RadioConfig {
            loss: 0.5,
            seed,
            ..RadioConfig::ephemeral()
        };
        let pos = line(2, 10.0);
        let mut m = medium(&cfg, 2);
        let mut c = connect_all(&mut m, &pos);
        let mut all = Vec::new();
        for n in 0..400 {
            all.extend(heartbeat(1, n));
        }
        c[0].send(&all);
        pump_until(&mut m, 0.0, &pos, "400 frames read", |m| {
            m.frames_read(0) == 400
        });
        m.step(1.0, &pos);
        let delivered = m.frames_written(1) as usize;
        let got = c[1].frames(delivered);
        assert!(c[1].quiet(Duration::from_millis(50)));
        let s = m.stats();
        // Two receivers (vehicle 1, the ground station), 400 frames each.
        assert_eq!(s.delivered + s.lost_random, 800);
        got.iter()
            .map(|f| match &f.message {
                MavMessage::HEARTBEAT(h) => h.custom_mode,
                other => panic!("unexpected {other:?}"),
            })
            .collect()
    };
    let first = run(11);
    assert!(
        (160..=240).contains(&first.len()),
        "{} of 400 delivered",
        first.len()
    );
    assert!(first.windows(2).all(|w| w[0] < w[1]), "order kept");
    assert_eq!(run(11), first, "same seed, same losses");
    assert_ne!(run(12), first, "another seed, other losses");
}

#[test]
fn the_ground_station_on_udp_hears_every_member_and_reaches_every_member() {
    let gcs = UdpSocket::bind("127.0.0.1:0").expect("GCS socket");
    gcs.set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let cfg = RadioConfig {
        gcs_udp: Some(gcs.local_addr().expect("addr")),
        ..RadioConfig::ephemeral()
    };
    let pos = line(3, 200.0);
    let mut m = medium(&cfg, 3);
    let radio_side = m.gcs_local_addr().expect("a GCS socket");
    let mut c = connect_all(&mut m, &pos);
    let frames: Vec<Vec<u8>> = (0..3).map(|v| heartbeat(v as u32 + 1, v as u32)).collect();
    for (client, f) in c.iter_mut().zip(&frames) {
        client.send(f);
    }
    pump_until(&mut m, 0.0, &pos, "every member's frame read", |m| {
        (0..3).all(|v| m.frames_read(v) == 1)
    });
    m.step(0.1, &pos);
    let mut heard = Vec::new();
    let deadline = Instant::now() + WAIT;
    let mut buf = [0u8; 2048];
    while heard.len() < 3 && Instant::now() < deadline {
        if let Ok((n, from)) = gcs.recv_from(&mut buf) {
            assert_eq!(from, radio_side, "all from the one radio socket");
            heard.push(buf[..n].to_vec());
        }
    }
    heard.sort();
    let mut want = frames.clone();
    want.sort();
    assert_eq!(heard, want, "one datagram per frame, byte for byte");

    // The ground station answers on the same socket: every member gets it.
    for cl in c.iter_mut() {
        cl.read_for(Duration::from_millis(50), 2);
        cl.raw.clear();
    }
    let reply = heartbeat(255, 9);
    gcs.send_to(&reply, radio_side).expect("send to the radio");
    pump_until(&mut m, 0.1, &pos, "the datagram read", |m| {
        m.stats().frames_sent == 4
    });
    m.step(0.2, &pos);
    for cl in c.iter_mut() {
        let f = cl.frames(1);
        assert_eq!(f[0].bytes, reply);
    }
}

#[test]
fn garbage_is_counted_and_the_next_real_frame_still_goes_through() {
    let pos = line(2, 10.0);
    let mut m = medium(&RadioConfig::ephemeral(), 2);
    let mut c = connect_all(&mut m, &pos);
    // Noise with frame markers and a truncated frame inside it.
    let mut junk = b"AT+XBEE garbage \xfd\x09\x00\x00".to_vec();
    let cut = heartbeat(1, 5);
    junk.extend_from_slice(&cut[..cut.len() - 4]);
    // A MAVLink 1 marker with a short declared length.
    junk.extend_from_slice(b"\xfe\x02\x00noise");
    let good = heartbeat(1, 6);
    c[0].send(&junk);
    c[0].send(&good);
    pump_until(&mut m, 0.0, &pos, "the good frame read", |m| {
        m.frames_read(0) >= 1
    });
    m.step(0.05, &pos);
    let got = c[1].frames(1);
    assert_eq!(got[0].bytes, good);
    assert!(c[1].quiet(Duration::from_millis(50)), "nothing else");
    let s = m.stats();
    assert_eq!(s.frames_sent, 1);
    assert_eq!(s.bad_bytes, junk.len() as u64, "every junk byte counted");
    assert!(s.bad_frames >= 1, "{s:?}");

    // Injected ground-station bytes are judged the same way.
    let mut injected = b"\x00\x01\x02".to_vec();
    injected.extend_from_slice(&heartbeat(255, 1));
    injected.extend_from_slice(&heartbeat(255, 2)[..6]);
    m.inject_from_gcs(0.05, &injected);
    m.step(0.1, &pos);
    let s2 = m.stats();
    assert_eq!(s2.bad_bytes - s.bad_bytes, 3 + 6);
    for cl in c.iter_mut() {
        assert_eq!(cl.frames(1)[0].bytes, heartbeat(255, 1));
    }
}

/// The autopilot acknowledges SET_MODE with COMMAND_ACK for command 11, which
/// the typed dialect cannot decode; a transparent radio still carries it.
#[test]
fn a_frame_the_dialect_cannot_decode_is_still_carried_and_counted() {
    let pos = line(2, 10.0);
    let mut m = medium(&RadioConfig::ephemeral(), 2);
    let mut c = connect_all(&mut m, &pos);
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 3,
    };
    let ack = encode_v2_command_ack(header, 11, MavResult::MAV_RESULT_ACCEPTED);
    c[0].send(&ack);
    c[0].send(&heartbeat(1, 4));
    pump_until(&mut m, 0.0, &pos, "both frames read", |m| {
        m.frames_read(0) == 2
    });
    m.step(0.05, &pos);
    c[1].read_for(WAIT, 1);
    let deadline = Instant::now() + WAIT;
    while c[1].raw.len() < ack.len() + heartbeat(1, 4).len() && Instant::now() < deadline {
        c[1].read_for(Duration::from_millis(20), 2);
    }
    let mut want = ack.clone();
    want.extend(heartbeat(1, 4));
    assert_eq!(c[1].raw, want, "carried byte for byte, in order");
    let s = m.stats();
    assert_eq!((s.undecodable, s.bad_frames, s.bad_bytes), (1, 0, 0));
    // The hook sees only what it can decode.
    assert_eq!(m.take_gcs_frames().len(), 1);
}

#[test]
fn a_client_that_reconnects_is_served_and_its_counters_restart() {
    let pos = line(2, 10.0);
    let mut m = medium(&RadioConfig::ephemeral(), 2);
    let mut c = connect_all(&mut m, &pos);
    // A second client on vehicle 1's port waits while the first is served.
    let mut waiting = Client::connect(m.ports()[1]);
    c[0].send(&heartbeat(1, 1));
    pump_until(&mut m, 0.0, &pos, "frame read", |m| m.frames_read(0) == 1);
    m.step(0.05, &pos);
    c[1].frames(1);
    assert_eq!(m.frames_written(1), 1);
    assert!(
        waiting.quiet(Duration::from_millis(50)),
        "one client at a time"
    );

    // The first client leaves; the waiting one takes over with fresh counts.
    let first = c.remove(1);
    drop(first);
    pump_until(&mut m, 0.05, &pos, "the next client accepted", |m| {
        m.stats().connections == 3 && m.is_connected(1)
    });
    assert_eq!(m.frames_written(1), 0);
    c[0].send(&heartbeat(1, 2));
    pump_until(&mut m, 0.05, &pos, "frame read", |m| m.frames_read(0) == 2);
    m.step(0.1, &pos);
    assert_eq!(waiting.frames(1)[0].bytes, heartbeat(1, 2));
    assert_eq!(m.frames_written(1), 1);
    // And it can transmit too.
    waiting.send(&heartbeat(2, 3));
    pump_until(&mut m, 0.1, &pos, "frame read", |m| m.frames_read(1) == 1);
    m.step(0.2, &pos);
    assert_eq!(c[0].frames(1)[0].bytes, heartbeat(2, 3));
}

#[test]
fn outages_lose_every_frame_while_on() {
    let pos = line(2, 10.0);
    let cfg = RadioConfig {
        links: vec![LinkOverride {
            a: Member::Vehicle(0),
            b: Member::Vehicle(1),
            loss: None,
            latency_s: Some(0.5),
            range_m: None,
        }],
        ..RadioConfig::ephemeral()
    };
    let mut m = medium(&cfg, 2);
    let mut c = connect_all(&mut m, &pos);
    m.set_outage(true);
    c[0].send(&heartbeat(1, 1));
    pump_until(&mut m, 0.0, &pos, "frame read", |m| m.frames_read(0) == 1);
    m.step(1.0, &pos);
    assert!(c[1].quiet(Duration::from_millis(100)));
    assert_eq!(m.stats().lost_outage, 2, "vehicle 1 and the ground station");

    m.set_outage(false);
    m.set_member_outage(Member::Vehicle(1), true);
    c[0].send(&heartbeat(1, 2));
    pump_until(&mut m, 1.0, &pos, "frame read", |m| m.frames_read(0) == 2);
    m.step(2.0, &pos);
    assert!(c[1].quiet(Duration::from_millis(100)), "its radio is off");
    assert_eq!(
        m.take_gcs_frames().len(),
        1,
        "the ground station still hears"
    );

    // Radio back: the link's own latency (0.5 s) applies.
    m.set_member_outage(Member::Vehicle(1), false);
    c[0].send(&heartbeat(1, 3));
    pump_until(&mut m, 2.0, &pos, "frame read", |m| m.frames_read(0) == 3);
    m.step(2.4, &pos);
    assert!(c[1].quiet(Duration::from_millis(50)), "not before 0.5 s");
    m.step(2.5, &pos);
    assert_eq!(c[1].frames(1)[0].bytes, heartbeat(1, 3));
}

/// What a scenario's ground-station script sees of the radio, and what it
/// sends over it.
struct RadioProbe {
    heard: Arc<Mutex<Vec<(u32, u8)>>>,
    next_send_s: f64,
    sent: u32,
}

impl WorldHook for RadioProbe {
    fn after_step(&mut self, world: &mut World, io: &mut HookIo) {
        // Every half second, so clients that connect late still get one.
        if world.time_s() >= self.next_send_s {
            io.send_radio_raw(heartbeat(255, 1000 + self.sent));
            self.sent += 1;
            self.next_send_s += 0.5;
        }
    }

    fn on_radio_frame(&mut self, header: &MavHeader, _msg: &MavMessage) {
        if let Ok(mut h) = self.heard.lock() {
            h.push((header.system_id, header.component_id));
        }
    }
}

fn airframe() -> Airframe {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/airframes/default.toml"
    );
    Airframe::from_file(path).expect("the default airframe loads")
}

#[test]
fn the_bridge_carries_radio_frames_between_companions_the_gcs_and_its_hook() {
    let gcs = UdpSocket::bind("127.0.0.1:0").expect("GCS socket");
    gcs.set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let heard = Arc::new(Mutex::new(Vec::new()));
    let world = World::new(&WorldConfig::new(2, Home::default(), airframe())).expect("world");
    let cfg = BridgeConfig {
        radio: RadioConfig {
            gcs_udp: Some(gcs.local_addr().expect("addr")),
            ..RadioConfig::ephemeral()
        },
        hook: Some(Box::new(RadioProbe {
            heard: Arc::clone(&heard),
            next_send_s: 0.5,
            sent: 0,
        })),
        ..BridgeConfig::new(
            EndpointConfig {
                bind: "127.0.0.1".parse().expect("address"),
                base_port: 0,
                vehicles: 2,
            },
            ClockMode::real_time(10.0).expect("speed-up"),
        )
    };
    let bridge = Bridge::start(world, cfg).expect("bridge starts");
    assert_eq!(bridge.radio_ports().len(), 2);
    let radio_side = bridge.radio_gcs_local_addr().expect("a GCS socket");
    let mut c: Vec<Client> = bridge
        .radio_ports()
        .iter()
        .map(|&a| Client::connect(a))
        .collect();

    // The hook's frames reach both modems.
    for cl in c.iter_mut() {
        let f = cl.frames(1);
        assert_eq!(f[0].header.system_id, 255, "from the ground station");
        assert!(matches!(&f[0].message, MavMessage::HEARTBEAT(h) if h.custom_mode >= 1000));
    }
    // A companion's frame reaches the other modem, the GCS on UDP and the hook.
    let mine = heartbeat(1, 5);
    c[0].send(&mine);
    let deadline = Instant::now() + WAIT;
    let got = loop {
        let f = c[1].read_for(Duration::from_millis(50), 1);
        if let Some(f) = f.into_iter().find(|f| f.header.system_id == 1) {
            break f;
        }
        assert!(Instant::now() < deadline, "vehicle 1 never heard vehicle 0");
    };
    assert_eq!(got.bytes, mine);
    let mut buf = [0u8; 2048];
    let deadline = Instant::now() + WAIT;
    loop {
        if let Ok((n, from)) = gcs.recv_from(&mut buf)
            && buf[..n] == mine[..]
        {
            assert_eq!(from, radio_side);
            break;
        }
        assert!(Instant::now() < deadline, "the GCS never heard vehicle 0");
    }
    let deadline = Instant::now() + WAIT;
    while !heard.lock().expect("lock").contains(&(1, 191)) {
        assert!(Instant::now() < deadline, "the hook never heard vehicle 0");
        std::thread::sleep(Duration::from_millis(10));
    }
    bridge.stop();
    let summary = bridge.join().expect("clean stop");
    assert!(summary.radio.frames_sent >= 2, "{:?}", summary.radio);
    assert!(summary.radio.delivered >= 4, "{:?}", summary.radio);
}

#[test]
fn serve_prints_the_radio_ports_and_refuses_bad_radio_options() {
    let bin = env!("CARGO_BIN_EXE_sitl-bridge");
    let logs = std::env::temp_dir().join(format!("sitl-radio-serve-{}", std::process::id()));
    let out = std::process::Command::new(bin)
        .args(["serve", "--vehicles", "2", "--base-port", "0"])
        .args(["--gcs-udp", "127.0.0.1:14999", "--radio-latency-ms", "50"])
        .args(["--speedup", "20", "--duration", "1", "--logs"])
        .arg(&logs)
        .output()
        .expect("run sitl-bridge");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    for (i, line) in stdout.lines().take(2).enumerate() {
        assert!(line.starts_with(&format!("vehicle {i} ")), "{line}");
        assert!(line.contains(" radio tcp:127.0.0.1:"), "{line}");
    }
    assert!(
        stdout.contains("radio ground station udp:127.0.0.1:14999 from udp:127.0.0.1:"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&logs);

    let out = std::process::Command::new(bin)
        .args(["serve", "--radio-loss", "2"])
        .output()
        .expect("run sitl-bridge");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("2 is out of range; expected a probability, 0 ..= 1"),
        "{stderr}"
    );
    let out = std::process::Command::new(bin)
        .args(["serve", "--gcs-udp", "localhost"])
        .output()
        .expect("run sitl-bridge");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("`localhost` is not an address; expected IP:PORT or none"),
        "{stderr}"
    );
}

/// Reads the RF port until an array frame comes (bounded).
fn array_frame(rf: &mut TcpStream, decoder: &mut frontend::Decoder) -> ArrayFrame {
    let deadline = Instant::now() + WAIT;
    let mut buf = vec![0u8; 65536];
    loop {
        if let Some(Ok(frontend::Message::Array(f))) = decoder.next_message() {
            return f;
        }
        assert!(Instant::now() < deadline, "no array frame");
        if let Ok(n) = rf.read(&mut buf) {
            decoder.push(&buf[..n]);
        }
    }
}

fn ack(rf: &mut TcpStream, seq: u32, radio: u32) {
    let sent = LinkCounts {
        autopilot: 0,
        radio,
    };
    rf.write_all(&frontend::encode(&frontend::Message::Ack { seq, sent }))
        .expect("ack");
}

/// Lockstep over the radio: array frames count the radio frames written to
/// the companion's modem, and the world waits until it has read as many radio
/// frames as the companion's acknowledgement says it wrote.
#[test]
fn in_lockstep_array_frames_count_radio_frames_and_the_world_waits_for_them() {
    let world = World::new(&WorldConfig::new(2, Home::default(), airframe())).expect("world");
    let cfg = BridgeConfig {
        radio: RadioConfig::ephemeral(),
        ..BridgeConfig::new(
            EndpointConfig {
                bind: "127.0.0.1".parse().expect("address"),
                base_port: 0,
                vehicles: 2,
            },
            ClockMode::Lockstep,
        )
    };
    let bridge = Bridge::start(world, cfg).expect("bridge starts");
    let gate = bridge.gate();
    let mut c0 = Client::connect(bridge.radio_ports()[0]);
    let mut c1 = Client::connect(bridge.radio_ports()[1]);
    let mut rf = TcpStream::connect(bridge.rf_ports()[1]).expect("RF port");
    rf.set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let mut decoder = frontend::Decoder::new();

    // Vehicle 0 transmits; vehicle 1's next frames say one radio frame was
    // written to its modem once it was delivered, and it is there to read.
    c0.send(&heartbeat(1, 77));
    let mut f = array_frame(&mut rf, &mut decoder);
    assert!(f.lockstep);
    let mut frames = 0;
    while f.sent.radio == 0 {
        ack(&mut rf, f.seq, 0);
        f = array_frame(&mut rf, &mut decoder);
        frames += 1;
        assert!(frames < 50, "the radio frame never counted");
    }
    assert_eq!(f.sent.radio, 1);
    assert_eq!(c1.frames(1)[0].bytes, heartbeat(1, 77));

    // The companion says it wrote 2 radio frames; 1 has come: the world holds.
    c1.send(&heartbeat(2, 1));
    ack(&mut rf, f.seq, 2);
    let held = gate.steps_done();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        gate.steps_done(),
        held,
        "ran on before the radio frames came"
    );
    // Held at this frame's own step (400 Hz physics), not at a later frame's.
    assert_eq!(held + 1, (f.time_us as f64 / 2500.0).round() as u64);
    c1.send(&heartbeat(2, 2));
    assert!(
        gate.wait_done(held + 1, WAIT),
        "every radio frame in, yet the world did not go on"
    );
    drop(rf);
    bridge.stop();
    let summary = bridge.join().expect("clean stop");
    assert_eq!(summary.rf.ack_timeouts, 0);
    assert_eq!(summary.radio.frames_sent, 3);
}
