//! `companion`: the flight process of a swarm member. This binary parses the command
//! line and starts the library.

use clap::{Args, Parser, Subcommand};
use companion::df::{Criterion, DfConfig, MusicConfig, SourceCount};
use companion::offline::{self, ArraySource, OfflineOptions};
use rf_model::{IfcId, load_airframe_array};
use std::path::PathBuf;
use std::process::ExitCode;

/// Companion computer for leader–follower swarm formation by direction finding.
#[derive(Parser, Debug)]
#[command(name = "companion", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Offline direction finding on a SigMF recording: one result per block of K
    /// snapshots (sources strongest first, and the leader when --ifc is given).
    ///
    /// With --json each block is one line:
    /// {"sample_start":…, "num_sources":…, "sources":[{"az_deg":…, "el_deg":…,
    /// "spectrum_db":…, "power_dbm":…}, …], "leader":{…}|null}
    /// A block the pipeline refuses (NaN samples, a singular covariance, …) is one
    /// line {"sample_start":…, "error":"…"}; the run goes on and exits with status 2.
    /// An option out of range or a recording that cannot be opened or is invalid
    /// also exits with status 2 (nothing is processed); a failure while running
    /// (reading the data, writing the results) with status 1.
    #[command(verbatim_doc_comment)]
    Doa(DoaArgs),

    /// The flight process: follow the leader by direction finding and GPS.
    ///
    /// Connects to the autopilot (heartbeat from component 191 at 1 Hz; asks for
    /// GLOBAL_POSITION_INT and ATTITUDE at 50 Hz), the radio (ATCC as FOLLOW_TARGET at
    /// ATCC_RATE, parameters, role changes) and the RF front-end (array frames in,
    /// beacon settings out), and streams SET_POSITION_TARGET_GLOBAL_INT at FOLL_SP_RATE
    /// while the vehicle is armed, airborne and in GUIDED. Leader lost for
    /// FOLL_TIMEOUT → hold; FOLL_FS_TIMEOUT later → FOLL_FS_ACTION (RTL by default).
    ///
    /// Every option is also a key of the --config TOML file (in brackets below); the
    /// command line wins over the file, and both win over the persisted parameter
    /// file. A config error exits with status 2.
    ///
    /// Example (SITL, two vehicles):
    ///   companion run --instance 0 --ifc 1.0
    ///   companion run --instance 1 --ifc 2.1 --offset -2,2,0
    #[command(verbatim_doc_comment)]
    Run(Box<companion::config::RunArgs>),
}

#[derive(Args, Debug)]
struct DoaArgs {
    /// Airframe file whose [array] section gives the array. A recording with
    /// spatial:element_geometry overrides it; required when the recording has none.
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,

    /// The recording: BASE.sigmf-meta (BASE.sigmf-data beside it), cf32_le.
    #[arg(long, value_name = "REC.sigmf-meta")]
    sigmf: PathBuf,

    /// Snapshots per block (one estimate per block).
    #[arg(long, default_value_t = 256, value_name = "K", value_parser = clap::value_parser!(u32).range(2..=1_048_576))]
    block: u32,

    /// Number of sources: a count, or `auto` (MDL), `mdl` or `aic` to estimate it
    /// from the covariance eigenvalues.
    #[arg(long, default_value = "auto", value_name = "N|auto|mdl|aic", value_parser = parse_sources)]
    sources: SourceCount,

    /// The leader's code T.G (e.g. 1.0 for the swarm leader, 2.1 for group 1's
    /// leader): the source carrying it is named leader, if any.
    #[arg(long, value_name = "T.G")]
    ifc: Option<IfcId>,

    /// IFC chip rate, chips/s [default: the recording's, else one chip per sample].
    #[arg(long, value_name = "HZ")]
    chip_rate: Option<f64>,

    /// Lowest elevation searched, degrees.
    #[arg(long, default_value_t = MusicConfig::default().el_min_deg, value_name = "DEG", allow_hyphen_values = true)]
    el_min: f64,

    /// Highest elevation searched, degrees.
    #[arg(long, default_value_t = MusicConfig::default().el_max_deg, value_name = "DEG", allow_hyphen_values = true)]
    el_max: f64,

    /// Diagonal loading of the beamformer, fraction of the mean element power.
    #[arg(long, default_value_t = DfConfig::default().loading_rel, value_name = "FRACTION")]
    loading: f64,

    /// Forward–backward averaging of the covariance (centro-symmetric arrays only).
    #[arg(long)]
    forward_backward: bool,

    /// Print one JSON object per line (the format of docs/conventions.md) instead of text.
    #[arg(long)]
    json: bool,
}

fn parse_sources(s: &str) -> Result<SourceCount, String> {
    match s {
        "auto" | "mdl" => Ok(SourceCount::Auto(Criterion::Mdl)),
        "aic" => Ok(SourceCount::Auto(Criterion::Aic)),
        n => n
            .parse::<usize>()
            .map(SourceCount::Fixed)
            .map_err(|_| format!("`{n}`: expected a number of sources, `auto`, `mdl` or `aic`")),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Doa(args) => doa(args),
        Command::Run(args) => run(*args),
    }
}

