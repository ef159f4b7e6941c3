//! The guidance law and the follower's state machine (see the crate README,
//! "Guidance", for the reasoning).

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rf_model::formation::SlotHeading;
use rf_model::geo::{GeoPoint, LocalFrame};

use crate::atcc::LeaderRelative;

use super::frames::{free_space_range_m, heading_to_ned};
use super::{
    DoaFix, FollowState, FsAction, GuidanceConfig, GuidanceMode, GuidanceOutput, LeaderTrack,
    OwnState, RelSource, SeparationShift, Setpoint,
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
    /// DoA fixes beyond the chi-square gate against the GPS relative vector, or off
    /// the filtered bearing by more than `doa_gate_deg`.
    pub doa_outliers: u64,
    /// DoA fixes set aside because the running innovation mean says the array
    /// disagrees with the GPS (the law flew GPS only meanwhile).
    pub doa_inconsistent: u64,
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
    /// Setpoints moved out to the keep-out (minimum separation plus uncertainty).
    pub separation_pushes: u64,
    /// Setpoints moved aside because the straight path to them would have passed
    /// inside a keep-out.
    pub separation_path_pushes: u64,
    /// Setpoints for which no point outside every neighbour's minimum separation was
    /// found (the least bad one was sent).
    pub separation_unresolved: u64,
    /// Setpoints whose pushes added up to more than one keep-out, held back to it.
    pub separation_capped: u64,
    /// Keep-outs placed by a relative measurement (a neighbour's position from our
    /// common leader, or a follower's from us), not by the two GPS positions.
    pub separation_relative: u64,
    /// Setpoints held back because we closed on a vehicle faster than we could
    /// stop outside its keep-out.
    pub separation_brakes: u64,
}

#[derive(Debug, Clone, Copy)]
struct OwnSample {
    time_s: f64,
    ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    att: UnitQuaternion<f64>,
}

/// One fix fused with the GPS relative vector.
#[derive(Debug, Clone, Copy)]
struct Fused {
    r_ned_m: Vector3<f64>,
    cov_ned_m2: Matrix3<f64>,
    /// Mahalanobis distance² of the fix from the GPS relative vector.
    nis: f64,
}

/// The low-passed relative vector leader − follower from the array (NED, m), at the
/// time of the last fix folded in.
#[derive(Debug, Clone, Copy)]
struct RelFilter {
    r_ned_m: Vector3<f64>,
    /// Covariance of the last fused fix, NED m².
    cov_ned_m2: Matrix3<f64>,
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

/// The running mean of the fixes' innovation (NIS) against the GPS.
#[derive(Debug, Clone, Copy)]
struct Consistency {
    nis_mean: f64,
    fix_time_s: f64,
    /// The array currently agrees with the GPS.
    consistent: bool,
}

/// Closing speed the velocities' noise (GPS velocity, both ends) makes of two
/// vehicles holding station, m/s: the braking check counts only what is beyond it.
const CLOSING_NOISE_MPS: f64 = 0.2;
/// Braking inside a keep-out aims to stop within this, m.
const BRAKE_MIN_GAP_M: f64 = 0.1;

/// Another vehicle the setpoint and its path must keep clear of.
#[derive(Debug, Clone, Copy)]
struct Obstacle {
    /// Its MAVLink system id; none for the leader.
    sysid: Option<u8>,
    ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    /// Covariance of its position relative to ours, NED m².
    cov_ned_m2: Matrix3<f64>,
    /// It follows us: it keeps clear of us (it holds its slot on our position),
    /// so we only keep out of its emergency bubble (see [`Guidance::on_follower`]).
    gives_way: bool,
}

#[derive(Debug, Clone, Copy)]
struct Neighbour {
    pos: GeoPoint,
    vel_ned_mps: Vector3<f64>,
    rx_s: f64,
    kin: Kin,
}

/// How another vehicle stands to us, from its ATCC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kin {
    /// Neither of the below; it follows the vehicle of this system id, when that
    /// is known.
    Other { leader: Option<u8> },
    /// It follows us (its ATCC names our code).
    Follower,
    /// It follows our leader: its position from the leader, measured by its array,
    /// and ours give the two's relative position to the arrays' accuracy.
    Sibling,
}

/// A neighbour's last [`LeaderRelative`] and our clock when it came.
#[derive(Debug, Clone, Copy)]
struct RelReport {
    rel: LeaderRelative,
    rx_s: f64,
}

