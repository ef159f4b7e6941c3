//! The RF feed over real TCP: array frames at the configured rate and size, the
//! physics of what they carry (direction and power of a beacon), lockstep on
//! acknowledgements and MAVLink counts, and bad input on the RF port.

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavType;
use nalgebra::{DMatrix, DVector};
use rf_model::frontend::{self, ArrayFrame, BeaconSettings, Decoder, LinkCounts, Message};
use rf_model::{ArrayGeometry, C64, Direction, IfcId};
use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig, BridgeSummary};
use sitl_bridge::net::endpoint::EndpointConfig;
use sitl_bridge::rf::{RfConfig, fspl_db};
use sitl_bridge::world::{Home, World, WorldConfig};

/// Home with yaw 0: every vehicle spawns facing north, so body = NED on the ground.
const HOME: Home = Home {
    lat_deg: -35.363261,
    lon_deg: 149.165230,
    alt_m: 584.0,
    yaw_deg: 0.0,
};

fn start(vehicles: usize, clock: ClockMode, ground: bool) -> Bridge {
    let world = World::new(&WorldConfig::new(vehicles, HOME, common::airframe())).expect("world");
    let mut rf = RfConfig::default();
    if !ground {
        rf.ground_reflection = None;
    }
    let cfg = BridgeConfig {
        rf,
        ..BridgeConfig::new(
            EndpointConfig {
                bind: "127.0.0.1".parse().expect("address"),
                base_port: 0,
                vehicles,
            },
            clock,
        )
    };
    Bridge::start(world, cfg).expect("bridge starts")
}

fn stop(bridge: Bridge) -> BridgeSummary {
    bridge.stop();
    bridge.join().expect("clean end")
}

/// A blocking RF front-end client, as a companion would be.
struct RfClient {
    stream: TcpStream,
    decoder: Decoder,
}

impl RfClient {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).expect("connect");
        stream
            .set_read_timeout(Some(Duration::from_millis(20)))
            .expect("timeout");
        stream.set_nodelay(true).expect("nodelay");
        Self {
            stream,
            decoder: Decoder::new(),
        }
    }

    fn send(&mut self, msg: &Message) {
        self.stream.write_all(&frontend::encode(msg)).expect("send");
    }

    fn ack(&mut self, seq: u32, sent: LinkCounts) {
        self.send(&Message::Ack { seq, sent });
    }

    /// The next array frame within `timeout`.
    fn frame(&mut self, timeout: Duration) -> Option<ArrayFrame> {
        let deadline = Instant::now() + timeout;
        let mut buf = vec![0u8; 65536];
        loop {
            match self.decoder.next_message() {
                Some(Ok(Message::Array(f))) => return Some(f),
                Some(other) => panic!("the bridge sent {other:?}"),
                None => {}
            }
            if Instant::now() >= deadline {
                return None;
            }
            match self.stream.read(&mut buf) {
                Ok(0) => return None,
                Ok(n) => self.decoder.push(&buf[..n]),
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => panic!("read: {e}"),
            }
        }
    }
}

fn covariance(f: &ArrayFrame) -> DMatrix<C64> {
    let x = f
        .samples
        .map(|c| C64::new(f64::from(c.re), f64::from(c.im)));
    &x * x.adjoint() / C64::new(x.ncols() as f64, 0.0)
}

/// |aᴴv|²/|a|² for the dominant eigenvector v of the frame's covariance.
fn alignment(f: &ArrayFrame, a: &DVector<C64>) -> f64 {
    let r = covariance(f);
    let mut v = DVector::from_element(r.nrows(), C64::new(1.0, 0.0));
    for _ in 0..300 {
        v = &r * &v;
        let n = v.norm();
        v /= C64::new(n, 0.0);
    }
    (a.adjoint() * &v)[0].norm_sqr() / a.norm_squared()
}

fn mean_power_dbm(f: &ArrayFrame) -> f64 {
    let s = &f.samples;
    let p = s.iter().map(|c| f64::from(c.norm_sqr())).sum::<f64>() / s.len() as f64;
    10.0 * p.log10()
}

#[test]
fn a_companion_gets_16_by_256_frames_at_50_hz_of_simulated_time() {
    let bridge = start(2, ClockMode::Lockstep, true);
    let mut rx = RfClient::connect(bridge.rf_ports()[1]);
    let mut last: Option<ArrayFrame> = None;
    for _ in 0..10 {
        let f = rx.frame(Duration::from_secs(10)).expect("a frame");
        assert_eq!(f.samples.shape(), (16, 256));
        assert!(f.lockstep);
        assert_eq!(f.sample_rate_hz, 2.0e6);
        assert_eq!(f.freq_hz, 2.4e9);
        if let Some(prev) = &last {
            assert_eq!(f.seq, prev.seq + 1);
            assert_eq!(f.time_us - prev.time_us, 20_000, "50 Hz of simulated time");
        }
        rx.ack(f.seq, LinkCounts::default());
        last = Some(f);
    }
    // Noise only (no beacon on): kTB + NF = −105 dBm per element (±0.3 dB
    // over 4096 samples).
    let p = mean_power_dbm(last.as_ref().expect("frames"));
    assert!((p + 105.0).abs() < 0.3, "{p} dBm");
    let summary = stop(bridge);
    assert!(summary.rf.frames_sent >= 10);
    assert_eq!(summary.rf.ack_timeouts, 0);
}

