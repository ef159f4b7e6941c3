//! COMMAND_LONG and COMMAND_INT. Both forms go through one handler (as modern
//! ArduPilot converts COMMAND_LONG to COMMAND_INT), and every command gets
//! exactly one COMMAND_ACK on the channel it came from: ACCEPTED, FAILED or
//! DENIED with a STATUSTEXT saying why, UNSUPPORTED for commands not
//! implemented. A reply message (AUTOPILOT_VERSION, MESSAGE_INTERVAL, …) follows
//! its ACK.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd,
    MavFrame, MavMessage, MavModeFlag, MavProtocolCapability as Cap, MavResult, MavSeverity,
};

use super::geo::{GeoPoint, geo_from_ned};
use super::modes::FlightMode;
use super::{Autopilot, Chan, Dest, Outbox, Peer, WireExt, statustext};

/// ArduPilot's magic param2 values that skip the arming / disarming checks.
const FORCE_ARM: f32 = 2989.0;
const FORCE_DISARM: f32 = 21196.0;

/// Firmware version reported in AUTOPILOT_VERSION: 4.5.0 official (major,
/// minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL = 255), as ArduCopter encodes it.
pub const FLIGHT_SW_VERSION: u32 = (4 << 24) | (5 << 16) | 255; // patch 0
/// ArduPilot's SITL board reports vendor/product 0x1209/0x5740 (pid.codes).
pub const VENDOR_ID: u16 = 0x1209;
pub const PRODUCT_ID: u16 = 0x5740;

/// The capability bits AUTOPILOT_VERSION advertises.
pub fn capabilities() -> Cap {
    #[allow(deprecated)]
    let param_float = Cap::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT;
    Cap::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | param_float
        | Cap::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | Cap::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | Cap::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | Cap::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | Cap::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | Cap::MAV_PROTOCOL_CAPABILITY_MAVLINK2
}

/// A command in either form. `x`/`y` are param5/6 of COMMAND_LONG (degrees for
/// positions) or the degE7 integers of COMMAND_INT converted to degrees.
#[derive(Debug, Clone, Copy)]
struct Cmd {
    command: MavCmd,
    p: [f32; 4],
    x: f64,
    y: f64,
    z: f32,
    /// COMMAND_INT's frame; COMMAND_LONG positions are read as relative to home.
    frame: MavFrame,
}

impl From<&COMMAND_LONG_DATA> for Cmd {
    fn from(m: &COMMAND_LONG_DATA) -> Self {
        Self {
            command: m.command,
            p: [m.param1, m.param2, m.param3, m.param4],
            x: f64::from(m.param5),
            y: f64::from(m.param6),
            z: m.param7,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        }
    }
}

impl From<&COMMAND_INT_DATA> for Cmd {
    fn from(m: &COMMAND_INT_DATA) -> Self {
        Self {
            command: m.command,
            p: [m.param1, m.param2, m.param3, m.param4],
            x: f64::from(m.x) * 1e-7,
            y: f64::from(m.y) * 1e-7,
            z: m.z,
            frame: m.frame,
        }
    }
}

impl Autopilot {
    pub(super) fn handle_command_long(
        &mut self,
        chan: Chan,
        header: &MavHeader,
        m: &COMMAND_LONG_DATA,
        out: &mut Outbox,
    ) {
        self.run_command(chan, header, Cmd::from(m), out);
    }

    pub(super) fn handle_command_int(
        &mut self,
        chan: Chan,
        header: &MavHeader,
        m: &COMMAND_INT_DATA,
        out: &mut Outbox,
    ) {
        // Parameters 5/6 of a COMMAND_INT are integers in every command; only
        // the position-taking ones read them as degE7.
        let mut cmd = Cmd::from(m);
        if !matches!(
            m.command,
            MavCmd::MAV_CMD_DO_SET_HOME
                | MavCmd::MAV_CMD_NAV_TAKEOFF
                | MavCmd::MAV_CMD_DO_REPOSITION
        ) {
            cmd.x = f64::from(m.x);
            cmd.y = f64::from(m.y);
        }
        self.run_command(chan, header, cmd, out);
    }

    fn run_command(&mut self, chan: Chan, header: &MavHeader, cmd: Cmd, out: &mut Outbox) {
        let (result, reply) = self.execute(chan, &cmd, out);
        command_ack(
            out,
            chan,
            Peer::of(header),
            cmd.command,
            cmd.command as u16,
            result,
        );
        if let Some(msg) = reply {
            out.push(Dest::Chan(chan), msg);
        }
    }

