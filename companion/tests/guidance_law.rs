//! The guidance law flown in a small closed loop: two GPS receivers with independent
//! constant biases, an exact array bearing and a free-space beacon, a follower whose
//! autopilot tracks the setpoint in its own (biased) GPS frame. Errors are measured
//! on the simulated truth, as a user of the formation would.

use companion::atcc::LeaderRelative;
use companion::guidance::frames::free_space_rx_dbm;
use companion::guidance::{
    DoaFix, FollowState, FsAction, Guidance, GuidanceConfig, GuidanceMode, LeaderTrack, Offset,
    OwnState, RelSource, Setpoint,
};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rf_model::Direction;
use rf_model::geo::{GeoPoint, LocalFrame};

const HOME: GeoPoint = GeoPoint {
    lat_deg: -35.363_261,
    lon_deg: 149.165_230,
    alt_m: 584.0,
};
const FRAME_DT_S: f64 = 0.02; // 50 Hz array frames
const SP_EVERY: usize = 2; // setpoints at 25 Hz
const ATCC_EVERY: usize = 10; // ATCC at 5 Hz
const RADIO_LATENCY_S: f64 = 0.04;
/// The leader's ATCC position is this old at its timestamp (its GPS/EKF pipeline).
const PIPELINE_LAG_S: f64 = 0.1;
const BEACON_DBM: f64 = 0.0;

/// Leader truth: north at 5 m/s for 12 s, then east at 5 m/s, 10 m up.
fn leader_truth(t: f64) -> (Vector3<f64>, Vector3<f64>, f64) {
    let turn = 12.0;
    if t < turn {
        (
            Vector3::new(5.0 * t, 0.0, -10.0),
            Vector3::new(5.0, 0.0, 0.0),
            0.0,
        )
    } else {
        (
            Vector3::new(5.0 * turn, 5.0 * (t - turn), -10.0),
            Vector3::new(0.0, 5.0, 0.0),
            90.0,
        )
    }
}

type Path = fn(f64) -> (Vector3<f64>, Vector3<f64>, f64);

fn desired(path: Path, t: f64, offset: &Offset) -> Vector3<f64> {
    let (l, _, yaw_deg) = path(t);
    l + Rotation3::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()) * offset.as_vector()
}

struct Run {
    /// Truth error follower − desired at t = 11 s (end of the north leg), m.
    err_north: Vector3<f64>,
    /// Largest truth error over the last 5 s of the east leg, and the last one, m.
    err_east_max_m: f64,
    err_east: Vector3<f64>,
    /// RMS of the truth error over 5–12 s and 16–24 s (steady flight), m.
    rms_m: f64,
    out: Vec<(f64, RelSource, FollowState)>,
}

/// Measurement noise on top of the constant GPS biases (all 1-σ).
#[derive(Clone, Copy)]
struct Noise {
    seed: u64,
    /// Per receiver and axis, white, a new draw at each 5 Hz GPS update, m.
    gps_m: f64,
    /// On the array's azimuth and elevation, per frame, degrees.
    doa_deg: f64,
    /// On the leader's received power (multipath, fading), per frame, dB.
    rssi_db: f64,
}

struct Gauss(ChaCha8Rng);

impl Gauss {
    /// A standard normal draw (Box–Muller).
    fn draw(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.0.random::<f64>();
        let u2: f64 = self.0.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    fn vec3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.draw(), self.draw(), self.draw()) * sigma
    }
}

/// Flies 24 s. `b_l`, `b_f`: the leader's and the follower's GPS biases (NED, m).
fn fly(cfg: GuidanceConfig, b_l: Vector3<f64>, b_f: Vector3<f64>, noise: Option<Noise>) -> Run {
    fly_path(leader_truth, cfg, b_l, b_f, noise)
}

