//! The guidance law and the follower's state machine (see the crate README,
//! "Guidance", for the reasoning).

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{UnitQuaternion, Vector3};
use rf_model::geo::{GeoPoint, LocalFrame};

use super::frames::{free_space_range_m, heading_to_ned};
use super::{
    DoaFix, FollowState, FsAction, GuidanceConfig, GuidanceMode, GuidanceOutput, LeaderTrack,
    OwnState, RelSource, Setpoint,
};

/// How far back own states are kept to find the attitude at a frame's time, s.
const HISTORY_S: f64 = 2.0;
/// Time constant of the leader velocity estimate while only the array sees it, s.
const DOA_VEL_TAU_S: f64 = 1.0;
/// A leader clock that jumps back this far is a restart, not a reordered message, s.
const SENDER_RESTART_S: f64 = 5.0;

/// Events counted since start (for the status line and the tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct GuidanceCounters {
    /// ATCC tracks with a non-finite or off-globe value, ignored.
    pub atcc_refused: u64,
    /// ATCC tracks older than the one held (reordered by the radio), ignored.
    pub atcc_out_of_order: u64,
    /// DoA fixes used.
    pub doa_accepted: u64,
    /// DoA fixes under the SINR gate.
    pub doa_low_sinr: u64,
    /// DoA fixes farther than the gate from the GPS relative vector, or off the
    /// filtered bearing by more than `doa_gate_deg`.
    pub doa_outliers: u64,
    /// Filters restarted after `doa_gate_frames` fixes in a row off the bearing.
    pub doa_restarts: u64,
    /// DoA fixes with a non-finite value, or older than the last one used.
    pub doa_refused: u64,
    /// Extrapolations cut to `max_extrapolation_s` (a stale message or a wrong clock).
    pub extrapolation_clamped: u64,
    /// Leader extrapolations whose sender time disagreed with the receive time by
    /// more than the bound (a wrong or unknown sender clock): aged from the receive
    /// time instead.
    pub leader_clock_refused: u64,
    /// Setpoints moved out to the minimum separation.
    pub separation_pushes: u64,
    /// Setpoints for which no point outside every neighbour's minimum separation was
    /// found (the least bad one was sent).
    pub separation_unresolved: u64,
}

#[derive(Debug, Clone, Copy)]
struct OwnSample {
    time_s: f64,
    ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    att: UnitQuaternion<f64>,
}

/// The low-passed relative vector leader − follower from the array (NED, m), at the
/// time of the last fix folded in.
#[derive(Debug, Clone, Copy)]
struct RelFilter {
    r_ned_m: Vector3<f64>,
    fix_time_s: f64,
    /// Our clock when it was folded in.
    at_s: f64,
}

/// The slowly low-passed difference array − GPS relative vector (NED, m): the two
/// receivers' bias difference, remembered for when the array loses the leader.
#[derive(Debug, Clone, Copy)]
struct Correction {
    c_ned_m: Vector3<f64>,
    /// Frame time of the last fix folded in.
    fix_time_s: f64,
    /// Our clock when it was folded in.
    at_s: f64,
}

/// The leader from the array alone (radio lost): position NED in our frame.
#[derive(Debug, Clone, Copy)]
struct DoaLeader {
    ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    fix_time_s: f64,
}

/// The leader's acceleration (its ATCC's, else from its last two ATCCs) and turn
/// rate (from its last two ATCCs).
#[derive(Debug, Clone, Copy, Default)]
struct LeaderMotion {
    accel_ned_mss: Vector3<f64>,
    /// The acceleration was measured on board the leader (clean enough to fly on).
    accel_measured: bool,
    yaw_rate_dps: f64,
}

/// The leader carried to a given time.
#[derive(Debug, Clone, Copy)]
struct LeaderNow {
    ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    /// The acceleration to feed forward (zero unless measured on board).
    accel_ff_ned_mss: Vector3<f64>,
    yaw_deg: f64,
    yaw_rate_dps: f64,
}

#[derive(Debug, Clone, Copy)]
struct HoldPoint {
    ned_m: Vector3<f64>,
    yaw_deg: f64,
}

#[derive(Debug, Clone, Copy)]
struct Neighbour {
    pos: GeoPoint,
    vel_ned_mps: Vector3<f64>,
    rx_s: f64,
}

