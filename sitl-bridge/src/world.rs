//! The simulated world: N vehicles, each a rigid body, its flight controller and
//! its autopilot, stepped together at the physics rate. Pure: no sockets and no
//! clocks — the caller ([`crate::net::bridge`], the benchmark, a test) decides
//! when to step and carries the MAVLink.
//!
//! Frames: every vehicle flies in its own local NED frame whose origin is its
//! own home (where it spawned), as each ArduPilot SITL instance does with its
//! own `--home`. Vehicle i spawns on the ground on a grid around the world's
//! home: 10 per row eastwards, rows southwards, [`WorldConfig::spacing_m`]
//! apart; vehicle 0 sits exactly on the world's home. `spawn_ned_m` gives a
//! vehicle's origin in the world's NED frame (from the world's home).
//!
//! Each physics step (400 Hz by default): the autopilot runs on every
//! `autopilot_divisor`-th step with the sensors of that instant and returns a
//! control target; the flight controller turns target and navigation state
//! into motor commands every step; the body integrates one step in the shared
//! wind. Parameters set over MAVLink reach the controller and the wind at the
//! next autopilot update.

use std::collections::BTreeMap;
use std::str::FromStr;
use std::time::{SystemTime, UNIX_EPOCH};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use nalgebra::Vector3;
use rf_model::frontend::BeaconSettings;
use rf_model::geo::{self, LocalFrame};

use crate::autopilot::{
    Autopilot, BatteryReading, Chan, Dest, EKF_ORIGIN_DELAY_S, GeoPoint, GpsFixKind, GpsReport,
    NUM_CHANS, Outbox, ParamDef, ParamKind, ParamTable, RxExt, SensorInput, TruthState,
};
use crate::control::{ControlParams, ControlTarget, FlightController};
use crate::rf::{Interferer, RfConfigError};
use crate::sim::{
    Airframe, GpsFix, GpsGlitch, GpsSetup, Gust, NavSource, SimEnvironment, SimVehicle, WindConfig,
};

/// Default physics rate, Hz (ArduCopter's main loop rate).
pub const PHYSICS_HZ: f64 = 400.0;
/// Default autopilot divisor: mode logic, missions and streams at 100 Hz, the
/// flight controller at the full 400 Hz (ArduCopter runs its rate loop fastest
/// too). The autopilot's logic is most of a step's cost, so this is what lets
/// a hundred vehicles run well ahead of real time.
pub const AUTOPILOT_DIVISOR: u32 = 4;

/// ArduPilot SITL's default home, "CMAC" (Canberra Model Aircraft Club).
pub const CMAC_HOME: Home = Home {
    lat_deg: -35.363261,
    lon_deg: 149.165230,
    alt_m: 584.0,
    yaw_deg: 353.0,
};

/// Where the world starts: WGS-84 position (altitude above mean sea level,
/// metres) and the heading every vehicle spawns with, degrees clockwise from
/// north.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub yaw_deg: f64,
}

impl Default for Home {
    fn default() -> Self {
        CMAC_HOME
    }
}

impl Home {
    pub fn geo(&self) -> GeoPoint {
        GeoPoint {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
            alt_m: self.alt_m,
        }
    }
}

/// A home that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HomeError {
    #[error("home `{0}`: expected LAT,LON,ALT,YAW (degrees, degrees, metres AMSL, degrees)")]
    Fields(String),
    #[error("home `{text}`: {field} `{value}` is not a number")]
    NotNumber {
        text: String,
        field: &'static str,
        value: String,
    },
    #[error("home `{text}`: {field} {value} is out of range; expected {range}")]
    OutOfRange {
        text: String,
        field: &'static str,
        value: f64,
        range: &'static str,
    },
}

impl FromStr for Home {
    type Err = HomeError;

    /// Parses `LAT,LON,ALT,YAW` as ArduPilot SITL's `--home` does.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 4 {
            return Err(HomeError::Fields(s.to_string()));
        }
        const FIELDS: [(&str, f64, f64, &str); 4] = [
            ("latitude", -90.0, 90.0, "-90 ..= 90 degrees"),
            ("longitude", -180.0, 180.0, "-180 ..= 180 degrees"),
            ("altitude", -500.0, 10_000.0, "-500 ..= 10000 metres AMSL"),
            ("yaw", -360.0, 360.0, "-360 ..= 360 degrees"),
        ];
        let mut v = [0.0; 4];
        for (i, (field, min, max, range)) in FIELDS.iter().enumerate() {
            let x: f64 = parts[i].parse().map_err(|_| HomeError::NotNumber {
                text: s.to_string(),
                field,
                value: parts[i].to_string(),
            })?;
            if !(x.is_finite() && x >= *min && x <= *max) {
                return Err(HomeError::OutOfRange {
                    text: s.to_string(),
                    field,
                    value: x,
                    range,
                });
            }
            v[i] = x;
        }
        Ok(Home {
            lat_deg: v[0],
            lon_deg: v[1],
            alt_m: v[2],
            yaw_deg: v[3].rem_euclid(360.0),
        })
    }
}