/// Flies 24 s behind a leader on `path` (position, velocity, heading of time).
fn fly_path(
    path: Path,
    cfg: GuidanceConfig,
    b_l: Vector3<f64>,
    b_f: Vector3<f64>,
    noise: Option<Noise>,
) -> Run {
    let frame = LocalFrame::new(HOME);
    let mut g = Guidance::new(cfg);
    let mut rng = Gauss(ChaCha8Rng::seed_from_u64(noise.map_or(0, |n| n.seed)));
    let gps_sigma = noise.map_or(0.0, |n| n.gps_m);
    let (mut n_l, mut n_f) = (Vector3::zeros(), Vector3::zeros());
    // The follower starts 3 m off its place; its autopilot flies on its own GPS.
    let mut f_true = desired(path, 0.0, &cfg.offset) + Vector3::new(3.0, -2.0, 1.0);
    let mut yaw_rad = 0.0f64;
    let mut sp: Option<(Vector3<f64>, Vector3<f64>, f64)> = None;
    let mut inbox: Vec<(f64, LeaderTrack)> = Vec::new();
    let mut run = Run {
        err_north: Vector3::zeros(),
        err_east_max_m: 0.0,
        err_east: Vector3::zeros(),
        rms_m: 0.0,
        out: Vec::new(),
    };
    let (mut sq, mut n_sq) = (0.0, 0usize);
    let steps = (24.0 / FRAME_DT_S) as usize;
    for k in 0..=steps {
        let t = k as f64 * FRAME_DT_S;
        if k % ATCC_EVERY == 0 && gps_sigma > 0.0 {
            n_l = rng.vec3(gps_sigma);
            n_f = rng.vec3(gps_sigma);
        }
        let f_gps = f_true + b_f + n_f;
        let (l_true, l_vel, _) = path(t);
        // A forward-flying copter pitches nose down a little; the array rotates with it.
        let (roll, pitch) = (0.03, -0.08);
        let own = OwnState {
            pos: frame.geo_of(&f_gps),
            vel_ned_mps: l_vel,
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rad,
            time_s: t,
        };
        if k % ATCC_EVERY == 0 {
            let (l_then, v_then, yaw_then) = path(t - PIPELINE_LAG_S);
            inbox.push((
                t + RADIO_LATENCY_S,
                LeaderTrack {
                    pos: frame.geo_of(&(l_then + b_l + n_l)),
                    vel_ned_mps: v_then,
                    accel_ned_mss: None,
                    yaw_deg: yaw_then,
                    sender_time_s: t,
                    receive_time_s: t + RADIO_LATENCY_S,
                    beacon_power_dbm: BEACON_DBM,
                },
            ));
        }
        for (_, track) in inbox.iter().filter(|(at, _)| *at <= t + 1e-9) {
            g.on_atcc(track, t);
        }
        inbox.retain(|(at, _)| *at > t + 1e-9);
        // The bearing of the leader in the follower's body frame (exact, or noisy).
        let r_true = l_true - f_true;
        let body = Rotation3::from_euler_angles(roll, pitch, yaw_rad).inverse() * r_true;
        let mut dir = Direction::from_vector(&body);
        let mut power_dbm = free_space_rx_dbm(BEACON_DBM, r_true.norm(), 0.0, 2.4e9);
        if let Some(n) = noise {
            dir = Direction::new(
                dir.az_deg + n.doa_deg * rng.draw(),
                dir.el_deg + n.doa_deg * rng.draw(),
            );
            power_dbm += n.rssi_db * rng.draw();
        }
        let fix = DoaFix {
            dir,
            power_dbm,
            sinr_db: 20.0,
            time_s: t,
            sigma_deg: None,
        };
        g.on_doa(Some(fix), &own, t);
        if k % SP_EVERY == 0 {
            let o = g.update(&own, t);
            run.out.push((t, o.rel_source, o.state));
            if let Some(s) = o.setpoint {
                sp = Some((frame.ned_of(&s.pos), s.vel_ned_mps, s.yaw_deg.to_radians()));
            }
        }
        // Truth error at t, before the step.
        let err = f_true - desired(path, t, &cfg.offset);
        if (t - 11.0).abs() < 1e-9 {
            run.err_north = err;
        }
        if t >= 19.0 {
            run.err_east_max_m = run.err_east_max_m.max(err.norm());
            run.err_east = err;
        }
        // Steady flight only: the 90° turn at 12 s swings the desired place round and
        // takes the follower a few seconds, whatever the guidance.
        if (5.0..12.0).contains(&t) || t >= 16.0 {
            sq += err.norm_squared();
            n_sq += 1;
        }
        // The autopilot: position target moving with its velocity, P gain 2/s on
        // its own GPS estimate, yaw with a 0.3 s lag.
        if let Some((p, v, y)) = sp.as_mut() {
            f_true += (*v + 2.0 * (*p - f_gps)) * FRAME_DT_S;
            *p += *v * FRAME_DT_S;
            let dy = (*y - yaw_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            yaw_rad += dy * FRAME_DT_S / 0.3;
        }
    }
    run.rms_m = (sq / n_sq.max(1) as f64).sqrt();
    run
}

fn biases() -> (Vector3<f64>, Vector3<f64>) {
    // Independent biases of about 2 m each (what a non-RTK receiver carries for
    // minutes); their difference is 2.6 m horizontally.
    (Vector3::new(1.2, 1.5, -0.4), Vector3::new(-1.1, 0.4, 0.5))
}

fn config(mode: GuidanceMode, range_weight: f64) -> GuidanceConfig {
    GuidanceConfig {
        offset: Offset::new(-2.0, 2.0, 0.0),
        mode,
        range_weight,
        link_latency_s: PIPELINE_LAG_S,
        // This harness's receivers carry independent biases of about 2 m (above).
        gps_rel_sigma_m: 1.5,
        gps_rel_sigma_v_m: 1.5,
        // The law's own figures: the keep-out's widening has its own tests.
        separation_sigmas: 0.0,
        ..GuidanceConfig::default()
    }
}

#[test]
fn doa_aiding_cancels_the_gps_bias_difference() {
    let (b_l, b_f) = biases();
    // Exact bearing, exact beacon range (free space, RSSI weight 1).
    let doa = fly(config(GuidanceMode::Doa, 1.0), b_l, b_f, None);
    assert!(doa.err_north.norm() < 0.2, "north leg: {}", doa.err_north);
    assert!(doa.err_east_max_m < 0.2, "east leg: {}", doa.err_east_max_m);
    assert!(
        doa.out
            .iter()
            .rev()
            .take(50)
            .all(|o| o.1 == RelSource::Doa && o.2 == FollowState::Follow)
    );

    // gps-only sits off by the bias difference (the follower flies the leader's
    // GPS error and the negative of its own).
    let gps = fly(config(GuidanceMode::GpsOnly, 1.0), b_l, b_f, None);
    let diff = b_f - b_l;
    eprintln!(
        "truth offset error: doa north {:.3} m, east max {:.3} m; gps-only {:.3} m (bias difference {:.3} m)",
        doa.err_north.norm(),
        doa.err_east_max_m,
        gps.err_east.norm(),
        diff.norm()
    );
    assert!(
        (gps.err_north + diff).norm() < 0.1,
        "{} vs {}",
        gps.err_north,
        -diff
    );
    assert!(
        (gps.err_east + diff).norm() < 0.1,
        "{} vs {}",
        gps.err_east,
        -diff
    );
    assert!(gps.out.iter().all(|o| o.1 == RelSource::Gps));
}

#[test]
fn without_rssi_only_the_part_across_the_line_of_sight_cancels() {
    let (b_l, b_f) = biases();
    let d = b_l - b_f; // error of r_gps
    for w in [0.0, 0.5] {
        let run = fly(config(GuidanceMode::Doa, w), b_l, b_f, None);
        // North leg: the leader is at the preset bearing from the follower.
        let u = -Offset::new(-2.0, 2.0, 0.0).as_vector().normalize();
        let along = run.err_north.dot(&u);
        let across = (run.err_north - along * u).norm();
        // The range along u is w·|r| + (1 − w)·u·(r + d), so the follower ends where
        // r_true = r_des − (1 − w)(d·u)u: off by (1 − w)(d·u) along the line of sight
        // (towards the leader), and nothing across it.
        let expected = (1.0 - w) * d.dot(&u);
        assert!(across < 0.1, "w = {w}: across {across}");
        assert!(
            (along - expected).abs() < 0.1,
            "w = {w}: along {along}, expected {expected}"
        );
    }
}

#[test]
fn with_noisy_gps_bearing_and_rssi_doa_still_beats_gps_only() {
    let (b_l, b_f) = biases();
    let noise = Noise {
        seed: 7,
        gps_m: 0.3,
        doa_deg: 1.0,
        rssi_db: 1.0,
    };
    let gps = fly(config(GuidanceMode::GpsOnly, 0.5), b_l, b_f, Some(noise));
    let mut report = format!("gps-only RMS {:.3} m", gps.rms_m);
    for w in [0.5, 1.0] {
        let doa = fly(config(GuidanceMode::Doa, w), b_l, b_f, Some(noise));
        report += &format!(
            "; doa w={w} RMS {:.3} m ({:.2}×)",
            doa.rms_m,
            doa.rms_m / gps.rms_m
        );
        // Seed 7; bounds leave a margin of about 2× over the measured values.
        assert!(doa.rms_m < 0.7 * gps.rms_m, "w = {w}: {report}");
        if w == 1.0 {
            assert!(doa.rms_m < 0.3, "{report}");
        }
    }
    eprintln!("noisy run: {report}");
    // gps-only carries the whole bias difference (2.7 m) plus the white noise.
    assert!(gps.rms_m > 2.5, "{report}");
}

/// A circle of 20 m radius at 5 m/s, heading along the track (14.3°/s turn).
fn circle(t: f64) -> (Vector3<f64>, Vector3<f64>, f64) {
    let (r, v) = (20.0, 5.0);
    let a = v / r * t;
    (
        Vector3::new(r * a.sin(), r * (1.0 - a.cos()), -10.0),
        Vector3::new(v * a.cos(), v * a.sin(), 0.0),
        rf_model::geometry::wrap_deg_360(a.to_degrees()),
    )
}

#[test]
fn turn_rate_and_acceleration_feed_forward_in_a_turn() {
    let z = Vector3::zeros();
    let with = fly_path(circle, config(GuidanceMode::GpsOnly, 0.5), z, z, None);
    let without = fly_path(
        circle,
        GuidanceConfig {
            max_leader_accel_mss: 0.0,
            max_leader_yaw_rate_dps: 0.0,
            ..config(GuidanceMode::GpsOnly, 0.5)
        },
        z,
        z,
        None,
    );
    eprintln!(
        "circle: RMS {:.3} m with turn rate and acceleration, {:.3} m with velocity only",
        with.rms_m, without.rms_m
    );
    // Unbiased GPS: what is left is the lag of a 5 Hz ATCC and of the autopilot.
    assert!(with.rms_m < 0.1, "{}", with.rms_m);
    assert!(
        with.rms_m < 0.5 * without.rms_m,
        "{} vs {}",
        with.rms_m,
        without.rms_m
    );
}

fn track(t: f64, north_m: f64) -> LeaderTrack {
    let frame = LocalFrame::new(HOME);
    LeaderTrack {
        pos: frame.geo_of(&Vector3::new(north_m, 0.0, -10.0)),
        vel_ned_mps: Vector3::new(5.0, 0.0, 0.0),
        accel_ned_mss: None,
        yaw_deg: 0.0,
        sender_time_s: t,
        receive_time_s: t,
        beacon_power_dbm: 0.0,
    }
}

fn own_at(north_m: f64, t: f64) -> OwnState {
    OwnState {
        pos: LocalFrame::new(HOME).geo_of(&Vector3::new(north_m, 0.0, -10.0)),
        vel_ned_mps: Vector3::zeros(),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
        time_s: t,
    }
}

fn ned(sp: &Setpoint) -> Vector3<f64> {
    LocalFrame::new(HOME).ned_of(&sp.pos)
}

#[test]
fn the_leader_is_extrapolated_over_its_age_and_the_latency() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        link_latency_s: 0.1,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    // Stamped at 10.0 s at 50 m north, moving north at 5 m/s; used at 10.3 s:
    // 0.3 s old + 0.1 s latency = 2.0 m further on.
    g.on_atcc(&track(10.0, 50.0), 10.05);
    let out = g.update(&own_at(40.0, 10.3), 10.3);
    let sp = out.setpoint.expect("following");
    let p = ned(&sp);
    assert!(
        (p - Vector3::new(52.0 - 3.0, 0.0, -10.0)).norm() < 0.01,
        "{p}"
    );
    assert_eq!(sp.vel_ned_mps, Vector3::new(5.0, 0.0, 0.0));
    assert_eq!(sp.yaw_deg, 0.0);
    // est_offset_error: the follower at 40 m is 9 m short of 49 m.
    assert!(
        (out.est_offset_error_m - 9.0).abs() < 0.01,
        "{}",
        out.est_offset_error_m
    );

    // Without a shared clock the age runs from the receive time (10.05 s).
    let mut g = Guidance::new(GuidanceConfig {
        sender_clock_shared: false,
        ..cfg
    });
    let mut t = track(10.0, 50.0);
    t.receive_time_s = 10.05;
    g.on_atcc(&t, 10.05);
    let p = ned(&g
        .update(&own_at(40.0, 10.3), 10.3)
        .setpoint
        .expect("following"));
    assert!((p.x - (50.0 + 5.0 * 0.35 - 3.0)).abs() < 0.01, "{p}");

    // A wildly old stamp is extrapolated at most max_extrapolation_s (1 s).
    let mut g = Guidance::new(cfg);
    g.on_atcc(&track(0.0, 50.0), 2.5);
    let p = ned(&g
        .update(&own_at(40.0, 2.5), 2.5)
        .setpoint
        .expect("following"));
    assert!((p.x - (55.0 - 3.0)).abs() < 0.01, "{p}");
    assert!(g.counters().extrapolation_clamped >= 1);
}

