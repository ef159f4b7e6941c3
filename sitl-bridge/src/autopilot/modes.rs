//! Flight modes: which ones exist, when a change is allowed, and the control
//! target each one produces every step.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult, MavSeverity, SET_MODE_DATA};
use nalgebra::Vector3;

use super::circle::Circle;
use super::smartrtl::{RecordEvent, SmartRtl};
use super::wpnav::{LandSpeeds, Lander, Limits, Track};
use super::yaw::{AutoYawMode, WpYawBehavior};
use super::{Autopilot, Chan, Outbox, Peer, statustext};
use crate::control::shaping::sqrt_controller;
use crate::control::{ControlTarget, YawTarget};

/// ArduCopter flight modes, numbered as ArduCopter's `custom_mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    Stabilize,
    AltHold,
    Auto,
    Guided,
    Loiter,
    Rtl,
    Circle,
    Land,
    PosHold,
    Brake,
    SmartRtl,
    Follow,
}

impl FlightMode {
    pub const ALL: [FlightMode; 12] = [
        FlightMode::Stabilize,
        FlightMode::AltHold,
        FlightMode::Auto,
        FlightMode::Guided,
        FlightMode::Loiter,
        FlightMode::Rtl,
        FlightMode::Circle,
        FlightMode::Land,
        FlightMode::PosHold,
        FlightMode::Brake,
        FlightMode::SmartRtl,
        FlightMode::Follow,
    ];

    /// ArduCopter's numbers (`ArduCopter/mode.h`, `enum class Number`).
    pub fn custom_mode(self) -> u32 {
        match self {
            FlightMode::Stabilize => 0,
            FlightMode::AltHold => 2,
            FlightMode::Auto => 3,
            FlightMode::Guided => 4,
            FlightMode::Loiter => 5,
            FlightMode::Rtl => 6,
            FlightMode::Circle => 7,
            FlightMode::Land => 9,
            FlightMode::PosHold => 16,
            FlightMode::Brake => 17,
            FlightMode::SmartRtl => 21,
            FlightMode::Follow => 23,
        }
    }

    pub fn from_custom_mode(n: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.custom_mode() == n)
    }

    /// The name ArduCopter prints (and pymavlink's mode mapping uses).
    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Stabilize => "STABILIZE",
            FlightMode::AltHold => "ALT_HOLD",
            FlightMode::Auto => "AUTO",
            FlightMode::Guided => "GUIDED",
            FlightMode::Loiter => "LOITER",
            FlightMode::Rtl => "RTL",
            FlightMode::Circle => "CIRCLE",
            FlightMode::Land => "LAND",
            FlightMode::PosHold => "POSHOLD",
            FlightMode::Brake => "BRAKE",
            FlightMode::SmartRtl => "SMART_RTL",
            FlightMode::Follow => "FOLLOW",
        }
    }

    /// ArduCopter's `Mode::allows_arming` for a GCS arming request.
    pub(crate) fn allows_arming(self) -> bool {
        matches!(
            self,
            FlightMode::Stabilize
                | FlightMode::AltHold
                | FlightMode::Guided
                | FlightMode::Loiter
                | FlightMode::PosHold
        )
    }

    /// ArduCopter's `Mode::requires_GPS`.
    pub(crate) fn requires_position(self) -> bool {
        !matches!(
            self,
            FlightMode::Stabilize | FlightMode::AltHold | FlightMode::Land
        )
    }
}

/// What the step functions of the modes need to know, gathered once per step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NavCtx {
    pub dt: f64,
    pub now_s: f64,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    pub landed: bool,
    pub lim: Limits,
    pub wp_radius_m: f64,
    pub rtl_alt_m: f64,
    pub rtl_speed_mps: f64,
    pub rtl_loit_s: f64,
    pub land: LandSpeeds,
    /// Home in the local frame (RTL's destination), metres NED.
    pub home_ned_m: Vector3<f64>,
    pub wp_yaw: WpYawBehavior,
}