/// The follower's guidance: feed it messages, ask it for setpoints.
#[derive(Debug, Clone)]
pub struct Guidance {
    cfg: GuidanceConfig,
    frame: Option<LocalFrame>,
    history: VecDeque<OwnSample>,
    leader: Option<LeaderTrack>,
    motion: LeaderMotion,
    atcc_heard_s: Option<f64>,
    doa_seen_s: Option<f64>,
    rel: Option<RelFilter>,
    corr: Option<Correction>,
    last_fix_s: Option<f64>,
    gate_misses: u32,
    doa_leader: Option<DoaLeader>,
    /// The range taken for the fix of the last `on_doa` call, if it was used.
    fix_range_m: Option<f64>,
    hold: Option<HoldPoint>,
    state: FollowState,
    fs_sent: bool,
    neighbours: BTreeMap<u8, Neighbour>,
    counters: GuidanceCounters,
}

impl Guidance {
    /// A follower with no leader yet (Idle).
    pub fn new(cfg: GuidanceConfig) -> Self {
        Self {
            cfg,
            frame: None,
            history: VecDeque::new(),
            leader: None,
            motion: LeaderMotion::default(),
            atcc_heard_s: None,
            doa_seen_s: None,
            rel: None,
            corr: None,
            last_fix_s: None,
            gate_misses: 0,
            doa_leader: None,
            fix_range_m: None,
            hold: None,
            state: FollowState::Idle,
            fs_sent: false,
            neighbours: BTreeMap::new(),
            counters: GuidanceCounters::default(),
        }
    }

    /// The settings in force.
    pub fn config(&self) -> &GuidanceConfig {
        &self.cfg
    }

    /// New settings, in force from the next call (an offset, mode or timeout change
    /// acts at once; the leader and its estimates are kept).
    pub fn set_config(&mut self, cfg: GuidanceConfig) {
        if cfg.mode == GuidanceMode::GpsOnly {
            // The array is ignored: its correction must not come back stale later.
            self.rel = None;
            self.corr = None;
            self.last_fix_s = None;
            self.doa_leader = None;
            self.doa_seen_s = None;
        }
        self.cfg = cfg;
    }

    /// Forget the leader (a role change): Idle until the new one is heard.
    pub fn reset_leader(&mut self) {
        self.leader = None;
        self.motion = LeaderMotion::default();
        self.atcc_heard_s = None;
        self.doa_seen_s = None;
        self.rel = None;
        self.corr = None;
        self.last_fix_s = None;
        self.gate_misses = 0;
        self.doa_leader = None;
        self.hold = None;
        self.state = FollowState::Idle;
        self.fs_sent = false;
    }

    /// The state after the last update.
    pub fn state(&self) -> FollowState {
        self.state
    }

    /// Counted events.
    pub fn counters(&self) -> &GuidanceCounters {
        &self.counters
    }

    /// The leader's last ATCC, if any since start or the last reset.
    pub fn leader(&self) -> Option<&LeaderTrack> {
        self.leader.as_ref()
    }

    /// The remembered array − GPS correction of the relative vector at `now_s`
    /// (the GPS bias difference as the array sees it), NED m; zero when there is none.
    pub fn doa_correction_ned_m(&self, now_s: f64) -> Vector3<f64> {
        self.correction_at(now_s)
    }

    /// Anchor the local frame at `origin` (the autopilot's EKF origin). Without a
    /// call the frame is anchored at the first own state. A new origin drops what
    /// was held in the old frame (own history, array filters, hold point).
    pub fn set_origin(&mut self, origin: GeoPoint) {
        if self.frame.is_some_and(|f| *f.origin() == origin) {
            return;
        }
        self.frame = Some(LocalFrame::new(origin));
        self.history.clear();
        self.rel = None;
        self.doa_leader = None;
        self.hold = None;
    }

    /// The local frame's origin, once anchored.
    pub fn origin(&self) -> Option<GeoPoint> {
        self.frame.map(|f| *f.origin())
    }

