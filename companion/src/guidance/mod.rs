//! Guidance: from the leader's ATCC (radio), its direction on the array (DoA) and the
//! vehicle's own state to position + velocity setpoints for the autopilot.
//!
//! Pure logic: no sockets, no clocks. The run loop feeds [`Guidance::on_atcc`],
//! [`Guidance::on_doa`] and [`Guidance::on_neighbour`] as messages arrive and calls
//! [`Guidance::update`] at the setpoint rate; [`setpoint_message`] turns the result
//! into the SET_POSITION_TARGET_GLOBAL_INT the autopilot accepts. The law and the
//! reasoning behind it are in the crate README ("Guidance").
//!
//! Times (`*_time_s`, `now_s`) are one mission clock in seconds (the array frames'
//! time in SITL); the leader's ATCC `sender_time_s` is read on the same clock when
//! [`GuidanceConfig::sender_clock_shared`] is set.

pub mod accel;
mod follow;
pub mod frames;
mod message;
mod offset;

pub use accel::AccelEstimator;
pub use follow::{Guidance, GuidanceCounters};

pub use message::{
    SETPOINT_TYPE_MASK, SetpointFrame, setpoint_message, setpoint_message_local_ned,
};
pub use offset::{Offset, Preset};

use nalgebra::Vector3;
use rf_model::Direction;
use rf_model::geo::GeoPoint;

use crate::df::FrameResult;

/// Which relative vector the law flies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuidanceMode {
    /// GPS relative vector corrected by the array's direction and the beacon's
    /// received power (FOLL_GUIDANCE 0).
    #[default]
    Doa,
    /// Both vehicles' GPS only; the array is ignored (FOLL_GUIDANCE 1): the baseline.
    GpsOnly,
}

/// What to do once the leader has been lost for FOLL_TIMEOUT + FOLL_FS_TIMEOUT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FsAction {
    /// Keep holding where the hold began (FOLL_FS_ACTION 0).
    Hold,
    /// Return to launch (FOLL_FS_ACTION 1, the default).
    #[default]
    Rtl,
    /// Land where it is (FOLL_FS_ACTION 2).
    Land,
}

impl FsAction {
    /// From the FOLL_FS_ACTION parameter value.
    pub fn from_param(value: f32) -> Option<Self> {
        match value {
            0.0 => Some(Self::Hold),
            1.0 => Some(Self::Rtl),
            2.0 => Some(Self::Land),
            _ => None,
        }
    }

    /// The FOLL_FS_ACTION parameter value.
    pub fn param(self) -> f32 {
        match self {
            Self::Hold => 0.0,
            Self::Rtl => 1.0,
            Self::Land => 2.0,
        }
    }
}

/// The follower's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FollowState {
    /// No leader heard or seen since start (or since the leader changed).
    Idle,
    /// Following: setpoints track the leader.
    Follow,
    /// The leader lost for FOLL_TIMEOUT: holding where the hold began.
    Hold,
    /// Lost for FOLL_FS_TIMEOUT more: the failsafe action is in force.
    Failsafe(FsAction),
}

impl FollowState {
    /// The telemetry name ("idle", "follow", "hold", "failsafe").
    pub fn name(&self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Follow => "follow",
            Self::Hold => "hold",
            Self::Failsafe(_) => "failsafe",
        }
    }
}

/// Where the relative vector of the last setpoint came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RelSource {
    /// The array's bearing (and the beacon's range) fused with the GPS relative
    /// vector by their covariances.
    Doa,
    /// GPS positions only (gps-only mode, or no recent DoA fix).
    Gps,
    /// GPS positions only although the array sees the leader: its fixes failed the
    /// innovation gate, or their running consistency did (a wrong bearing).
    GpsFallback,
}

impl RelSource {
    /// The telemetry name ("doa", "gps", "gps-fallback").
    pub fn name(&self) -> &'static str {
        match self {
            Self::Doa => "doa",
            Self::Gps => "gps",
            Self::GpsFallback => "gps-fallback",
        }
    }
}