#[test]
fn leader_loss_hold_then_rtl_once_then_resume() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        follow_timeout_s: 3.0,
        fs_timeout_s: 10.0,
        fs_action: FsAction::Rtl,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let idle = g.update(&own_at(0.0, 0.0), 0.0);
    assert_eq!((idle.state, idle.setpoint), (FollowState::Idle, None));

    let mut actions = Vec::new();
    let mut hold_sp = None;
    let mut states = Vec::new();
    for k in 0..=400 {
        let t = k as f64 * 0.1;
        // The leader is heard until 5.0 s, silent until 25.0 s, heard again after.
        if k % 2 == 0 && (t <= 5.0 + 1e-9 || t >= 25.0 - 1e-9) {
            g.on_atcc(&track(t, 5.0 * t), t);
        }
        // The follower drifts on at 1 m/s so the hold point is visible.
        let own = own_at(t, t);
        let out = g.update(&own, t);
        if let Some(a) = out.action {
            actions.push((t, a));
        }
        states.push((t, out.state));
        match out.state {
            FollowState::Hold if hold_sp.is_none() => {
                hold_sp = out.setpoint;
                assert!((t - 8.1).abs() < 1e-6, "hold began at {t}");
            }
            FollowState::Hold => {
                assert_eq!(out.setpoint, hold_sp, "the hold point stays put");
            }
            FollowState::Failsafe(a) => {
                assert_eq!(a, FsAction::Rtl);
                assert_eq!(out.setpoint, None, "RTL flies itself");
            }
            _ => {}
        }
    }
    let state_at = |t: f64| {
        states
            .iter()
            .find(|(s, _)| (s - t).abs() < 1e-6)
            .map(|s| s.1)
            .expect("sampled")
    };
    assert_eq!(state_at(4.0), FollowState::Follow);
    assert_eq!(state_at(8.0), FollowState::Follow);
    assert_eq!(state_at(8.1), FollowState::Hold);
    assert_eq!(state_at(18.0), FollowState::Hold);
    assert_eq!(state_at(18.1), FollowState::Failsafe(FsAction::Rtl));
    assert_eq!(state_at(24.9), FollowState::Failsafe(FsAction::Rtl));
    assert_eq!(state_at(25.0), FollowState::Follow);
    assert_eq!(state_at(40.0), FollowState::Follow);
    // One RTL request, on the edge.
    assert_eq!(actions.len(), 1, "{actions:?}");
    assert!((actions[0].0 - 18.1).abs() < 1e-6 && actions[0].1 == FsAction::Rtl);
    // The hold point is where the follower was when the hold began (8.1 m north),
    // with zero velocity.
    let hold = hold_sp.expect("held");
    assert!((ned(&hold) - Vector3::new(8.1, 0.0, -10.0)).norm() < 0.01);
    assert_eq!(hold.vel_ned_mps, Vector3::zeros());

    // A second loss asks again.
    for k in 401..=600 {
        let t = k as f64 * 0.1;
        if let Some(a) = g.update(&own_at(0.0, t), t).action {
            actions.push((t, a));
        }
    }
    assert_eq!(actions.len(), 2, "{actions:?}");
    assert!((actions[1].0 - 53.1).abs() < 1e-6, "{actions:?}");
}

fn fix_towards(r_ned: Vector3<f64>, t: f64) -> DoaFix {
    DoaFix {
        dir: Direction::from_vector(&r_ned),
        power_dbm: free_space_rx_dbm(0.0, r_ned.norm(), 0.0, 2.4e9),
        sinr_db: 15.0,
        time_s: t,
        sigma_deg: None,
    }
}

#[test]
fn the_array_alone_keeps_following_in_a_radio_outage() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        ..GuidanceConfig::default()
    };
    for mode in [GuidanceMode::Doa, GuidanceMode::GpsOnly] {
        let mut g = Guidance::new(GuidanceConfig { mode, ..cfg });
        let mut last = None;
        for k in 0..=320 {
            let t = k as f64 * 0.05;
            // Leader hovering 3 m north of the follower; radio only for 2 s.
            if t <= 2.0 && k % 4 == 0 {
                let mut tr = track(t, 3.0);
                tr.vel_ned_mps = Vector3::zeros();
                g.on_atcc(&tr, t);
            }
            let own = own_at(0.0, t);
            g.on_doa(Some(fix_towards(Vector3::new(3.0, 0.0, 0.0), t)), &own, t);
            if mode == GuidanceMode::Doa {
                // The range taken for the fix: the beacon's 3 m, with the radio or without.
                let r = g.fix_range_m().expect("fix used");
                assert!((r - 3.0).abs() < 1e-6, "t {t}: {r}");
            }
            last = Some(g.update(&own, t));
        }
        let out = last.expect("ran");
        match mode {
            GuidanceMode::Doa => {
                assert_eq!(out.state, FollowState::Follow);
                assert_eq!(out.rel_source, RelSource::Doa);
                let p = ned(&out.setpoint.expect("following"));
                // The leader at 3 m (from the bearing and the beacon), 3 m behind it.
                assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.05, "{p}");
            }
            GuidanceMode::GpsOnly => {
                // The array is ignored: 16 s − 2 s > FOLL_TIMEOUT + FOLL_FS_TIMEOUT.
                assert_eq!(out.state, FollowState::Failsafe(FsAction::Rtl));
            }
        }
    }
}

#[test]
fn bad_fixes_are_counted_not_flown() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        min_doa_sinr_db: 3.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let own = own_at(0.0, 1.0);
    let mut tr = track(1.0, 3.0);
    tr.vel_ned_mps = Vector3::zeros();
    g.on_atcc(&tr, 1.0);
    // A fix pointing south (a wrong source): 6 m from the GPS vector, over 3σ = 6 m?
    // GPS says 3 m north; the fix says 10 m south → 13 m off: refused.
    g.on_doa(
        Some(fix_towards(Vector3::new(-10.0, 0.0, 0.0), 1.0)),
        &own,
        1.0,
    );
    assert_eq!(g.counters().doa_outliers, 1);
    assert_eq!(g.fix_range_m(), None, "a refused fix has no range");
    let mut weak = fix_towards(Vector3::new(3.0, 0.5, 0.0), 1.02);
    weak.sinr_db = 1.0;
    g.on_doa(Some(weak), &own, 1.02);
    assert_eq!(g.counters().doa_low_sinr, 1);
    let mut nan = fix_towards(Vector3::new(3.0, 0.5, 0.0), 1.04);
    nan.power_dbm = f64::NAN;
    g.on_doa(Some(nan), &own, 1.04);
    assert_eq!(g.counters().doa_refused, 1);
    let out = g.update(&own, 1.05);
    assert_eq!(
        out.rel_source,
        RelSource::GpsFallback,
        "no fix was used, and the output says the array's were refused"
    );
    assert!((ned(&out.setpoint.expect("following")) - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.3);
    // Bad ATCC values are refused too.
    let mut bad = track(2.0, 3.0);
    bad.vel_ned_mps.x = f64::INFINITY;
    g.on_atcc(&bad, 2.0);
    let older = track(0.5, 3.0);
    g.on_atcc(&older, 2.0);
    assert_eq!(
        (g.counters().atcc_refused, g.counters().atcc_out_of_order),
        (1, 1)
    );
}

