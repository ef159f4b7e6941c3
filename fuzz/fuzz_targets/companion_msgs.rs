//! The companion's handling of incoming MAVLink, fed an arbitrary sequence of
//! messages. The companion's whole loop (companion::app::App) only runs on its
//! sockets, so this drives the deepest pure handlers it calls for each frame, in
//! its order: the radio signing policy (companion::app::radio), the autopilot
//! state (app::vehicle::VehicleState), command acknowledgements
//! (app::vehicle::Commands), the parameter protocol (app::params_proto::ParamServer
//! over companion::params::Params), the ATCC decoder (companion::atcc) and the
//! leader's sysid binding. No panic, and: on a keyed radio no unsigned message
//! off the telemetry allow-list is ever taken; every parameter stays within its
//! range; a decoded ATCC is finite.
#![no_main]

use companion::app::params_proto::{ParamServer, Via};
use companion::app::radio::{FrameClass, LeaderBinding, SigningPolicy, classify};
use companion::app::vehicle::{Commands, VehicleState};
use companion::atcc::Atcc;
use companion::link::SignatureCheck;
use companion::params::{PARAMS, Params};
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::ardupilotmega::MavMessage;
use rf_model::IfcId;
use std::sync::OnceLock;

const OWN_SYSID: u8 = 2;
const COMPANION_COMPID: u8 = 191;

fn ids() -> &'static [u32] {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    IDS.get_or_init(swarm_df_fuzz::ids)
}

fuzz_target!(|data: &[u8]| {
    let Some((&flags, rest)) = data.split_first() else {
        return;
    };
    let policy = SigningPolicy {
        keyed: true,
        accept_unsigned_telemetry: flags & 1 != 0,
    };
    let mut vehicle = VehicleState::default();
    let mut commands = Commands::new(3, 1.0);
    let mut server = ParamServer::new(OWN_SYSID, COMPANION_COMPID);
    let mut params = Params::new();
    let mut binding = LeaderBinding::default();
    let mut now = 0.0;
    for r in swarm_df_fuzz::messages(rest, ids()) {
        now += 0.01;
        let msg = &r.msg;
        // The radio: unsigned, or (flags bit 1) validly signed.
        let sig = if flags & 2 != 0 {
            SignatureCheck::Valid
        } else {
            SignatureCheck::Unsigned
        };
        let taken = policy.check(msg, sig).is_none();
        if taken && sig == SignatureCheck::Unsigned {
            assert_eq!(classify(msg), FrameClass::Telemetry, "unsigned {msg:?} taken");
            assert!(policy.accept_unsigned_telemetry);
        }
        if r.sysid == OWN_SYSID {
            vehicle.on_message(r.compid, msg, now);
            let _ = vehicle.guided();
            let _ = vehicle.airborne();
            let _ = vehicle.mode_name();
            let _ = vehicle.fresh(now);
        }
        if let MavMessage::COMMAND_ACK(a) = msg {
            let _ = commands.on_ack(a);
        }
        let _ = commands.poll(now);
        if taken {
            let via = if flags & 4 != 0 { Via::Radio } else { Via::Autopilot };
            if let Some(replies) = server.handle(msg, &mut params, via) {
                assert!(replies.changed.is_none() || replies.refused.is_none());
            }
            let _ = server.poll_with(&params);
            for spec in PARAMS {
                let v = params.get(spec.name).expect("every parameter has a value");
                assert!(
                    v.is_finite() && v >= spec.min && v <= spec.max,
                    "{} = {v} outside {} ..= {}",
                    spec.name,
                    spec.min,
                    spec.max
                );
            }
            if let MavMessage::FOLLOW_TARGET(ft) = msg
                && let Ok(a) = Atcc::from_follow_target(r.sysid, ft)
            {
                assert!(a.pos.lat_deg.is_finite() && a.pos.lon_deg.is_finite());
                assert!(a.vel_ned_mps.iter().all(|x| x.is_finite()));
                let _ = a.leader_track(now);
                let leader = params.leader();
                let _ = binding.check(a.ifc, r.sysid, leader, None);
                let _ = a.yaw_deg();
                let _ = IfcId::new(a.ifc.tier, a.ifc.group).expect("a decoded code is of the family");
            }
        }
    }
});
