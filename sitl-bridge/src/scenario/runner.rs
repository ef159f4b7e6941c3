//! `sitl-bridge run`: builds the world from a scenario, starts the bridge with
//! the ground station's [`Script`] as its hook, starts one `companion run`
//! per vehicle (or waits for companions started by hand), flies the scenario
//! and writes the report.
//!
//! In lockstep the world is held at its first step until every companion has
//! connected its autopilot, RF and radio ports; from then on the RF feed's
//! acks pace the world, so the same seed repeats the same run. Children are
//! stopped and reaped however the run ends, Ctrl-C included.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;

use super::metrics::{self, Latency, VehicleLogs, VehicleMetrics};
use super::plots;
use super::report::{Baseline, RunInfo, ScenarioInfo, Summary, git_describe, ratios};
use super::script::{Script, ScriptLog, initial_interferers};
use super::spec::{GpsKind, Scenario};
use crate::clock::ClockMode;
use crate::net::bridge::{Bridge, BridgeConfig, BridgeSummary, HookIo, WorldHook};
use crate::net::endpoint::EndpointConfig;
use crate::net::radio::RadioConfig;
use crate::net::tlog::TlogWriter;
use crate::rf::RfConfig;
use crate::world::{World, WorldConfig};

/// How long companions get to connect before the run is abandoned, wall s.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(60);
/// The same for companions started by hand (`--external`), wall s.
const EXTERNAL_CONNECT_TIMEOUT: Duration = Duration::from_secs(3600);
/// Nice value of the companions in a real-time run. The world stands in for the
/// physics, which never waits; at equal priority a hundred busy companion processes
/// get a hundred shares of the CPU to the world thread's one, and the world falls
/// behind (`scale`: 0.76× real time at equal priority, 1.00× with this).
const REALTIME_COMPANION_NICE: i32 = 10;

/// Which guidance the companions fly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guidance {
    Doa,
    GpsOnly,
}

impl Guidance {
    pub fn as_str(self) -> &'static str {
        match self {
            Guidance::Doa => "doa",
            Guidance::GpsOnly => "gps-only",
        }
    }
}

/// How to run a scenario.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out_dir: PathBuf,
    /// Lockstep or real time (with its speed-up).
    pub clock: ClockMode,
    /// Also fly it with `gps-only` guidance into `out_dir/baseline/`.
    pub baseline: bool,
    /// Wait for companions started by hand (their command lines are printed).
    pub external: bool,
    /// The `companion` binary; `None`: next to this executable, else PATH.
    pub companion: Option<PathBuf>,
    /// Vehicle 0's GCS port; its companion, RF and radio ports are +2, +6,
    /// +8 and vehicle i adds 10·i (0: every port chosen by the system).
    pub base_port: u16,
    /// Draw a progress bar on the terminal.
    pub progress: bool,
    /// Where the radio medium's ground-station side sends by UDP (a stock GCS
    /// listening there sees every vehicle); `None`: the script is the only
    /// ground station.
    pub gcs_udp: Option<SocketAddr>,
}

/// A run that could not be done.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot create {path}: {source}")]
    Dir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "the companion binary was not found ({tried}); build it with `cargo build -p companion` or give --companion PATH"
    )]
    NoCompanion { tried: String },
    #[error("cannot start {binary} for vehicle {vehicle}: {source}")]
    Spawn {
        binary: PathBuf,
        vehicle: usize,
        source: std::io::Error,
    },
    #[error("companion of vehicle {vehicle} exited ({status}) before the run ended; see {log}")]
    CompanionExited {
        vehicle: usize,
        status: String,
        log: PathBuf,
    },
    #[error(
        "companions of vehicles {missing:?} did not connect within {secs} s (autopilot, RF and radio ports)"
    )]
    NotConnected { missing: Vec<usize>, secs: u64 },
    #[error("the world cannot be built: {0}")]
    World(String),
    #[error("the bridge failed: {0}")]
    Bridge(String),
    #[error("interrupted")]
    Interrupted,
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    #[error(transparent)]
    Report(#[from] super::report::ReportError),
}

/// One flight of the scenario and what it measured.
#[derive(Debug)]
pub struct Flight {
    pub guidance: Guidance,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub vehicles: Vec<VehicleMetrics>,
    pub latency: Vec<Latency>,
    pub separation: metrics::Separation,
    pub bridge: BridgeSummary,
    pub plots: Vec<String>,
}

