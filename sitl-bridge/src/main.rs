//! `sitl-bridge`: the simulated world for the swarm, as N ArduPilot SITL
//! instances would be. Parses the command line, loads the airframe, starts the
//! library's bridge and waits for Ctrl-C (or `--duration`).

use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

use sitl_bridge::clock::ClockMode;
use sitl_bridge::net::bridge::{Bridge, BridgeConfig, BridgeError};
use sitl_bridge::net::endpoint::{DEFAULT_BASE_PORT, EndpointConfig};
use sitl_bridge::net::radio::{DEFAULT_RADIO_BASE_PORT, RadioConfig}; // radio:
use sitl_bridge::rf::{DEFAULT_RF_BASE_PORT, RfConfig};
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
    /// per port; its antenna array's RF front-end (array frames for the
    /// companion) on RF_BASE+10·i. Connect e.g.
    /// `mavproxy.py --master tcp:127.0.0.1:5760`.
    Serve(ServeArgs),
    /// Run a scenario end to end (world, companions, ground-station script)
    /// and write its report: summary.json, summary.md, plots, tlogs.
    Run(sitl_bridge::scenario::cli::RunArgs),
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
    /// Seconds after boot at which every vehicle's EKF sets its origin and home
    /// from GPS, in [0, 600]; until then GLOBAL_POSITION_INT carries zeros and
    /// arming in GUIDED/LOITER is refused ("PreArm: Need Position Estimate"), as
    /// ArduCopter 4.7 SITL does for about 7.5 s. 0: at the first 3-D fix.
    #[arg(long, value_name = "SECONDS", default_value_t = sitl_bridge::autopilot::EKF_ORIGIN_DELAY_S, value_parser = parse_origin_delay)]
    ekf_origin_delay: f64,
    /// Also send every vehicle's GCS-port traffic by UDP to this address, and
    /// take the answers as GCS-port input (MAVSDK's default
    /// `udpin://0.0.0.0:14540`: `--udp-out 127.0.0.1:14540`), as MAVProxy's
    /// `--out` does for ArduPilot SITL; or `none`.
    #[arg(long, value_name = "ADDR|none", default_value = "none", value_parser = parse_gcs_udp)]
    udp_out: GcsUdp,
    #[command(flatten)]
    radio: RadioArgs, // radio:
    #[command(flatten)]
    rf: RfArgs,
}

/// The `serve` options of the RF feed.
#[derive(Args, Debug)]
struct RfArgs {
    /// Vehicle 0's RF front-end port (array frames out, beacon settings in);
    /// vehicle i uses P + 10·i. With --base-port 0 the system chooses these too.
    #[arg(long, value_name = "P", default_value_t = DEFAULT_RF_BASE_PORT)]
    rf_base_port: u16,
    /// Array frames per simulated second, in (0, 1000].
    #[arg(long, value_name = "HZ", default_value_t = 50.0, value_parser = parse_rf_hz)]
    rf_hz: f64,
    /// No RF feed (no RF ports, no array frames).
    #[arg(long)]
    no_rf: bool,
}

