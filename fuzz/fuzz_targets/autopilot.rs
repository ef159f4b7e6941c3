//! The simulated autopilot (sitl_bridge::world::World, one quadrotor with its
//! ArduCopter-like autopilot and physics) fed an arbitrary sequence of MAVLink
//! messages, from the GCS or the companion, with simulated time passing between
//! them. No panic, and after every message and step: the flight mode is one the
//! autopilot has; every HEARTBEAT it sends reports such a mode; every MISSION_COUNT
//! it sends equals the mission it holds and MISSION_CURRENT names an item of it;
//! the vehicle's position stays finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use sitl_bridge::autopilot::{FlightMode, Outbox};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{Home, World, WorldConfig};
use std::sync::OnceLock;

const AIRFRAME: &str = include_str!("../../config/airframes/default.toml");
/// Most physics steps (400 Hz) one input may run: 5 s simulated.
const MAX_STEPS: usize = 2000;

fn airframe() -> Airframe {
    static AF: OnceLock<Airframe> = OnceLock::new();
    AF.get_or_init(|| Airframe::from_toml_str(AIRFRAME, "default.toml").expect("default airframe"))
        .clone()
}

fn ids() -> &'static [u32] {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    IDS.get_or_init(swarm_df_fuzz::ids)
}

fn check(world: &World, out: &mut Outbox) {
    let v = world.vehicle(0).expect("vehicle 0");
    let ap = v.autopilot();
    assert!(FlightMode::from_custom_mode(ap.mode().custom_mode()) == Some(ap.mode()));
    let m = ap.mission();
    assert_eq!(usize::from(m.num_items()), m.items().len() + 1);
    assert!(m.current() < m.num_items(), "current {} of {}", m.current(), m.num_items());
    assert!(v.pos_ned_m().iter().all(|x| x.is_finite()));
    for (_, msg) in out.drain() {
        match msg {
            MavMessage::HEARTBEAT(h) if h.autopilot == mavlink::dialects::ardupilotmega::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => {
                assert!(
                    FlightMode::from_custom_mode(h.custom_mode).is_some(),
                    "HEARTBEAT with custom_mode {}",
                    h.custom_mode
                );
            }
            MavMessage::MISSION_COUNT(c) => {
                assert_eq!(c.count, m.num_items(), "MISSION_COUNT against the stored mission");
            }
            MavMessage::MISSION_CURRENT(c) => {
                assert!(c.seq < m.num_items(), "MISSION_CURRENT {} of {}", c.seq, m.num_items());
            }
            _ => {}
        }
    }
}

fuzz_target!(|data: &[u8]| {
    // Record i is followed by (its step byte % 64) physics steps; the step bytes are
    // the inputs' first bytes, one per record, up to 32.
    let Some((&nsteps, rest)) = data.split_first() else {
        return;
    };
    let nsteps = usize::from(nsteps % 33);
    if rest.len() < nsteps {
        return;
    }
    let (steps, msgs) = rest.split_at(nsteps);
    let mut wc = WorldConfig::new(1, Home::default(), airframe());
    wc.ekf_origin_delay_s = vec![0.0];
    let mut world = World::new(&wc).expect("world");
    let mut outs = vec![Outbox::new()];
    let mut total = 0usize;
    for (i, r) in swarm_df_fuzz::messages(msgs, ids()).into_iter().enumerate() {
        let header = MavHeader {
            system_id: u32::from(r.sysid),
            component_id: r.compid,
            sequence: i as u8,
        };
        // The GCS on channel 0, the companion's side on channel 1.
        let chan = if r.sysid == 255 { 0 } else { 1 };
        world.handle_msg(0, chan, &header, &r.msg, &mut outs[0]);
        check(&world, &mut outs[0]);
        // At most MAX_STEPS in all (the total never passes it).
        let n = steps
            .get(i)
            .map_or(1, |s| usize::from(s % 64))
            .min(MAX_STEPS - total);
        for _ in 0..n {
            world.step(&mut outs);
            check(&world, &mut outs[0]);
        }
        total += n;
    }
});