/// How to build a world.
#[derive(Debug, Clone)]
pub struct WorldConfig {
    /// Number of vehicles, 1 ..= [`MAX_VEHICLES`]; vehicle i has system id i + 1.
    pub vehicles: usize,
    pub home: Home,
    pub airframe: Airframe,
    /// Physics (and flight controller) rate, Hz.
    pub physics_hz: f64,
    /// The autopilot runs every this many physics steps (1 = at the physics rate).
    pub autopilot_divisor: u32,
    /// Distance between neighbouring spawn points, metres.
    pub spacing_m: f64,
    /// What the controllers fly on: the GPS-aided estimate, or the truth.
    pub nav_source: NavSource,
    /// GPS receivers and their shared (common-mode) error.
    pub gps: GpsSetup,
    /// Initial wind (SIM_WIND_* parameters change it in flight).
    pub wind: WindConfig,
    /// Seeds every random process (GPS, estimator, turbulence): the same seed
    /// gives the same run.
    pub seed: u64,
    /// Unix time at simulated time 0, seconds (GPS time, SYSTEM_TIME, tlogs).
    pub start_unix_s: f64,
    /// Fixed transmitters the RF feed adds to every receiver's frames.
    pub interferers: Vec<Interferer>,
    /// Each vehicle's spawn point, world NED from home, metres (a scenario's
    /// layout); `None`: the grid of `spacing_m`.
    pub spawn_ned_m: Option<Vec<Vector3<f64>>>,
    /// Flight-controller parameters (ArduPilot names and units, the keys of an
    /// airframe's `[vehicle.params]`) set on vehicle i's autopilot at start, over the
    /// airframe's, as a SITL instance's `--defaults` file would; index i, none beyond
    /// the list. A name the controller does not have, or a value out of its range,
    /// is refused by [`World::new`].
    pub vehicle_params: Vec<BTreeMap<String, f32>>,
    /// Seconds after boot at which vehicle i's EKF sets its origin (and home)
    /// from its GPS, as ArduCopter's does; index i, vehicles beyond the list
    /// take [`EKF_ORIGIN_DELAY_S`] (ArduCopter 4.7 SITL's, 7.5 s). Until then
    /// GLOBAL_POSITION_INT reports zeros and arming needs a position refused.
    pub ekf_origin_delay_s: Vec<f64>,
}

/// Vehicles a world can hold: system ids 1 ..= 254 (255 is the usual GCS id).
pub const MAX_VEHICLES: usize = 254;
/// Spawn points per grid row.
const SPAWN_ROW: usize = 10;

impl WorldConfig {
    /// `vehicles` of `airframe` at `home`: 400 Hz physics, autopilot at
    /// 100 Hz, 5 m apart, GPS-aided navigation with default receivers,
    /// calm air, seed 1, starting now.
    pub fn new(vehicles: usize, home: Home, airframe: Airframe) -> Self {
        Self {
            vehicles,
            home,
            airframe,
            physics_hz: PHYSICS_HZ,
            autopilot_divisor: AUTOPILOT_DIVISOR,
            spacing_m: 5.0,
            nav_source: NavSource::Gps,
            gps: GpsSetup::default_receivers(),
            wind: WindConfig::default(),
            seed: 1,
            start_unix_s: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            interferers: Vec::new(),
            spawn_ned_m: None,
            ekf_origin_delay_s: Vec::new(),
            vehicle_params: Vec::new(),
        }
    }
}

/// A world that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("vehicles = {0} is out of range; expected 1 ..= {MAX_VEHICLES}")]
    Vehicles(usize),
    #[error("physics rate {0} Hz is out of range; expected 100 ..= 10000 Hz")]
    PhysicsRate(f64),
    #[error("autopilot divisor {0} is out of range; expected 1 ..= 100")]
    Divisor(u32),
    #[error("spawn spacing {0} m is out of range; expected 0.5 ..= 1000 m")]
    Spacing(f64),
    #[error("the parameter table cannot be built: {0}")]
    Params(String),
    #[error(transparent)]
    Interferer(#[from] RfConfigError),
}

/// One simulated vehicle.
#[derive(Debug)]
pub struct Vehicle {
    sim: SimVehicle,
    controller: FlightController,
    autopilot: Autopilot,
    target: ControlTarget,
    motor_cmd: [f64; 4],
    /// This vehicle's home: the origin of its local NED frame.
    frame: LocalFrame,
    /// Its home in the world's NED frame, metres.
    spawn_ned_m: Vector3<f64>,
}

impl Vehicle {
    /// Body, battery, GPS and estimator.
    pub fn sim(&self) -> &SimVehicle {
        &self.sim
    }

    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    pub fn controller(&self) -> &FlightController {
        &self.controller
    }

    /// The control target of the last autopilot update.
    pub fn target(&self) -> &ControlTarget {
        &self.target
    }

    /// Body, battery, GPS and estimator, for faults (see
    /// [`Vehicle::gps_glitch`]).
    pub fn sim_mut(&mut self) -> &mut SimVehicle {
        &mut self.sim
    }

    /// A GPS glitch: `offset_ned_m` added to every fix this vehicle's receiver
    /// measures from `start_s` for `duration_s` (simulated seconds); replaces
    /// any glitch scheduled before. The autopilot and its estimator both see it.
    pub fn gps_glitch(&mut self, offset_ned_m: Vector3<f64>, start_s: f64, duration_s: f64) {
        self.sim.set_gps_glitch(Some(GpsGlitch {
            offset_ned_m,
            start_s,
            end_s: start_s + duration_s.max(0.0),
        }));
    }