    /// The leader's ATCC arrived (received at `now_s`).
    pub fn on_atcc(&mut self, track: &LeaderTrack, now_s: f64) {
        let finite = [
            track.pos.lat_deg,
            track.pos.lon_deg,
            track.pos.alt_m,
            track.yaw_deg,
            track.sender_time_s,
            track.receive_time_s,
            track.beacon_power_dbm,
        ]
        .iter()
        .chain(track.vel_ned_mps.iter())
        .chain(track.accel_ned_mss.iter().flatten())
        .all(|v| v.is_finite());
        if !finite
            || track.pos.lat_deg.abs() > 90.0
            || track.pos.lon_deg.abs() > 180.0
            || !now_s.is_finite()
        {
            self.counters.atcc_refused += 1;
            return;
        }
        if let Some(prev) = &self.leader {
            let back = prev.sender_time_s - track.sender_time_s;
            if (0.0..SENDER_RESTART_S).contains(&back) {
                self.counters.atcc_out_of_order += 1;
                return;
            }
        }
        let a_max = self.cfg.max_leader_accel_mss.max(0.0);
        let bounded = |a: Vector3<f64>| {
            if a.norm() > a_max {
                a * (a_max / a.norm())
            } else {
                a
            }
        };
        self.motion = match &self.leader {
            // Differences over one ATCC period; a gap of more than a second says
            // nothing about the motion now.
            Some(prev) if (1e-3..=1.0).contains(&(track.sender_time_s - prev.sender_time_s)) => {
                let dt = track.sender_time_s - prev.sender_time_s;
                let r_max = self.cfg.max_leader_yaw_rate_dps.max(0.0);
                let raw = bounded(
                    track
                        .accel_ned_mss
                        .unwrap_or((track.vel_ned_mps - prev.vel_ned_mps) / dt),
                );
                LeaderMotion {
                    accel_ned_mss: raw,
                    accel_measured: track.accel_ned_mss.is_some(),
                    yaw_rate_dps: (rf_model::geometry::wrap_deg_180(track.yaw_deg - prev.yaw_deg)
                        / dt)
                        .clamp(-r_max, r_max),
                }
            }
            // The leader's own measurement needs no previous ATCC.
            _ => LeaderMotion {
                accel_ned_mss: track.accel_ned_mss.map_or(Vector3::zeros(), bounded),
                accel_measured: track.accel_ned_mss.is_some(),
                yaw_rate_dps: 0.0,
            },
        };
        self.leader = Some(*track);
        self.atcc_heard_s = Some(now_s);
    }

    /// The range (m) the guidance took for the fix given to the last
    /// [`Guidance::on_doa`] (RSSI and GPS blended, or RSSI alone without the radio);
    /// `None` when that fix was not used.
    pub fn fix_range_m(&self) -> Option<f64> {
        self.fix_range_m
    }

    /// Another vehicle's position (from its ATCC) for the separation guard.
    pub fn on_neighbour(&mut self, id: u8, pos: GeoPoint, vel_ned_mps: Vector3<f64>, now_s: f64) {
        let finite = [pos.lat_deg, pos.lon_deg, pos.alt_m, now_s]
            .iter()
            .chain(vel_ned_mps.iter())
            .all(|v| v.is_finite());
        if finite {
            self.neighbours.insert(
                id,
                Neighbour {
                    pos,
                    vel_ned_mps,
                    rx_s: now_s,
                },
            );
        }
    }