fn run(args: companion::config::RunArgs) -> ExitCode {
    let cfg = match companion::config::Config::from_args(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    init_logging(cfg.log_level.level());
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(companion::app::run(cfg)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ companion::app::AppError::Config(_))
        | Err(e @ companion::app::AppError::Params(_)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Logs to stderr at `level`, or as RUST_LOG says (`info`, `companion=debug`, …)
/// when it is set and valid.
fn init_logging(level: tracing::Level) {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::prelude::*;
    let filter = std::env::var("RUST_LOG")
        .ok()
        .and_then(|v| v.parse::<Targets>().ok())
        .unwrap_or_else(|| Targets::new().with_default(LevelFilter::from_level(level)));
    let _ = tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
        )
        .with(filter)
        .try_init();
}

/// The `doa` options clap cannot check alone; the message names the option.
fn check_doa_options(args: &DoaArgs) -> Result<(), String> {
    if let Some(rate) = args.chip_rate
        && !(rate.is_finite() && rate > 0.0)
    {
        return Err(format!(
            "--chip-rate {rate}: expected a positive number of chips/s"
        ));
    }
    for (name, v) in [("--el-min", args.el_min), ("--el-max", args.el_max)] {
        if !(-90.0..=90.0).contains(&v) {
            return Err(format!("{name} {v}: expected -90 ..= 90 degrees"));
        }
    }
    if args.el_min > args.el_max {
        return Err(format!(
            "--el-min {} is above --el-max {}: expected el_min <= el_max",
            args.el_min, args.el_max
        ));
    }
    if !(0.0..=10.0).contains(&args.loading) {
        return Err(format!(
            "--loading {}: expected 0 ..= 10 (fraction of the mean element power)",
            args.loading
        ));
    }
    Ok(())
}

/// Exit status of a failed offline run: 2 for what the command line or the recording
/// got wrong (clap's convention for usage errors), 1 for a failure while running.
fn doa_failure(e: &offline::OfflineError) -> ExitCode {
    use offline::OfflineError as E;
    use rf_model::sigmf::SigmfError;
    match e {
        E::Output(_) | E::Sigmf(SigmfError::Io { .. }) => ExitCode::FAILURE,
        E::Sigmf(_) | E::Df(_) | E::NoArray { .. } | E::ChannelMismatch { .. } => ExitCode::from(2),
    }
}

fn doa(args: DoaArgs) -> ExitCode {
    if let Err(e) = check_doa_options(&args) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let airframe_array = match &args.airframe {
        Some(path) => match load_airframe_array(path) {
            Ok(a) => Some(a),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    let airframe_positions: Option<Vec<_>> = airframe_array
        .as_ref()
        .map(|a| a.elements.iter().map(|e| e.pos_m).collect());
    let (mut reader, array, source) = match offline::open_recording(&args.sigmf, airframe_array) {
        Ok(x) => x,
        // A recording that cannot be opened is an input error, whatever the reason.
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let same_as_airframe = airframe_positions.is_some_and(|p| {
        p.len() == array.len()
            && p.iter()
                .zip(&array.elements)
                .all(|(a, e)| (a - e.pos_m).norm() < 1e-6)
    });
    if source == ArraySource::Recording && args.airframe.is_some() && !same_as_airframe {
        eprintln!(
            "note: using the recording's element geometry ({} elements at {:.6} GHz) over the airframe's array",
            array.len(),
            array.freq_hz / 1e9
        );
    }
    let df = DfConfig {
        sources: args.sources,
        music: MusicConfig {
            el_min_deg: args.el_min,
            el_max_deg: args.el_max,
            ..MusicConfig::default()
        },
        loading_rel: args.loading,
        forward_backward: args.forward_backward,
        expected_ifc: args.ifc,
        ..DfConfig::default()
    };
    let opts = OfflineOptions {
        block: args.block as usize,
        df,
        chip_rate_hz: args.chip_rate,
        json: args.json,
    };
    let started = std::time::Instant::now();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let stats = match offline::run(&mut reader, &array, &opts, &mut out) {
        Ok(s) => s,
        // The reader went away (`companion doa … | head`): stop quietly, as Unix
        // filters do.
        Err(offline::OfflineError::Output(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("error: {e}");
            return doa_failure(&e);
        }
    };
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "{} blocks of {} snapshots in {:.2} s ({:.0} blocks/s); leader named in {}; refused {}{}",
        stats.blocks,
        opts.block,
        secs,
        stats.blocks as f64 / secs.max(1e-9),
        stats.leader_blocks,
        stats.refused,
        if stats.tail_skipped > 0 {
            format!(
                "; last {} snapshots (less than a block) skipped",
                stats.tail_skipped
            )
        } else {
            String::new()
        }
    );
    if stats.refused > 0 {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    }
}