    /// The last motor outputs, 0..1.
    pub fn motor_cmd(&self) -> [f64; 4] {
        self.motor_cmd
    }

    /// Its home (origin of its local NED frame).
    pub fn home(&self) -> geo::GeoPoint {
        *self.frame.origin()
    }

    /// Its home in the world's NED frame, metres.
    pub fn spawn_ned_m(&self) -> Vector3<f64> {
        self.spawn_ned_m
    }

    /// True position in its own local NED frame, metres.
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        self.sim.truth().pos_ned_m
    }

    /// True position in the world's NED frame, metres.
    pub fn world_pos_ned_m(&self) -> Vector3<f64> {
        self.spawn_ned_m + self.sim.truth().pos_ned_m
    }

    /// True position, WGS-84.
    pub fn geo(&self) -> geo::GeoPoint {
        self.frame.geo_of(&self.sim.truth().pos_ned_m)
    }

    fn truth(&self) -> TruthState {
        let s = self.sim.truth();
        TruthState {
            pos_ned_m: s.pos_ned_m,
            vel_ned_mps: s.vel_ned_mps,
            att: s.att,
            rate_frd_radps: s.rate_frd_radps,
            accel_frd_mss: s.specific_force_frd_mss(),
        }
    }

    fn battery(&self) -> BatteryReading {
        let b = self.sim.battery();
        BatteryReading {
            voltage_v: b.voltage_v,
            current_a: b.current_a,
            consumed_mah: b.consumed_mah,
            remaining_pct: 100.0 * b.remaining_fraction(),
        }
    }
}

/// The autopilot's view of a GPS fix.
fn gps_report(fix: &GpsFix, start_unix_s: f64) -> GpsReport {
    // MAVLink GPS_FIX_TYPE numbering.
    let kind = match fix.fix_type {
        0 | 1 => GpsFixKind::NoFix,
        2 => GpsFixKind::Fix2d,
        3 => GpsFixKind::Fix3d,
        4 => GpsFixKind::Dgps,
        5 => GpsFixKind::RtkFloat,
        _ => GpsFixKind::RtkFixed,
    };
    GpsReport {
        fix: kind,
        pos: GeoPoint {
            lat_deg: fix.lat_deg,
            lon_deg: fix.lon_deg,
            alt_m: fix.alt_m,
        },
        vel_ned_mps: fix.vel_ned_mps,
        h_acc_m: fix.eph_m,
        v_acc_m: fix.epv_m,
        satellites: fix.num_sats,
        time_unix_s: start_unix_s + fix.time_s,
    }
}

/// The controller's parameters as the autopilot's parameter protocol serves
/// them, with the airframe's values as defaults.
fn control_param_defs(cp: &ControlParams) -> Vec<ParamDef> {
    ControlParams::param_defs()
        .iter()
        .map(|d| ParamDef {
            name: d.name,
            unit: d.unit,
            min: f64::from(d.min),
            max: f64::from(d.max),
            default: f64::from(cp.get(d.name).unwrap_or(d.default)),
            kind: ParamKind::Real32,
            description: d.description,
        })
        .collect()
}

/// N vehicles sharing one environment (wind, GPS common-mode error, time).
#[derive(Debug)]
pub struct World {
    vehicles: Vec<Vehicle>,
    env: SimEnvironment,
    dt_s: f64,
    autopilot_divisor: u64,
    steps: u64,
    start_unix_s: f64,
    interferers: Vec<Interferer>,
    /// Each vehicle's beacon as its companion last set it over the RF port.
    beacons: Vec<Option<BeaconSettings>>,
}