    /// One array frame's result: the leader's fix (None when not identified) and the
    /// own state nearest the frame.
    pub fn on_doa(&mut self, fix: Option<DoaFix>, own: &OwnState, now_s: f64) {
        self.push_own(own);
        self.fix_range_m = None;
        let Some(fix) = fix else { return };
        if self.cfg.mode == GuidanceMode::GpsOnly {
            return;
        }
        let finite = [
            fix.dir.az_deg,
            fix.dir.el_deg,
            fix.power_dbm,
            fix.sinr_db,
            fix.time_s,
            now_s,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            self.counters.doa_refused += 1;
            return;
        }
        if fix.sinr_db < self.cfg.min_doa_sinr_db {
            self.counters.doa_low_sinr += 1;
            return;
        }
        let (Some(leader), Some(frame)) = (self.leader, self.frame) else {
            // Seen before heard: the leader counts as present, but without its beacon
            // power and heading there is no relative vector yet.
            self.doa_seen_s = Some(now_s);
            return;
        };
        let Some(at) = self.own_at(fix.time_s) else {
            self.counters.doa_refused += 1;
            return;
        };
        if self.last_fix_s.is_some_and(|t| fix.time_s <= t) {
            self.counters.doa_refused += 1;
            return;
        }
        let u = at.att * fix.dir.unit_vector();
        let rho_rssi = free_space_range_m(
            leader.beacon_power_dbm,
            fix.power_dbm,
            self.cfg.rssi_gain_db,
            self.cfg.carrier_hz,
        );
        let atcc_fresh = self
            .atcc_heard_s
            .is_some_and(|t| now_s - t <= self.cfg.follow_timeout_s);
        let fix_range;
        if atcc_fresh {
            let then = self.leader_at(&frame, &leader, fix.time_s);
            let leader_ned = then.ned_m;
            let r_gps = leader_ned - at.ned_m;
            let rho_gps = u.dot(&r_gps);
            let w = self.cfg.range_weight.clamp(0.0, 1.0);
            let rho = if rho_rssi.is_finite() && rho_rssi > 0.0 {
                w * rho_rssi + (1.0 - w) * rho_gps
            } else {
                rho_gps
            };
            let r_doa = rho * u;
            let gate = self.cfg.outlier_sigma * self.cfg.gps_rel_sigma_m;
            if rho <= 0.0 || (r_doa - r_gps).norm() > gate {
                self.counters.doa_outliers += 1;
                return;
            }
            fix_range = rho;
            // The relative vector, predicted over the frame gap by the relative
            // velocity (small in formation) and low-passed.
            let v_rel = then.vel_ned_mps - at.vel_ned_mps;
            if let Some(f) = self.rel
                && now_s - f.at_s <= self.cfg.doa_max_age_s
            {
                let predicted = f.r_ned_m + v_rel * (fix.time_s - f.fix_time_s);
                if !self.bearing_consistent(&u, &predicted) {
                    return;
                }
            }
            let r = match self.rel {
                Some(f) if now_s - f.at_s <= self.cfg.doa_max_age_s => {
                    let dt = fix.time_s - f.fix_time_s;
                    let predicted = f.r_ned_m + v_rel * dt;
                    predicted + low_pass_gain(dt, self.cfg.doa_filter_tau_s) * (r_doa - predicted)
                }
                _ => r_doa,
            };
            self.rel = Some(RelFilter {
                r_ned_m: r,
                fix_time_s: fix.time_s,
                at_s: now_s,
            });
            let c_raw = r_doa - r_gps;
            let c = match self.corr {
                Some(c) if now_s - c.at_s <= self.cfg.doa_max_age_s => {
                    let alpha = low_pass_gain(fix.time_s - c.fix_time_s, self.cfg.correction_tau_s);
                    c.c_ned_m + alpha * (c_raw - c.c_ned_m)
                }
                _ => c_raw,
            };
            self.corr = Some(Correction {
                c_ned_m: c,
                fix_time_s: fix.time_s,
                at_s: now_s,
            });
            // Keep the array-only estimate warm for a radio outage.
            self.doa_leader = Some(DoaLeader {
                ned_m: at.ned_m + r,
                vel_ned_mps: then.vel_ned_mps,
                fix_time_s: fix.time_s,
            });
        } else {
            if !(rho_rssi.is_finite() && rho_rssi > 0.0) {
                self.counters.doa_refused += 1;
                return;
            }
            fix_range = rho_rssi;
            let raw = at.ned_m + rho_rssi * u;
            if let Some(d) = self.doa_leader
                && fix.time_s > d.fix_time_s
            {
                let predicted = d.ned_m + d.vel_ned_mps * (fix.time_s - d.fix_time_s) - at.ned_m;
                if !self.bearing_consistent(&u, &predicted) {
                    return;
                }
            }
            self.doa_leader = Some(match self.doa_leader {
                Some(d) if fix.time_s > d.fix_time_s => {
                    let dt = fix.time_s - d.fix_time_s;
                    let predicted = d.ned_m + d.vel_ned_mps * dt;
                    let alpha = low_pass_gain(dt, self.cfg.doa_filter_tau_s);
                    let ned_m = predicted + alpha * (raw - predicted);
                    let beta = low_pass_gain(dt, DOA_VEL_TAU_S);
                    let vel_raw = (ned_m - d.ned_m) / dt;
                    DoaLeader {
                        ned_m,
                        vel_ned_mps: d.vel_ned_mps + beta * (vel_raw - d.vel_ned_mps),
                        fix_time_s: fix.time_s,
                    }
                }
                _ => DoaLeader {
                    ned_m: raw,
                    vel_ned_mps: Vector3::zeros(),
                    fix_time_s: fix.time_s,
                },
            });
        }
        self.counters.doa_accepted += 1;
        self.fix_range_m = Some(fix_range);
        self.last_fix_s = Some(fix.time_s);
        self.doa_seen_s = Some(now_s);
    }