/// The leader as its last ATCC told it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderTrack {
    /// Position (altitude AMSL) from the leader's GLOBAL_POSITION_INT.
    pub pos: GeoPoint,
    /// Velocity NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Acceleration NED, m/s², as the leader measured it on board (FOLLOW_TARGET
    /// `acc`); `None` when its ATCC does not carry one.
    pub accel_ned_mss: Option<Vector3<f64>>,
    /// Heading, degrees clockwise from north.
    pub yaw_deg: f64,
    /// The ATCC timestamp on the leader's mission clock, s.
    pub sender_time_s: f64,
    /// When this companion received it, own mission clock, s.
    pub receive_time_s: f64,
    /// The leader's beacon transmit power, dBm (for the RSSI range).
    pub beacon_power_dbm: f64,
}

/// This vehicle's state from its autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnState {
    /// Position (altitude AMSL) from GLOBAL_POSITION_INT.
    pub pos: GeoPoint,
    /// Velocity NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude from ATTITUDE, radians (ZYX Euler).
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// When this state was valid, mission clock, s.
    pub time_s: f64,
}

/// The leader's direction measured by the array in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoaFix {
    /// Direction towards the leader, body frame (FRD azimuth/elevation).
    pub dir: Direction,
    /// The leader's received power per element, dBm: its code's power, so that a
    /// beacon in line with it does not make it look nearer.
    pub power_dbm: f64,
    /// The leader's SINR after the beamformer, dB.
    pub sinr_db: f64,
    /// The frame's time, mission clock, s.
    pub time_s: f64,
    /// 1-σ of the azimuth and elevation, deg, when the direction finder gives them;
    /// `None`: modelled from the SINR ([`GuidanceConfig::doa_sigma_0db_deg`],
    /// [`GuidanceConfig::doa_sigma_floor_deg`]).
    pub sigma_deg: Option<AngleSigma>,
}

/// Per-fix 1-σ of a direction, degrees (azimuth as an angle of azimuth, so the
/// error across the line of sight is `ρ·cos(el)·σ_az`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleSigma {
    pub az_deg: f64,
    pub el_deg: f64,
}

impl DoaFix {
    /// The leader fix of a pipeline result, if the leader was identified.
    pub fn from_frame(result: &FrameResult, time_s: f64) -> Option<Self> {
        let leader = result.leader.as_ref()?;
        Some(Self {
            dir: leader.dir,
            power_dbm: 10.0 * leader.code_power.max(1e-30).log10(),
            sinr_db: leader.sinr_db,
            time_s,
            sigma_deg: None,
        })
    }
}

/// The paper's angle errors (eq. 1a/1b), degrees: preset minus measured, azimuth
/// wrapped into (−180, 180].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AngleErrors {
    pub az_deg: f64,
    pub el_deg: f64,
}

/// Eq. 1a/1b for one fix: the measured direction to the leader, taken from the body
/// frame to NED by the own attitude and into the leader's heading frame by its yaw,
/// against the preset angles of `offset`. Zero when the follower sits exactly at its
/// offset, whatever its own heading.
pub fn angle_errors(
    fix: &DoaFix,
    own: &OwnState,
    leader_yaw_deg: f64,
    offset: &Offset,
) -> AngleErrors {
    let ned = frames::rotate_body_to_ned(
        &fix.dir.unit_vector(),
        own.roll_rad,
        own.pitch_rad,
        own.yaw_rad,
    );
    let in_leader = frames::heading_to_ned(&ned, -leader_yaw_deg.to_radians());
    let measured = Direction::from_vector(&in_leader);
    let preset = offset.preset_angles();
    AngleErrors {
        az_deg: rf_model::geometry::wrap_deg_180(preset.az_deg - measured.az_deg),
        el_deg: preset.el_deg - measured.el_deg,
    }
}