#[test]
fn a_climbing_follower_in_a_tight_lattice_keeps_its_setpoint_near_its_slot() {
    // `scale`'s rows: slots 2 m apart, FOLL_MIN_SEP 1.5 m, GPS σ widening the
    // keep-out to about 2.1 m. Every vehicle still climbing to its height (the
    // takeoff) when its companion takes over: the leader 3 m ahead and 1 m above
    // the slot, the row's neighbours 2 and 4 m left and right, the next row 3 m
    // behind, all climbing at 1 m/s, 3 m below their slots. The
    // neighbours' keep-outs touch the slot; the setpoint may move out of them by
    // a few decimetres, never metres (it jumped 5–17 m in `scale`, and two
    // vehicles passed at 0.14 m).
    let frame = LocalFrame::new(HOME);
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, -1.0),
        mode: GuidanceMode::GpsOnly,
        min_separation_m: 1.5,
        // The lattice is drawn as tight as the keep-outs without the autopilot's
        // tracking margin: with it no setpoint is clear of all, and which
        // compromise wins is not what this checks.
        separation_margin_m: 0.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::new(0.0, 0.0, -1.0);
    g.on_atcc(&tr, 1.0);
    let climbing = Vector3::new(0.0, 0.0, -1.0);
    let slot = Vector3::new(17.0, 0.0, -11.0);
    for (id, nb) in [
        (7, Vector3::new(17.0, -2.0, -8.0)),
        (8, Vector3::new(17.0, 2.0, -8.0)),
        (9, Vector3::new(14.0, 0.0, -8.0)),
        (10, Vector3::new(17.0, -4.0, -8.0)),
        (11, Vector3::new(17.0, 4.0, -8.0)),
        (12, Vector3::new(14.0, -2.0, -8.0)),
        (13, Vector3::new(14.0, 2.0, -8.0)),
    ] {
        g.on_neighbour(id, frame.geo_of(&nb), climbing, None, 1.0);
    }
    // Own: 2 m below the slot, climbing.
    let own = OwnState {
        pos: frame.geo_of(&Vector3::new(17.0, 0.0, -7.0)),
        vel_ned_mps: climbing,
        ..own_at(17.0, 1.0)
    };
    let p = ned(&g.update(&own, 1.0).setpoint.expect("following"));
    assert!((p - slot).norm() < 0.5, "setpoint {p}, slot {slot}");

    // Boxed in: neighbours all round the slot at 2 m, none of it resolvable. The
    // least bad setpoint is sent, but never more than one keep-out (≈ 2.1 m) from
    // the slot: the pushes of a crowd must not add up to a leap.
    let mut g = Guidance::new(GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        ..cfg
    });
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::zeros();
    g.on_atcc(&tr, 1.0);
    let slot = Vector3::new(17.0, 0.0, -10.0);
    let mut id = 20;
    for k in 0..8 {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        for dz in [-1.0, 0.0, 1.0] {
            let nb = slot + Vector3::new(2.0 * a.cos(), 2.0 * a.sin(), dz);
            g.on_neighbour(id, frame.geo_of(&nb), Vector3::zeros(), None, 1.0);
            id += 1;
        }
    }
    for dz in [-2.0, 2.0] {
        g.on_neighbour(
            id,
            frame.geo_of(&(slot + Vector3::new(0.0, 0.0, dz))),
            Vector3::zeros(),
            None,
            1.0,
        );
        id += 1;
    }
    let own = OwnState {
        pos: frame.geo_of(&Vector3::new(16.0, 0.5, -10.0)),
        ..own_at(16.0, 1.0)
    };
    let p = ned(&g.update(&own, 1.0).setpoint.expect("following"));
    assert!(
        (p - slot).norm() <= 2.3,
        "setpoint {p} leapt from the slot {slot}"
    );
    assert!(g.counters().separation_unresolved > 0);
}

#[test]
fn a_leader_does_not_move_for_its_own_follower() {
    // We follow our leader 3 m behind it; a vehicle 1.6 m behind our slot is
    // inside our 2 m keep-out. As a neighbour it pushes our setpoint away; as our
    // own follower (its ATCC names our code) it gives way, and we stay in our slot
    // — otherwise it would push us on, follow, and push again. Closer than half
    // the minimum separation even our follower moves us.
    let frame = LocalFrame::new(HOME);
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        min_separation_m: 2.0,
        ..GuidanceConfig::default()
    };
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::zeros();
    let slot = Vector3::new(17.0, 0.0, -10.0);
    let behind = Vector3::new(15.4, 0.0, -10.0);
    let setpoint = |g: &mut Guidance| {
        ned(&g
            .update(&own_at(17.0, 1.0), 1.0)
            .setpoint
            .expect("following"))
    };

    let mut g = Guidance::new(cfg);
    g.on_atcc(&tr, 1.0);
    g.on_neighbour(7, frame.geo_of(&behind), Vector3::zeros(), None, 1.0);
    let p = setpoint(&mut g);
    assert!((p - slot).norm() > 0.3, "a neighbour pushes: {p}");

    let mut g = Guidance::new(cfg);
    g.on_atcc(&tr, 1.0);
    g.on_follower(7, frame.geo_of(&behind), Vector3::zeros(), 1.0);
    let p = setpoint(&mut g);
    assert!((p - slot).norm() < 1e-3, "our follower gives way: {p}");
    assert_eq!(g.counters().separation_pushes, 0);

    let mut g = Guidance::new(cfg);
    g.on_atcc(&tr, 1.0);
    let close = Vector3::new(16.4, 0.0, -10.0);
    g.on_follower(7, frame.geo_of(&close), Vector3::zeros(), 1.0);
    let p = setpoint(&mut g);
    assert!(
        (p - close).norm() >= 1.0 - 1e-6,
        "the emergency bubble holds: {p}"
    );
}

/// Hovering 3 m behind a leader that the array sees where its GPS puts it, for
/// 2 s: a follower whose fused relative vector is fresh and consistent.
fn following_on_the_array(cfg: GuidanceConfig) -> Guidance {
    let mut g = Guidance::new(cfg);
    for k in 0..=40 {
        let t = k as f64 * 0.05;
        if k % 4 == 0 {
            let mut tr = track(t, 20.0);
            tr.vel_ned_mps = Vector3::zeros();
            g.on_atcc(&tr, t);
        }
        let own = own_at(17.0, t);
        g.on_doa(Some(fix_towards(Vector3::new(3.0, 0.0, 0.0), t)), &own, t);
        g.update(&own, t);
    }
    g
}

/// A follower 3 m behind its leader (at 20 m north, `following_on_the_array`) with
/// FOLL_MIN_SEP `min_separation_m`.
fn three_metres_behind(min_separation_m: f64) -> GuidanceConfig {
    GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        min_separation_m,
        ..GuidanceConfig::default()
    }
}

/// A vehicle's position from its leader as its array reports it: still, σ per axis.
fn array_report(pos_ned_m: Vector3<f64>, sigma_m: f64) -> LeaderRelative {
    LeaderRelative {
        pos_ned_m,
        vel_ned_mps: Vector3::zeros(),
        cov_ned_m2: Matrix3::from_diagonal_element(sigma_m.powi(2)),
        time_ms: 0,
    }
}

