//! `sitl-bridge`: the simulated world for the swarm, as N ArduPilot SITL
//! instances would be. Parses the command line, loads the airframe, starts the
//! library's bridge and waits for Ctrl-C (or `--duration`).

use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig};
use sitl_bridge::net::endpoint::{DEFAULT_BASE_PORT, EndpointConfig};
use sitl_bridge::sim::Airframe;
use sitl_bridge::world::{Home, MAX_VEHICLES, World, WorldConfig};

/// The airframe flown when `--airframe` is not given.
const DEFAULT_AIRFRAME: &str = include_str!("../../config/airframes/default.toml");

#[derive(Parser, Debug)]
#[command(
    name = "sitl-bridge",
    version,
    about = "Simulated multirotor swarm speaking MAVLink as ArduPilot Copter SITL does"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Start a world of N vehicles and serve their MAVLink ports until Ctrl-C.
    ///
    /// Vehicle i (0-based, system id i+1) serves its GCS side on TCP
    /// BASE+10·i and its companion side on BASE+10·i+2, one client at a time
    /// per port. Connect e.g. `mavproxy.py --master tcp:127.0.0.1:5760`.
    Serve(ServeArgs),
}

#[derive(Args, Debug)]
struct ServeArgs {
    /// Number of vehicles (system ids 1..=N).
    #[arg(long, default_value_t = 1, value_parser = parse_vehicles)]
    vehicles: usize,
    /// Simulated seconds per wall-clock second (real-time clock), in (0, 1000].
    #[arg(long, default_value_t = 1.0, conflicts_with = "lockstep")]
    speedup: f64,
    /// Lockstep clock: step as fast as the CPU allows (gated by lockstep
    /// participants, if any) instead of following the wall clock.
    #[arg(long)]
    lockstep: bool,
    /// World home as LAT,LON,ALT,YAW (degrees, degrees, metres AMSL, degrees
    /// clockwise from north). Vehicles spawn 5 m apart around it.
    #[arg(long, default_value = "-35.363261,149.165230,584,353", value_parser = parse_home)]
    home: Home,
    /// Airframe TOML (see config/airframes/); default: the built-in
    /// config/airframes/default.toml.
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,
    /// Directory for the telemetry logs vehicle1.tlog, vehicle2.tlog, …
    #[arg(long, value_name = "DIR", default_value = ".")]
    logs: PathBuf,
    /// Vehicle 0's GCS port; 0 lets the system choose every port (they are
    /// printed).
    #[arg(long, value_name = "P", default_value_t = DEFAULT_BASE_PORT)]
    base_port: u16,
    /// Address the ports listen on.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Stop after this much simulated time, seconds.
    #[arg(long, value_name = "SECONDS", value_parser = parse_duration)]
    duration: Option<f64>,
}

fn parse_vehicles(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|_| format!("`{s}` is not a whole number"))?;
    if (1..=MAX_VEHICLES).contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "{n} is out of range; expected 1 ..= {MAX_VEHICLES}"
        ))
    }
}

fn parse_home(s: &str) -> Result<Home, String> {
    s.parse::<Home>().map_err(|e| e.to_string())
}

fn parse_duration(s: &str) -> Result<f64, String> {
    let d: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if d.is_finite() && d > 0.0 {
        Ok(d)
    } else {
        Err(format!(
            "{d} is out of range; expected a positive number of seconds"
        ))
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::INFO)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => match serve(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("sitl-bridge: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

fn serve(args: ServeArgs) -> Result<(), String> {
    let airframe = match &args.airframe {
        Some(path) => Airframe::from_file(path).map_err(|e| e.to_string())?,
        None => Airframe::from_toml_str(DEFAULT_AIRFRAME, "config/airframes/default.toml")
            .map_err(|e| e.to_string())?,
    };
    let clock = if args.lockstep {
        ClockMode::Lockstep
    } else {
        ClockMode::real_time(args.speedup).map_err(|e| format!("--speedup: {e}"))?
    };
    let world = World::new(&WorldConfig::new(args.vehicles, args.home, airframe))
        .map_err(|e| e.to_string())?;
    let cfg = BridgeConfig {
        logs_dir: Some(args.logs.clone()),
        duration_s: args.duration,
        ..BridgeConfig::new(
            EndpointConfig {
                bind: args.bind,
                base_port: args.base_port,
                vehicles: args.vehicles,
            },
            clock,
        )
    };
    let bridge = Bridge::start(world, &cfg).map_err(|e| e.to_string())?;
    for (i, p) in bridge.ports().iter().enumerate() {
        println!(
            "vehicle {} sysid {} gcs tcp:{} companion tcp:{}",
            i,
            i + 1,
            p.gcs,
            p.companion
        );
    }
    println!(
        "serving; telemetry logs in {}; Ctrl-C to stop",
        args.logs.display()
    );
    use std::io::Write;
    let _ = std::io::stdout().flush();

    wait_for_signal_or_end(&bridge)?;
    bridge.stop();
    let summary = bridge.join().map_err(|e| e.to_string())?;
    println!(
        "stopped at t = {:.2} s simulated ({} steps); frames in {}, out {}, dropped {}, rejected {}",
        summary.sim_time_s,
        summary.steps,
        summary.frames_in,
        summary.frames_out,
        summary.frames_dropped,
        summary.bad_frames
    );
    Ok(())
}

/// Returns on Ctrl-C, SIGTERM, or when the bridge ends by itself.
fn wait_for_signal_or_end(bridge: &Bridge) -> Result<(), String> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the signal handler: {e}"))?;
    rt.block_on(async {
        #[cfg(unix)]
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .map_err(|e| format!("cannot handle SIGTERM: {e}"))?;
        loop {
            #[cfg(unix)]
            let terminated = term.recv();
            #[cfg(not(unix))]
            let terminated = std::future::pending::<Option<()>>();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => return Ok(()),
                _ = terminated => return Ok(()),
                _ = tokio::time::sleep(Duration::from_millis(100)) => {
                    if bridge.is_finished() {
                        return Ok(());
                    }
                }
            }
        }
    })
}