    fn execute(
        &mut self,
        chan: Chan,
        c: &Cmd,
        out: &mut Outbox,
    ) -> (MavResult, Option<MavMessage>) {
        use MavResult::*;
        let r = match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.cmd_arm_disarm(c, out),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let base = MavModeFlag::from_bits_truncate(c.p[0] as u8);
                if base.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
                    self.change_mode_by_number(c.p[1] as u32, out)
                } else {
                    statustext(
                        out,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Unsupported base mode: needs CUSTOM_MODE_ENABLED",
                    );
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => match self.guided_takeoff(f64::from(c.z)) {
                Ok(()) => MAV_RESULT_ACCEPTED,
                Err(why) => {
                    statustext(
                        out,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Takeoff refused: {why}"),
                    );
                    MAV_RESULT_FAILED
                }
            },
            MavCmd::MAV_CMD_NAV_LAND => self.mode_result(FlightMode::Land, out),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.mode_result(FlightMode::Rtl, out),
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => self.cmd_change_speed(c),
            MavCmd::MAV_CMD_DO_SET_HOME => self.cmd_set_home(c, out),
            MavCmd::MAV_CMD_DO_REPOSITION => self.cmd_reposition(c, out),
            MavCmd::MAV_CMD_MISSION_START => self.cmd_mission_start(c, out),
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT => {
                if self.mission_set_current(c.p[0] as u16, out) {
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                self.set_message_interval(chan, c.p[0] as u32, c.p[1])
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                return match self.message_interval_msg(chan, c.p[0] as u32) {
                    Some(m) => (MAV_RESULT_ACCEPTED, Some(m)),
                    None => (MAV_RESULT_FAILED, None),
                };
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                return self.request_message(c.p[0] as u32);
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                if c.p[0] as i32 == 1 {
                    return (MAV_RESULT_ACCEPTED, Some(self.autopilot_version_msg()));
                }
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        (r, None)
    }

    fn mode_result(&mut self, mode: FlightMode, out: &mut Outbox) -> MavResult {
        if self.set_mode(mode, out) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }

    pub(crate) fn autopilot_version_msg(&self) -> MavMessage {
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: capabilities(),
            uid: 0x5349_544c_0000_0000 | u64::from(self.sysid),
            flight_sw_version: FLIGHT_SW_VERSION,
            middleware_sw_version: 0,
            os_sw_version: 0,
            board_version: 0,
            vendor_id: VENDOR_ID,
            product_id: PRODUCT_ID,
            flight_custom_version: *b"sitlbrdg",
            middleware_custom_version: [0; 8],
            os_custom_version: [0; 8],
        })
    }