/// Runs the scenario (and its baseline) and writes the report into
/// `opts.out_dir`.
pub fn run(
    sc: &Scenario,
    opts: &RunOptions,
    interrupt: &Arc<AtomicBool>,
) -> Result<Summary, RunError> {
    let doa = fly(sc, opts, &opts.out_dir, Guidance::Doa, interrupt)?;
    let base = if opts.baseline {
        Some(fly(
            sc,
            opts,
            &opts.out_dir.join("baseline"),
            Guidance::GpsOnly,
            interrupt,
        )?)
    } else {
        None
    };
    let lockstep = matches!(opts.clock, ClockMode::Lockstep);
    let summary = Summary {
        scenario: ScenarioInfo {
            name: sc.name.clone(),
            description: sc.description.clone(),
            file: sc.path.display().to_string(),
            seed: sc.seed,
            duration_s: sc.duration_s,
            settle_s: sc.settle_s,
            vehicles: sc.vehicles.len(),
            airframe: sc.airframe_name.clone(),
            gps: match sc.gps {
                GpsKind::Default => "default".into(),
                GpsKind::Rtk => "rtk".into(),
            },
            min_separation_m: sc.min_separation_m,
            rf_frame_hz: sc.rf.frame_hz,
        },
        sim_time_s: doa.sim_time_s,
        guidance: doa.guidance.as_str().into(),
        ratio_to_baseline: base
            .as_ref()
            .map(|b| ratios(&doa.vehicles, &b.vehicles))
            .unwrap_or_default(),
        baseline: base.as_ref().map(|b| Baseline {
            guidance: b.guidance.as_str().into(),
            sim_time_s: b.sim_time_s,
            vehicles: b.vehicles.clone(),
            separation: Some(b.separation.clone()),
        }),
        vehicles: doa.vehicles.clone(),
        separation: Some(doa.separation.clone()),
        plots: doa.plots.clone(),
        run: RunInfo {
            clock: if lockstep {
                "lockstep".into()
            } else {
                "realtime".into()
            },
            wall_time_s: doa.wall_time_s,
            speed_factor: if doa.wall_time_s > 0.0 {
                doa.sim_time_s / doa.wall_time_s
            } else {
                0.0
            },
            git_describe: git_describe(),
            frames_in: doa.bridge.frames_in,
            frames_out: doa.bridge.frames_out,
            bad_frames: doa.bridge.bad_frames,
            baseline_wall_time_s: base.as_ref().map(|b| b.wall_time_s),
            latency: doa.latency.clone(),
        },
    };
    summary.write(&opts.out_dir)?;
    Ok(summary)
}

fn mkdir(path: &Path) -> Result<(), RunError> {
    std::fs::create_dir_all(path).map_err(|source| RunError::Dir {
        path: path.to_path_buf(),
        source,
    })
}

/// The companion binary: `--companion`, else beside this executable, else PATH.
pub fn find_companion(given: Option<&Path>) -> Result<PathBuf, RunError> {
    if let Some(p) = given {
        return if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(RunError::NoCompanion {
                tried: format!("--companion {}", p.display()),
            })
        };
    }
    let name = format!("companion{}", std::env::consts::EXE_SUFFIX);
    let mut tried = Vec::new();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        // Beside sitl-bridge; for a test executable in target/<profile>/deps, one up.
        for d in [dir.clone(), dir.join("..")] {
            let p = d.join(&name);
            if p.is_file() {
                return Ok(p);
            }
            tried.push(p.display().to_string());
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        for d in std::env::split_paths(&path) {
            let p = d.join(&name);
            if p.is_file() {
                return Ok(p);
            }
        }
        tried.push("PATH".into());
    }
    Err(RunError::NoCompanion {
        tried: tried.join(", "),
    })
}

/// The companions this run started; stopped and reaped when dropped.
struct Companions {
    children: Vec<(usize, Child, PathBuf)>,
}

impl Companions {
    /// The first child that has exited, if any.
    fn exited(&mut self) -> Option<RunError> {
        for (v, c, log) in &mut self.children {
            if let Ok(Some(status)) = c.try_wait() {
                return Some(RunError::CompanionExited {
                    vehicle: *v,
                    status: status.to_string(),
                    log: log.clone(),
                });
            }
        }
        None
    }