#[test]
fn a_beacon_set_on_one_vehicle_arrives_from_its_true_direction_with_ptx_minus_fspl() {
    let bridge = start(2, ClockMode::RealTime { speedup: 5.0 }, false);
    // Vehicle 0's companion turns its beacon on at 10 dBm, then leaves (the
    // setting stays, as in the hardware).
    let mut tx = RfClient::connect(bridge.rf_ports()[0]);
    tx.send(&Message::Beacon(BeaconSettings {
        ifc: IfcId::new(1, 0).expect("IFC 1.0"),
        enabled: true,
        power_dbm: 10.0,
    }));
    std::thread::sleep(Duration::from_millis(200));
    drop(tx);
    // Vehicle 1 spawns 5 m east of vehicle 0, both on the ground facing north:
    // vehicle 0 is on vehicle 1's left, az 270°, el 0.
    let mut rx = RfClient::connect(bridge.rf_ports()[1]);
    let array = ArrayGeometry::default_airframe();
    let a = array.steering(&Direction::new(270.0, 0.0));
    let want_dbm = 10.0 - fspl_db(5.0, array.wavelength_m());
    let mut checked = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while checked < 5 && Instant::now() < deadline {
        let f = rx.frame(Duration::from_secs(5)).expect("a frame");
        let p = mean_power_dbm(&f);
        if p < -100.0 {
            continue; // a frame from before the beacon came on
        }
        assert!(!f.lockstep);
        let fit = alignment(&f, &a);
        assert!(
            fit > 0.95,
            "dominant eigenvector vs the true direction: {fit}"
        );
        // The wrong side (az 90°) does not fit.
        let mirror = alignment(&f, &array.steering(&Direction::new(90.0, 0.0)));
        assert!(mirror < 0.5, "{mirror}");
        // −12 dBm … +0.02 dB of noise: within 1 dB of P_tx − FSPL (−64.0 dBm).
        assert!((p - want_dbm).abs() < 1.0, "{p} dBm vs {want_dbm} dBm");
        checked += 1;
    }
    assert_eq!(checked, 5, "frames carrying the beacon");
    let summary = stop(bridge);
    assert_eq!(summary.rf.messages_in, 1);
    assert_eq!(summary.rf.refused, 0);
}

#[test]
fn in_lockstep_the_world_waits_for_the_ack_and_the_companions_mavlink_frames() {
    let bridge = start(1, ClockMode::Lockstep, true);
    let gate = bridge.gate();
    let mut rx = RfClient::connect(bridge.rf_ports()[0]);
    let mut mav = common::Client::connect_as(bridge.ports()[0].companion, 1, 191);
    let f = rx.frame(Duration::from_secs(10)).expect("a frame");
    // The frame's step is not finished until the answer is in.
    let step_s = 1.0 / 400.0;
    let held = gate.steps_done();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(gate.steps_done(), held, "the world ran on without an ack");
    assert_eq!(
        held + 1,
        (f.time_us as f64 * 1e-6 / step_s).round() as u64,
        "held at the frame's step"
    );
    // The companion says it wrote 3 MAVLink frames before acking; only 1 has
    // been sent so far: the world keeps waiting.
    mav.send_heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    rx.ack(
        f.seq,
        LinkCounts {
            autopilot: 3,
            radio: 0,
        },
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        gate.steps_done(),
        held,
        "ran on before the companion's frames came"
    );
    mav.send_heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    mav.send_heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    assert!(
        gate.wait_done(held + 1, Duration::from_secs(5)),
        "all frames in, yet the world did not go on"
    );
    // The next frame comes 20 ms of simulated time later; unanswered, it holds
    // the world again.
    let g = rx.frame(Duration::from_secs(10)).expect("the next frame");
    assert_eq!(g.seq, f.seq + 1);
    assert_eq!(g.time_us - f.time_us, 20_000);
    // It counts what the bridge wrote to the companion port (heartbeats and
    // streams of the autopilot) since that connection opened.
    assert!(g.sent.autopilot >= f.sent.autopilot);
    std::thread::sleep(Duration::from_millis(200));
    let held2 = gate.steps_done();
    assert_eq!(held2 + 1, (g.time_us as f64 * 1e-6 / step_s).round() as u64);
    rx.ack(
        g.seq,
        LinkCounts {
            autopilot: 3,
            radio: 0,
        },
    );
    assert!(gate.wait_done(held2 + 1, Duration::from_secs(5)));
    // Without a client on the RF port nobody is waited for.
    drop(rx);
    assert!(
        gate.wait_done(held2 + 2000, Duration::from_secs(30)),
        "the world should free-run once the RF client left"
    );
    let summary = stop(bridge);
    assert_eq!(summary.rf.ack_timeouts, 0);
    assert_eq!(summary.rf.unexpected, 0);
}