    fn cmd_arm_disarm(&mut self, c: &Cmd, out: &mut Outbox) -> MavResult {
        let forced = c.p[1] == FORCE_ARM || c.p[1] == FORCE_DISARM;
        if c.p[0] == 1.0 {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            match self.arming_check(forced) {
                Ok(()) => {
                    self.arm(out);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                Err(text) => {
                    statustext(out, MavSeverity::MAV_SEVERITY_CRITICAL, &text);
                    MavResult::MAV_RESULT_FAILED
                }
            }
        } else if c.p[0] == 0.0 {
            if !self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !forced && !self.sensed.landed {
                statustext(
                    out,
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Disarm: vehicle is flying",
                );
                return MavResult::MAV_RESULT_FAILED;
            }
            self.disarm(out);
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_DENIED
        }
    }

    /// ArduCopter's pre-arm and arm checks, in its words; Err is the STATUSTEXT.
    pub(crate) fn arming_check(&self, forced: bool) -> Result<(), String> {
        if forced {
            return Ok(());
        }
        let mode = self.modes.mode;
        if self.cfg.arming_check && mode.requires_position() {
            if !self.gps_3d_ok() {
                return Err("PreArm: Need 3D Fix".into());
            }
            if !self.position_ok() {
                return Err("PreArm: Need Position Estimate".into());
            }
        }
        if !mode.allows_arming() {
            return Err(format!("Arm: {} mode not armable", mode.name()));
        }
        Ok(())
    }

    fn arm(&mut self, out: &mut Outbox) {
        self.armed = true;
        self.auto_yaw.reset();
        self.modes.landed_idle_since_s = None;
        if self.modes.mode == FlightMode::Guided {
            self.guided_enter();
        }
        self.reset_smart_rtl_path();
        statustext(out, MavSeverity::MAV_SEVERITY_INFO, "Arming motors");
    }

    pub(crate) fn disarm(&mut self, out: &mut Outbox) {
        self.armed = false;
        self.guided_exit();
        self.modes.landed_idle_since_s = None;
        statustext(out, MavSeverity::MAV_SEVERITY_INFO, "Disarming motors");
    }

    fn cmd_change_speed(&mut self, c: &Cmd) -> MavResult {
        let speed = f64::from(c.p[1]);
        // −1 (or any non-positive) means "no change", as ArduPilot reads it.
        if !speed.is_finite() || speed <= 0.0 {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let m = &mut self.modes;
        match c.p[0] as i32 {
            0 | 1 => m.speed_xy_override_mps = Some(speed),
            2 => m.speed_up_override_mps = Some(speed),
            3 => m.speed_dn_override_mps = Some(speed),
            _ => return MavResult::MAV_RESULT_DENIED,
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn cmd_set_home(&mut self, c: &Cmd, out: &mut Outbox) -> MavResult {
        // Copter::set_home: refused until the EKF has an origin.
        if self.ekf.origin.is_none() {
            return MavResult::MAV_RESULT_FAILED;
        }
        let new_home = if c.p[0] == 1.0 {
            geo_from_ned(&self.origin, &self.sensed.nav.pos_ned_m)
        } else {
            let p = GeoPoint {
                lat_deg: c.x,
                lon_deg: c.y,
                alt_m: f64::from(c.z),
            };
            let valid = p.lat_deg.abs() <= 90.0 && p.lon_deg.abs() <= 180.0 && p.alt_m.is_finite();
            if !valid || (p.lat_deg == 0.0 && p.lon_deg == 0.0) {
                return MavResult::MAV_RESULT_DENIED;
            }
            p
        };
        self.home = new_home;
        self.ekf.home_set = true;
        self.refresh_config();
        statustext(out, MavSeverity::MAV_SEVERITY_INFO, "Home set");
        out.push(Dest::AllChans, self.home_position_msg());
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_DO_REPOSITION (a GCS's "go here"): fly to lat/lon/alt in
    /// GUIDED, switching to GUIDED first if param2 has
    /// MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, as ArduCopter does.
    fn cmd_reposition(&mut self, c: &Cmd, out: &mut Outbox) -> MavResult {
        let relative = match c.frame {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => false,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => true,
            _ => return MavResult::MAV_RESULT_DENIED,
        };
        let valid = c.x.abs() <= 90.0 && c.y.abs() <= 180.0 && c.z.is_finite();
        if !valid || (c.x == 0.0 && c.y == 0.0) {
            return MavResult::MAV_RESULT_DENIED;
        }
        if self.ekf.origin.is_none() {
            // `ModeGuided::set_destination` cannot place it without an origin.
            return MavResult::MAV_RESULT_FAILED;
        }
        if self.modes.mode != FlightMode::Guided {
            let change_mode = (c.p[1] as u32) & 1 != 0;
            if !change_mode {
                return MavResult::MAV_RESULT_DENIED;
            }
            if !self.set_mode(FlightMode::Guided, out) {
                return MavResult::MAV_RESULT_FAILED;
            }
        }
        let alt = f64::from(c.z);
        let p = GeoPoint {
            lat_deg: c.x,
            lon_deg: c.y,
            alt_m: if relative { self.home.alt_m + alt } else { alt },
        };
        let speed = f64::from(c.p[0]);
        if speed.is_finite() && speed > 0.0 {
            self.modes.speed_xy_override_mps = Some(speed);
        }
        self.guided_goto(super::geo::ned_from_geo(&self.origin, &p));
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn cmd_mission_start(&mut self, c: &Cmd, out: &mut Outbox) -> MavResult {
        if self.modes.mode != FlightMode::Auto || !self.armed {
            statustext(
                out,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission start needs AUTO and armed",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        let first = (c.p[0] as u16).max(1);
        if self.mission_set_current(first, out) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }
}

/// Queues a COMMAND_ACK to `peer` on `chan`, as ArduPilot sends it
/// (`mavlink_msg_command_ack_send(..., msg.sysid, msg.compid)`): `command` is the
/// typed command, `wire_id` the id on the wire.
pub(super) fn command_ack(
    out: &mut Outbox,
    chan: Chan,
    peer: Peer,
    command: MavCmd,
    wire_id: u16,
    result: MavResult,
) {
    out.push_ext(
        Dest::Chan(chan),
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result }),
        WireExt::CommandAck {
            command_id: wire_id,
            target_system: peer.sysid,
            target_component: peer.compid,
        },
    );
}