impl World {
    pub fn new(cfg: &WorldConfig) -> Result<Self, WorldError> {
        if cfg.vehicles == 0 || cfg.vehicles > MAX_VEHICLES {
            return Err(WorldError::Vehicles(cfg.vehicles));
        }
        if !(cfg.physics_hz.is_finite() && (100.0..=10_000.0).contains(&cfg.physics_hz)) {
            return Err(WorldError::PhysicsRate(cfg.physics_hz));
        }
        if !(1..=100).contains(&cfg.autopilot_divisor) {
            return Err(WorldError::Divisor(cfg.autopilot_divisor));
        }
        if !(cfg.spacing_m.is_finite() && (0.5..=1000.0).contains(&cfg.spacing_m)) {
            return Err(WorldError::Spacing(cfg.spacing_m));
        }
        for (i, intf) in cfg.interferers.iter().enumerate() {
            intf.validate(i)?;
        }
        let af = &cfg.airframe;
        let world_frame = LocalFrame::new(geo::GeoPoint::new(
            cfg.home.lat_deg,
            cfg.home.lon_deg,
            cfg.home.alt_m,
        ));
        let yaw_rad = cfg.home.yaw_deg.to_radians();
        let env = SimEnvironment::new(cfg.wind.clone(), cfg.gps, cfg.seed);
        let cp = ControlParams::for_airframe(af);
        let table = ParamTable::new(&control_param_defs(&cp))
            .map_err(|e| WorldError::Params(e.to_string()))?;
        let vehicles = (0..cfg.vehicles)
            .map(|i| {
                let grid = Vector3::new(
                    -((i / SPAWN_ROW) as f64) * cfg.spacing_m,
                    (i % SPAWN_ROW) as f64 * cfg.spacing_m,
                    0.0,
                );
                let spawn_ned_m = cfg
                    .spawn_ned_m
                    .as_ref()
                    .and_then(|s| s.get(i).copied())
                    .unwrap_or(grid);
                let home = world_frame.geo_of(&spawn_ned_m);
                let seed = cfg.seed ^ ((i as u64 + 1) << 32);
                let sim = SimVehicle::new(
                    af,
                    home,
                    Vector3::zeros(),
                    yaw_rad,
                    cfg.nav_source,
                    &env,
                    seed,
                );
                let ap_home = GeoPoint {
                    lat_deg: home.lat_deg,
                    lon_deg: home.lon_deg,
                    alt_m: home.alt_m,
                };
                // The wind and GPS the world starts with are what SIM_WIND_* and
                // SIM_GPS_* report.
                let mut params = table.clone();
                let mut cp_i = cp.clone();
                for (name, &v) in cfg.vehicle_params.get(i).into_iter().flatten() {
                    let refused = |e: &dyn std::fmt::Display| {
                        WorldError::Params(format!("vehicle {i}: {name}: {e}"))
                    };
                    cp_i.set(name, v).map_err(|e| refused(&e))?;
                    params.set(name, f64::from(v)).map_err(|e| refused(&e))?;
                }
                let gps = sim.gps_preset();
                for (name, v) in [
                    ("SIM_WIND_SPD", cfg.wind.speed_mps),
                    ("SIM_WIND_DIR", cfg.wind.from_deg.rem_euclid(360.0)),
                    ("SIM_WIND_TURB", cfg.wind.turbulence_mps),
                    ("SIM_GPS_HZ", gps.rate_hz.round()),
                    ("SIM_GPS_LAG_MS", (gps.lag_s * 1000.0).round()),
                    ("SIM_GPS_NOISE", gps.white_h_m),
                    ("SIM_GPS_NUMSATS", f64::from(gps.num_sats)),
                ] {
                    if let Err(e) = params.set(name, v) {
                        tracing::warn!("{name} not set from the world's settings: {e}");
                    }
                }
                let mut autopilot = Autopilot::new((i + 1) as u8, ap_home, NUM_CHANS, params);
                let delay_s = cfg
                    .ekf_origin_delay_s
                    .get(i)
                    .copied()
                    .unwrap_or(EKF_ORIGIN_DELAY_S);
                if !(delay_s.is_finite() && (0.0..=600.0).contains(&delay_s)) {
                    return Err(WorldError::Params(format!(
                        "vehicle {i}: EKF origin delay {delay_s} s is out of range; expected 0 ..= 600 s"
                    )));
                }
                autopilot.set_ekf_origin_delay(delay_s);
                Ok(Vehicle {
                    sim,
                    controller: FlightController::new(af, cp_i),
                    autopilot,
                    target: ControlTarget::Idle { armed: false },
                    motor_cmd: [0.0; 4],
                    frame: LocalFrame::new(home),
                    spawn_ned_m,
                })
            })
            .collect::<Result<Vec<_>, WorldError>>()?;
        Ok(Self {
            vehicles,
            env,
            dt_s: 1.0 / cfg.physics_hz,
            autopilot_divisor: u64::from(cfg.autopilot_divisor),
            steps: 0,
            start_unix_s: cfg.start_unix_s,
            interferers: cfg.interferers.clone(),
            beacons: vec![None; cfg.vehicles],
        })
    }

    /// Vehicle i's beacon as its companion last set it (over the RF port, or
    /// [`World::set_beacon`]); `None` before any setting. It keeps its last
    /// setting when the companion disconnects, as the radio hardware would.
    pub fn beacon(&self, i: usize) -> Option<BeaconSettings> {
        self.beacons.get(i).copied().flatten()
    }

    /// Sets (or with `None` forgets) vehicle i's beacon.
    pub fn set_beacon(&mut self, i: usize, beacon: Option<BeaconSettings>) {
        if let Some(b) = self.beacons.get_mut(i) {
            *b = beacon;
        }
    }

    /// The fixed interferers.
    pub fn interferers(&self) -> &[Interferer] {
        &self.interferers
    }

    /// Adds a fixed interferer (e.g. switched on by a scenario at a given time).
    pub fn add_interferer(&mut self, interferer: Interferer) -> Result<(), RfConfigError> {
        interferer.validate(self.interferers.len())?;
        self.interferers.push(interferer);
        Ok(())
    }

    /// Removes every fixed interferer.
    pub fn clear_interferers(&mut self) {
        self.interferers.clear();
    }

    pub fn num_vehicles(&self) -> usize {
        self.vehicles.len()
    }

    /// Vehicle i's MAVLink system id.
    pub fn sysid(&self, i: usize) -> u8 {
        self.vehicles.get(i).map_or(0, |v| v.autopilot.sysid())
    }

    pub fn vehicle(&self, i: usize) -> Option<&Vehicle> {
        self.vehicles.get(i)
    }

    /// Vehicle i, for faults (GPS glitches, …).
    pub fn vehicle_mut(&mut self, i: usize) -> Option<&mut Vehicle> {
        self.vehicles.get_mut(i)
    }

    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// Schedules a wind gust for every vehicle (one air mass); `gust.start_s`
    /// is simulated time. A gust already under way or past changes nothing
    /// before its time.
    pub fn add_gust(&mut self, gust: Gust) {
        self.env.wind.config.gusts.push(gust);
    }

