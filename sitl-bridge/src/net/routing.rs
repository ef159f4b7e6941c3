//! MAVLink routing between one vehicle's ports, following ArduPilot's
//! `MAVLink_routing::check_and_forward`.
//!
//! The router learns, for every (system, component) it hears, which channel it
//! was heard on. A message arriving on channel `in` is then:
//!
//! - **handled locally** when it has no target system, a target system of 0, or
//!   our system with no target component / component 0 / our component; also
//!   when it names our system and a component that has not been heard on any
//!   channel (rule 1e: nobody else could take it);
//! - **forwarded** (unchanged, original header and sequence) to every *other*
//!   channel on which a matching route was learned: any route for broadcasts
//!   (no target or target system 0), routes of the target system for a target
//!   component of 0 or none, and routes of exactly (target system, target
//!   component) otherwise; a message for another system goes to every channel
//!   where that system was heard, whatever component;
//! - HEARTBEATs are handled locally and forwarded to every other channel except
//!   those where the sender itself was heard, so routes propagate;
//! - RADIO, RADIO_STATUS and ADSB_VEHICLE are never forwarded;
//! - frames with our own (system, component) as sender are loopback: handled
//!   locally (and ignored by the autopilot), never learned or forwarded.
//!
//! Each channel receives a forwarded message at most once.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, Message};

use super::endpoint::Chan;

/// Routes kept per vehicle; ArduPilot keeps 20. Further senders are still
/// served, they just cannot be reached by targeted messages.
pub const MAX_ROUTES: usize = 64;

/// A (system, component) heard on a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub sysid: u8,
    pub compid: u8,
    pub chan: Chan,
    /// MAV_TYPE from its HEARTBEAT, if one was heard.
    pub mav_type: Option<u8>,
}

/// What to do with one incoming message.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RouteDecision {
    /// Give it to the autopilot.
    pub local: bool,
    /// Channels to forward the frame to, in ascending order, without duplicates.
    pub forward: Vec<Chan>,
}

/// The routing table of one vehicle.
#[derive(Debug, Clone)]
pub struct Router {
    sysid: u8,
    compid: u8,
    num_chans: usize,
    routes: Vec<Route>,
}

impl Router {
    /// A router for the component (`sysid`, `compid`) with channels
    /// `0..num_chans`.
    pub fn new(sysid: u8, compid: u8, num_chans: usize) -> Self {
        Self {
            sysid,
            compid,
            num_chans,
            routes: Vec::new(),
        }
    }

    pub fn routes(&self) -> &[Route] {
        &self.routes
    }

    /// Learns the sender's route and decides where `msg` goes.
    // RADIO is deprecated in the dialect but still sent by old radios.
    #[allow(deprecated)]
    pub fn route(&mut self, in_chan: Chan, header: &MavHeader, msg: &MavMessage) -> RouteDecision {
        let sender_sys = u8::try_from(header.system_id).unwrap_or(u8::MAX);
        if sender_sys == self.sysid && header.component_id == self.compid {
            return RouteDecision {
                local: true,
                forward: Vec::new(),
            };
        }
        self.learn(in_chan, sender_sys, header.component_id, msg);

        match msg {
            MavMessage::RADIO(_) | MavMessage::RADIO_STATUS(_) | MavMessage::ADSB_VEHICLE(_) => {
                return RouteDecision {
                    local: true,
                    forward: Vec::new(),
                };
            }
            MavMessage::HEARTBEAT(_) => {
                let forward = (0..self.num_chans)
                    .filter(|&c| c != in_chan)
                    .filter(|&c| {
                        !self.routes.iter().any(|r| {
                            r.sysid == sender_sys && r.compid == header.component_id && r.chan == c
                        })
                    })
                    .collect();
                return RouteDecision {
                    local: true,
                    forward,
                };
            }
            _ => {}
        }

        let target_sys = msg.target_system_id();
        let target_comp = msg.target_component_id();
        let broadcast_sys = matches!(target_sys, None | Some(0));
        let broadcast_comp = matches!(target_comp, None | Some(0));
        let match_sys = broadcast_sys || target_sys == Some(self.sysid);
        let match_comp = match_sys && (broadcast_comp || target_comp == Some(self.compid));
        let mut local = match_sys && match_comp;
        if local && !broadcast_sys && !broadcast_comp {
            return RouteDecision {
                local,
                forward: Vec::new(),
            };
        }

        let mut forward: Vec<Chan> = Vec::new();
        for r in &self.routes {
            let wanted = broadcast_sys
                || (target_sys == Some(r.sysid)
                    && (broadcast_comp || target_comp == Some(r.compid) || !match_sys));
            if wanted && r.chan != in_chan && !forward.contains(&r.chan) {
                forward.push(r.chan);
            }
        }
        forward.sort_unstable();
        if forward.is_empty() && match_sys {
            local = true;
        }
        RouteDecision { local, forward }
    }