impl NavCtx {
    /// The auto-yaw mode for a leg without a yaw demand (`rtl`: in a return).
    pub(crate) fn auto_yaw_mode(&self, rtl: bool) -> AutoYawMode {
        AutoYawMode::default_for(self.wp_yaw, rtl)
    }

    /// Where the vehicle would stop if it braked now at the track acceleration
    /// (horizontally; vertically it holds the current altitude).
    pub(crate) fn stopping_point(&self) -> Vector3<f64> {
        let v = self.vel_ned_mps.xy();
        let a = self.lim.accel_mss.max(0.1);
        let d = v * (v.norm() / (2.0 * a));
        Vector3::new(
            self.pos_ned_m.x + d.x,
            self.pos_ned_m.y + d.y,
            self.pos_ned_m.z,
        )
    }

    pub(crate) fn hold(pos_ned_m: Vector3<f64>, yaw: YawTarget) -> ControlTarget {
        ControlTarget::Position {
            pos_ned_m,
            vel_ff_ned_mps: Vector3::zeros(),
            accel_ff_ned_mss: Vector3::zeros(),
            yaw,
            limit_total: true,
        }
    }
}

/// Parameter values the step functions use, in SI units, cached from the
/// parameter table.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Config {
    pub speed_xy_mps: f64,
    pub speed_up_mps: f64,
    pub speed_dn_mps: f64,
    pub accel_mss: f64,
    pub wp_radius_m: f64,
    pub rtl_alt_m: f64,
    /// 0 = WPNAV_SPEED.
    pub rtl_speed_mps: f64,
    pub rtl_loit_s: f64,
    pub land_final_mps: f64,
    /// 0 = WPNAV_SPEED_DN.
    pub land_high_mps: f64,
    pub land_alt_low_m: f64,
    pub guid_timeout_s: f64,
    pub disarm_delay_s: f64,
    pub arming_check: bool,
    pub home_ned_m: Vector3<f64>,
    pub wp_yaw: WpYawBehavior,
}

/// Phases of a return to launch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum RtlPhase {
    Climb(Track),
    Return(Track),
    /// Hover above home until the time, s since boot.
    Loiter {
        until_s: f64,
        pos_ned_m: Vector3<f64>,
    },
    Land(Lander),
}

/// A return to launch in progress (RTL mode, or a mission's
/// NAV_RETURN_TO_LAUNCH).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rtl {
    pub phase: RtlPhase,
}

impl Rtl {
    /// Climbs to RTL_ALT (or stays higher if already above it), flies home,
    /// hovers RTL_LOIT_TIME, then lands.
    pub(crate) fn start(ctx: &NavCtx) -> Self {
        let alt_m = ctx.rtl_alt_m.max(-ctx.pos_ned_m.z);
        let top = Vector3::new(ctx.pos_ned_m.x, ctx.pos_ned_m.y, -alt_m);
        Self {
            phase: RtlPhase::Climb(Track::new(ctx.pos_ned_m, top, ctx.vel_ned_mps)),
        }
    }

    pub(crate) fn is_landing(&self) -> bool {
        matches!(self.phase, RtlPhase::Land(_))
    }

    /// Where the return is flying to (ArduCopter's `ModeRTL::get_wp`; none
    /// while landing).
    pub(crate) fn wp_destination(&self) -> Option<Vector3<f64>> {
        match &self.phase {
            RtlPhase::Climb(t) | RtlPhase::Return(t) => Some(t.dest()),
            RtlPhase::Loiter { pos_ned_m, .. } => Some(*pos_ned_m),
            RtlPhase::Land(_) => None,
        }
    }