    /// The innovation gate on the bearing: a fix more than `doa_gate_deg` off the
    /// filter's prediction (another source, a reflection) is refused, until
    /// `doa_gate_frames` in a row say the same; then the filters restart on it (the
    /// GPS gate still applies).
    fn bearing_consistent(&mut self, u: &Vector3<f64>, predicted: &Vector3<f64>) -> bool {
        let angle_deg = u.angle(predicted).to_degrees();
        // A zero prediction (NaN angle) has no bearing to hold against.
        if angle_deg.is_nan() || angle_deg <= self.cfg.doa_gate_deg {
            self.gate_misses = 0;
            return true;
        }
        self.gate_misses += 1;
        if self.gate_misses < self.cfg.doa_gate_frames {
            self.counters.doa_outliers += 1;
            return false;
        }
        self.gate_misses = 0;
        self.counters.doa_restarts += 1;
        self.rel = None;
        self.doa_leader = None;
        true
    }

    /// The setpoint and state at `now_s`.
    pub fn update(&mut self, own: &OwnState, now_s: f64) -> GuidanceOutput {
        self.push_own(own);
        let timeout = self.cfg.neighbour_timeout_s;
        self.neighbours.retain(|_, n| now_s - n.rx_s <= timeout);
        let idle = GuidanceOutput {
            setpoint: None,
            state: FollowState::Idle,
            action: None,
            est_offset_error_m: f64::NAN,
            rel_source: RelSource::Gps,
        };
        let (Some(frame), Some(leader)) = (self.frame, self.leader) else {
            self.state = FollowState::Idle;
            return idle;
        };
        if !now_s.is_finite() {
            return GuidanceOutput {
                state: self.state,
                ..idle
            };
        }
        let own_ned = frame.ned_of(&own.pos);
        let doa_used = self.cfg.mode == GuidanceMode::Doa;
        let last_seen = [self.atcc_heard_s, self.doa_seen_s.filter(|_| doa_used)]
            .into_iter()
            .flatten()
            .fold(f64::NEG_INFINITY, f64::max);
        let age = now_s - last_seen;
        let mut obstacles = self.neighbour_obstacles(&frame, now_s);

        let (sp_ned, vel, accel, yaw_deg, err, rel, state) = if age <= self.cfg.follow_timeout_s {
            let atcc_fresh = self
                .atcc_heard_s
                .is_some_and(|t| now_s - t <= self.cfg.follow_timeout_s);
            let now = self.leader_at(&frame, &leader, now_s);
            let (leader_ned, leader_vel, leader_accel, yaw_deg, yaw_rate_dps, rel) = if atcc_fresh {
                match self.rel {
                    Some(f) if doa_used && now_s - f.at_s <= self.cfg.doa_max_age_s => {
                        // The array's relative vector, carried to now.
                        let v_rel = now.vel_ned_mps - own.vel_ned_mps;
                        let dt = self.clamp_extrapolation(now_s - f.fix_time_s);
                        let ned = own_ned + f.r_ned_m + v_rel * dt;
                        (
                            ned,
                            now.vel_ned_mps,
                            now.accel_ff_ned_mss,
                            now.yaw_deg,
                            now.yaw_rate_dps,
                            RelSource::Doa,
                        )
                    }
                    _ => {
                        let c = if doa_used {
                            self.correction_at(now_s)
                        } else {
                            Vector3::zeros()
                        };
                        let ned = now.ned_m + c;
                        (
                            ned,
                            now.vel_ned_mps,
                            now.accel_ff_ned_mss,
                            now.yaw_deg,
                            now.yaw_rate_dps,
                            RelSource::Gps,
                        )
                    }
                }
            } else if let Some(d) = self.doa_leader {
                // Radio lost: the heading stays at the last ATCC's (its turn rate is
                // not carried on for seconds).
                let dt = self.clamp_extrapolation(now_s - d.fix_time_s);
                let ned = d.ned_m + d.vel_ned_mps * dt;
                (
                    ned,
                    d.vel_ned_mps,
                    Vector3::zeros(),
                    leader.yaw_deg,
                    0.0,
                    RelSource::Doa,
                )
            } else {
                // Seen on the array before any usable fix: fly on the last ATCC.
                (
                    now.ned_m,
                    Vector3::zeros(),
                    Vector3::zeros(),
                    leader.yaw_deg,
                    0.0,
                    RelSource::Gps,
                )
            };
            let offset_ned = heading_to_ned(&self.cfg.offset.as_vector(), yaw_deg.to_radians());
            let r = leader_ned - own_ned;
            let r_des = -offset_ned;
            // The offset turns with the leader's heading: its rate of change is fed
            // forward with the leader's velocity, and (with the leader's measured
            // acceleration) its centripetal acceleration −ω²·offset.
            let w = yaw_rate_dps.to_radians();
            let turn_vel = Vector3::new(-w * offset_ned.y, w * offset_ned.x, 0.0);
            let accel_ff = if self.motion.accel_measured && self.cfg.accel_feed_forward {
                beyond_deadband(leader_accel, self.cfg.accel_ff_deadband_mss)
                    - w * w * Vector3::new(offset_ned.x, offset_ned.y, 0.0)
            } else {
                Vector3::zeros()
            };
            obstacles.push((leader_ned, leader_vel));
            self.hold = None;
            self.fs_sent = false;
            (
                own_ned + (r - r_des),
                leader_vel + turn_vel,
                accel_ff,
                yaw_deg,
                (r - r_des).norm(),
                rel,
                FollowState::Follow,
            )
        } else {
            let hold = *self.hold.get_or_insert(HoldPoint {
                ned_m: own_ned,
                yaw_deg: own.yaw_rad.to_degrees(),
            });
            let leader_ned = self.leader_at(&frame, &leader, now_s).ned_m;
            obstacles.push((leader_ned, Vector3::zeros()));
            let state = if age <= self.cfg.follow_timeout_s + self.cfg.fs_timeout_s {
                FollowState::Hold
            } else {
                FollowState::Failsafe(self.cfg.fs_action)
            };
            (
                hold.ned_m,
                Vector3::zeros(),
                Vector3::zeros(),
                hold.yaw_deg,
                f64::NAN,
                RelSource::Gps,
                state,
            )
        };

        // A failsafe switches once; the action is asked for on that edge only.
        let mut action = None;
        if let FollowState::Failsafe(a) = state
            && !self.fs_sent
        {
            self.fs_sent = true;
            if a != FsAction::Hold {
                action = Some(a);
            }
        }
        self.state = state;
        let fly = !matches!(state, FollowState::Failsafe(FsAction::Rtl | FsAction::Land));
        let setpoint = fly.then(|| {
            let (p, v, a) = self.separate(sp_ned, vel, accel, own_ned, &obstacles);
            Setpoint {
                pos: frame.geo_of(&p),
                vel_ned_mps: v,
                accel_ned_mss: a,
                yaw_deg: rf_model::geometry::wrap_deg_360(yaw_deg),
            }
        });
        GuidanceOutput {
            setpoint,
            state,
            action,
            est_offset_error_m: err,
            rel_source: rel,
        }
    }