fn parse_rf_hz(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() && v > 0.0 && v <= 1000.0 {
        Ok(v)
    } else {
        Err(format!("{v} is out of range; expected (0, 1000] frames/s"))
    }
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

fn parse_origin_delay(s: &str) -> Result<f64, String> {
    let d: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if d.is_finite() && (0.0..=600.0).contains(&d) {
        Ok(d)
    } else {
        Err(format!("{d} is out of range; expected 0 ..= 600 seconds"))
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::INFO)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => sitl_bridge::scenario::cli::main(args),
        Command::Serve(args) => match serve(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(ServeError::Input(e)) => {
                eprintln!("sitl-bridge: {e}");
                ExitCode::from(2)
            }
            Err(ServeError::Runtime(e)) => {
                eprintln!("sitl-bridge: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

/// Why `serve` stopped: exit status 2 for what the command line or its files got
/// wrong (clap's convention for usage errors), 1 for a failure while starting or
/// running (a port in use, a log that cannot be written).
enum ServeError {
    Input(String),
    Runtime(String),
}

impl From<String> for ServeError {
    /// Failures while running are the default; input errors are marked where found.
    fn from(e: String) -> Self {
        Self::Runtime(e)
    }
}

fn input<E: std::fmt::Display>(e: E) -> ServeError {
    ServeError::Input(e.to_string())
}

/// Whether the bridge refused its configuration (a usage error) rather than failed
/// to start.
fn bridge_input_error(e: &BridgeError) -> bool {
    use sitl_bridge::net::endpoint::EndpointError;
    use sitl_bridge::net::radio::RadioError;
    use sitl_bridge::net::{RfError, RfPortError};
    match e {
        BridgeError::Endpoint(EndpointError::PortRange { .. })
        | BridgeError::Rf(RfError::Config(_) | RfError::Port(RfPortError::PortRange { .. }))
        | BridgeError::VehicleCount { .. } => true,
        BridgeError::Radio(r) => !matches!(r, RadioError::Bind { .. } | RadioError::GcsBind { .. }),
        _ => false,
    }
}

fn serve(args: ServeArgs) -> Result<(), ServeError> {
    let (airframe_text, airframe_name) = match &args.airframe {
        Some(path) => (
            std::fs::read_to_string(path)
                .map_err(|e| input(format!("cannot read the airframe {}: {e}", path.display())))?,
            path.display().to_string(),
        ),
        None => (
            DEFAULT_AIRFRAME.to_string(),
            "config/airframes/default.toml".to_string(),
        ),
    };
    let airframe =
        sitl_bridge::control::params::airframe_from_toml_str(&airframe_text, &airframe_name)
            .map_err(input)?;
    // The array (with its element errors) every vehicle's RF feed receives on.
    let array = rf_model::parse_airframe_array(&airframe_text, &airframe_name).map_err(input)?;
    let rf = RfConfig {
        enabled: !args.rf.no_rf,
        base_port: args.rf.rf_base_port,
        frame_hz: args.rf.rf_hz,
        ..RfConfig::new(array)
    };
    rf.validate().map_err(input)?;
    let clock = if args.lockstep {
        ClockMode::Lockstep
    } else {
        ClockMode::real_time(args.speedup).map_err(|e| input(format!("--speedup: {e}")))?
    };
    let mut wc = WorldConfig::new(args.vehicles, args.home, airframe);
    wc.ekf_origin_delay_s = vec![args.ekf_origin_delay; args.vehicles];
    let world = World::new(&wc).map_err(input)?;
    let cfg = BridgeConfig {
        logs_dir: Some(args.logs.clone()),
        duration_s: args.duration,
        radio: args.radio.config(args.bind), // radio:
        rf,
        gcs_udp_out: args.udp_out.0,
        ..BridgeConfig::new(
            EndpointConfig {
                bind: args.bind,
                base_port: args.base_port,
                vehicles: args.vehicles,
            },
            clock,
        )
    };
    let bridge = Bridge::start(world, &cfg).map_err(|e| {
        if bridge_input_error(&e) {
            input(e)
        } else {
            ServeError::Runtime(e.to_string())
        }
    })?;
    for (i, p) in bridge.ports().iter().enumerate() {
        print!(
            "vehicle {} sysid {} gcs tcp:{} companion tcp:{}",
            i,
            i + 1,
            p.gcs,
            p.companion
        );
        if let Some(r) = bridge.radio_ports().get(i) {
            print!(" radio tcp:{r}"); // radio:
        }
        if let Some(r) = bridge.rf_ports().get(i) {
            print!(" rf tcp:{r}");
        }
        println!();
    }
    if let (Some(local), Some(gcs)) = (bridge.radio_gcs_local_addr(), cfg.radio.gcs_udp) {
        println!("radio ground station udp:{gcs} from udp:{local}"); // radio:
    }
    if let Some(dest) = cfg.gcs_udp_out {
        println!("gcs ports also on udp:{dest}");
    }
    println!(
        "serving; telemetry logs in {}; Ctrl-C to stop",
        args.logs.display()
    );
    use std::io::Write;
    let _ = std::io::stdout().flush();

    wait_for_signal_or_end(&bridge)?;
    bridge.stop();
    let summary = bridge
        .join()
        .map_err(|e| ServeError::Runtime(e.to_string()))?;
    println!(
        "stopped at t = {:.2} s simulated ({} steps); frames in {}, out {}, dropped {}, rejected {}",
        summary.sim_time_s,
        summary.steps,
        summary.frames_in,
        summary.frames_out,
        summary.frames_dropped,
        summary.bad_frames
    );
    if !args.rf.no_rf {
        let rf = &summary.rf;
        println!(
            "rf: array frames out {}, dropped {}; from companions {} messages, {} refused, {} bytes skipped, {} cut short, {} unexpected; lockstep timeouts {}",
            rf.frames_sent,
            rf.frames_dropped,
            rf.messages_in,
            rf.refused,
            rf.skipped_bytes,
            rf.truncated,
            rf.unexpected,
            rf.ack_timeouts
        );
    }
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

// radio: the `serve` options of the radio medium.
#[derive(Args, Debug)]
struct RadioArgs {
    /// Vehicle 0's radio modem port (the companion's radio link); vehicle i
    /// uses P + 10·i. With --base-port 0 the system chooses these too.
    #[arg(long, value_name = "P", default_value_t = DEFAULT_RADIO_BASE_PORT)]
    radio_base_port: u16,
    /// Where the radio's ground-station side sends every frame by UDP (a GCS
    /// listening there hears the whole swarm and can answer), or `none`.
    #[arg(long, value_name = "ADDR|none", default_value = "127.0.0.1:14550", value_parser = parse_gcs_udp)]
    gcs_udp: GcsUdp,
    /// Radio range between vehicles, metres (true distance), > 0.
    #[arg(long, value_name = "M", default_value_t = 1000.0, value_parser = parse_radio_range)]
    radio_range: f64,
    /// Radio latency, milliseconds of simulated time, 0 ..= 10000.
    #[arg(long, value_name = "MS", default_value_t = 20.0, value_parser = parse_radio_latency_ms)]
    radio_latency_ms: f64,
    /// Probability that a radio frame is lost on a link, 0 ..= 1.
    #[arg(long, value_name = "P", default_value_t = 0.0, value_parser = parse_radio_loss)]
    radio_loss: f64,
    /// No radio medium (no modem ports, nothing on UDP).
    #[arg(long)]
    no_radio: bool,
}

/// `--gcs-udp`, `--udp-out`: an address or `none`.
#[derive(Debug, Clone, Copy)]
struct GcsUdp(Option<std::net::SocketAddr>);

impl RadioArgs {
    fn config(&self, bind: IpAddr) -> RadioConfig {
        RadioConfig {
            enabled: !self.no_radio,
            bind,
            base_port: self.radio_base_port,
            gcs_udp: self.gcs_udp.0,
            range_m: self.radio_range,
            latency_s: self.radio_latency_ms / 1000.0,
            loss: self.radio_loss,
            ..RadioConfig::default()
        }
    }
}

fn parse_gcs_udp(s: &str) -> Result<GcsUdp, String> {
    if s == "none" {
        return Ok(GcsUdp(None));
    }
    s.parse()
        .map(|a| GcsUdp(Some(a)))
        .map_err(|_| format!("`{s}` is not an address; expected IP:PORT or none"))
}

fn parse_number_in(s: &str, ok: impl Fn(f64) -> bool, expected: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if ok(v) {
        Ok(v)
    } else {
        Err(format!("{v} is out of range; expected {expected}"))
    }
}

fn parse_radio_range(s: &str) -> Result<f64, String> {
    parse_number_in(s, |v| v > 0.0, "more than 0 m")
}

fn parse_radio_latency_ms(s: &str) -> Result<f64, String> {
    parse_number_in(s, |v| (0.0..=10_000.0).contains(&v), "0 ..= 10000 ms")
}

fn parse_radio_loss(s: &str) -> Result<f64, String> {
    parse_number_in(s, |v| (0.0..=1.0).contains(&v), "a probability, 0 ..= 1")
}