/// The relative vector the last setpoint flew on (array fused), for
/// [`Guidance::leader_relative`].
#[derive(Debug, Clone, Copy)]
struct RelOut {
    at_s: f64,
    /// Leader minus own position, NED, m.
    r_ned_m: Vector3<f64>,
    cov_ned_m2: Matrix3<f64>,
    /// Leader minus own velocity, NED, m/s.
    v_rel_ned_mps: Vector3<f64>,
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
    consistency: Option<Consistency>,
    /// Our clock at the last fix refused by the gates (for `GpsFallback`).
    rejected_s: Option<f64>,
    /// The leader's heading unwrapped over its ATCCs: (last raw, unwrapped), deg.
    yaw_unwrapped: Option<(f64, f64)>,
    /// The formation heading's limiter and when it last stepped (s).
    slot: SlotHeading,
    slot_t_s: Option<f64>,
    /// The own receiver reports RTK fixed.
    rtk: bool,
    hold: Option<HoldPoint>,
    state: FollowState,
    fs_sent: bool,
    neighbours: BTreeMap<u8, Neighbour>,
    neighbour_rel: BTreeMap<u8, RelReport>,
    /// The leader's system id and that of the vehicle it follows, when known.
    leader_ids: Option<(u8, Option<u8>)>,
    rel_out: Option<RelOut>,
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
            consistency: None,
            rejected_s: None,
            yaw_unwrapped: None,
            slot: SlotHeading::new(cfg.offset.as_array(), cfg.slot_accel_mss),
            slot_t_s: None,
            rtk: false,
            hold: None,
            state: FollowState::Idle,
            fs_sent: false,
            neighbours: BTreeMap::new(),
            neighbour_rel: BTreeMap::new(),
            leader_ids: None,
            rel_out: None,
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
            self.consistency = None;
            self.rejected_s = None;
        }
        self.slot.retune(cfg.offset.as_array(), cfg.slot_accel_mss);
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
        self.consistency = None;
        self.rejected_s = None;
        self.yaw_unwrapped = None;
        self.slot.reset();
        self.slot_t_s = None;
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
        self.yaw_unwrapped = Some(match self.yaw_unwrapped {
            // The way the leader's heading went between two ATCCs (at 10 Hz
            // unambiguous below 1800 deg/s) is the way the slot turns.
            Some((raw, unwrapped)) => (
                track.yaw_deg,
                unwrapped + rf_model::geometry::wrap_deg_180(track.yaw_deg - raw),
            ),
            None => (track.yaw_deg, track.yaw_deg),
        });
        self.leader = Some(*track);
        self.atcc_heard_s = Some(now_s);
    }

    /// The range (m) the guidance took for the fix given to the last
    /// [`Guidance::on_doa`] (RSSI and GPS blended, or RSSI alone without the radio);
    /// `None` when that fix was not used.
    pub fn fix_range_m(&self) -> Option<f64> {
        self.fix_range_m
    }

    /// The own receiver's fix type (GPS_RAW_INT `fix_type`): RTK fixed (6) makes
    /// the GPS relative σ `rtk_rel_sigma_m`, anything else `gps_rel_sigma_m`.
    pub fn on_gps_fix(&mut self, fix_type: u8) {
        self.rtk = fix_type == 6;
    }

    /// Another vehicle's position (from its ATCC) for the separation guard, and the
    /// system id of the vehicle it follows when known: through the formation tree
    /// its keep-out is then placed by the arrays along the way (see
    /// [`Guidance::on_neighbour_relative`]), not by the two GPS positions.
    pub fn on_neighbour(
        &mut self,
        id: u8,
        pos: GeoPoint,
        vel_ned_mps: Vector3<f64>,
        leader: Option<u8>,
        now_s: f64,
    ) {
        self.insert_neighbour(id, pos, vel_ned_mps, Kin::Other { leader }, now_s);
    }

    /// Our leader's system id and that of the vehicle it follows (none for the
    /// swarm leader or when not known), from its ATCC: the formation tree's way up.
    pub fn on_leader_ids(&mut self, sysid: u8, follows: Option<u8>) {
        self.leader_ids = Some((sysid, follows));
    }

    /// A vehicle that follows our leader reported its position (its ATCC names our
    /// leader's code). With its [`LeaderRelative`] and our own array fix, its
    /// keep-out is placed by the two arrays, not by the two GPS positions.
    pub fn on_sibling(&mut self, id: u8, pos: GeoPoint, vel_ned_mps: Vector3<f64>, now_s: f64) {
        self.insert_neighbour(id, pos, vel_ned_mps, Kin::Sibling, now_s);
    }

    /// Another vehicle's position from its leader, as its array measured it (sent
    /// after its ATCC). Chained through the formation tree (ours to our leader,
    /// our leader's to its leader, and down again), these place every vehicle
    /// whose chain is complete to the arrays' accuracy.
    pub fn on_neighbour_relative(&mut self, id: u8, rel: LeaderRelative, now_s: f64) {
        if now_s.is_finite() {
            self.neighbour_rel
                .insert(id, RelReport { rel, rx_s: now_s });
        }
    }

    /// Our position from the leader as the array measures it, to broadcast with
    /// the ATCC: `None` unless the last setpoint flew on a fresh, consistent array
    /// fix (within FOLL_DOA_AGE), carried to `now_s`.
    pub fn leader_relative(&self, now_s: f64) -> Option<LeaderRelative> {
        let o = self.rel_out?;
        let dt = now_s - o.at_s;
        if !(0.0..=self.cfg.doa_max_age_s).contains(&dt) {
            return None;
        }
        Some(LeaderRelative {
            pos_ned_m: -(o.r_ned_m + o.v_rel_ned_mps * dt),
            vel_ned_mps: -o.v_rel_ned_mps,
            cov_ned_m2: o.cov_ned_m2,
            time_ms: 0,
        })
    }

    /// A vehicle that follows us reported its position (its ATCC names our code).
    /// Right of way: a follower keeps clear of its leader, so its leader does not
    /// move for it. Were both to keep each other's keep-out, a follower whose slot
    /// lies inside ours (the GPS σ widens it) would push us on, follow, and push
    /// again: a chase. We keep out of half the minimum separation round it only,
    /// an emergency bubble its own guard should never let us near.
    pub fn on_follower(&mut self, id: u8, pos: GeoPoint, vel_ned_mps: Vector3<f64>, now_s: f64) {
        self.insert_neighbour(id, pos, vel_ned_mps, Kin::Follower, now_s);
    }

    fn insert_neighbour(
        &mut self,
        id: u8,
        pos: GeoPoint,
        vel_ned_mps: Vector3<f64>,
        kin: Kin,
        now_s: f64,
    ) {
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
                    kin,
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
        let accepted = if atcc_fresh {
            self.fuse_fix(&fix, &at, &leader, &frame, &u, rho_rssi, now_s)
        } else {
            self.array_only_fix(&fix, &at, &u, rho_rssi)
        };
        let Some(fix_range) = accepted else { return };
        self.counters.doa_accepted += 1;
        self.fix_range_m = Some(fix_range);
        self.last_fix_s = Some(fix.time_s);
        self.doa_seen_s = Some(now_s);
    }

    /// A fix with the leader's ATCC fresh: fused with the radioed GPS vector
    /// (gated, checked for consistency), then the relative filter and the GPS
    /// correction updated. The range along the bearing when accepted.
    #[allow(clippy::too_many_arguments)]
    fn fuse_fix(
        &mut self,
        fix: &DoaFix,
        at: &OwnSample,
        leader: &LeaderTrack,
        frame: &LocalFrame,
        u: &Vector3<f64>,
        rho_rssi: f64,
        now_s: f64,
    ) -> Option<f64> {
        let then = self.leader_at(frame, leader, fix.time_s);
        let r_gps = then.ned_m - at.ned_m;
        let Some(fused) = self.fuse(fix, &at.att, rho_rssi, &r_gps) else {
            self.counters.doa_outliers += 1;
            self.rejected_s = Some(now_s);
            return None;
        };
        // Every fix counts towards the consistency, the refused ones too.
        let consistent = self.consistent_after(fused.nis, fix.time_s);
        if fused.nis > self.cfg.fusion_gate_chi2 {
            self.counters.doa_outliers += 1;
            self.rejected_s = Some(now_s);
            return None;
        }
        if !consistent {
            self.counters.doa_inconsistent += 1;
            self.rejected_s = Some(now_s);
            return None;
        }
        let r_doa = fused.r_ned_m;
        let rho = u.dot(&r_doa);
        // The relative vector, predicted over the frame gap by the relative
        // velocity (small in formation) and low-passed.
        let v_rel = then.vel_ned_mps - at.vel_ned_mps;
        if let Some(f) = self.rel
            && now_s - f.at_s <= self.cfg.doa_max_age_s
        {
            let predicted = f.r_ned_m + v_rel * (fix.time_s - f.fix_time_s);
            if !self.bearing_consistent(u, &predicted) {
                return None;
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
            cov_ned_m2: fused.cov_ned_m2,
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
        Some(rho)
    }

    /// A fix without a fresh ATCC: the array alone (bearing and range from the
    /// received power) keeps the leader's estimate. The range when accepted.
    fn array_only_fix(
        &mut self,
        fix: &DoaFix,
        at: &OwnSample,
        u: &Vector3<f64>,
        rho_rssi: f64,
    ) -> Option<f64> {
        if !(rho_rssi.is_finite() && rho_rssi > 0.0) {
            self.counters.doa_refused += 1;
            return None;
        }
        let raw = at.ned_m + rho_rssi * u;
        if let Some(d) = self.doa_leader
            && fix.time_s > d.fix_time_s
        {
            let predicted = d.ned_m + d.vel_ned_mps * (fix.time_s - d.fix_time_s) - at.ned_m;
            if !self.bearing_consistent(u, &predicted) {
                return None;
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
        Some(rho_rssi)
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

    /// Covariance of the GPS relative vector as the array is weighed against it
    /// (both receivers' private errors; with RTK, the ATCC's age), NED m².
    fn gps_rel_cov(&self) -> Matrix3<f64> {
        if self.rtk {
            diag_cov(self.cfg.rtk_rel_sigma_m, 2.0 * self.cfg.rtk_rel_sigma_m)
        } else {
            diag_cov(self.cfg.gps_rel_sigma_m, self.cfg.gps_rel_sigma_v_m)
        }
    }

    /// Covariance of a vehicle's reported position relative to ours, for its
    /// keep-out, NED m².
    fn position_cov(&self) -> Matrix3<f64> {
        if self.rtk {
            diag_cov(
                self.cfg.rtk_position_sigma_m,
                2.0 * self.cfg.rtk_position_sigma_m,
            )
        } else {
            diag_cov(self.cfg.position_sigma_m, self.cfg.position_sigma_v_m)
        }
    }

    /// The bearing's 1-σ in azimuth and elevation, rad: the fix's own when the
    /// direction finder gives them, else `σ0/√SINR`; never below the floor.
    fn bearing_sigma_rad(&self, fix: &DoaFix) -> (f64, f64) {
        let floor = self.cfg.doa_sigma_floor_deg.max(0.0);
        let (az, el) = match fix.sigma_deg {
            Some(s) if s.az_deg.is_finite() && s.el_deg.is_finite() => (s.az_deg, s.el_deg),
            _ => {
                let snr = 10f64.powf(fix.sinr_db / 10.0).max(1e-3);
                let s = self.cfg.doa_sigma_0db_deg.max(0.0) / snr.sqrt();
                (s, s)
            }
        };
        let bound = |s: f64| s.abs().hypot(floor).max(1e-4).to_radians();
        (bound(az), bound(el))
    }

    /// One fix fused with the GPS relative vector `r_gps` by their covariances: the
    /// bearing constrains the two directions across the line of sight (σ = ρ·σ_θ),
    /// the beacon's range the third (σ from FOLL_RANGE_W: w = σ_gps² / (σ_gps² +
    /// σ_ρ²) along the line of sight, so w keeps its meaning), the GPS all three.
    /// `None` for a non-positive range.
    fn fuse(
        &self,
        fix: &DoaFix,
        att: &UnitQuaternion<f64>,
        rho_rssi: f64,
        r_gps: &Vector3<f64>,
    ) -> Option<Fused> {
        let (az, el) = (fix.dir.az_deg.to_radians(), fix.dir.el_deg.to_radians());
        let u = att * fix.dir.unit_vector();
        let e_az = att * Vector3::new(-az.sin(), az.cos(), 0.0);
        let e_el = att * Vector3::new(-el.sin() * az.cos(), -el.sin() * az.sin(), -el.cos());
        let p = self.gps_rel_cov();
        let p_inv = p.try_inverse()?;
        let along_info = u.dot(&(p_inv * u));
        let w = self.cfg.range_weight.clamp(0.0, 1.0 - 1e-9);
        let rssi = rho_rssi.is_finite() && rho_rssi > 0.0 && w > 0.0;
        // The range measured along u: the beacon's, else the GPS's own along u.
        let (rho, range_info) = if rssi {
            (rho_rssi, along_info * w / (1.0 - w))
        } else {
            (u.dot(&(p_inv * r_gps)) / along_info, 0.0)
        };
        if !(rho.is_finite() && rho > 0.0) {
            return None;
        }
        let (s_az, s_el) = self.bearing_sigma_rad(fix);
        let var_az = (rho * el.cos().abs().max(0.05) * s_az).powi(2);
        let var_el = (rho * s_el).powi(2);
        let (uu, aa, ee) = (
            u * u.transpose(),
            e_az * e_az.transpose(),
            e_el * e_el.transpose(),
        );
        let r_inv = range_info * uu + aa / var_az + ee / var_el;
        let z = rho * u;
        let cov = (p_inv + r_inv).try_inverse()?;
        let r_ned_m = cov * (p_inv * r_gps + r_inv * z);
        // The innovation against the GPS, with a range that says nothing counted
        // as a very loose one.
        let var_range = if range_info > 0.0 {
            1.0 / range_info
        } else {
            1e6
        };
        let s_cov = p + var_range * uu + var_az * aa + var_el * ee;
        let y = z - r_gps;
        let nis = y.dot(&(s_cov.try_inverse()? * y));
        nis.is_finite().then_some(Fused {
            r_ned_m,
            cov_ned_m2: cov,
            nis,
        })
    }

    /// Folds a fix's innovation into the running consistency (capped, so one wild
    /// fix counts as at most four gates) and says whether the array agrees with the
    /// GPS after it. Losing agreement drops the array's filter and correction.
    fn consistent_after(&mut self, nis: f64, fix_time_s: f64) -> bool {
        let gate = self.cfg.fusion_gate_chi2.max(0.0);
        let x = nis.min(4.0 * gate);
        let c = match self.consistency {
            Some(c) if fix_time_s > c.fix_time_s => {
                let a = low_pass_gain(fix_time_s - c.fix_time_s, self.cfg.fusion_nis_tau_s);
                let nis_mean = c.nis_mean + a * (x - c.nis_mean);
                // Hysteresis: back in once the mean is well inside the gate.
                let consistent = if c.consistent {
                    nis_mean <= gate
                } else {
                    nis_mean <= 0.5 * gate
                };
                Consistency {
                    nis_mean,
                    fix_time_s,
                    consistent,
                }
            }
            Some(c) => c,
            None => Consistency {
                nis_mean: x,
                fix_time_s,
                consistent: x <= gate,
            },
        };
        if !c.consistent {
            self.rel = None;
            self.corr = None;
        }
        self.consistency = Some(c);
        c.consistent
    }

    /// The setpoint and state at `now_s`.
    pub fn update(&mut self, own: &OwnState, now_s: f64) -> GuidanceOutput {
        self.push_own(own);
        let timeout = self.cfg.neighbour_timeout_s;
        self.neighbours.retain(|_, n| now_s - n.rx_s <= timeout);
        self.neighbour_rel.retain(|_, r| now_s - r.rx_s <= timeout);
        let idle = GuidanceOutput {
            setpoint: None,
            state: FollowState::Idle,
            action: None,
            est_offset_error_m: f64::NAN,
            rel_source: RelSource::Gps,
            separation: None,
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
        let gps_cov = self.position_cov();
        let consistent = self.consistency.is_none_or(|c| c.consistent);
        let atcc_fresh = self
            .atcc_heard_s
            .is_some_and(|t| now_s - t <= self.cfg.follow_timeout_s);
        // The fused relative vector (leader − own), carried to now, with its
        // covariance: what the setpoint flies on while the array agrees.
        let leader_now = self.leader_at(&frame, &leader, now_s);
        let own_rel = match self.rel {
            Some(f)
                if atcc_fresh
                    && doa_used
                    && consistent
                    && now_s - f.at_s <= self.cfg.doa_max_age_s =>
            {
                let v_rel = leader_now.vel_ned_mps - own.vel_ned_mps;
                let dt = self.clamp_extrapolation(now_s - f.fix_time_s);
                Some(RelOut {
                    at_s: now_s,
                    r_ned_m: f.r_ned_m + v_rel * dt,
                    cov_ned_m2: f.cov_ned_m2,
                    v_rel_ned_mps: v_rel,
                })
            }
            _ => None,
        };
        self.rel_out = own_rel;
        let mut obstacles = self.neighbour_obstacles(&frame, own_ned, own_rel.as_ref(), now_s);
        let fallback = if doa_used
            && (!consistent
                || self
                    .rejected_s
                    .is_some_and(|t| now_s - t <= self.cfg.doa_max_age_s))
        {
            RelSource::GpsFallback
        } else {
            RelSource::Gps
        };

        let (sp_ned, vel, accel, yaw_deg, err, rel, state) = if age <= self.cfg.follow_timeout_s {
            let now = leader_now;
            // The leader's heading unwrapped (the way it turned), extrapolated.
            let unwrapped = self.yaw_unwrapped.map_or(leader.yaw_deg, |(_, u)| u);
            let (leader_ned, leader_vel, leader_accel, target_yaw, yaw_rate_dps, rel, cov) =
                if atcc_fresh {
                    let target = unwrapped + (now.yaw_deg - leader.yaw_deg);
                    match own_rel {
                        Some(o) => (
                            own_ned + o.r_ned_m,
                            now.vel_ned_mps,
                            now.accel_ff_ned_mss,
                            target,
                            now.yaw_rate_dps,
                            RelSource::Doa,
                            o.cov_ned_m2,
                        ),
                        _ => {
                            // The remembered correction bridges gaps in the
                            // array's fixes, not fixes it refuses.
                            let c = if doa_used && fallback == RelSource::Gps {
                                self.correction_at(now_s)
                            } else {
                                Vector3::zeros()
                            };
                            (
                                now.ned_m + c,
                                now.vel_ned_mps,
                                now.accel_ff_ned_mss,
                                target,
                                now.yaw_rate_dps,
                                fallback,
                                gps_cov,
                            )
                        }
                    }
                } else if let Some(d) = self.doa_leader {
                    // Radio lost: the heading stays at the last ATCC's (its turn rate
                    // is not carried on for seconds).
                    let dt = self.clamp_extrapolation(now_s - d.fix_time_s);
                    (
                        d.ned_m + d.vel_ned_mps * dt,
                        d.vel_ned_mps,
                        Vector3::zeros(),
                        unwrapped,
                        0.0,
                        RelSource::Doa,
                        gps_cov,
                    )
                } else {
                    // Seen on the array before any usable fix: fly on the last ATCC.
                    (
                        now.ned_m,
                        Vector3::zeros(),
                        Vector3::zeros(),
                        unwrapped,
                        0.0,
                        RelSource::Gps,
                        gps_cov,
                    )
                };
            // The slot is carried round the leader at a bounded rate, the way the
            // leader turned: never across it.
            let (yaw_deg, w_dps) = self.slot_heading(target_yaw, yaw_rate_dps, now_s);
            let offset_ned = heading_to_ned(&self.cfg.offset.as_vector(), yaw_deg.to_radians());
            let r = leader_ned - own_ned;
            let r_des = -offset_ned;
            // The offset turns with the slot: its rate of change is fed forward with
            // the leader's velocity, and (with the leader's measured acceleration)
            // its centripetal acceleration −ω²·offset.
            let w = w_dps.to_radians();
            let turn_vel = Vector3::new(-w * offset_ned.y, w * offset_ned.x, 0.0);
            let accel_ff = if self.motion.accel_measured && self.cfg.accel_feed_forward {
                beyond_deadband(leader_accel, self.cfg.accel_ff_deadband_mss)
                    - w * w * Vector3::new(offset_ned.x, offset_ned.y, 0.0)
            } else {
                Vector3::zeros()
            };
            obstacles.push(Obstacle {
                sysid: None,
                ned_m: leader_ned,
                vel_ned_mps: leader_vel,
                cov_ned_m2: cov,
                gives_way: false,
            });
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
            let leader_ned = leader_now.ned_m;
            obstacles.push(Obstacle {
                sysid: None,
                ned_m: leader_ned,
                vel_ned_mps: Vector3::zeros(),
                cov_ned_m2: gps_cov,
                gives_way: false,
            });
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
        let mut separation = None;
        let setpoint = fly.then(|| {
            let (p, v, a, shift) =
                self.separate(sp_ned, vel, accel, own_ned, own.vel_ned_mps, &obstacles);
            separation = shift;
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
            separation,
        }
    }

    /// The formation heading at `now_s` (deg, unwrapped) and its rate (deg/s):
    /// the leader's (unwrapped) heading `target_deg` through the slot's limiter
    /// (rf_model::formation), which the bridge's report judges against too.
    fn slot_heading(&mut self, target_deg: f64, leader_rate_dps: f64, now_s: f64) -> (f64, f64) {
        let dt = self.slot_t_s.map_or(0.0, |t| now_s - t);
        self.slot_t_s = Some(now_s);
        self.slot.step(target_deg, leader_rate_dps, dt)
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

    /// Every vehicle the formation tree places relative to us, by system id: its
    /// position minus ours (NED, m) and that vector's covariance. Each follower
    /// reports its position from its leader as its array measured it; with our
    /// own fix of our leader, the chain up (our leader to its leader, and so on)
    /// and down again (a vehicle from the one it follows) places every vehicle
    /// whose chain is complete to the arrays' accuracy, the covariances added
    /// along the way. A follower of ours hangs from us directly.
    fn tree_anchors(
        &self,
        own_rel: Option<&RelOut>,
        now_s: f64,
    ) -> BTreeMap<u8, (Vector3<f64>, Matrix3<f64>)> {
        let latency = self.cfg.link_latency_s;
        let max_age = self.cfg.doa_max_age_s;
        // A report carried over its age by the sender's velocity relative to its
        // leader.
        let report = |id: u8| {
            let r = self
                .neighbour_rel
                .get(&id)
                .filter(|r| now_s - r.rx_s <= max_age)?;
            let dt = self.clamp_extrapolation(now_s - r.rx_s + latency);
            Some((r.rel.pos_ned_m + r.rel.vel_ned_mps * dt, r.rel.cov_ned_m2))
        };
        let leader = own_rel.map(|o| (o.r_ned_m, o.cov_ned_m2));
        let mut anchors = BTreeMap::new();
        // Up from our leader.
        if let (Some((id, follows)), Some(l)) = (self.leader_ids, leader) {
            anchors.insert(id, l);
            let (mut id, mut follows) = (id, follows);
            while let Some(next) = follows {
                if anchors.contains_key(&next) {
                    break;
                }
                let (Some(&(a, c)), Some((r, rc))) = (anchors.get(&id), report(id)) else {
                    break;
                };
                anchors.insert(next, (a - r, c + rc));
                follows = match self.neighbours.get(&next).map(|n| n.kin) {
                    Some(Kin::Other { leader }) => leader,
                    _ => None,
                };
                id = next;
            }
        }
        // Down from every placed vehicle, a tier per pass.
        for _ in 0..8 {
            let mut added = false;
            for (&id, n) in &self.neighbours {
                if anchors.contains_key(&id) {
                    continue;
                }
                let base = match n.kin {
                    Kin::Follower => Some((Vector3::zeros(), Matrix3::zeros())),
                    Kin::Sibling => leader,
                    Kin::Other { leader: Some(l) } => anchors.get(&l).copied(),
                    Kin::Other { leader: None } => None,
                };
                if let (Some((a, c)), Some((r, rc))) = (base, report(id)) {
                    anchors.insert(id, (a + r, c + rc));
                    added = true;
                }
            }
            if !added {
                break;
            }
        }
        anchors
    }

    /// Every neighbour as an obstacle: where its ATCC puts it (both GPS errors
    /// in its covariance), or where the formation tree puts it
    /// ([`Guidance::tree_anchors`]: the arrays' errors only) when that is the
    /// tighter of the two.
    fn neighbour_obstacles(
        &mut self,
        frame: &LocalFrame,
        own_ned: Vector3<f64>,
        own_rel: Option<&RelOut>,
        now_s: f64,
    ) -> Vec<Obstacle> {
        let latency = self.cfg.link_latency_s;
        let cov = self.position_cov();
        let anchors = self.tree_anchors(own_rel, now_s);
        let neighbours: Vec<(u8, Neighbour)> =
            self.neighbours.iter().map(|(id, n)| (*id, *n)).collect();
        let mut out = Vec::with_capacity(neighbours.len());
        for (id, n) in neighbours {
            let gives_way = n.kin == Kin::Follower;
            let relative = anchors
                .get(&id)
                .filter(|(_, c)| c.trace() < cov.trace())
                .map(|(a, c)| (own_ned + a, *c));
            let obstacle = match relative {
                Some((ned_m, cov_ned_m2)) => {
                    self.counters.separation_relative += 1;
                    Obstacle {
                        sysid: Some(id),
                        ned_m,
                        vel_ned_mps: n.vel_ned_mps,
                        cov_ned_m2,
                        gives_way,
                    }
                }
                None => {
                    let age = now_s - n.rx_s + latency;
                    let dt = self.clamp_extrapolation(age);
                    if dt != age {
                        self.counters.extrapolation_clamped += 1;
                    }
                    Obstacle {
                        sysid: Some(id),
                        ned_m: frame.ned_of(&n.pos) + n.vel_ned_mps * dt,
                        vel_ned_mps: n.vel_ned_mps,
                        cov_ned_m2: cov,
                        gives_way,
                    }
                }
            };
            out.push(obstacle);
        }
        out
    }

    /// The keep-out radius of `o` seen along the unit vector `n` (from it towards
    /// us): the minimum separation, plus the autopilot's tracking margin, plus
    /// `separation_sigmas` σ of its position relative to ours along that line.
    fn keep_out(cfg: &GuidanceConfig, o: &Obstacle, n: &Vector3<f64>) -> f64 {
        if o.gives_way {
            return 0.5 * cfg.min_separation_m;
        }
        let var = n.dot(&(o.cov_ned_m2 * n)).max(0.0);
        cfg.min_separation_m
            + cfg.separation_margin_m.max(0.0)
            + cfg.separation_sigmas.max(0.0) * var.sqrt()
    }

    /// Keeps the setpoint `p` and the straight path to it clear of every obstacle's
    /// keep-out. The path first: own position to `p` (which moves on with `vel`)
    /// against each obstacle moving with its velocity over `separation_horizon_s`;
    /// where it would pass inside, the setpoint is moved sideways until the path
    /// passes at the keep-out (the follower goes round, not across).
    /// Then the point: moved radially out of every keep-out (up to 8 passes for
    /// crowds). The velocity and acceleration components closing on a vehicle the
    /// setpoint was moved for are removed.
    fn separate(
        &mut self,
        p: Vector3<f64>,
        vel: Vector3<f64>,
        accel: Vector3<f64>,
        own_ned: Vector3<f64>,
        own_vel: Vector3<f64>,
        obstacles: &[Obstacle],
    ) -> (
        Vector3<f64>,
        Vector3<f64>,
        Vector3<f64>,
        Option<SeparationShift>,
    ) {
        let min = self.cfg.min_separation_m;
        if min.is_nan() || min <= 0.0 || obstacles.is_empty() {
            return (p, vel, accel, None);
        }
        // Slightly beyond, so that rounding in the global conversion stays outside.
        let beyond = |r: f64| r * (1.0 + 1e-6) + 1e-6;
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
        let cfg = self.cfg;
        let radius = |q: &Vector3<f64>, o: &Obstacle| Self::keep_out(&cfg, o, &away(q, &o.ned_m));
        // How far q is outside the nearest keep-out (negative: inside).
        let margin = |q: &Vector3<f64>| {
            obstacles
                .iter()
                .map(|o| (q - o.ned_m).norm() - radius(q, o))
                .fold(f64::INFINITY, f64::min)
        };
        let mut q = p;
        let mut pushed = false;
        let mut path_pushed = false;
        // The largest single push and the obstacle that made it.
        let mut largest: Option<(f64, &Obstacle)> = None;
        fn note<'a>(amount: f64, o: &'a Obstacle, largest: &mut Option<(f64, &'a Obstacle)>) {
            if largest.is_none_or(|(a, _)| amount > a) {
                *largest = Some((amount, o));
            }
        }
        let horizon = self.cfg.separation_horizon_s.max(0.0);
        // Closing too fast to stop outside a keep-out (the autopilot's reaction,
        // then braking at its deceleration): the setpoint asks for no more
        // closing, no nearer that vehicle than we are, so that the autopilot
        // brakes now. A follower catching up on a leader that slows overshoots
        // its slot otherwise (a string of tiers amplifies it: 2.5, 3.3, 4.2 m/s
        // for a 2 m/s mission in `tiers`).
        // Each vehicle we brake for, the unit vector from it to us, and the
        // deceleration that stops our closing at its keep-out.
        let mut braking: Vec<(&Obstacle, Vector3<f64>, f64)> = Vec::new();
        let brake = self.cfg.separation_brake_mss;
        if brake > 0.0 {
            for o in obstacles.iter().filter(|o| !o.gives_way) {
                let rel = own_ned - o.ned_m;
                let dist = rel.norm();
                if dist < 1e-6 {
                    continue;
                }
                let n = rel / dist;
                // Less what the two velocities' noise can make of nothing.
                let closing = -(own_vel - o.vel_ned_mps).dot(&n) - CLOSING_NOISE_MPS;
                if closing <= 0.0 {
                    continue;
                }
                let stop = closing * self.cfg.separation_react_s.max(0.0)
                    + closing * closing / (2.0 * brake);
                let gap = dist - radius(&own_ned, o);
                if stop <= gap {
                    continue;
                }
                let short = dist - (q - o.ned_m).dot(&n);
                if short > 0.0 {
                    q += n * short;
                }
                note(short.max(0.0), o, &mut largest);
                // Stop at the keep-out; inside it already, within a short distance
                // (not all the braking there is for a drift of centimetres a second).
                let decel = (closing * closing / (2.0 * gap.max(BRAKE_MIN_GAP_M))).min(brake);
                braking.push((o, n, decel));
            }
        }
        // Two paths: the straight one, and the one an autopilot still busy with its
        // altitude (a takeoff climb) flies, horizontal first at its own height.
        for o in obstacles {
            for level_first in [false, true] {
                // Level already: the level path is the straight one.
                if level_first && (q.z - own_ned.z).abs() < 0.1 {
                    continue;
                }
                let end = if level_first {
                    Vector3::new(q.x, q.y, own_ned.z)
                } else {
                    q
                };
                let start = own_ned - o.ned_m;
                // Already at or inside its keep-out: the path does not bring us
                // there, and going round it would throw the setpoint metres away
                // (a lattice tighter than the widened keep-out, every vehicle
                // climbing); the point stage moves us out instead.
                if start.norm() <= radius(&own_ned, o) {
                    continue;
                }
                let m = (end - own_ned) + (vel - o.vel_ned_mps) * horizon;
                if m.norm() < 1e-9 {
                    continue;
                }
                let s = (-start.dot(&m) / m.norm_squared()).clamp(0.0, 1.0);
                let d = start + s * m;
                let r_keep = radius(&(o.ned_m + d), o);
                // Closest at the start: nothing to do on the path; at the end of
                // the straight path the point stage below handles it, but the end
                // of the level path is a point the point stage does not see.
                if s <= 1e-3 || (s >= 1.0 - 1e-3 && !level_first) || d.norm() >= r_keep {
                    continue;
                }
                // Round the near side: the closest point's side, else (head-on) the
                // horizontal perpendicular of the path on our right.
                let n = if d.norm() > 1e-3 {
                    d.normalize()
                } else {
                    let side = Vector3::new(-m.y, m.x, 0.0);
                    if side.norm() > 1e-9 {
                        side.normalize()
                    } else {
                        Vector3::new(0.0, 0.0, -1.0)
                    }
                };
                // Moving the end by δ moves the closest point by s·δ: the path then
                // passes at the keep-out (an end far past the obstacle moves little),
                // by no more than the keep-out itself.
                let amount = ((beyond(r_keep) - d.norm()) / s.max(0.2)).min(r_keep);
                q += n * amount;
                note(amount, o, &mut largest);
                path_pushed = true;
            }
        }
        for _ in 0..8 {
            let mut moved = false;
            for o in obstacles {
                let r_keep = radius(&q, o);
                if (q - o.ned_m).norm() < r_keep {
                    note(r_keep - (q - o.ned_m).norm(), o, &mut largest);
                    q = o.ned_m + away(&q, &o.ned_m) * beyond(r_keep);
                    moved = true;
                    pushed = true;
                }
            }
            if !moved {
                break;
            }
        }
        if margin(&q) < 0.0 {
            // Crowded: try staying put, or stepping straight away from each one.
            let mut candidates = vec![own_ned];
            candidates.extend(
                obstacles
                    .iter()
                    .map(|o| o.ned_m + away(&own_ned, &o.ned_m) * beyond(radius(&own_ned, o))),
            );
            q = candidates
                .into_iter()
                .chain(std::iter::once(q))
                .max_by(|a, b| margin(a).total_cmp(&margin(b)))
                .unwrap_or(q);
            if margin(&q) < 0.0 {
                self.counters.separation_unresolved += 1;
            }
        }
        if !pushed && !path_pushed && braking.is_empty() {
            return (p, vel, accel, None);
        }
        if !braking.is_empty() {
            self.counters.separation_brakes += 1;
        }
        // Never more than one keep-out from where the guidance wanted to be: in a
        // crowd the pushes of many vehicles add up (setpoints 5–17 m away in
        // `scale`, where the vehicles then met), and a setpoint that leaps does
        // not separate anyone.
        let max_shift = obstacles.iter().map(|o| radius(&p, o)).fold(min, f64::max);
        let shift = q - p;
        if shift.norm() > max_shift {
            q = p + shift * (max_shift / shift.norm());
            self.counters.separation_capped += 1;
        }
        if pushed {
            self.counters.separation_pushes += 1;
        }
        if path_pushed {
            self.counters.separation_path_pushes += 1;
        }
        let (mut v, mut a) = (vel, accel);
        for o in obstacles {
            let d = q - o.ned_m;
            let near = d.norm() < radius(&q, o) * 1.01
                || braking.iter().any(|(b, _, _)| std::ptr::eq(*b, o));
            if near && d.norm() > 1e-9 {
                let n = d.normalize();
                let closing = (v - o.vel_ned_mps).dot(&n);
                if closing < 0.0 {
                    v -= closing * n;
                }
                let closing_a = a.dot(&n);
                if closing_a < 0.0 {
                    a -= closing_a * n;
                }
            }
        }
        // Braking: at least the deceleration that stops our closing in time, away
        // from the vehicle along the line from it to us.
        for (_, n, decel) in &braking {
            let along = a.dot(n);
            if along < *decel {
                a += n * (decel - along);
            }
        }
        let shift = largest.map(|(_, o)| SeparationShift {
            shift_m: (q - p).norm(),
            by_sysid: o.sysid,
            keep_out_m: radius(&q, o),
            distance_m: (q - o.ned_m).norm(),
        });
        (q, v, a, shift)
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

/// A diagonal NED covariance from horizontal and vertical σ (each at least 1 mm).
fn diag_cov(h_m: f64, v_m: f64) -> Matrix3<f64> {
    let (h, v) = (h_m.max(1e-3).powi(2), v_m.max(1e-3).powi(2));
    Matrix3::from_diagonal(&Vector3::new(h, h, v))
}

/// Gain of a first-order low-pass for a step of `dt` with time constant `tau`.
fn low_pass_gain(dt: f64, tau: f64) -> f64 {
    if tau <= 0.0 {
        1.0
    } else {
        1.0 - (-dt.max(0.0) / tau).exp()
    }
}