#[test]
fn siblings_are_kept_apart_by_their_arrays_not_by_their_gps() {
    // Two followers of one leader, 3 m behind it. The sibling's GPS and its array
    // disagree by 1.4 m (both receivers' private errors are 0.6 m per axis): the
    // guard must believe the arrays, which measure both from the same leader.
    let frame = LocalFrame::new(HOME);
    let cfg = three_metres_behind(1.5);
    let t = 2.0;
    let own = own_at(17.0, t);
    let slot = Vector3::new(17.0, 0.0, -10.0);
    let rel = |east_m: f64| array_report(Vector3::new(-3.0, east_m, 0.0), 0.1);
    let mut g = following_on_the_array(cfg);
    let mine = g.leader_relative(t).expect("flying on the array");
    assert!(
        (mine.pos_ned_m - Vector3::new(-3.0, 0.0, 0.0)).norm() < 0.05,
        "{mine:?}"
    );

    // Its GPS says 2.6 m east (outside 1.5 m + the GPS σ), its array 1.2 m.
    let gps = Vector3::new(17.0, 2.6, -10.0);
    g.on_sibling(7, frame.geo_of(&gps), Vector3::zeros(), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!(
        (p - slot).norm() < 1e-3,
        "by the GPS alone nobody is near: {p}"
    );
    g.on_neighbour_relative(7, rel(1.2), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    let truth = Vector3::new(17.0, 1.2, -10.0);
    assert!(
        (p - truth).norm() >= 1.5 && p.y < 0.0,
        "pushed west, clear of where the arrays put it: {p}"
    );
    assert!(g.counters().separation_relative > 0);

    // Its GPS says 1.2 m (inside 1.5 m + σ), its array 2.0 m: a slot 2 m away is
    // flown as drawn, not pushed by a GPS error.
    let mut g = following_on_the_array(cfg);
    let gps = Vector3::new(17.0, 1.2, -10.0);
    g.on_sibling(7, frame.geo_of(&gps), Vector3::zeros(), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!((p - slot).norm() > 0.3, "the GPS alone pushes: {p}");
    g.on_neighbour_relative(7, rel(2.0), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!((p - slot).norm() < 1e-3, "the arrays say 2 m: no push: {p}");

    // A vehicle that does not follow our leader is placed by its GPS, report or not.
    let mut g = following_on_the_array(cfg);
    g.on_neighbour(
        7,
        frame.geo_of(&Vector3::new(17.0, 2.6, -10.0)),
        Vector3::zeros(),
        None,
        t,
    );
    g.on_neighbour_relative(7, rel(1.2), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!((p - slot).norm() < 1e-3, "{p}");

    // A stale report (older than FOLL_DOA_AGE) falls back to the GPS.
    let mut g = following_on_the_array(cfg);
    g.on_sibling(
        7,
        frame.geo_of(&Vector3::new(17.0, 2.6, -10.0)),
        Vector3::zeros(),
        t,
    );
    g.on_neighbour_relative(7, rel(1.2), t - 1.0);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!((p - slot).norm() < 1e-3, "{p}");
}

#[test]
fn a_neighbouring_groups_follower_is_placed_through_the_formation_tree() {
    // Our leader (system 2, at 20 m north) follows system 9, 4 m west of it; a
    // follower of another group (system 7) follows 9 too. Its GPS says 2.6 m east
    // of our slot (clear of 1.5 m + σ); the arrays along the tree (ours to our
    // leader, our leader's to 9, its own to 9) say 1.2 m: believe the arrays.
    let frame = LocalFrame::new(HOME);
    let cfg = three_metres_behind(1.5);
    let t = 2.0;
    let own = own_at(17.0, t);
    let slot = Vector3::new(17.0, 0.0, -10.0);
    let top = Vector3::new(20.0, -4.0, -10.0);
    let report = |from_top: Vector3<f64>| array_report(from_top, 0.1);
    let cousin_truth = Vector3::new(17.0, 1.2, -10.0);
    let setup = |leader_follows: Option<u8>, cousin_follows: Option<u8>| {
        let mut g = following_on_the_array(cfg);
        g.on_leader_ids(2, leader_follows);
        g.on_neighbour(9, frame.geo_of(&top), Vector3::zeros(), None, t);
        g.on_neighbour_relative(2, report(Vector3::new(20.0, 0.0, -10.0) - top), t);
        g.on_neighbour(
            7,
            frame.geo_of(&Vector3::new(17.0, 2.6, -10.0)),
            Vector3::zeros(),
            cousin_follows,
            t,
        );
        g.on_neighbour_relative(7, report(cousin_truth - top), t);
        g
    };

    let mut g = setup(Some(9), Some(9));
    let out = g.update(&own, t);
    let p = ned(&out.setpoint.expect("following"));
    assert!(
        (p - cousin_truth).norm() >= 1.5 && p.y < 0.0,
        "pushed west, clear of where the arrays put it: {p}"
    );
    let shift = out.separation.expect("the guard moved the setpoint");
    assert_eq!(shift.by_sysid, Some(7), "{shift:?}");
    assert!(
        (shift.shift_m - (p - slot).norm()).abs() < 1e-6,
        "{shift:?}"
    );

    // Without the way up (whom our leader follows unknown) the chain is broken:
    // the GPS places it, clear of our slot.
    let mut g = setup(None, Some(9));
    let out = g.update(&own, t);
    let p = ned(&out.setpoint.expect("following"));
    assert!((p - slot).norm() < 1e-3, "{p}");
    assert_eq!(out.separation, None);
}

#[test]
fn our_followers_are_placed_by_their_arrays() {
    // Our follower's GPS says 3 m behind us; its array, 0.8 m: inside the
    // emergency bubble (half of 2 m), so we move.
    let frame = LocalFrame::new(HOME);
    let cfg = three_metres_behind(2.0);
    let t = 2.0;
    let own = own_at(17.0, t);
    let mut g = following_on_the_array(cfg);
    g.on_follower(
        9,
        frame.geo_of(&Vector3::new(14.0, 0.0, -10.0)),
        Vector3::zeros(),
        t,
    );
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!((p - Vector3::new(17.0, 0.0, -10.0)).norm() < 1e-3, "{p}");
    g.on_neighbour_relative(9, array_report(Vector3::new(-0.8, 0.0, 0.0), 0.05), t);
    let p = ned(&g.update(&own, t).setpoint.expect("following"));
    assert!(
        (p - Vector3::new(16.2, 0.0, -10.0)).norm() >= 1.0 - 1e-6,
        "out of its bubble: {p}"
    );
}

#[test]
fn a_follower_closing_faster_than_it_can_stop_is_held_back() {
    // The leader cruises north at 2 m/s, 3.1 m ahead; we catch up at 4.5 m/s on a
    // slot 2.5 m behind it. Closing at 2.3 m/s beyond the velocities' noise,
    // reacting (0.5 s) then braking at 2.5 m/s² we need 2.2 m to stop closing, and
    // the keep-out (2 m + the 0.1 m tracking margin) is 1.0 m away: the setpoint
    // asks for no closing (no nearer the leader than we are, no faster than it).
    let cfg = GuidanceConfig {
        offset: Offset::new(-2.5, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        min_separation_m: 2.0,
        separation_sigmas: 0.0,
        ..GuidanceConfig::default()
    };
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::new(2.0, 0.0, 0.0);
    let run = |own_vel_north: f64| {
        let mut g = Guidance::new(cfg);
        g.on_atcc(&tr, 1.0);
        let own = OwnState {
            vel_ned_mps: Vector3::new(own_vel_north, 0.0, 0.0),
            ..own_at(17.0, 1.0)
        };
        let out = g.update(&own, 1.0);
        (out, g.counters().separation_brakes)
    };
    let (out, brakes) = run(4.5);
    let sp = out.setpoint.expect("following");
    let p = ned(&sp);
    assert!((p.x - 17.0).abs() < 0.01, "held at our distance: {p}");
    assert!(
        sp.vel_ned_mps.x <= 2.0 + 1e-9,
        "no faster than the leader: {sp:?}"
    );
    // 2.3²/(2·1.0) = 2.6 m/s² would stop it at the keep-out: all the 2.5 there is.
    assert!(
        (sp.accel_ned_mss.x + 2.5).abs() < 1e-6,
        "braking fed forward: {sp:?}"
    );
    assert_eq!(brakes, 1);
    let shift = out.separation.expect("moved");
    assert_eq!(shift.by_sysid, None, "for the leader: {shift:?}");

    // Matching its speed, the slot is flown as drawn.
    let (out, brakes) = run(2.0);
    let p = ned(&out.setpoint.expect("following"));
    assert!(
        (p.x - (20.0 + 2.0 * cfg.link_latency_s - 2.5)).abs() < 0.01,
        "{p}"
    );
    assert_eq!(brakes, 0);
    assert_eq!(out.separation, None);
}

#[test]
fn setpoints_never_land_inside_the_minimum_separation() {
    let frame = LocalFrame::new(HOME);
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        min_separation_m: 1.0,
        // The geometry of the push alone (the widening by the GPS σ is tested in
        // the_keep_out_widens_with_the_gps_sigma).
        separation_sigmas: 0.0,
        separation_margin_m: 0.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::zeros();
    g.on_atcc(&tr, 1.0);
    // A neighbour hovering 0.4 m from where the follower wants to be (17 m north).
    let nb = Vector3::new(17.0, 0.4, -10.0);
    g.on_neighbour(7, frame.geo_of(&nb), Vector3::zeros(), None, 1.0);
    let out = g.update(&own_at(10.0, 1.0), 1.0);
    let p = ned(&out.setpoint.expect("following"));
    let d = (p - nb).norm();
    assert!((1.0..1.001).contains(&d), "{d} m from the neighbour: {p}");
    // Moved radially: straight away from the neighbour (to the left, y < 0).
    assert!((p - Vector3::new(17.0, -0.6, -10.0)).norm() < 1e-3, "{p}");
    assert_eq!(g.counters().separation_pushes, 1);

    // An offset shorter than the minimum separation is pushed out from the leader.
    let mut g = Guidance::new(GuidanceConfig {
        offset: Offset::new(-0.5, 0.0, 0.0),
        ..cfg
    });
    g.on_atcc(&tr, 1.0);
    let p = ned(&g
        .update(&own_at(10.0, 1.0), 1.0)
        .setpoint
        .expect("following"));
    assert!(
        ((p - Vector3::new(20.0, 0.0, -10.0)).norm() - 1.0).abs() < 1e-3,
        "{p}"
    );

    // Two neighbours 1.2 m apart straddling the desired point: a point clear of both
    // is found (never inside either's 1 m).
    let mut g = Guidance::new(cfg);
    g.on_atcc(&tr, 1.0);
    let a = Vector3::new(17.0, -0.6, -10.0);
    let b = Vector3::new(17.0, 0.6, -10.0);
    g.on_neighbour(7, frame.geo_of(&a), Vector3::zeros(), None, 1.0);
    g.on_neighbour(8, frame.geo_of(&b), Vector3::zeros(), None, 1.0);
    let p = ned(&g
        .update(&own_at(10.0, 1.0), 1.0)
        .setpoint
        .expect("following"));
    assert!((p - a).norm() >= 1.0 && (p - b).norm() >= 1.0, "{p}");
    assert_eq!(g.counters().separation_unresolved, 0);

    // Neighbours are forgotten after neighbour_timeout_s: no push any more.
    let mut g = Guidance::new(cfg);
    g.on_neighbour(7, frame.geo_of(&nb), Vector3::zeros(), None, 1.0);
    let mut tr2 = track(5.0, 20.0);
    tr2.vel_ned_mps = Vector3::zeros();
    g.on_atcc(&tr2, 5.0);
    let p = ned(&g
        .update(&own_at(10.0, 5.0), 5.0)
        .setpoint
        .expect("following"));
    assert!((p - Vector3::new(17.0, 0.0, -10.0)).norm() < 1e-3, "{p}");
}

#[test]
fn config_changes_act_at_once_and_reset_forgets_the_leader() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        // The follower sits 10 m behind the leader and is sent past it below: the
        // separation guard (tested on its own) is not what this is about.
        min_separation_m: 0.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::zeros();
    tr.yaw_deg = 90.0; // leader heading east
    g.on_atcc(&tr, 1.0);
    let p = ned(&g
        .update(&own_at(10.0, 1.0), 1.0)
        .setpoint
        .expect("following"));
    // 3 m behind an east-heading leader is 3 m west of it.
    assert!((p - Vector3::new(20.0, -3.0, -10.0)).norm() < 1e-3, "{p}");
    g.set_config(GuidanceConfig {
        offset: Offset::from_preset(2.0, 90.0, 0.0),
        ..cfg
    });
    // Leader seen at az 90° (to the right of its heading) from 2 m: the follower is
    // 2 m to its left, i.e. north of it.
    let p = ned(&g
        .update(&own_at(10.0, 1.1), 1.1)
        .setpoint
        .expect("following"));
    assert!((p - Vector3::new(22.0, 0.0, -10.0)).norm() < 1e-3, "{p}");
    g.reset_leader();
    let out = g.update(&own_at(10.0, 1.2), 1.2);
    assert_eq!((out.state, out.setpoint), (FollowState::Idle, None));
}

#[test]
fn a_bearing_is_rotated_with_the_attitude_of_its_frame_time() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        range_weight: 1.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(1.0, 3.0);
    tr.vel_ned_mps = Vector3::zeros();
    g.on_atcc(&tr, 1.0);
    // Heading north at 1.0 s, yawed to east by 1.1 s (a fast turn).
    let north = own_at(0.0, 1.0);
    g.update(&north, 1.0);
    let east = OwnState {
        yaw_rad: 90f64.to_radians(),
        time_s: 1.1,
        ..north
    };
    // The frame of 1.0 s saw the leader dead ahead: that was north, not east.
    let fix = DoaFix {
        dir: Direction::new(0.0, 0.0),
        power_dbm: free_space_rx_dbm(0.0, 3.0, 0.0, 2.4e9),
        sinr_db: 20.0,
        time_s: 1.0,
        sigma_deg: None,
    };
    g.on_doa(Some(fix), &east, 1.1);
    let out = g.update(&east, 1.1);
    assert_eq!(out.rel_source, RelSource::Doa);
    // Leader 3 m north, follower wanted 3 m behind it: right where it is.
    let p = ned(&out.setpoint.expect("following"));
    assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.01, "{p}");
    // And halfway through the turn (1.05 s) the attitude is interpolated: a bearing of
    // −45° in the body (yaw 45°) is north too.
    let mut g = Guidance::new(cfg);
    g.on_atcc(&tr, 1.0);
    g.update(&north, 1.0);
    let half = DoaFix {
        dir: Direction::new(-45.0, 0.0),
        time_s: 1.05,
        ..fix
    };
    g.on_doa(Some(half), &east, 1.1);
    let p = ned(&g.update(&east, 1.1).setpoint.expect("following"));
    assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.01, "{p}");
}

#[test]
fn a_bearing_jump_is_refused_until_it_persists() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        range_weight: 1.0,
        doa_gate_deg: 15.0,
        doa_gate_frames: 25,
        // A GPS loose enough for the other source to pass the chi-square gate: the
        // bearing gate is what refuses it here.
        gps_rel_sigma_m: 2.0,
        gps_rel_sigma_v_m: 2.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(0.0, 3.0);
    tr.vel_ned_mps = Vector3::zeros();
    let own = |t: f64| own_at(0.0, t);
    let leader = Vector3::new(3.0, 0.0, 0.0);
    // 1 s of good fixes: the leader 3 m north.
    let mut k = 0;
    let mut t = 0.0;
    while t < 1.0 {
        if k % 10 == 0 {
            g.on_atcc(&TrackAt(tr).at(t), t);
        }
        g.on_doa(Some(fix_towards(leader, t)), &own(t), t);
        k += 1;
        t = k as f64 * 0.02;
    }
    // Another source 60° off, 3 m away: inside the GPS gate (3 m from r_gps), but
    // off the filtered bearing. 24 frames of it change nothing.
    let wrong = Vector3::new(1.5, 2.598, 0.0);
    for _ in 0..24 {
        g.on_doa(Some(fix_towards(wrong, t)), &own(t), t);
        k += 1;
        t = k as f64 * 0.02;
    }
    assert_eq!(g.counters().doa_outliers, 24);
    let out = g.update(&own(t), t);
    assert_eq!(out.rel_source, RelSource::Doa);
    let p = ned(&out.setpoint.expect("following"));
    assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 0.01, "{p}");
    // The 25th in a row restarts the filter on it (the GPS gate still passes it).
    g.on_doa(Some(fix_towards(wrong, t)), &own(t), t);
    assert_eq!(g.counters().doa_restarts, 1);
    let p = ned(&g.update(&own(t), t).setpoint.expect("following"));
    assert!(
        (p - (wrong - Vector3::new(3.0, 0.0, 0.0) + Vector3::new(0.0, 0.0, -10.0))).norm() < 0.01,
        "{p}"
    );
}