    fn push_own(&mut self, own: &OwnState) {
        let finite = [
            own.pos.lat_deg,
            own.pos.lon_deg,
            own.pos.alt_m,
            own.roll_rad,
            own.pitch_rad,
            own.yaw_rad,
            own.time_s,
        ]
        .iter()
        .chain(own.vel_ned_mps.iter())
        .all(|v| v.is_finite());
        if !finite {
            return;
        }
        let frame = *self.frame.get_or_insert_with(|| LocalFrame::new(own.pos));
        let sample = OwnSample {
            time_s: own.time_s,
            ned_m: frame.ned_of(&own.pos),
            vel_ned_mps: own.vel_ned_mps,
            att: UnitQuaternion::from_euler_angles(own.roll_rad, own.pitch_rad, own.yaw_rad),
        };
        match self.history.back() {
            Some(last) if own.time_s < last.time_s => return,
            Some(last) if own.time_s == last.time_s => {
                self.history.pop_back();
            }
            _ => {}
        }
        self.history.push_back(sample);
        while self
            .history
            .front()
            .is_some_and(|s| own.time_s - s.time_s > HISTORY_S)
        {
            self.history.pop_front();
        }
    }

    /// Own position and attitude at `t`: interpolated between the states around it,
    /// or the nearest one moved by its velocity (bounded) outside the history.
    fn own_at(&self, t: f64) -> Option<OwnSample> {
        let first = self.history.front()?;
        let last = self.history.back()?;
        let moved = |s: &OwnSample| {
            let dt = self.clamp_extrapolation(t - s.time_s).clamp(-0.5, 0.5);
            OwnSample {
                time_s: t,
                ned_m: s.ned_m + s.vel_ned_mps * dt,
                ..*s
            }
        };
        if t <= first.time_s {
            return Some(moved(first));
        }
        if t >= last.time_s {
            return Some(moved(last));
        }
        let i = self.history.partition_point(|s| s.time_s <= t);
        let (a, b) = (&self.history[i - 1], &self.history[i]);
        let f = (t - a.time_s) / (b.time_s - a.time_s);
        Some(OwnSample {
            time_s: t,
            ned_m: a.ned_m.lerp(&b.ned_m, f),
            vel_ned_mps: a.vel_ned_mps.lerp(&b.vel_ned_mps, f),
            att: a.att.slerp(&b.att, f),
        })
    }