    pub(crate) fn step(&mut self, ctx: &NavCtx) -> ControlTarget {
        let yaw = YawTarget::Hold;
        let mut lim = ctx.lim;
        lim.speed_xy_mps = ctx.rtl_speed_mps;
        // Bounded: each phase change moves forward, so four passes suffice.
        for _ in 0..4 {
            match &mut self.phase {
                RtlPhase::Climb(t) => {
                    if t.target_at_end() {
                        let top = t.dest();
                        let home = Vector3::new(ctx.home_ned_m.x, ctx.home_ned_m.y, top.z);
                        self.phase = RtlPhase::Return(Track::new(top, home, Vector3::zeros()));
                        continue;
                    }
                    t.step(ctx.dt, &lim, &ctx.pos_ned_m);
                    return t.target(yaw);
                }
                RtlPhase::Return(t) => {
                    let arrived = (t.dest() - ctx.pos_ned_m).norm() < ctx.wp_radius_m;
                    if t.target_at_end() && arrived {
                        self.phase = RtlPhase::Loiter {
                            until_s: ctx.now_s + ctx.rtl_loit_s,
                            pos_ned_m: t.dest(),
                        };
                        continue;
                    }
                    t.step(ctx.dt, &lim, &ctx.pos_ned_m);
                    return t.target(yaw);
                }
                RtlPhase::Loiter { until_s, pos_ned_m } => {
                    if ctx.now_s >= *until_s {
                        self.phase = RtlPhase::Land(Lander::new(pos_ned_m));
                        continue;
                    }
                    return NavCtx::hold(*pos_ned_m, yaw);
                }
                RtlPhase::Land(l) => {
                    if ctx.landed {
                        return ControlTarget::Idle { armed: true };
                    }
                    return l.step(ctx.dt, &ctx.land, &ctx.pos_ned_m, yaw);
                }
            }
        }
        NavCtx::hold(ctx.pos_ned_m, yaw)
    }
}

/// Mode-specific state.
#[derive(Debug, Clone)]
pub(crate) struct ModeState {
    pub mode: FlightMode,
    /// Position held by LOITER / BRAKE (BRAKE first slows down: `None` until stopped).
    hold_ned_m: Option<Vector3<f64>>,
    rtl: Option<Rtl>,
    land: Option<Lander>,
    /// ALT_HOLD's altitude target, metres down.
    alt_hold_z_m: Option<f64>,
    circle: Option<Circle>,
    smart_rtl: Option<SmartRtl>,
    /// DO_CHANGE_SPEED override of the horizontal speed until the next mode change, m/s.
    pub speed_xy_override_mps: Option<f64>,
    pub speed_up_override_mps: Option<f64>,
    pub speed_dn_override_mps: Option<f64>,
    /// True until the mode has run its first step (entry actions need the
    /// current position, which `set_mode` may not have fresh).
    entering: bool,
    /// Landed continuously since this time (s since boot), for auto-disarm.
    pub landed_idle_since_s: Option<f64>,
}

impl ModeState {
    pub(crate) fn new() -> Self {
        Self {
            mode: FlightMode::Stabilize,
            hold_ned_m: None,
            rtl: None,
            land: None,
            alt_hold_z_m: None,
            circle: None,
            smart_rtl: None,
            speed_xy_override_mps: None,
            speed_up_override_mps: None,
            speed_dn_override_mps: None,
            entering: true,
            landed_idle_since_s: None,
        }
    }
}

/// Why a mode change was refused (the text follows ArduCopter's
/// "Mode change to X failed: …").
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum ModeChangeError {
    RequiresPosition,
    NoMission,
    MissingTakeoff,
    /// The mode's init refused (ArduCopter's "init failed").
    InitFailed,
}

impl ModeChangeError {
    fn reason(&self) -> &'static str {
        match self {
            ModeChangeError::RequiresPosition => "requires position",
            ModeChangeError::NoMission => "init failed (no mission)",
            ModeChangeError::MissingTakeoff => "Missing Takeoff Cmd",
            ModeChangeError::InitFailed => "init failed",
        }
    }
}

