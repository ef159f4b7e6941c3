//! HEARTBEAT, as ArduCopter fills it.

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};

use super::Autopilot;
use crate::control::ControlTarget;

/// Battery percentage below which an armed vehicle reports CRITICAL.
const CRITICAL_BATTERY_PCT: f64 = 10.0;

impl Autopilot {
    /// base_mode bits as ArduCopter's `GCS_MAVLINK_Copter::base_mode` sets
    /// them: CUSTOM_MODE_ENABLED, STABILIZE_ENABLED and MANUAL_INPUT_ENABLED
    /// always, GUIDED_ENABLED while the horizontal position controller is
    /// active, SAFETY_ARMED when armed.
    /// The position controller runs (ArduCopter's `pos_control->is_active_NE()`
    /// / `is_active_U()`): armed, with a position, velocity or acceleration
    /// target.
    pub(crate) fn position_control_active(&self) -> bool {
        self.armed
            && matches!(
                self.last_target,
                ControlTarget::Position { .. }
                    | ControlTarget::Velocity { .. }
                    | ControlTarget::Accel { .. }
            )
    }

    pub(crate) fn base_mode(&self) -> MavModeFlag {
        let mut f = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
        if self.position_control_active() {
            f |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        }
        if self.armed {
            f |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        f
    }

    /// STANDBY on the ground disarmed, ACTIVE armed, CRITICAL when armed with a
    /// failing position solution in a mode that needs one, or a nearly empty
    /// battery.
    pub(crate) fn system_status(&self) -> MavState {
        if !self.armed {
            return MavState::MAV_STATE_STANDBY;
        }
        let lost_position = self.modes.mode.requires_position() && !self.position_ok();
        if lost_position || self.sensed.battery.remaining_pct < CRITICAL_BATTERY_PCT {
            MavState::MAV_STATE_CRITICAL
        } else {
            MavState::MAV_STATE_ACTIVE
        }
    }

    pub(crate) fn heartbeat_msg(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.modes.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: self.base_mode(),
            system_status: self.system_status(),
            mavlink_version: 3,
        })
    }
}