/// Settings of the guidance law. Defaults follow the parameter table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceConfig {
    /// Where to fly relative to the leader (FOLL_OFS_X/Y/Z), leader heading frame.
    pub offset: Offset,
    /// DoA-aided or gps-only (FOLL_GUIDANCE).
    pub mode: GuidanceMode,
    /// Age the ATCC timestamps do not show (the leader's GPS/autopilot pipeline
    /// before stamping, and the time until our setpoint acts), s; added to the
    /// measured age when extrapolating the leader.
    pub link_latency_s: f64,
    /// Weight of the RSSI range against the GPS range along the DoA (FOLL_RANGE_W),
    /// 0..1.
    pub range_weight: f64,
    /// Time constant of the low-pass on the array's relative vector (frame-rate
    /// updates, predicted by the relative velocity between frames), s.
    pub doa_filter_tau_s: f64,
    /// Time constant of the remembered array − GPS correction (the GPS bias
    /// difference), s: long enough to average GPS noise, short against bias drift.
    pub correction_tau_s: f64,
    /// A fix older than this no longer counts as current: the relative vector falls
    /// back to GPS plus the remembered correction (the output says `Gps`), s.
    pub doa_max_age_s: f64,
    /// After that, the remembered correction fades with this time constant, s (GPS
    /// biases drift slowly, so an old correction is better than none for a while).
    pub doa_decay_tau_s: f64,
    /// Minimum SINR for a DoA fix to be used, dB.
    pub min_doa_sinr_db: f64,
    /// 1-σ per horizontal axis of the GPS relative vector between two nearby
    /// receivers as the array is weighed and gated against it, m. Wider than the
    /// receivers' private errors (`position_sigma_m`): their biases wander with a
    /// minute's correlation time, so in a swarm some pairs fly for a minute at
    /// 2.5–3σ, where a right bearing must still pass the gate (measured in `tiers`).
    pub gps_rel_sigma_m: f64,
    /// The same, vertical, m.
    pub gps_rel_sigma_v_m: f64,
    /// 1-σ per horizontal axis of another vehicle's reported position relative to
    /// ours (both receivers' private errors; the part they share cancels), for its
    /// keep-out, m.
    pub position_sigma_m: f64,
    /// The same, vertical, m.
    pub position_sigma_v_m: f64,
    /// The horizontal σ instead while the own receiver reports an RTK fixed
    /// solution (GPS_RAW_INT fix_type 6; the swarm's receivers taken as alike), m;
    /// twice it vertically. Not the receivers' centimetres: with RTK the GPS
    /// relative vector's error is the leader's ATCC age and extrapolation through
    /// its manoeuvres (gps-only flies 0.3 m RMS in `straight-follow` on RTK).
    pub rtk_rel_sigma_m: f64,
    /// With RTK fixed, `position_sigma_m` instead (twice it vertically), m: the
    /// receivers' centimetres plus the ATCC's extrapolation.
    pub rtk_position_sigma_m: f64,
    /// Chi-square gate on a fix's innovation against the GPS relative vector
    /// (Mahalanobis distance², 3 degrees of freedom: 11.34 = 99 %). A fix beyond it
    /// is refused; the running mean of the (capped) values beyond it marks the array
    /// inconsistent and the law flies GPS only (`RelSource::GpsFallback`).
    pub fusion_gate_chi2: f64,
    /// Time constant of that running mean, s.
    pub fusion_nis_tau_s: f64,
    /// Bearing 1-σ at 0 dB SINR, shrinking as 1/√SINR, deg (for fixes without their
    /// own σ).
    pub doa_sigma_0db_deg: f64,
    /// Bearing 1-σ the array is never trusted beyond (calibration, multipath,
    /// attitude), deg.
    pub doa_sigma_floor_deg: f64,
    /// A fix further than this from the filtered bearing is refused, deg.
    pub doa_gate_deg: f64,
    /// ... unless this many in a row are: then the filter restarts on them, frames.
    pub doa_gate_frames: u32,
    /// Carrier frequency of the beacons, Hz (for the RSSI range).
    pub carrier_hz: f64,
    /// Sum of transmit and receive antenna gains and losses, dB.
    pub rssi_gain_db: f64,
    /// Never command a setpoint, or a path to it, closer than this to any known
    /// vehicle's true position (FOLL_MIN_SEP), m.
    pub min_separation_m: f64,
    /// The keep-out around a vehicle is `min_separation_m` plus this many σ of its
    /// position relative to ours along the line between us (GPS σ of both for a
    /// neighbour, the fused array/GPS σ for the leader).
    pub separation_sigmas: f64,
    /// How far the autopilot strays from a setpoint it holds (gusts, the stop at
    /// a waypoint), m: added to every keep-out, so that a vehicle holding a
    /// setpoint just outside one stays outside the minimum separation in truth.
    pub separation_margin_m: f64,
    /// How far ahead the straight path to the setpoint is checked against the other
    /// vehicles moving with their velocities, s.
    pub separation_horizon_s: f64,
    /// The deceleration the autopilot brakes with (ArduCopter's PSC_ACCEL_XY-class
    /// limit), m/s²: while our stopping distance at it, after
    /// `separation_react_s`, reaches into a keep-out, the setpoint asks for no
    /// closing on that vehicle. 0: off.
    pub separation_brake_mss: f64,
    /// The autopilot's reaction to a new setpoint before it brakes in earnest
    /// (jerk-limited), s.
    pub separation_react_s: f64,
    /// Highest acceleration of the slot round the leader when the leader turns
    /// (FOLL_SLOT_ACC), m/s²: the slot is carried round on its arc the way the
    /// leader turned (never cut across) within it, and settles on the leader's
    /// heading (rf_model::formation). 0: the slot turns with the leader's heading
    /// at once.
    pub slot_accel_mss: f64,
    /// Leader neither heard nor seen for this long → Hold (FOLL_TIMEOUT), s.
    pub follow_timeout_s: f64,
    /// Hold for this long → the failsafe action (FOLL_FS_TIMEOUT), s.
    pub fs_timeout_s: f64,
    /// The failsafe action (FOLL_FS_ACTION).
    pub fs_action: FsAction,
    /// Bound on the leader acceleration (its ATCC's `acc`, else the difference of
    /// two ATCC velocities), m/s² (0 = extrapolate with velocity only, and no
    /// acceleration feed-forward).
    pub max_leader_accel_mss: f64,
    /// Send the leader's acceleration as the setpoint's acceleration feed-forward,
    /// when its ATCC carries a measured one (never the difference of two ATCC
    /// velocities: too noisy to fly on).
    pub accel_feed_forward: bool,
    /// Horizontal leader acceleration below which nothing is fed forward, and
    /// which is taken off larger ones, m/s². A leader holding its place tilts
    /// against every gust: its measured acceleration then is mostly its own
    /// disturbance rejection, which a follower copying it only wobbles with
    /// (measured in `arrow`, 0.3 m/s turbulence); its manoeuvres (2.7 m/s² at a
    /// waypoint stop) pass nearly whole.
    pub accel_ff_deadband_mss: f64,
    /// Bound on the leader turn rate taken from two ATCC headings, deg/s (0 = hold
    /// the heading of the last ATCC).
    pub max_leader_yaw_rate_dps: f64,
    /// Longest extrapolation of an ATCC or neighbour position, s (bounds the damage
    /// of a wrong clock).
    pub max_extrapolation_s: f64,
    /// A neighbour not heard for this long is forgotten, s.
    pub neighbour_timeout_s: f64,
    /// The ATCC's sender time is on our mission clock (SITL; GPS-disciplined clocks
    /// on hardware). When false, the age is measured from the receive time.
    pub sender_clock_shared: bool,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            offset: Offset::new(-2.0, 0.0, 0.0),
            mode: GuidanceMode::Doa,
            link_latency_s: 0.05,
            range_weight: 0.9,
            doa_filter_tau_s: 0.3,
            correction_tau_s: 2.0,
            doa_max_age_s: 0.5,
            doa_decay_tau_s: 10.0,
            min_doa_sinr_db: 0.0,
            gps_rel_sigma_m: 1.0,
            gps_rel_sigma_v_m: 1.5,
            position_sigma_m: 0.6,
            position_sigma_v_m: 1.0,
            rtk_rel_sigma_m: 0.2,
            rtk_position_sigma_m: 0.05,
            fusion_gate_chi2: 11.34,
            fusion_nis_tau_s: 2.0,
            doa_sigma_0db_deg: 5.0,
            doa_sigma_floor_deg: 0.5,
            doa_gate_deg: 15.0,
            doa_gate_frames: 25,
            carrier_hz: rf_model::geometry::DEFAULT_CARRIER_HZ,
            rssi_gain_db: 0.0,
            min_separation_m: 1.0,
            separation_sigmas: 1.0,
            separation_margin_m: 0.1,
            separation_horizon_s: 1.0,
            separation_brake_mss: 2.5,
            separation_react_s: 0.5,
            slot_accel_mss: 1.0,
            follow_timeout_s: 3.0,
            fs_timeout_s: 10.0,
            fs_action: FsAction::Rtl,
            max_leader_accel_mss: 8.0,
            accel_feed_forward: true,
            accel_ff_deadband_mss: 1.0,
            max_leader_yaw_rate_dps: 180.0,
            max_extrapolation_s: 1.0,
            neighbour_timeout_s: 3.0,
            sender_clock_shared: true,
        }
    }
}