impl Autopilot {
    /// Re-reads the parameters the step functions use (after a PARAM_SET or a
    /// new home), so the control step does no name lookups.
    pub(crate) fn refresh_config(&mut self) {
        let cm = |n: &str| self.param(n) / 100.0;
        self.cfg = Config {
            speed_xy_mps: cm("WPNAV_SPEED"),
            speed_up_mps: cm("WPNAV_SPEED_UP"),
            speed_dn_mps: cm("WPNAV_SPEED_DN"),
            accel_mss: cm("WPNAV_ACCEL"),
            wp_radius_m: cm("WPNAV_RADIUS"),
            rtl_alt_m: cm("RTL_ALT"),
            rtl_speed_mps: cm("RTL_SPEED"),
            rtl_loit_s: self.param("RTL_LOIT_TIME") / 1000.0,
            land_final_mps: cm("LAND_SPEED"),
            land_high_mps: cm("LAND_SPEED_HIGH"),
            land_alt_low_m: cm("LAND_ALT_LOW"),
            guid_timeout_s: self.param("GUID_TIMEOUT"),
            disarm_delay_s: self.param("DISARM_DELAY"),
            arming_check: self.param("ARMING_CHECK") != 0.0,
            home_ned_m: super::geo::ned_from_geo(&self.origin, &self.home),
            wp_yaw: WpYawBehavior::from_param(self.param("WP_YAW_BEHAVIOR")),
        };
    }

    pub(crate) fn nav_ctx(&self, dt: f64) -> NavCtx {
        let m = &self.modes;
        let c = &self.cfg;
        let speed_xy = m.speed_xy_override_mps.unwrap_or(c.speed_xy_mps);
        let speed_dn = m.speed_dn_override_mps.unwrap_or(c.speed_dn_mps);
        // 0 means "use the waypoint speed", as in ArduCopter.
        let or = |v: f64, fallback: f64| if v > 0.0 { v } else { fallback };
        NavCtx {
            dt,
            now_s: self.now_s,
            pos_ned_m: self.sensed.nav.pos_ned_m,
            vel_ned_mps: self.sensed.nav.vel_ned_mps,
            landed: self.sensed.landed,
            lim: Limits {
                speed_xy_mps: speed_xy,
                speed_up_mps: m.speed_up_override_mps.unwrap_or(c.speed_up_mps),
                speed_dn_mps: speed_dn,
                accel_mss: c.accel_mss,
            },
            wp_radius_m: c.wp_radius_m,
            rtl_alt_m: c.rtl_alt_m,
            rtl_speed_mps: or(c.rtl_speed_mps, speed_xy),
            rtl_loit_s: c.rtl_loit_s,
            land: LandSpeeds {
                final_mps: c.land_final_mps,
                high_mps: or(c.land_high_mps, speed_dn),
                alt_low_m: c.land_alt_low_m,
            },
            home_ned_m: c.home_ned_m,
            wp_yaw: c.wp_yaw,
        }
    }