/// A hovering leader's track re-stamped at time `t`.
struct TrackAt(LeaderTrack);

impl TrackAt {
    fn at(&self, t: f64) -> LeaderTrack {
        LeaderTrack {
            sender_time_s: t,
            receive_time_s: t,
            ..self.0
        }
    }
}

#[test]
fn the_leaders_measured_acceleration_is_fed_forward_and_extrapolated_with() {
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        link_latency_s: 0.1,
        accel_ff_deadband_mss: 0.0,
        ..GuidanceConfig::default()
    };
    // Braking at 2.5 m/s² (and sinking at 0.5 m/s²) while flying north at 5 m/s.
    let a = Vector3::new(-2.5, 0.0, 0.5);
    for mode in [GuidanceMode::Doa, GuidanceMode::GpsOnly] {
        let mut g = Guidance::new(GuidanceConfig { mode, ..cfg });
        let mut tr = track(10.0, 50.0);
        tr.accel_ned_mss = Some(a);
        g.on_atcc(&tr, 10.05);
        let sp = g
            .update(&own_at(46.0, 10.3), 10.3)
            .setpoint
            .expect("following");
        // The same law in both modes: 0.4 s carried with the acceleration,
        // 50 + 5·0.4 − ½·2.5·0.4² = 51.8 m, velocity 5 − 2.5·0.4 = 4 m/s.
        let p = ned(&sp);
        assert!(
            (p - Vector3::new(51.8 - 3.0, 0.0, -10.0 + 0.04)).norm() < 0.01,
            "{mode:?}: {p}"
        );
        assert!(
            (sp.vel_ned_mps - Vector3::new(4.0, 0.0, 0.2)).norm() < 1e-9,
            "{mode:?}: {}",
            sp.vel_ned_mps
        );
        assert!(
            (sp.accel_ned_mss - a).norm() < 1e-9,
            "{mode:?}: {}",
            sp.accel_ned_mss
        );
    }

    // Bounded by max_leader_accel_mss; off with accel_feed_forward = false.
    let mut g = Guidance::new(GuidanceConfig {
        max_leader_accel_mss: 1.0,
        ..cfg
    });
    let mut tr = track(10.0, 50.0);
    tr.accel_ned_mss = Some(Vector3::new(-4.0, 3.0, 0.0));
    g.on_atcc(&tr, 10.05);
    let sp = g
        .update(&own_at(46.0, 10.3), 10.3)
        .setpoint
        .expect("following");
    assert!((sp.accel_ned_mss - Vector3::new(-0.8, 0.6, 0.0)).norm() < 1e-9);
    let mut g = Guidance::new(GuidanceConfig {
        accel_feed_forward: false,
        ..cfg
    });
    g.on_atcc(&tr, 10.05);
    let sp = g
        .update(&own_at(46.0, 10.3), 10.3)
        .setpoint
        .expect("following");
    assert_eq!(sp.accel_ned_mss, Vector3::zeros());

    // The deadband (default 1 m/s² horizontally) is taken off: 2.5 → 1.5 m/s²,
    // and a leader holding against gusts (0.8 m/s²) feeds nothing forward. The
    // extrapolation keeps the whole acceleration.
    for (a_x, want_x) in [(-2.5, -1.5), (-0.8, 0.0)] {
        let mut g = Guidance::new(GuidanceConfig {
            accel_ff_deadband_mss: 1.0,
            ..cfg
        });
        let mut tr = track(10.0, 50.0);
        tr.accel_ned_mss = Some(Vector3::new(a_x, 0.0, 0.0));
        g.on_atcc(&tr, 10.05);
        let sp = g
            .update(&own_at(46.0, 10.3), 10.3)
            .setpoint
            .expect("following");
        assert!(
            (sp.accel_ned_mss.x - want_x).abs() < 1e-9,
            "{a_x}: {}",
            sp.accel_ned_mss
        );
        assert!((sp.vel_ned_mps.x - (5.0 + a_x * 0.4)).abs() < 1e-9);
    }

    // An ATCC without `acc`: velocities differenced for the extrapolation only
    // (too noisy to fly on), no feed-forward.
    let mut g = Guidance::new(cfg);
    g.on_atcc(&track(10.0, 50.0), 10.0);
    let mut tr = track(10.1, 50.5);
    tr.vel_ned_mps = Vector3::new(4.75, 0.0, 0.0);
    g.on_atcc(&tr, 10.1);
    let sp = g
        .update(&own_at(46.0, 10.3), 10.3)
        .setpoint
        .expect("following");
    assert_eq!(sp.accel_ned_mss, Vector3::zeros());
    assert!((sp.vel_ned_mps.x - (4.75 - 2.5 * 0.3)).abs() < 1e-9);

    // An ATCC with a non-finite acceleration is refused whole.
    let mut g = Guidance::new(cfg);
    let mut tr = track(10.0, 50.0);
    tr.accel_ned_mss = Some(Vector3::new(f64::NAN, 0.0, 0.0));
    g.on_atcc(&tr, 10.05);
    assert_eq!(g.counters().atcc_refused, 1);
    assert!(g.leader().is_none());
}