/// A setpoint for the autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Position; altitude AMSL (MAV_FRAME_GLOBAL_INT).
    pub pos: GeoPoint,
    /// Velocity feed-forward NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Acceleration feed-forward NED, m/s² (zero when there is none to give).
    pub accel_ned_mss: Vector3<f64>,
    /// Heading, degrees clockwise from north.
    pub yaw_deg: f64,
}

/// What one [`Guidance::update`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceOutput {
    /// The setpoint to send, if any (none when Idle, or in an RTL/LAND failsafe).
    pub setpoint: Option<Setpoint>,
    /// The follower's state.
    pub state: FollowState,
    /// Set once, on entering an RTL or LAND failsafe: command it.
    pub action: Option<FsAction>,
    /// |estimated relative vector − desired relative vector|, m (NaN when there is
    /// no leader estimate).
    pub est_offset_error_m: f64,
    /// Where the relative vector came from.
    pub rel_source: RelSource,
    /// How far the separation guard moved the setpoint, and for whom; none when it
    /// did not.
    pub separation: Option<SeparationShift>,
}

/// The separation guard's move of one setpoint (frames.jsonl `separation`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SeparationShift {
    /// How far the setpoint was moved, m.
    pub shift_m: f64,
    /// The vehicle whose keep-out moved it most (MAVLink system id); none for the
    /// leader.
    pub by_sysid: Option<u8>,
    /// That vehicle's keep-out radius towards the moved setpoint, m: the minimum
    /// separation widened by the relative position's uncertainty.
    pub keep_out_m: f64,
    /// The moved setpoint's distance from that vehicle, m.
    pub distance_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_errors_against_the_preset() {
        // Right arrow follower of the paper: preset 135° at 2√2 m.
        let offset = Offset::from_preset(8f64.sqrt(), 135.0, 0.0);
        let level = |yaw_deg: f64| OwnState {
            pos: GeoPoint::new(0.0, 0.0, 0.0),
            vel_ned_mps: Vector3::zeros(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: yaw_deg.to_radians(),
            time_s: 0.0,
        };
        let fix = |az: f64, el: f64| DoaFix {
            dir: Direction::new(az, el),
            power_dbm: -50.0,
            sinr_db: 20.0,
            time_s: 0.0,
            sigma_deg: None,
        };
        // Leader heading east (90°), follower heading east: the leader at body 135°.
        let e = angle_errors(&fix(135.0, 0.0), &level(90.0), 90.0, &offset);
        assert!(e.az_deg.abs() < 1e-9 && e.el_deg.abs() < 1e-9, "{e:?}");
        // Follower heading north instead: the same place shows the leader at 225°.
        let e = angle_errors(&fix(225.0, 0.0), &level(0.0), 90.0, &offset);
        assert!(e.az_deg.abs() < 1e-9, "{e:?}");
        // 5° short in azimuth, 3° too high.
        let e = angle_errors(&fix(130.0, 3.0), &level(90.0), 90.0, &offset);
        assert!(
            (e.az_deg - 5.0).abs() < 1e-9 && (e.el_deg + 3.0).abs() < 1e-9,
            "{e:?}"
        );
        // Wrapped: preset 135° vs measured 300° is +195° → −165°.
        let e = angle_errors(&fix(300.0, 0.0), &level(90.0), 90.0, &offset);
        assert!((e.az_deg + 165.0).abs() < 1e-9, "{e:?}");
    }
}