    /// Changes mode if allowed; on refusal sends ArduCopter's STATUSTEXT and
    /// returns false.
    pub(crate) fn set_mode(&mut self, mode: FlightMode, out: &mut Outbox) -> bool {
        if mode == FlightMode::Follow && self.param("FOLL_ENABLE") < 0.5 {
            // `ModeFollow::init`: its own text, then the mode-change failure.
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Set FOLL_ENABLE = 1",
            );
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode change to FOLLOW failed: init failed",
            );
            return false;
        }
        if let Err(e) = self.check_mode_change(mode) {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mode change to {} failed: {}", mode.name(), e.reason()),
            );
            return false;
        }
        if mode == self.modes.mode {
            return true;
        }
        self.exit_mode(self.modes.mode);
        let m = &mut self.modes;
        m.mode = mode;
        m.entering = true;
        m.hold_ned_m = None;
        m.rtl = None;
        m.land = None;
        m.alt_hold_z_m = None;
        m.circle = None;
        m.smart_rtl = None;
        m.speed_xy_override_mps = None;
        m.speed_up_override_mps = None;
        m.speed_dn_override_mps = None;
        self.auto_yaw.reset();
        match mode {
            FlightMode::Guided => self.guided_enter(),
            FlightMode::Auto => self.auto_enter(),
            FlightMode::SmartRtl => {
                self.modes.smart_rtl = Some(SmartRtl::start(self.srtl_path.points()));
            }
            _ => {}
        }
        true
    }

    fn check_mode_change(&self, mode: FlightMode) -> Result<(), ModeChangeError> {
        // ArduCopter lets a disarmed vehicle enter any mode; arming checks the
        // mode later.
        let ignore_checks = !self.armed;
        if ignore_checks {
            // `ModeSmartRTL::init` needs a path whatever the arming state.
            if mode == FlightMode::SmartRtl && !self.srtl_path.is_active() {
                return Err(ModeChangeError::InitFailed);
            }
            return Ok(());
        }
        if mode.requires_position() && !self.position_ok() {
            return Err(ModeChangeError::RequiresPosition);
        }
        if mode == FlightMode::SmartRtl && !self.srtl_path.is_active() {
            return Err(ModeChangeError::InitFailed);
        }
        if mode == FlightMode::Auto {
            if self.mission.num_items() <= 1 {
                return Err(ModeChangeError::NoMission);
            }
            if self.sensed.landed && !self.mission.current_is_takeoff() {
                return Err(ModeChangeError::MissingTakeoff);
            }
        }
        Ok(())
    }

    fn exit_mode(&mut self, mode: FlightMode) {
        match mode {
            FlightMode::Guided => self.guided_exit(),
            FlightMode::Follow => self.follow_exit(),
            _ => {}
        }
    }

    /// Starts SMART_RTL's path at the arming point.
    pub(crate) fn reset_smart_rtl_path(&mut self) {
        let max = self.param("SRTL_POINTS").max(0.0) as usize;
        let here = self.sensed.nav.pos_ned_m;
        self.srtl_path.reset(here, max);
    }

    /// Records SMART_RTL's path while armed, position-controlled and not
    /// returning along it.
    pub(super) fn record_smart_rtl_path(&mut self, out: &mut Outbox) {
        if !self.armed || self.modes.mode == FlightMode::SmartRtl || !self.position_ok() {
            return;
        }
        let accuracy = self.param("SRTL_ACCURACY");
        let max = self.param("SRTL_POINTS").max(0.0) as usize;
        let here = self.sensed.nav.pos_ned_m;
        if self.srtl_path.record(&here, accuracy, max) == RecordEvent::Full {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "SmartRTL deactivated: buffer full",
            );
        }
    }

    pub(super) fn handle_set_mode(
        &mut self,
        chan: Chan,
        header: &MavHeader,
        m: &SET_MODE_DATA,
        out: &mut Outbox,
    ) {
        // ArduCopter acknowledges the SET_MODE message with COMMAND_ACK for
        // command 11 (the message's id), as GCSs expect.
        let result = self.change_mode_by_number(m.custom_mode, out);
        super::commands::command_ack(
            out,
            chan,
            Peer::of(header),
            MavCmd::MAV_CMD_DO_SET_MODE,
            SET_MODE_ACK_COMMAND_ID,
            result,
        );
    }

    /// Mode change requested by number (SET_MODE, MAV_CMD_DO_SET_MODE).
    pub(crate) fn change_mode_by_number(
        &mut self,
        custom_mode: u32,
        out: &mut Outbox,
    ) -> MavResult {
        match FlightMode::from_custom_mode(custom_mode) {
            None => {
                statustext(
                    out,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Unsupported mode {custom_mode}"),
                );
                MavResult::MAV_RESULT_FAILED
            }
            Some(mode) if self.set_mode(mode, out) => MavResult::MAV_RESULT_ACCEPTED,
            Some(_) => MavResult::MAV_RESULT_FAILED,
        }
    }

    /// The current mode's waypoint destination, internal frame
    /// (POSITION_TARGET_GLOBAL_INT; ArduCopter's `Mode::get_wp`).
    pub(crate) fn wp_destination(&self) -> Option<Vector3<f64>> {
        if !self.armed {
            return None;
        }
        match self.modes.mode {
            FlightMode::Guided => self.guided_wp_destination(),
            FlightMode::Auto => self.auto_wp_destination(),
            FlightMode::Rtl => self.modes.rtl.and_then(|r| r.wp_destination()),
            FlightMode::SmartRtl => self
                .modes
                .smart_rtl
                .as_ref()
                .and_then(|r| r.wp_destination()),
            FlightMode::Circle => self.modes.circle.map(|c| c.centre()),
            FlightMode::Follow => self.follow_wp_destination(),
            _ => None,
        }
    }

    /// True while the current mode is descending to land (for EXTENDED_SYS_STATE
    /// and the quick disarm after touchdown).
    pub(crate) fn is_landing(&self) -> bool {
        match self.modes.mode {
            FlightMode::Land => true,
            FlightMode::Rtl => self.modes.rtl.is_some_and(|r| r.is_landing()),
            FlightMode::SmartRtl => self
                .modes
                .smart_rtl
                .as_ref()
                .is_some_and(|r| r.is_landing()),
            FlightMode::Auto => self.auto_is_landing(),
            _ => false,
        }
    }

    pub(crate) fn is_taking_off(&self) -> bool {
        match self.modes.mode {
            FlightMode::Guided => self.guided_is_taking_off(),
            FlightMode::Auto => self.auto_is_taking_off(),
            _ => false,
        }
    }

    pub(super) fn run_mode(&mut self, dt: f64, out: &mut Outbox) -> ControlTarget {
        if !self.armed {
            self.modes.entering = true;
            return ControlTarget::Idle { armed: false };
        }
        let ctx = self.nav_ctx(dt);
        let entering = std::mem::replace(&mut self.modes.entering, false);
        let yaw = YawTarget::Hold;
        match self.modes.mode {
            FlightMode::Stabilize => {
                if ctx.landed {
                    ControlTarget::Idle { armed: true }
                } else {
                    ControlTarget::Level {
                        climb_rate_mps: 0.0,
                        yaw,
                    }
                }
            }
            FlightMode::Guided => self.run_guided(&ctx, out),
            FlightMode::Auto => self.run_auto(&ctx, out),
            FlightMode::AltHold => {
                if ctx.landed {
                    self.modes.alt_hold_z_m = None;
                    return ControlTarget::Idle { armed: true };
                }
                // Throttle stick centred: hold the altitude the mode started
                // at (`set_pos_target_U_from_climb_rate` with zero climb),
                // lean level (roll and pitch sticks centred).
                let z = *self.modes.alt_hold_z_m.get_or_insert(ctx.pos_ned_m.z);
                let climb =
                    sqrt_controller(ctx.pos_ned_m.z - z, ALT_HOLD_P, ALT_HOLD_ACCEL_MSS, ctx.dt)
                        .clamp(-ctx.lim.speed_dn_mps, ctx.lim.speed_up_mps);
                ControlTarget::Level {
                    climb_rate_mps: climb,
                    yaw,
                }
            }
            FlightMode::Circle => {
                if ctx.landed {
                    return ControlTarget::Idle { armed: true };
                }
                let radius_m = self.param("CIRCLE_RADIUS") / 100.0;
                let rate = self.param("CIRCLE_RATE");
                let yaw_now = self.sensed.yaw_rad();
                let c = self
                    .modes
                    .circle
                    .get_or_insert_with(|| Circle::start(&ctx, yaw_now, radius_m, rate));
                c.step(ctx.dt)
            }
            FlightMode::SmartRtl => {
                let Some(r) = self.modes.smart_rtl.as_mut() else {
                    return NavCtx::hold(ctx.pos_ned_m, yaw);
                };
                if ctx.landed && !r.is_landing() {
                    return ControlTarget::Idle { armed: true };
                }
                let target = r.step(&ctx, yaw);
                self.auto_yaw.apply(
                    target,
                    ctx.auto_yaw_mode(true),
                    ctx.lim.speed_xy_mps,
                    &ctx.vel_ned_mps,
                )
            }
            FlightMode::Follow => self.run_follow(&ctx, out),
            FlightMode::Loiter | FlightMode::PosHold => {
                // POSHOLD with its sticks centred brakes and holds where it
                // stopped, as LOITER does.
                if ctx.landed {
                    self.modes.hold_ned_m = None;
                    return ControlTarget::Idle { armed: true };
                }
                let p = *self
                    .modes
                    .hold_ned_m
                    .get_or_insert_with(|| ctx.stopping_point());
                NavCtx::hold(p, yaw)
            }
            FlightMode::Brake => {
                if ctx.landed {
                    return ControlTarget::Idle { armed: true };
                }
                if entering {
                    self.modes.hold_ned_m = None;
                }
                if self.modes.hold_ned_m.is_none() && ctx.vel_ned_mps.norm() < 0.2 {
                    self.modes.hold_ned_m = Some(ctx.pos_ned_m);
                }
                match self.modes.hold_ned_m {
                    Some(p) => NavCtx::hold(p, yaw),
                    None => ControlTarget::Velocity {
                        vel_ned_mps: Vector3::zeros(),
                        accel_ff_ned_mss: Vector3::zeros(),
                        yaw,
                    },
                }
            }
            FlightMode::Rtl => {
                if ctx.landed && self.modes.rtl.is_none_or(|r| !r.is_landing()) {
                    // Landed already: nothing to return from (ArduCopter stays
                    // on the ground).
                    return ControlTarget::Idle { armed: true };
                }
                let rtl = self.modes.rtl.get_or_insert_with(|| Rtl::start(&ctx));
                let target = rtl.step(&ctx);
                self.auto_yaw.apply(
                    target,
                    ctx.auto_yaw_mode(true),
                    ctx.lim.speed_xy_mps,
                    &ctx.vel_ned_mps,
                )
            }
            FlightMode::Land => {
                if ctx.landed {
                    return ControlTarget::Idle { armed: true };
                }
                let sp = ctx.stopping_point();
                let l = self.modes.land.get_or_insert_with(|| Lander::new(&sp));
                l.step(ctx.dt, &ctx.land, &ctx.pos_ned_m, yaw)
            }
        }
    }

    /// Disarms after touchdown: one second after landing in a landing phase
    /// (ArduCopter's land-complete disarm), DISARM_DELAY seconds landed at idle
    /// otherwise.
    pub(super) fn update_landing_disarm(&mut self, out: &mut Outbox) {
        let idle_on_ground = self.armed
            && self.sensed.landed
            && self.last_target == ControlTarget::Idle { armed: true };
        if !idle_on_ground {
            self.modes.landed_idle_since_s = None;
            return;
        }
        let landing = self.is_landing() || self.modes.mode == FlightMode::Land;
        let since = *self.modes.landed_idle_since_s.get_or_insert_with(|| {
            if landing {
                statustext(out, MavSeverity::MAV_SEVERITY_INFO, "Landed");
            }
            self.now_s
        });
        let delay = if landing {
            1.0
        } else {
            match self.cfg.disarm_delay_s {
                d if d > 0.0 => d,
                _ => return,
            }
        };
        if self.now_s - since >= delay {
            self.disarm(out);
        }
    }
}

/// ALT_HOLD's altitude gain (PSC_POSZ_P's default), 1/s.
const ALT_HOLD_P: f64 = 1.0;
/// ALT_HOLD's vertical acceleration for the altitude correction
/// (WPNAV_ACCEL_Z's default), m/s².
const ALT_HOLD_ACCEL_MSS: f64 = 1.0;

/// The command id in the COMMAND_ACK answering the SET_MODE message: ArduCopter
/// puts 11 there (the SET_MODE message id, not a MAV_CMD). The mavlink crate's
/// typed `MavCmd` cannot hold 11, so the typed ACK says MAV_CMD_DO_SET_MODE and
/// the bridge writes 11 on the wire; Rust clients built on the mavlink crate see
/// a payload they cannot decode (as against a real ArduCopter) and should change
/// modes with MAV_CMD_DO_SET_MODE, which is acknowledged as 176.
pub const SET_MODE_ACK_COMMAND_ID: u16 = 11;