    fn learn(&mut self, chan: Chan, sysid: u8, compid: u8, msg: &MavMessage) {
        if sysid == 0 {
            return;
        }
        let mav_type = match msg {
            MavMessage::HEARTBEAT(hb) => Some(hb.mavtype as u8),
            _ => None,
        };
        if let Some(r) = self
            .routes
            .iter_mut()
            .find(|r| r.sysid == sysid && r.compid == compid && r.chan == chan)
        {
            if r.mav_type.is_none() {
                r.mav_type = mav_type;
            }
            return;
        }
        if self.routes.len() < MAX_ROUTES {
            self.routes.push(Route {
                sysid,
                compid,
                chan,
                mav_type,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavType, PARAM_REQUEST_LIST_DATA,
        STATUSTEXT_DATA,
    };

    const GCS: Chan = 0;
    const COMPANION: Chan = 1;

    fn h(sys: u32, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: comp,
            sequence: 0,
        }
    }

    fn heartbeat(t: MavType) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: t,
            ..HEARTBEAT_DATA::DEFAULT
        })
    }

    fn command(sys: u8, comp: u8) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: sys,
            target_component: comp,
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            ..COMMAND_LONG_DATA::DEFAULT
        })
    }

    fn param_list(sys: u8, comp: u8) -> MavMessage {
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: sys,
            target_component: comp,
        })
    }

    /// A router for vehicle 1 with a GCS (255/190) heard on port 0 and a
    /// companion (1/191) on port 1.
    fn learned() -> Router {
        let mut r = Router::new(1, 1, 2);
        r.route(GCS, &h(255, 190), &heartbeat(MavType::MAV_TYPE_GCS));
        r.route(
            COMPANION,
            &h(1, 191),
            &heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER),
        );
        r
    }

    #[test]
    fn heartbeats_propagate_to_the_other_ports() {
        let mut r = Router::new(1, 1, 2);
        let d = r.route(
            COMPANION,
            &h(1, 191),
            &heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER),
        );
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![GCS]
            }
        );
        assert_eq!(
            r.routes()[0].mav_type,
            Some(MavType::MAV_TYPE_ONBOARD_CONTROLLER as u8)
        );
    }

    #[test]
    fn a_command_for_the_autopilot_stays_local() {
        let mut r = learned();
        let d = r.route(GCS, &h(255, 190), &command(1, 1));
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![]
            }
        );
    }

    #[test]
    fn a_command_for_the_companion_is_forwarded_not_handled() {
        let mut r = learned();
        let d = r.route(GCS, &h(255, 190), &command(1, 191));
        assert_eq!(
            d,
            RouteDecision {
                local: false,
                forward: vec![COMPANION]
            }
        );
    }

    #[test]
    fn a_component_never_heard_falls_back_to_the_autopilot() {
        let mut r = learned();
        let d = r.route(GCS, &h(255, 190), &command(1, 154));
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![]
            }
        );
    }

    #[test]
    fn broadcasts_go_everywhere_else() {
        let mut r = learned();
        let d = r.route(GCS, &h(255, 190), &param_list(0, 0));
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![COMPANION]
            }
        );
        // Our system, any component: the autopilot and every component of ours.
        let d = r.route(GCS, &h(255, 190), &param_list(1, 0));
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![COMPANION]
            }
        );
        // Untargeted messages from the companion reach the GCS.
        let text = MavMessage::STATUSTEXT(STATUSTEXT_DATA::DEFAULT);
        let d = r.route(COMPANION, &h(1, 191), &text);
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![GCS]
            }
        );
    }

    #[test]
    fn messages_for_another_system_go_only_where_it_was_heard() {
        let mut r = learned();
        let d = r.route(COMPANION, &h(1, 191), &command(255, 190));
        assert_eq!(
            d,
            RouteDecision {
                local: false,
                forward: vec![GCS]
            }
        );
        let d = r.route(COMPANION, &h(1, 191), &command(42, 1));
        assert_eq!(d, RouteDecision::default());
    }

    #[test]
    fn our_own_frames_are_not_learned_or_forwarded() {
        let mut r = Router::new(1, 1, 2);
        let d = r.route(GCS, &h(1, 1), &heartbeat(MavType::MAV_TYPE_QUADROTOR));
        assert_eq!(
            d,
            RouteDecision {
                local: true,
                forward: vec![]
            }
        );
        assert!(r.routes().is_empty());
    }
}