    fn clamp_extrapolation(&self, dt: f64) -> f64 {
        let m = self.cfg.max_extrapolation_s;
        dt.clamp(-m, m)
    }

    /// The leader at time `t` from its ATCC: carried over its age plus the latency
    /// the timestamps do not show, with its acceleration and turn rate (from the
    /// last two ATCCs) as well as its velocity.
    fn leader_at(&mut self, frame: &LocalFrame, leader: &LeaderTrack, t: f64) -> LeaderNow {
        let by_receive = t - leader.receive_time_s + self.cfg.link_latency_s;
        let mut age = if self.cfg.sender_clock_shared {
            t - leader.sender_time_s + self.cfg.link_latency_s
        } else {
            by_receive
        };
        // A stamp that makes the ATCC older than it is by the receive time plus the
        // extrapolation bound, or from the future, is a wrong clock (a sender whose
        // offset is not known yet): its age is taken from the receive time.
        if self.cfg.sender_clock_shared
            && !(by_receive - 0.1..=by_receive + self.cfg.max_extrapolation_s).contains(&age)
        {
            self.counters.leader_clock_refused += 1;
            age = by_receive;
        }
        let dt = self.clamp_extrapolation(age);
        if dt != age {
            self.counters.extrapolation_clamped += 1;
        }
        let m = self.motion;
        LeaderNow {
            ned_m: frame.ned_of(&leader.pos)
                + leader.vel_ned_mps * dt
                + 0.5 * m.accel_ned_mss * dt * dt,
            vel_ned_mps: leader.vel_ned_mps + m.accel_ned_mss * dt,
            accel_ff_ned_mss: if m.accel_measured {
                m.accel_ned_mss
            } else {
                Vector3::zeros()
            },
            yaw_deg: leader.yaw_deg + m.yaw_rate_dps * dt,
            yaw_rate_dps: m.yaw_rate_dps,
        }
    }

    /// The remembered correction at `now_s`: in full while fixes keep coming, then
    /// fading out.
    fn correction_at(&self, now_s: f64) -> Vector3<f64> {
        match self.corr {
            None => Vector3::zeros(),
            Some(c) => {
                let stale_s = now_s - c.at_s - self.cfg.doa_max_age_s;
                if stale_s <= 0.0 {
                    c.c_ned_m
                } else {
                    c.c_ned_m * (-stale_s / self.cfg.doa_decay_tau_s.max(1e-3)).exp()
                }
            }
        }
    }