#[test]
fn turning_with_a_measured_acceleration_feeds_the_centripetal_term_of_the_offset() {
    // Leader heading east and turning at 30°/s (differenced from two ATCCs);
    // the follower's place 3 m behind swings round with it.
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        link_latency_s: 0.0,
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(10.0, 50.0);
    tr.vel_ned_mps = Vector3::zeros();
    tr.accel_ned_mss = Some(Vector3::zeros());
    tr.yaw_deg = 87.0;
    g.on_atcc(&tr, 10.0);
    tr.sender_time_s = 10.1;
    tr.receive_time_s = 10.1;
    tr.yaw_deg = 90.0;
    g.on_atcc(&tr, 10.1);
    let sp = g
        .update(&own_at(50.0, 10.1), 10.1)
        .setpoint
        .expect("following");
    // Offset in NED (0, −3, 0); ω = 30°/s: centripetal −ω²·offset = (0, 3ω², 0),
    // towards the leader.
    let w = 30f64.to_radians();
    assert!(
        (sp.accel_ned_mss - Vector3::new(0.0, 3.0 * w * w, 0.0)).norm() < 1e-6,
        "{}",
        sp.accel_ned_mss
    );
}

/// Forward acceleration of a stop and go at 2.7 m/s², ramped at 5.4 m/s³: brake
/// from 2 m/s at 3 s, hover, accelerate back to 2 m/s from 7 s.
fn stop_and_go_accel_mss(t: f64) -> f64 {
    let (a, ramp_s, hold_s) = (2.7, 0.5, (2.0 - 2.7 * 0.5) / 2.7);
    let pulse = |t0: f64| {
        let x = t - t0;
        if !(0.0..2.0 * ramp_s + hold_s).contains(&x) {
            0.0
        } else if x < ramp_s {
            a * x / ramp_s
        } else if x < ramp_s + hold_s {
            a
        } else {
            a * (2.0 * ramp_s + hold_s - x) / ramp_s
        }
    };
    pulse(7.0) - pulse(3.0)
}

#[test]
fn the_own_acceleration_is_estimated_through_a_stop_and_go() {
    use companion::guidance::AccelEstimator;
    const G: f64 = 9.806_65;
    const DT: f64 = 0.02; // GLOBAL_POSITION_INT and ATTITUDE at 50 Hz
    let mut rng = Gauss(ChaCha8Rng::seed_from_u64(11));
    for heading_deg in [0.0f64, 120.0] {
        let yaw = heading_deg.to_radians();
        let fwd = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        // A 2 m/s headwind; the airframe's drag per kg: 0.075 s⁻¹ linear, 0.015 m⁻¹
        // quadratic (the default airframe's 0.15 N·s/m and 0.03 N·s²/m² on 2 kg).
        let wind: f64 = -2.0;
        let mut est = AccelEstimator::new();
        let mut v: f64 = 2.0;
        let (mut sq, mut n, mut worst, mut worst_diff) = (0.0, 0, 0.0f64, 0.0f64);
        let mut v_prev_q: Option<f64> = None;
        for k in 0..=(12.0 / DT) as usize {
            let t = k as f64 * DT;
            let a = stop_and_go_accel_mss(t);
            let air = v - wind;
            let drag = -0.075 * air - 0.015 * air.abs() * air;
            // The autopilot tilts for the thrust that gives `a` against the drag;
            // its attitude estimate carries 0.1° of noise.
            let pitch = -((a - drag) / G).atan() + 0.1f64.to_radians() * rng.draw();
            let roll = 0.1f64.to_radians() * rng.draw();
            // GLOBAL_POSITION_INT carries cm/s.
            let v_q = (v * 100.0).round() / 100.0;
            est.update(t, fwd * v_q, roll, pitch, yaw);
            if t >= 2.0 {
                let e = est.accel_ned_mss().expect("settled") - fwd * a;
                sq += e.norm_squared();
                worst = worst.max(e.norm());
                n += 1;
                // What differencing the reported velocity at 50 Hz would give.
                if let Some(p) = v_prev_q {
                    worst_diff = worst_diff.max(((v_q - p) / DT - a).abs());
                }
            } else if t < 1.0 {
                assert!(est.accel_ned_mss().is_none(), "settling at {t}");
            }
            v_prev_q = Some(v_q);
            v += a * DT;
        }
        let rms = (sq / n as f64).sqrt();
        eprintln!(
            "stop and go at heading {heading_deg}°: acceleration error RMS {rms:.3} m/s², \
             worst {worst:.3} m/s² (differenced velocity at 50 Hz: worst {worst_diff:.3} m/s²)"
        );
        // Seed 11; bounds about 1.5× the measured errors.
        assert!(rms < 0.15, "RMS {rms}");
        assert!(worst < 0.4, "worst {worst}");
        assert!(
            worst < 0.7 * worst_diff,
            "{worst} vs differenced {worst_diff}"
        );
    }
    // A gap restarts it: nothing is given out until it has settled again.
    let mut est = AccelEstimator::new();
    for k in 0..100 {
        est.update(k as f64 * DT, Vector3::zeros(), 0.0, 0.0, 0.0);
    }
    assert!(est.accel_ned_mss().is_some());
    est.update(10.0, Vector3::zeros(), 0.0, 0.0, 0.0);
    assert!(est.accel_ned_mss().is_none());
    est.update(10.02, Vector3::new(f64::NAN, 0.0, 0.0), 0.0, 0.0, 0.0);
    assert!(est.accel_ned_mss().is_none());
}

#[test]
fn a_wrong_bearing_with_a_consistent_gps_is_refused_and_gps_flown() {
    // Hovering leader 3 m north; both GPS right. The array reports it 140° off
    // (a mirror, another source) at the right range: 5.6 m from the GPS vector,
    // which a fixed 3σ·2 m gate let through. The chi-square gate on the
    // covariances refuses it; the law flies the GPS vector and says so.
    let cfg = GuidanceConfig {
        offset: Offset::new(-3.0, 0.0, 0.0),
        ..GuidanceConfig::default()
    };
    let mut g = Guidance::new(cfg);
    let mut tr = track(0.0, 3.0);
    tr.vel_ned_mps = Vector3::zeros();
    let own = |t: f64| own_at(0.0, t);
    let wrong =
        Rotation3::from_euler_angles(0.0, 0.0, 140f64.to_radians()) * Vector3::new(3.0, 0.0, 0.0);
    let mut outs = Vec::new();
    for k in 0..150 {
        let t = k as f64 * 0.02;
        if k % 5 == 0 {
            g.on_atcc(&TrackAt(tr).at(t), t);
        }
        g.on_doa(Some(fix_towards(wrong, t)), &own(t), t);
        if k % 2 == 0 {
            outs.push(g.update(&own(t), t));
        }
    }
    assert_eq!(g.counters().doa_accepted, 0, "{:?}", g.counters());
    assert_eq!(g.counters().doa_outliers, 150);
    for o in &outs {
        assert_eq!(o.rel_source, RelSource::GpsFallback);
        let p = ned(&o.setpoint.expect("following"));
        assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-3, "{p}");
    }
    assert_eq!(RelSource::GpsFallback.name(), "gps-fallback");

    // A bearing 25° off (1.3 m across the line of sight at 3 m: 1.3σ of the
    // GPS, inside the gate) held for seconds: the running innovation mean stays
    // under the gate and the array is used (a GPS that far off is plausible)...
    let slight =
        Rotation3::from_euler_angles(0.0, 0.0, 25f64.to_radians()) * Vector3::new(3.0, 0.0, 0.0);
    let mut g = Guidance::new(cfg);
    let mut last = None;
    for k in 0..150 {
        let t = k as f64 * 0.02;
        if k % 5 == 0 {
            g.on_atcc(&TrackAt(tr).at(t), t);
        }
        g.on_doa(Some(fix_towards(slight, t)), &own(t), t);
        last = Some(g.update(&own(t), t));
    }
    let o = last.unwrap();
    assert_eq!(o.rel_source, RelSource::Doa);
    // ... but a bearing that keeps disagreeing beyond the gate (80°: 2.95 m
    // across, 2.5 m short along the line of sight; d² ≈ 14) is dropped as a
    // whole: GPS only, no remembered correction.
    let far =
        Rotation3::from_euler_angles(0.0, 0.0, 80f64.to_radians()) * Vector3::new(3.0, 0.0, 0.0);
    for k in 150..400 {
        let t = k as f64 * 0.02;
        if k % 5 == 0 {
            g.on_atcc(&TrackAt(tr).at(t), t);
        }
        g.on_doa(Some(fix_towards(far, t)), &own(t), t);
        last = Some(g.update(&own(t), t));
    }
    let o = last.unwrap();
    assert_eq!(o.rel_source, RelSource::GpsFallback, "{:?}", g.counters());
    let p = ned(&o.setpoint.expect("following"));
    assert!((p - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-3, "{p}");
    // The running mean went over the gate: the correction is forgotten too.
    assert_eq!(g.doa_correction_ned_m(8.0), Vector3::zeros());
}