#[test]
fn an_unanswered_frame_times_out_after_5_s_and_the_world_goes_on() {
    let bridge = start(1, ClockMode::Lockstep, true);
    let mut rx = RfClient::connect(bridge.rf_ports()[0]);
    let f = rx.frame(Duration::from_secs(10)).expect("a frame");
    let t0 = Instant::now();
    let g = rx
        .frame(Duration::from_secs(15))
        .expect("a frame after the timeout");
    let waited = t0.elapsed();
    assert_eq!(g.seq, f.seq + 1);
    // 5 s wall-clock timeout (the bound allows a slow machine).
    assert!(
        waited >= Duration::from_millis(4900) && waited < Duration::from_secs(9),
        "{waited:?}"
    );
    drop(rx);
    let summary = stop(bridge);
    assert!(summary.rf.ack_timeouts >= 1, "{:?}", summary.rf);
}

#[test]
fn garbage_and_cut_frames_on_the_rf_port_are_counted_not_fatal() {
    let bridge = start(1, ClockMode::RealTime { speedup: 5.0 }, true);
    let mut c = RfClient::connect(bridge.rf_ports()[0]);
    let beacon = frontend::encode(&Message::Beacon(BeaconSettings {
        ifc: IfcId::new(2, 1).expect("IFC 2.1"),
        enabled: true,
        power_dbm: 0.0,
    }));
    // Garbage, then half a frame followed by a whole one (the cut frame is
    // refused, the whole one after it is taken), then a frame with a flipped
    // checksum byte, then a beacon with an out-of-range power.
    c.stream
        .write_all(b"hello, this is not a frame")
        .expect("send");
    c.stream.write_all(&beacon[..14]).expect("send");
    c.stream.write_all(&beacon).expect("send");
    let mut bad = beacon.clone();
    let n = bad.len();
    bad[n - 1] ^= 0xFF;
    c.stream.write_all(&bad).expect("send");
    let mut loud = frontend::encode(&Message::Beacon(BeaconSettings {
        ifc: IfcId::new(2, 1).expect("IFC 2.1"),
        enabled: true,
        power_dbm: 99.0,
    }));
    let n = loud.len();
    let crc = crc32(&loud[..n - 4]);
    loud[n - 4..].copy_from_slice(&crc.to_le_bytes());
    c.stream.write_all(&loud).expect("send");
    // The port still serves this client…
    assert!(
        c.frame(Duration::from_secs(10)).is_some(),
        "frames after garbage"
    );
    // …and one that leaves in the middle of a frame, then the next client.
    c.stream.write_all(&beacon[..10]).expect("send");
    drop(c);
    std::thread::sleep(Duration::from_millis(200));
    let mut next = RfClient::connect(bridge.rf_ports()[0]);
    assert!(
        next.frame(Duration::from_secs(10)).is_some(),
        "the next client is served"
    );
    drop(next);
    std::thread::sleep(Duration::from_millis(200));
    let summary = stop(bridge);
    let rf = summary.rf;
    assert_eq!(rf.messages_in, 1, "{rf:?}");
    assert!(rf.refused >= 3, "cut, bad checksum, bad power: {rf:?}");
    assert!(rf.skipped_bytes >= 26, "{rf:?}");
    assert_eq!(rf.truncated, 1, "{rf:?}");
}

/// CRC-32 (IEEE), as the protocol's trailer.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn in_lockstep_an_undecodable_frame_from_the_companion_counts_as_read() {
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::MavResult;
    use sitl_bridge::net::frame::encode_v2_command_ack;

    let bridge = start(1, ClockMode::Lockstep, true);
    let gate = bridge.gate();
    let mut rx = RfClient::connect(bridge.rf_ports()[0]);
    let mut mav = common::Client::connect_as(bridge.ports()[0].companion, 1, 191);
    let f = rx.frame(Duration::from_secs(10)).expect("a frame");
    let held = gate.steps_done();
    // A heartbeat and a COMMAND_ACK for command 11 (good checksum, a command
    // id the dialect cannot hold): the companion wrote 2 frames.
    mav.send_heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 1,
    };
    mav.send_raw(&encode_v2_command_ack(
        header,
        11,
        MavResult::MAV_RESULT_ACCEPTED,
    ));
    rx.ack(
        f.seq,
        LinkCounts {
            autopilot: 2,
            radio: 0,
        },
    );
    // Well inside the 5 s timeout.
    assert!(
        gate.wait_done(held + 1, Duration::from_secs(2)),
        "the undecodable frame was not counted"
    );
    drop(rx);
    let summary = stop(bridge);
    assert_eq!(summary.rf.ack_timeouts, 0);
}