    fn neighbour_obstacles(
        &mut self,
        frame: &LocalFrame,
        now_s: f64,
    ) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let latency = self.cfg.link_latency_s;
        let neighbours: Vec<Neighbour> = self.neighbours.values().copied().collect();
        neighbours
            .iter()
            .map(|n| {
                let age = now_s - n.rx_s + latency;
                let dt = self.clamp_extrapolation(age);
                if dt != age {
                    self.counters.extrapolation_clamped += 1;
                }
                (frame.ned_of(&n.pos) + n.vel_ned_mps * dt, n.vel_ned_mps)
            })
            .collect()
    }

    /// Moves `p` radially out of every obstacle's minimum-separation sphere and
    /// drops the velocity and acceleration components that would close on it again.
    fn separate(
        &mut self,
        p: Vector3<f64>,
        vel: Vector3<f64>,
        accel: Vector3<f64>,
        own_ned: Vector3<f64>,
        obstacles: &[(Vector3<f64>, Vector3<f64>)],
    ) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let min = self.cfg.min_separation_m;
        if min.is_nan() || min <= 0.0 || obstacles.is_empty() {
            return (p, vel, accel);
        }
        // Slightly beyond, so that rounding in the global conversion stays outside.
        let target = min * (1.0 + 1e-6) + 1e-6;
        let clearance = |q: &Vector3<f64>| {
            obstacles
                .iter()
                .map(|(o, _)| (q - o).norm())
                .fold(f64::INFINITY, f64::min)
        };
        let away = |q: &Vector3<f64>, o: &Vector3<f64>| {
            let d = q - o;
            if d.norm() > 1e-9 {
                d.normalize()
            } else if (own_ned - o).norm() > 1e-9 {
                (own_ned - o).normalize()
            } else {
                Vector3::new(0.0, 0.0, -1.0)
            }
        };
        let mut q = p;
        let mut pushed = false;
        for _ in 0..8 {
            let mut moved = false;
            for (o, _) in obstacles {
                if (q - o).norm() < min {
                    q = o + away(&q, o) * target;
                    moved = true;
                    pushed = true;
                }
            }
            if !moved {
                break;
            }
        }
        if clearance(&q) < min {
            // Crowded: try staying put, or stepping straight away from each one.
            let mut candidates = vec![own_ned];
            candidates.extend(
                obstacles
                    .iter()
                    .map(|(o, _)| o + away(&own_ned, o) * target),
            );
            q = candidates
                .into_iter()
                .chain(std::iter::once(q))
                .max_by(|a, b| clearance(a).total_cmp(&clearance(b)))
                .unwrap_or(q);
            if clearance(&q) < min {
                self.counters.separation_unresolved += 1;
            }
        }
        if !pushed {
            return (p, vel, accel);
        }
        self.counters.separation_pushes += 1;
        let (mut v, mut a) = (vel, accel);
        for (o, ov) in obstacles {
            let d = q - o;
            if d.norm() < min * 1.01 && d.norm() > 1e-9 {
                let n = d.normalize();
                let closing = (v - ov).dot(&n);
                if closing < 0.0 {
                    v -= closing * n;
                }
                let closing_a = a.dot(&n);
                if closing_a < 0.0 {
                    a -= closing_a * n;
                }
            }
        }
        (q, v, a)
    }
}

/// The part of an acceleration beyond `deadband_mss` of horizontal magnitude (the
/// whole vector scaled down by it; zero inside it).
fn beyond_deadband(a: Vector3<f64>, deadband_mss: f64) -> Vector3<f64> {
    let n = a.xy().norm();
    if n <= deadband_mss.max(0.0) {
        Vector3::zeros()
    } else {
        a * (1.0 - deadband_mss.max(0.0) / n)
    }
}

/// Gain of a first-order low-pass for a step of `dt` with time constant `tau`.
fn low_pass_gain(dt: f64, tau: f64) -> f64 {
    if tau <= 0.0 {
        1.0
    } else {
        1.0 - (-dt.max(0.0) / tau).exp()
    }
}