#[test]
fn a_good_bearing_improves_on_noisy_gps_at_the_default_sigma() {
    // Receivers as the SITL's default GPS (relative error ≈ 0.6 m per axis: a
    // 0.8 m bias difference plus 0.3 m white noise each), bearing noise 1°, RSSI
    // noise 1 dB (seed 7): the gate keeps the good fixes, and the fusion beats
    // gps-only by far.
    let b_l = Vector3::new(0.3, 0.4, -0.2);
    let b_f = Vector3::new(-0.2, -0.2, 0.3);
    let noise = Noise {
        seed: 7,
        gps_m: 0.3,
        doa_deg: 1.0,
        rssi_db: 1.0,
    };
    let cfg = |mode| GuidanceConfig {
        offset: Offset::new(-2.0, 2.0, 0.0),
        mode,
        link_latency_s: PIPELINE_LAG_S,
        ..GuidanceConfig::default()
    };
    let gps = fly(cfg(GuidanceMode::GpsOnly), b_l, b_f, Some(noise));
    let doa = fly(cfg(GuidanceMode::Doa), b_l, b_f, Some(noise));
    let used = doa.out.iter().filter(|o| o.1 == RelSource::Doa).count();
    eprintln!(
        "default sigma: gps-only RMS {:.3} m, fused {:.3} m ({:.2}x), DoA used in {used} of {} setpoints",
        gps.rms_m,
        doa.rms_m,
        doa.rms_m / gps.rms_m,
        doa.out.len()
    );
    // Seed 7; measured 0.2x; the bound leaves 2x.
    assert!(
        doa.rms_m < 0.5 * gps.rms_m,
        "{} vs {}",
        doa.rms_m,
        gps.rms_m
    );
    assert!(used * 10 > doa.out.len() * 9, "{used} of {}", doa.out.len());
}

#[test]
fn the_keep_out_widens_with_the_gps_sigma() {
    // A neighbour known by GPS only, 1.8 m from where the follower wants to be;
    // min separation 1.5 m. Its position relative to ours is off by both
    // receivers' errors: the keep-out is 1.5 m + 1σ (separation_sigmas) along the
    // line between us.
    let frame = LocalFrame::new(HOME);
    let mut tr = track(1.0, 20.0);
    tr.vel_ned_mps = Vector3::zeros();
    let nb = Vector3::new(12.0, 1.8, -10.0);
    let push = |sigma: f64, rtk: bool| {
        let mut g = Guidance::new(GuidanceConfig {
            // The slot 8 m behind the leader, clear of it.
            offset: Offset::new(-8.0, 0.0, 0.0),
            mode: GuidanceMode::GpsOnly,
            min_separation_m: 1.5,
            // The widening by σ alone (the tracking margin adds to every keep-out).
            separation_margin_m: 0.0,
            position_sigma_m: sigma,
            ..GuidanceConfig::default()
        });
        if rtk {
            g.on_gps_fix(6);
        }
        g.on_atcc(&tr, 1.0);
        g.on_neighbour(7, frame.geo_of(&nb), Vector3::zeros(), None, 1.0);
        let p = ned(&g
            .update(&own_at(11.0, 1.0), 1.0)
            .setpoint
            .expect("following"));
        (p - nb).norm()
    };
    let d0 = push(0.0, false);
    let d06 = push(0.6, false);
    let d1 = push(1.0, false);
    let rtk = push(0.6, true);
    eprintln!("keep-out: σ 0 → {d0:.3} m, 0.6 → {d06:.3} m, 1.0 → {d1:.3} m, RTK → {rtk:.3} m");
    assert!((d0 - 1.8).abs() < 1e-3, "outside 1.5 m: left alone ({d0})");
    assert!((d06 - 2.1).abs() < 1e-3, "{d06}");
    assert!((d1 - 2.5).abs() < 1e-3, "{d1}");
    assert!((rtk - 1.8).abs() < 1e-3, "RTK: 1.5 + 0.05 < 1.8 ({rtk})");
}

/// A follower whose autopilot, like ArduCopter's position controller, is
/// acceleration- and speed-limited: velocity command = feed-forward + 2/s ×
/// position error, the acceleration towards it bounded by `a_max`.
struct LimitedCopter {
    pos: Vector3<f64>,
    vel: Vector3<f64>,
}

impl LimitedCopter {
    fn step(&mut self, sp: &(Vector3<f64>, Vector3<f64>), dt: f64) {
        let (a_max, v_max) = (2.5, 5.0);
        let mut v_cmd = sp.1 + 2.0 * (sp.0 - self.pos);
        if v_cmd.norm() > v_max {
            v_cmd *= v_max / v_cmd.norm();
        }
        let mut a = (v_cmd - self.vel) / 0.25;
        if a.norm() > a_max {
            a *= a_max / a.norm();
        }
        self.vel += a * dt;
        self.pos += self.vel * dt;
    }
}

/// The distance from `c` to the segment `a`–`b`.
fn segment_distance(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    let m = b - a;
    let s = if m.norm_squared() > 0.0 {
        ((c - a).dot(&m) / m.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + s * m - c).norm()
}

#[test]
fn a_leader_yawing_180_degrees_never_brings_the_follower_inside_min_separation() {
    // The leader hovers at the origin and, at 3 s, turns round: 180° in 0.6 s
    // (300°/s, ArduCopter's fast yaw to a new leg). Follower slot 2 m behind and
    // 2 m to the right (2.83 m off), min separation 1.5 m, GPS right. The slot
    // swings round the leader to the far side: the follower must go round it,
    // not across. Every setpoint and the straight path to it stay outside, and
    // so does the (acceleration-limited) follower.
    let frame = LocalFrame::new(HOME);
    let min = 1.5;
    let cfg = GuidanceConfig {
        offset: Offset::new(-2.0, 2.0, 0.0),
        mode: GuidanceMode::GpsOnly,
        min_separation_m: min,
        ..GuidanceConfig::default()
    };
    let leader_yaw = |t: f64| (300.0 * (t - 3.0)).clamp(0.0, 180.0);
    let leader = Vector3::new(0.0, 0.0, -10.0);
    let mut g = Guidance::new(cfg);
    let mut f = LimitedCopter {
        pos: Vector3::new(-2.0, 2.0, -10.0),
        vel: Vector3::zeros(),
    };
    let mut sp = (f.pos, Vector3::zeros());
    let (mut closest_sp, mut closest_path, mut closest_true) =
        (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let dt = 0.02;
    for k in 0..(12.0 / dt) as usize {
        let t = k as f64 * dt;
        if k % 5 == 0 {
            g.on_atcc(
                &LeaderTrack {
                    pos: frame.geo_of(&leader),
                    vel_ned_mps: Vector3::zeros(),
                    accel_ned_mss: None,
                    yaw_deg: leader_yaw(t),
                    sender_time_s: t,
                    receive_time_s: t,
                    beacon_power_dbm: 0.0,
                },
                t,
            );
        }
        let own = OwnState {
            pos: frame.geo_of(&f.pos),
            vel_ned_mps: f.vel,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
            time_s: t,
        };
        if k % 2 == 0 {
            let out = g.update(&own, t);
            let s = out.setpoint.expect("following");
            sp = (ned(&s), s.vel_ned_mps);
            closest_sp = closest_sp.min((sp.0 - leader).norm());
            closest_path = closest_path.min(segment_distance(&f.pos, &sp.0, &leader));
        }
        f.step(&sp, dt);
        closest_true = closest_true.min((f.pos - leader).norm());
    }
    // It got round: 2 m ahead-left of the leader heading south is (2, −2).
    let end = (f.pos - Vector3::new(2.0, -2.0, -10.0)).norm();
    eprintln!(
        "180° yaw: closest setpoint {closest_sp:.2} m, path {closest_path:.2} m, follower {closest_true:.2} m; ends {end:.2} m from its slot"
    );
    assert!(
        closest_sp >= min && closest_path >= min,
        "{closest_sp} {closest_path}"
    );
    assert!(closest_true >= min, "{closest_true}");
    assert!(end < 0.1, "{end}");
}