    /// SIGTERM (so telemetry is flushed), then SIGKILL after a grace period.
    fn stop(&mut self) {
        #[cfg(unix)]
        for (_, c, _) in &self.children {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        for (_, c, _) in &mut self.children {
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        self.children.clear();
    }
}

impl Drop for Companions {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A companion the scenario starts late (`[[vehicle]] companion_start_s`).
struct LateStart {
    vehicle: usize,
    at_s: f64,
    /// Set by the world thread when simulated time reaches `at_s`.
    due: AtomicBool,
    /// Set by the runner once the companion is connected (or on any exit path).
    released: AtomicBool,
}

/// Holds the world at its first step until released (lockstep start), and, in
/// lockstep, at the step where a late companion is due until it has connected,
/// so it joins at the same simulated time in every run.
struct StartHold {
    released: Arc<AtomicBool>,
    late: Arc<Vec<LateStart>>,
    inner: Script,
    first: bool,
    lockstep: bool,
}

impl WorldHook for StartHold {
    fn after_step(&mut self, world: &mut World, io: &mut HookIo) {
        if self.first {
            self.first = false;
            // Connections are accepted by the ports' own threads meanwhile.
            while !self.released.load(Ordering::Acquire) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        let t = world.time_s();
        for l in self.late.iter() {
            if t < l.at_s || l.due.swap(true, Ordering::AcqRel) {
                continue;
            }
            self.inner.note(
                t,
                format!(
                    "starting vehicle {}'s companion (companion_start_s = {} s)",
                    l.vehicle, l.at_s
                ),
            );
            if self.lockstep {
                while !l.released.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        }
        self.inner.after_step(world, io);
    }

    fn on_gcs_frame(&mut self, vehicle: usize, header: &MavHeader, msg: &MavMessage) {
        self.inner.on_gcs_frame(vehicle, header, msg);
    }

    fn on_radio_frame(&mut self, header: &MavHeader, msg: &MavMessage) {
        self.inner.on_radio_frame(header, msg);
    }
}

/// How long companions wait for their first array frame before sending anything
/// on the wall clock: in lockstep, longer than the world is held for them all to
/// connect, so that a companion connected early does not start on its own while a
/// slow one is still starting (the run would then depend on process start-up
/// times); `None` (the companion's default) in real time.
fn first_frame_wait(opts: &RunOptions) -> Option<Duration> {
    matches!(opts.clock, ClockMode::Lockstep).then(|| {
        if opts.external {
            EXTERNAL_CONNECT_TIMEOUT
        } else {
            CONNECT_TIMEOUT + Duration::from_secs(30)
        }
    })
}

/// The companion command line for vehicle `i`.
fn companion_args(
    sc: &Scenario,
    i: usize,
    bridge: &Bridge,
    dir: &Path,
    guidance: Guidance,
    first_frame_wait: Option<Duration>,
) -> Vec<String> {
    let v = &sc.vehicles[i];
    let tcp = |a: SocketAddr| format!("tcp:{a}");
    let mut args = vec![
        "run".to_string(),
        "--instance".into(),
        i.to_string(),
        "--sysid".into(),
        (i + 1).to_string(),
        "--ifc".into(),
        v.ifc.to_string(),
        "--autopilot".into(),
        tcp(bridge.ports()[i].companion),
    ];
    if let Some(a) = bridge.rf_ports().get(i) {
        args.extend(["--rf".into(), tcp(*a)]);
    }
    if let Some(a) = bridge.radio_ports().get(i) {
        args.extend(["--radio".into(), tcp(*a)]);
    }
    if let Some(f) = v.follow_override {
        args.extend(["--follow".into(), f.to_string()]);
    }
    if let Some(o) = v.offset {
        args.extend(["--offset".into(), format!("{},{},{}", o.x, o.y, o.z)]);
    }
    if let Some(c) = &sc.companion_config {
        args.extend(["--config".into(), c.display().to_string()]);
    }
    // The scenario's minimum separation is the companions' too (FOLL_MIN_SEP):
    // the report judges every pair against it.
    args.extend([
        "--min-separation".into(),
        format!("{}", sc.min_separation_m),
    ]);
    // The slot the report judges against is the one the companions fly.
    args.extend(["--slot-accel".into(), format!("{}", sc.slot_accel_mss)]);
    if let Some(w) = first_frame_wait {
        args.extend(["--rf-first-frame-wait".into(), w.as_secs().to_string()]);
    }
    let tdir = dir.join("companions").join(i.to_string());
    args.extend([
        "--airframe".into(),
        sc.airframe_path.display().to_string(),
        "--guidance".into(),
        guidance.as_str().into(),
        "--telemetry".into(),
        tdir.display().to_string(),
        "--params-file".into(),
        tdir.join("params.toml").display().to_string(),
        "--spectrum-at".into(),
        format!("{}", sc.settle_s),
        "--log-level".into(),
        "warn".into(),
    ]);
    args
}

/// Local ports with an established TCP connection (Linux /proc/net/tcp*).
fn established_local_ports() -> Option<std::collections::HashSet<u16>> {
    let mut ports = std::collections::HashSet::new();
    let mut any = false;
    for f in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(f) else {
            continue;
        };
        any = true;
        for line in text.lines().skip(1) {
            let cols: Vec<&str> = line.split_whitespace().collect();
            // sl local_address rem_address st …; st 01 = ESTABLISHED.
            if cols.len() > 3
                && cols[3] == "01"
                && let Some(port) = cols[1]
                    .rsplit(':')
                    .next()
                    .and_then(|p| u16::from_str_radix(p, 16).ok())
            {
                ports.insert(port);
            }
        }
    }
    any.then_some(ports)
}

/// Vehicles whose companion has not connected all its ports yet.
fn unconnected(bridge: &Bridge) -> Vec<usize> {
    let Some(est) = established_local_ports() else {
        // No /proc: nothing to look at; trust the companions after a pause.
        std::thread::sleep(Duration::from_secs(3));
        return Vec::new();
    };
    (0..bridge.ports().len())
        .filter(|&i| {
            let mut want = vec![bridge.ports()[i].companion.port()];
            want.extend(bridge.rf_ports().get(i).map(SocketAddr::port));
            want.extend(bridge.radio_ports().get(i).map(SocketAddr::port));
            !want.iter().all(|p| est.contains(p))
        })
        .collect()
}

/// Flies the scenario once into `dir`.
pub fn fly(
    sc: &Scenario,
    opts: &RunOptions,
    dir: &Path,
    guidance: Guidance,
    interrupt: &Arc<AtomicBool>,
) -> Result<Flight, RunError> {
    let n = sc.vehicles.len();
    mkdir(dir)?;
    // Old telemetry and persisted parameters would mix into this run.
    let _ = std::fs::remove_dir_all(dir.join("companions"));
    for i in 0..n {
        mkdir(&dir.join("companions").join(i.to_string()))?;
    }
    let tlog_dir = dir.join("tlogs");
    mkdir(&tlog_dir)?;

    let lockstep = matches!(opts.clock, ClockMode::Lockstep);
    let mut wc = WorldConfig::new(n, sc.home, sc.airframe.clone());
    wc.gps = sc.gps.setup();
    wc.wind = sc.wind.clone();
    wc.seed = sc.seed;
    wc.spawn_ned_m = Some(sc.vehicles.iter().map(|v| v.spawn_ned_m).collect());
    wc.vehicle_params = sc
        .vehicles
        .iter()
        .map(|v| {
            if v.leader.is_some() {
                sc.follower_params.clone()
            } else {
                std::collections::BTreeMap::new()
            }
        })
        .collect();
    wc.interferers = initial_interferers(sc);
    // Fixed, not now: GPS time reaches the companions, and the run must repeat.
    wc.start_unix_s = sc.start_unix_s;
    wc.ekf_origin_delay_s = sc.vehicles.iter().map(|v| v.ekf_origin_s).collect();
    let start_unix_s = wc.start_unix_s;
    let world = World::new(&wc).map_err(|e| RunError::World(e.to_string()))?;

    let array_text = std::fs::read_to_string(&sc.airframe_path)
        .map_err(|e| RunError::World(format!("{}: {e}", sc.airframe_path.display())))?;
    let array =
        rf_model::parse_airframe_array(&array_text, &sc.airframe_path.display().to_string())
            .map_err(|e| RunError::World(e.to_string()))?;
    let port = |offset: u16| {
        if opts.base_port == 0 {
            0
        } else {
            opts.base_port + offset
        }
    };
    let rf = RfConfig {
        base_port: port(6),
        frame_hz: sc.rf.frame_hz,
        snapshots: sc.rf.snapshots,
        seed: sc.seed,
        ..RfConfig::new(array)
    };
    let radio = RadioConfig {
        base_port: port(8),
        range_m: sc.radio.range_m,
        latency_s: sc.radio.latency_ms / 1000.0,
        loss: sc.radio.loss,
        seed: sc.seed,
        // The script is the ground station; a GCS on UDP may listen too.
        gcs_udp: opts.gcs_udp,
        ..RadioConfig::default()
    };
    let log = Arc::new(Mutex::new(ScriptLog::default()));
    let released = Arc::new(AtomicBool::new(!lockstep));
    let late: Arc<Vec<LateStart>> = Arc::new(
        sc.vehicles
            .iter()
            .enumerate()
            .filter(|(_, v)| v.companion_start_s > 0.0 && !opts.external)
            .map(|(i, v)| LateStart {
                vehicle: i,
                at_s: v.companion_start_s,
                due: AtomicBool::new(false),
                released: AtomicBool::new(false),
            })
            .collect(),
    );
    let hook = StartHold {
        released: Arc::clone(&released),
        late: Arc::clone(&late),
        inner: Script::new(sc, Arc::clone(&log)),
        first: lockstep,
        lockstep,
    };
    let cfg = BridgeConfig {
        logs_dir: Some(tlog_dir.clone()),
        duration_s: Some(sc.duration_s),
        hook: Some(Box::new(hook)),
        rf,
        radio,
        ..BridgeConfig::new(
            EndpointConfig {
                bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
                base_port: opts.base_port,
                vehicles: n,
            },
            opts.clock,
        )
    };
    let bridge = Bridge::start(world, cfg).map_err(|e| RunError::Bridge(e.to_string()))?;
    // From here the world thread must be released and stopped on every path.
    let result = drive(
        sc, opts, dir, guidance, interrupt, &bridge, &released, &late,
    );
    released.store(true, Ordering::Release);
    for l in late.iter() {
        l.released.store(true, Ordering::Release);
    }
    if result.is_err() {
        bridge.stop();
    }
    let (children, wall_time_s) = match result {
        Ok(v) => v,
        Err(e) => {
            let _ = bridge.join();
            return Err(e);
        }
    };
    let joined = bridge.join_with_hook();
    drop(children); // stopped after the world, so their last acks were read
    let (summary, _hook) = joined.map_err(|e| RunError::Bridge(e.to_string()))?;

    let log = match Arc::try_unwrap(log) {
        Ok(m) => m.into_inner().unwrap_or_else(|p| p.into_inner()),
        Err(shared) => std::mem::take(&mut *shared.lock().unwrap_or_else(|p| p.into_inner())),
    };
    let script_log = dir.join("script.log");
    if let Err(e) = std::fs::write(&script_log, log.actions.join("\n") + "\n") {
        tracing::warn!("{}: {e}", script_log.display());
    }
    let trace = log.trace;
    let truth_path = dir.join("truth.csv");
    if let Err(e) = std::fs::write(&truth_path, metrics::truth_csv(&trace)) {
        tracing::warn!("{}: {e}", truth_path.display());
    }
    let mut logs = Vec::with_capacity(n);
    for i in 0..n {
        let frames = metrics::read_frames_jsonl(
            &dir.join("companions")
                .join(i.to_string())
                .join("frames.jsonl"),
        )?;
        let tlog = tlog_dir.join(TlogWriter::vehicle_file_name(i));
        let setpoint_times_s =
            metrics::setpoint_times_from_tlog(&tlog, (i + 1) as u8, start_unix_s)
                .unwrap_or_default();
        logs.push(VehicleLogs {
            frames,
            setpoint_times_s,
        });
    }
    let (vehicles, latency) = metrics::compute(&trace, &logs, sc.settle_s);
    let plots = draw_plots(sc, dir, &trace);
    Ok(Flight {
        guidance,
        sim_time_s: summary.sim_time_s,
        wall_time_s,
        vehicles,
        latency,
        separation: metrics::separation(&trace, sc.min_separation_m),
        bridge: summary,
        plots,
    })
}

/// Runs the spawned process at nice `nice` (best effort: if the system refuses, it
/// runs at the runner's priority).
fn lower_priority(cmd: &mut Command, nice: i32) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: the closure runs in the child between fork and exec and only calls
        // setpriority(2), which is async-signal-safe; it touches no memory of ours.
        unsafe {
            cmd.pre_exec(move || {
                let _ = libc::setpriority(libc::PRIO_PROCESS, 0, nice);
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (cmd, nice);
}

/// Starts (or waits for) the companions, releases the world, follows it to
/// the end. Returns the running companions and the wall time of the flight.
#[allow(clippy::too_many_arguments)]
fn drive(
    sc: &Scenario,
    opts: &RunOptions,
    dir: &Path,
    guidance: Guidance,
    interrupt: &Arc<AtomicBool>,
    bridge: &Bridge,
    released: &AtomicBool,
    late: &[LateStart],
) -> Result<(Companions, f64), RunError> {
    let n = sc.vehicles.len();
    let lockstep = matches!(opts.clock, ClockMode::Lockstep);
    let mut companions = Companions {
        children: Vec::new(),
    };
    let is_late = |i: usize| late.iter().any(|l| l.vehicle == i);
    let bin = if opts.external {
        println!("start one companion per vehicle, e.g. in {n} terminals:");
        for (i, v) in sc.vehicles.iter().enumerate() {
            let when = if v.companion_start_s > 0.0 {
                format!(
                    "   (the scenario starts it at t = {} s; time it yourself)",
                    v.companion_start_s
                )
            } else {
                String::new()
            };
            println!(
                "  companion {}{when}",
                companion_args(sc, i, bridge, dir, guidance, first_frame_wait(opts)).join(" ")
            );
        }
        None
    } else {
        let bin = find_companion(opts.companion.as_deref())?;
        for i in (0..n).filter(|&i| !is_late(i)) {
            spawn_companion(&bin, sc, opts, i, bridge, dir, guidance, &mut companions)?;
        }
        Some(bin)
    };
    let started: Vec<usize> = (0..n).filter(|&i| !is_late(i)).collect();
    if lockstep {
        let timeout = if opts.external {
            EXTERNAL_CONNECT_TIMEOUT
        } else {
            CONNECT_TIMEOUT
        };
        wait_connected(bridge, &started, timeout, interrupt, &mut companions)?;
    }
    released.store(true, Ordering::Release);
    let t0 = Instant::now();
    let gate = bridge.gate();
    let dt = 1.0 / crate::world::PHYSICS_HZ;
    let bar = if opts.progress {
        let b = ProgressBar::new((sc.duration_s * 10.0).round() as u64);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:40}] {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b.set_prefix(format!("{} ({})", sc.name, guidance.as_str()));
        b
    } else {
        ProgressBar::hidden()
    };
    let mut started = started;
    while !bridge.is_finished() {
        if interrupt.load(Ordering::Relaxed) {
            bar.abandon();
            return Err(RunError::Interrupted);
        }
        if let Some(bin) = &bin {
            for l in late {
                if !l.due.load(Ordering::Acquire) || started.contains(&l.vehicle) {
                    continue;
                }
                spawn_companion(
                    bin,
                    sc,
                    opts,
                    l.vehicle,
                    bridge,
                    dir,
                    guidance,
                    &mut companions,
                )?;
                started.push(l.vehicle);
                if lockstep {
                    let r = wait_connected(
                        bridge,
                        &started,
                        CONNECT_TIMEOUT,
                        interrupt,
                        &mut companions,
                    );
                    if r.is_err() {
                        bar.abandon();
                    }
                    r?;
                }
                l.released.store(true, Ordering::Release);
            }
        }
        if let Some(e) = companions.exited() {
            bar.abandon();
            return Err(e);
        }
        let t = gate.steps_done() as f64 * dt;
        let wall = t0.elapsed().as_secs_f64();
        bar.set_position((t * 10.0) as u64);
        bar.set_message(format!(
            "t = {t:6.1} / {:.0} s  {:.2}× real time",
            sc.duration_s,
            if wall > 0.0 { t / wall } else { 0.0 }
        ));
        std::thread::sleep(Duration::from_millis(100));
    }
    bar.finish_and_clear();
    Ok((companions, t0.elapsed().as_secs_f64()))
}

/// Starts vehicle `i`'s companion, its output into `companions/i/companion.log`.
#[allow(clippy::too_many_arguments)]
fn spawn_companion(
    bin: &Path,
    sc: &Scenario,
    opts: &RunOptions,
    i: usize,
    bridge: &Bridge,
    dir: &Path,
    guidance: Guidance,
    companions: &mut Companions,
) -> Result<(), RunError> {
    let logp = dir
        .join("companions")
        .join(i.to_string())
        .join("companion.log");
    let out = std::fs::File::create(&logp).map_err(|source| RunError::Dir {
        path: logp.clone(),
        source,
    })?;
    let err = out.try_clone().map_err(|source| RunError::Dir {
        path: logp.clone(),
        source,
    })?;
    let mut cmd = Command::new(bin);
    cmd.args(companion_args(
        sc,
        i,
        bridge,
        dir,
        guidance,
        first_frame_wait(opts),
    ))
    .stdin(Stdio::null())
    .stdout(out)
    .stderr(err);
    if matches!(opts.clock, ClockMode::RealTime { .. }) {
        lower_priority(&mut cmd, REALTIME_COMPANION_NICE);
    }
    let child = cmd.spawn().map_err(|source| RunError::Spawn {
        binary: bin.to_path_buf(),
        vehicle: i,
        source,
    })?;
    tracing::info!("companion of vehicle {i} started");
    companions.children.push((i, child, logp));
    Ok(())
}

/// Waits until the companions of `vehicles` have all their ports connected.
fn wait_connected(
    bridge: &Bridge,
    vehicles: &[usize],
    timeout: Duration,
    interrupt: &AtomicBool,
    companions: &mut Companions,
) -> Result<(), RunError> {
    let t0 = Instant::now();
    loop {
        if interrupt.load(Ordering::Relaxed) {
            return Err(RunError::Interrupted);
        }
        if let Some(e) = companions.exited() {
            return Err(e);
        }
        let missing: Vec<usize> = unconnected(bridge)
            .into_iter()
            .filter(|i| vehicles.contains(i))
            .collect();
        if missing.is_empty() {
            break;
        }
        if t0.elapsed() > timeout {
            return Err(RunError::NotConnected {
                missing,
                secs: timeout.as_secs(),
            });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // The ports' threads hand the new connections to the world thread.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

fn draw_plots(sc: &Scenario, dir: &Path, trace: &metrics::Trace) -> Vec<String> {
    let mut files = Vec::new();
    let mut add = |r: Result<Vec<String>, String>| match r {
        Ok(f) => files.extend(f),
        Err(e) => tracing::warn!("plot not drawn: {e}"),
    };
    let wps: Vec<(f64, f64)> = sc
        .mission
        .as_ref()
        .map(|m| m.waypoints_ned_m.iter().map(|w| (w.x, w.y)).collect())
        .unwrap_or_default();
    add(plots::trajectories(
        dir,
        trace,
        &wps,
        &format!("{}: true trajectories (top view)", sc.name),
    ));
    add(plots::offset_errors(dir, trace, sc.settle_s));
    // Spectra of the first followers that wrote one (at most four curves).
    let mut cuts = Vec::new();
    let mut beams = Vec::new();
    let mut marks = Vec::new();
    let mut heatmap_done = false;
    for i in 0..sc.vehicles.len() {
        if sc.vehicles[i].leader.is_none() || cuts.len() >= 4 {
            continue;
        }
        let p = dir
            .join("companions")
            .join(i.to_string())
            .join("spectrum.json");
        if !p.is_file() {
            continue;
        }
        match plots::Spectrum::read(&p) {
            Ok(s) => {
                if !heatmap_done {
                    add(plots::music_heatmap(
                        dir,
                        "music_spectrum",
                        &s,
                        &format!("vehicle {i}"),
                    ));
                    heatmap_done = true;
                }
                let who = format!("vehicle {i} ({})", sc.vehicles[i].ifc);
                cuts.push((who.clone(), s.az_cut_db()));
                let truth = plots::true_interferers_az_deg(sc, trace, i, s.t_s);
                beams.push(s.beam_curve(who, truth));
                if let Some(l) = s.leader_index.and_then(|k| s.sources.get(k)) {
                    marks.push(l.az_deg);
                }
            }
            Err(e) => tracing::warn!("spectrum not plotted: {e}"),
        }
    }
    if !cuts.is_empty() {
        add(plots::music_az_cut(dir, &cuts, &marks));
        add(plots::beam_db(dir, &beams));
        add(plots::beam_polar(dir, &beams));
    }
    files
}