    /// Wind, GPS common mode.
    pub fn env(&self) -> &SimEnvironment {
        &self.env
    }

    /// Physics step, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.dt_s
    }

    /// Unix time of the simulated present, s.
    pub fn time_unix_s(&self) -> f64 {
        self.start_unix_s + self.time_s()
    }

    /// Hands a message addressed to vehicle `i`'s autopilot to it.
    pub fn handle_msg(
        &mut self,
        i: usize,
        chan: Chan,
        header: &MavHeader,
        msg: &MavMessage,
        out: &mut Outbox,
    ) {
        self.handle_msg_ext(i, chan, header, msg, RxExt::default(), out);
    }

    /// [`World::handle_msg`] with the extension fields the frame carried.
    pub fn handle_msg_ext(
        &mut self,
        i: usize,
        chan: Chan,
        header: &MavHeader,
        msg: &MavMessage,
        ext: RxExt,
        out: &mut Outbox,
    ) {
        let now_s = self.time_s();
        if let Some(v) = self.vehicles.get_mut(i) {
            v.autopilot
                .handle_msg_ext(chan, header, msg, ext, now_s, out);
        }
        self.apply_param_changes(i);
    }

    /// One physics step of every vehicle; `outs[i]` collects what vehicle i's
    /// autopilot emits (vehicles beyond `outs` are silent).
    pub fn step(&mut self, outs: &mut [Outbox]) {
        let now_s = self.time_s();
        let run_autopilot = self.steps.is_multiple_of(self.autopilot_divisor);
        let dt = self.dt_s;
        self.env.step(dt);
        let mut scratch = Outbox::new();
        // Where this step's messages start in each outbox (the caller may
        // drain less often than it steps).
        let share = run_autopilot
            && self
                .vehicles
                .iter()
                .any(|v| v.autopilot.wants_other_positions());
        let starts: Vec<usize> = if share {
            outs.iter().map(Outbox::len).collect()
        } else {
            Vec::new()
        };
        for i in 0..self.vehicles.len() {
            if run_autopilot {
                let out = outs.get_mut(i).unwrap_or(&mut scratch);
                self.update_autopilot(i, now_s, out);
                scratch.clear();
            }
            let v = &mut self.vehicles[i];
            v.motor_cmd = v.controller.update(dt, v.sim.nav(), &v.target);
            v.sim.step(dt, &v.motor_cmd, &self.env);
        }
        if share {
            self.share_positions(now_s, outs, &starts);
        }
        self.steps += 1;
    }

    /// Hands each vehicle's GLOBAL_POSITION_INT of this step (the one its
    /// first channel streams) to every other autopilot with FOLL_ENABLE set,
    /// as if they shared one MAVLink network (ArduPilot SITL followers hear
    /// their lead through MAVProxy's forwarding). FOLLOW needs nothing else.
    fn share_positions(&mut self, now_s: f64, outs: &[Outbox], starts: &[usize]) {
        let reports: Vec<(u8, MavMessage)> = outs
            .iter()
            .zip(starts)
            .zip(&self.vehicles)
            .filter_map(|((out, &start), v)| {
                out.iter()
                    .skip(start)
                    .find(|(d, m)| {
                        matches!(d, Dest::Chan(0) | Dest::AllChans)
                            && matches!(m, MavMessage::GLOBAL_POSITION_INT(_))
                    })
                    .map(|(_, m)| (v.autopilot.sysid(), m.clone()))
            })
            .collect();
        let mut scratch = Outbox::new();
        for v in &mut self.vehicles {
            if !v.autopilot.wants_other_positions() {
                continue;
            }
            for (sysid, msg) in &reports {
                if *sysid == v.autopilot.sysid() {
                    continue;
                }
                let header = MavHeader {
                    system_id: u32::from(*sysid),
                    component_id: 1,
                    sequence: 0,
                };
                v.autopilot.handle_msg(0, &header, msg, now_s, &mut scratch);
            }
        }
    }

    fn update_autopilot(&mut self, i: usize, now_s: f64, out: &mut Outbox) {
        let start_unix_s = self.start_unix_s;
        let v = &mut self.vehicles[i];
        // SIM_GPS_DISABLE as in ArduPilot SITL: the receiver reports no fix.
        let gps_disabled = v.autopilot.params().get("SIM_GPS_DISABLE").unwrap_or(0.0) >= 0.5;
        let gps = v.sim.take_new_fix().map(|f| {
            let mut r = gps_report(&f, start_unix_s);
            if gps_disabled {
                r.fix = GpsFixKind::NoFix;
                r.satellites = 0;
            }
            r
        });
        let nav = *v.sim.nav();
        let truth = v.truth();
        let input = SensorInput {
            time_s: now_s,
            nav: &nav,
            truth: &truth,
            gps,
            nav_ok: !gps_disabled && v.sim.gps_fix().is_some_and(|f| f.fix_type >= 3),
            battery: v.battery(),
            landed: nav.landed,
            throttle: v.motor_cmd.iter().sum::<f64>() / 4.0,
        };
        v.target = v.autopilot.update(&input, out);
        self.apply_param_changes(i);
    }

    /// Passes parameters set over MAVLink to the controller and the wind.
    fn apply_param_changes(&mut self, i: usize) {
        let Some(v) = self.vehicles.get_mut(i) else {
            return;
        };
        let changes = v.autopilot.take_param_changes();
        if changes.is_empty() {
            return;
        }
        let mut wind_changed = false;
        let mut gps_changed = false;
        for (name, value) in changes {
            if ControlParams::index_of(name).is_some() {
                // The autopilot's table has the same range, so this holds.
                if let Err(e) = v.controller.params_mut().set(name, value as f32) {
                    tracing::warn!("parameter {name} not applied to the controller: {e}");
                }
            }
            wind_changed |= name.starts_with("SIM_WIND");
            gps_changed |= matches!(
                name,
                "SIM_GPS_HZ" | "SIM_GPS_LAG_MS" | "SIM_GPS_NOISE" | "SIM_GPS_NUMSATS"
            );
        }
        if gps_changed {
            // This vehicle's receiver only, as on one SITL instance. Vertical white
            // noise keeps its ratio to the horizontal.
            let p = v.autopilot.params();
            let mut g = *v.sim.gps_preset();
            g.rate_hz = p.get("SIM_GPS_HZ").unwrap_or(g.rate_hz);
            g.lag_s = p.get("SIM_GPS_LAG_MS").map_or(g.lag_s, |ms| ms / 1000.0);
            if let Some(noise) = p.get("SIM_GPS_NOISE") {
                let ratio = if g.white_h_m > 0.0 {
                    g.white_v_m / g.white_h_m
                } else {
                    1.5
                };
                g.white_h_m = noise;
                g.white_v_m = noise * ratio;
            }
            g.num_sats = p.get("SIM_GPS_NUMSATS").map_or(g.num_sats, |n| n as u8);
            v.sim.set_gps_preset(g);
        }
        if wind_changed {
            // One air mass: the last vehicle told is what every vehicle flies in,
            // as SIM_WIND_* on any SITL instance sets that instance's world.
            let p = v.autopilot.params();
            let w = &mut self.env.wind.config;
            w.speed_mps = p.get("SIM_WIND_SPD").unwrap_or(w.speed_mps);
            w.from_deg = p.get("SIM_WIND_DIR").unwrap_or(w.from_deg);
            w.turbulence_mps = p.get("SIM_WIND_TURB").unwrap_or(w.turbulence_mps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_LONG_DATA, MavCmd, MavParamType, PARAM_SET_DATA,
    };

    fn airframe() -> Airframe {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/airframes/default.toml"
        );
        Airframe::from_file(path).expect("default airframe")
    }

    const GCS: MavHeader = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };

    fn command(sysid: u8, command: MavCmd, p: [f32; 7]) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param7: p[6],
            command,
            target_system: sysid,
            target_component: 1,
            ..COMMAND_LONG_DATA::DEFAULT
        })
    }

    /// Every vehicle in GUIDED, armed and taking off to 5 m.
    fn take_off(world: &mut World) {
        let mut outs = vec![Outbox::new(); world.num_vehicles()];
        // GPS fixes and the EKF origin (ArduCopter's 7.5 s) before arming.
        for _ in 0..((EKF_ORIGIN_DELAY_S + 1.0) * PHYSICS_HZ) as usize {
            world.step(&mut outs);
        }
        for i in 0..world.num_vehicles() {
            let sys = world.sysid(i);
            let mut out = Outbox::new();
            for msg in [
                command(
                    sys,
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, 4.0, 0., 0., 0., 0., 0.],
                ),
                command(
                    sys,
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0., 0., 0., 0., 0., 0.],
                ),
                command(
                    sys,
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0., 0., 0., 0., 0., 0., 5.0],
                ),
            ] {
                world.handle_msg(i, 0, &GCS, &msg, &mut out);
            }
        }
    }

    #[test]
    fn vehicles_spawn_on_a_grid_around_home_with_their_own_ids() {
        let world = World::new(&WorldConfig::new(12, CMAC_HOME, airframe())).expect("world");
        let ids: Vec<u8> = (0..12).map(|i| world.sysid(i)).collect();
        assert_eq!(ids, (1..=12).collect::<Vec<u8>>());
        let v = world.vehicles();
        let home0 = v[0].home();
        assert!((home0.lat_deg - CMAC_HOME.lat_deg).abs() < 1e-9);
        assert!((home0.lon_deg - CMAC_HOME.lon_deg).abs() < 1e-9);
        assert_eq!(v[1].spawn_ned_m(), Vector3::new(0.0, 5.0, 0.0));
        assert_eq!(v[10].spawn_ned_m(), Vector3::new(-5.0, 0.0, 0.0));
        // The homes really are 5 m apart on the ellipsoid (1 mm).
        let d = geo::ned_from_geo(&home0, &v[1].home());
        assert!((d - Vector3::new(0.0, 5.0, 0.0)).norm() < 1e-3, "{d:?}");
        let d = geo::ned_from_geo(&home0, &v[11].home());
        assert!((d - Vector3::new(-5.0, 5.0, 0.0)).norm() < 1e-3, "{d:?}");
        // Each vehicle starts at the origin of its own frame, on the ground.
        assert!(v.iter().all(|v| v.pos_ned_m() == Vector3::zeros()));
    }

    #[test]
    fn the_same_seed_gives_the_same_flight() {
        let run = |seed: u64| {
            let mut cfg = WorldConfig::new(2, CMAC_HOME, airframe());
            cfg.seed = seed;
            let mut world = World::new(&cfg).expect("world");
            take_off(&mut world);
            let mut outs = vec![Outbox::new(); 2];
            for _ in 0..1600 {
                world.step(&mut outs);
            }
            let v = &world.vehicles()[1];
            (v.pos_ned_m(), v.sim().nav().pos_ned_m)
        };
        let (a_true, a_nav) = run(7);
        let (b_true, b_nav) = run(7);
        assert_eq!(a_true, b_true, "same seed, same true path");
        assert_eq!(a_nav, b_nav, "same seed, same estimate");
        assert!(a_true.z < -2.0, "it took off: {a_true:?}");
        let (_, c_nav) = run(8);
        assert_ne!(a_nav, c_nav, "another seed, other GPS errors");
    }

    #[test]
    fn vehicle_params_set_that_vehicles_controller_and_table_only() {
        let mut cfg = WorldConfig::new(3, CMAC_HOME, airframe());
        cfg.vehicle_params = vec![
            BTreeMap::new(),
            BTreeMap::from([
                ("PSC_JERK_XY".to_string(), 15.0),
                ("WPNAV_ACCEL".to_string(), 500.0),
            ]),
        ];
        let world = World::new(&cfg).expect("world");
        let jerk = |i: usize| {
            let v = &world.vehicles()[i];
            (
                v.controller().params().get("PSC_JERK_XY"),
                v.autopilot().params().get("PSC_JERK_XY"),
            )
        };
        assert_eq!(jerk(0), (Some(5.0), Some(5.0)), "ArduCopter's default");
        assert_eq!(jerk(1), (Some(15.0), Some(15.0)));
        assert_eq!(jerk(2), (Some(5.0), Some(5.0)), "none beyond the list");
        assert_eq!(
            world.vehicles()[1].autopilot().params().get("WPNAV_ACCEL"),
            Some(500.0)
        );

        for (name, value) in [("PSC_JERK_XX", 5.0), ("PSC_JERK_XY", 99.0)] {
            let mut bad = WorldConfig::new(2, CMAC_HOME, airframe());
            bad.vehicle_params = vec![BTreeMap::new(), BTreeMap::from([(name.to_string(), value)])];
            let Err(e) = World::new(&bad) else {
                panic!("{name} = {value} was accepted");
            };
            let e = e.to_string();
            assert!(e.contains("vehicle 1") && e.contains(name), "{e}");
        }
    }

    #[test]
    fn sim_wind_parameters_set_the_shared_wind() {
        let mut world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        assert_eq!(world.env().wind.steady_ned_mps(), Vector3::zeros());
        let mut out = Outbox::new();
        for (name, value) in [("SIM_WIND_SPD", 5.0), ("SIM_WIND_DIR", 90.0)] {
            let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 2,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            });
            world.handle_msg(1, 0, &GCS, &msg, &mut out);
        }
        // From the east: the air moves west, for every vehicle.
        let w = world.env().wind.steady_ned_mps();
        assert!((w - Vector3::new(0.0, -5.0, 0.0)).norm() < 1e-9, "{w:?}");
    }

    #[test]
    fn sim_gps_parameters_report_the_receiver_and_change_it() {
        let mut world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        let preset = *world.vehicles()[0].sim().gps_preset();
        let p = world.vehicles()[0].autopilot().params();
        assert_eq!(p.get("SIM_GPS_HZ"), Some(preset.rate_hz.round()));
        assert_eq!(p.get("SIM_GPS_NUMSATS"), Some(f64::from(preset.num_sats)));

        let mut out = Outbox::new();
        for (name, value, ty) in [
            ("SIM_GPS_HZ", 10.0, MavParamType::MAV_PARAM_TYPE_INT8),
            ("SIM_GPS_LAG_MS", 50.0, MavParamType::MAV_PARAM_TYPE_INT16),
            ("SIM_GPS_NOISE", 2.0, MavParamType::MAV_PARAM_TYPE_REAL32),
            ("SIM_GPS_NUMSATS", 7.0, MavParamType::MAV_PARAM_TYPE_INT8),
        ] {
            let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: ty,
            });
            world.handle_msg(0, 0, &GCS, &set, &mut out);
        }
        let mut outs = vec![Outbox::new(), Outbox::new()];
        world.step(&mut outs);
        let g = world.vehicles()[0].sim().gps_preset();
        assert_eq!(g.rate_hz, 10.0);
        assert!((g.lag_s - 0.05).abs() < 1e-9);
        assert_eq!(g.white_h_m, 2.0);
        assert_eq!(g.num_sats, 7);
        // 2 s at 400 Hz: the fixes now come at 10 Hz, and carry the new count.
        let mut fixes = 0;
        let mut last_time = f64::NAN;
        for _ in 0..800 {
            world.step(&mut outs);
            if let Some(f) = world.vehicles()[0].sim().gps_fix()
                && f.time_s != last_time
            {
                last_time = f.time_s;
                fixes += 1;
                assert!(f.num_sats == 7 || f.time_s < 0.1, "{f:?}");
            }
        }
        assert!((19..=21).contains(&fixes), "{fixes} fixes in 2 s at 10 Hz");
        // The other vehicle's receiver is its own.
        assert_eq!(world.vehicles()[1].sim().gps_preset(), &preset);
    }

    #[test]
    fn with_sim_gps_disable_it_cannot_fly_guided() {
        let mut world = World::new(&WorldConfig::new(1, CMAC_HOME, airframe())).expect("world");
        let mut out = Outbox::new();
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 1.0,
            target_system: 1,
            target_component: 1,
            param_id: "SIM_GPS_DISABLE".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_INT8,
        });
        world.handle_msg(0, 0, &GCS, &set, &mut out);
        let mut outs = vec![Outbox::new()];
        for _ in 0..800 {
            world.step(&mut outs);
        }
        // GUIDED needs a position: refused, or arming in it refused.
        out.clear();
        let guided = command(
            1,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 0., 0., 0., 0., 0.],
        );
        let arm = command(
            1,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0., 0., 0., 0., 0., 0.],
        );
        world.handle_msg(0, 0, &GCS, &guided, &mut out);
        world.handle_msg(0, 0, &GCS, &arm, &mut out);
        let refusals = out
            .iter()
            .filter(|(_, m)| {
                matches!(m, MavMessage::COMMAND_ACK(a)
                    if a.result != mavlink::dialects::ardupilotmega::MavResult::MAV_RESULT_ACCEPTED)
            })
            .count();
        assert!(refusals >= 1, "{:?}", out.iter().collect::<Vec<_>>());
        let ap = world.vehicles()[0].autopilot();
        assert!(
            !(ap.is_armed() && ap.mode() == crate::autopilot::FlightMode::Guided),
            "armed in GUIDED without a GPS fix"
        );
    }

    #[test]
    fn a_gps_glitch_moves_one_vehicles_fixes_for_its_duration_and_a_gust_blows() {
        let mut world = World::new(&WorldConfig::new(2, CMAC_HOME, airframe())).expect("world");
        let mut outs = vec![Outbox::new(); 2];
        // 20 m north from 1 s to 2 s on vehicle 1 only.
        world
            .vehicle_mut(1)
            .expect("vehicle 1")
            .gps_glitch(Vector3::new(20.0, 0.0, 0.0), 1.0, 1.0);
        world.add_gust(Gust {
            start_s: 1.0,
            duration_s: 2.0,
            peak_ned_mps: Vector3::new(0.0, 6.0, 0.0),
        });
        let mut max_err = [[0.0f64; 2]; 3]; // [before, during, after] × vehicle
        for _ in 0..(3.5 * 400.0) as usize {
            world.step(&mut outs);
            for (i, v) in world.vehicles().iter().enumerate() {
                if let Some(f) = v.sim().gps_fix() {
                    let err = (f.pos_ned_m - v.pos_ned_m()).x;
                    // Fixes arrive 0.2 s (the lag) after they are measured.
                    // (The body's clock sums steps: allow for rounding at the edges.)
                    let phase = match f.time_s + 1e-9 {
                        t if t < 1.0 => 0,
                        t if t < 2.0 => 1,
                        _ => 2,
                    };
                    max_err[phase][i] = max_err[phase][i].max(err.abs());
                }
            }
            if (world.time_s() - 2.0).abs() < 1e-9 {
                // The gust's peak, halfway: 6 m/s east.
                let w = world.env().mean_wind_ned_mps();
                assert!((w - Vector3::new(0.0, 6.0, 0.0)).norm() < 0.1, "{w:?}");
            }
        }
        // Metre-level GPS error outside the glitch, ≈ 20 m inside it, vehicle 1 only.
        assert!(max_err[0][1] < 5.0 && max_err[2][1] < 5.0, "{max_err:?}");
        assert!(max_err[1][1] > 15.0 && max_err[1][1] < 25.0, "{max_err:?}");
        assert!(max_err[1][0] < 5.0, "vehicle 0 glitched too: {max_err:?}");
        assert!(world.env().mean_wind_ned_mps().norm() < 1e-9, "gust over");
    }

    #[test]
    fn bad_world_settings_are_refused() {
        let mut cfg = WorldConfig::new(0, CMAC_HOME, airframe());
        let e = World::new(&cfg).unwrap_err();
        assert_eq!(
            e.to_string(),
            "vehicles = 0 is out of range; expected 1 ..= 254"
        );
        cfg.vehicles = 1;
        cfg.autopilot_divisor = 0;
        assert!(
            World::new(&cfg)
                .unwrap_err()
                .to_string()
                .contains("1 ..= 100")
        );
    }

    #[test]
    fn home_parses_like_arducopter_sitl() {
        let h: Home = "-35.363261,149.165230,584,353".parse().expect("CMAC");
        assert_eq!(h, CMAC_HOME);
        let h: Home = " 51.5, -0.12 , 20, -90"
            .parse()
            .expect("spaces and negative yaw");
        assert_eq!(h.yaw_deg, 270.0);
    }

    #[test]
    fn bad_homes_say_what_is_wrong() {
        let e = "1,2,3".parse::<Home>().unwrap_err();
        assert!(e.to_string().contains("expected LAT,LON,ALT,YAW"), "{e}");
        let e = "1,x,3,4".parse::<Home>().unwrap_err();
        assert!(
            e.to_string().contains("longitude `x` is not a number"),
            "{e}"
        );
        let e = "95,2,3,4".parse::<Home>().unwrap_err();
        assert!(
            e.to_string()
                .contains("latitude 95 is out of range; expected -90 ..= 90"),
            "{e}"
        );
    }
}
