//! `sitl-bridge run`'s command line (the binary's `run` subcommand).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Args;

use super::runner::{RunOptions, run};
use super::spec::Scenario;
use crate::clock::ClockMode;
use crate::net::endpoint::DEFAULT_BASE_PORT;

/// `sitl-bridge run SCENARIO.toml …`
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Scenario file (see config/scenarios/ and sitl-bridge/README.md "Scenarios").
    #[arg(value_name = "SCENARIO.toml")]
    pub scenario: PathBuf,
    /// Report directory (summary.json, summary.md, plots, tlogs/, companions/);
    /// default: runs/<scenario name>.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Lockstep clock (the default): the world waits for every companion's
    /// answer to each array frame, so the same seed repeats the same run.
    #[arg(long, conflicts_with = "realtime")]
    pub lockstep: bool,
    /// Real-time clock (times --speedup) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Simulated seconds per wall second with --realtime, in (0, 1000].
    #[arg(long, value_name = "S", default_value_t = 1.0, requires = "realtime")]
    pub speedup: f64,
    /// Fly the scenario again with `--guidance gps-only` into DIR/baseline/ and
    /// report the ratio.
    #[arg(long)]
    pub baseline: bool,
    /// Do not start companions: print their command lines and wait for them.
    #[arg(long)]
    pub external: bool,
    /// The companion binary (default: beside sitl-bridge, else on PATH).
    #[arg(long, value_name = "PATH")]
    pub companion: Option<PathBuf>,
    /// Vehicle 0's GCS port; companion, RF and radio ports are +2, +6, +8 and
    /// vehicle i adds 10·i (as ArduPilot SITL's instances).
    #[arg(long, value_name = "P", default_value_t = DEFAULT_BASE_PORT)]
    pub base_port: u16,
    /// Where the ground station's radio side sends by UDP, so a stock GCS listening
    /// there sees every vehicle; `none`: the scenario's script is the only ground
    /// station.
    #[arg(long, value_name = "ADDR|none", default_value = "127.0.0.1:14550", value_parser = parse_gcs_udp)]
    pub gcs_udp: GcsUdp,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Only check the scenario file and print its formation; fly nothing.
    #[arg(long)]
    pub check: bool,
}

/// `--gcs-udp`: an address, or none.
#[derive(Debug, Clone, Copy)]
pub struct GcsUdp(pub Option<std::net::SocketAddr>);

fn parse_gcs_udp(s: &str) -> Result<GcsUdp, String> {
    if s == "none" {
        return Ok(GcsUdp(None));
    }
    s.parse()
        .map(|a| GcsUdp(Some(a)))
        .map_err(|_| format!("`{s}` is not an address; expected IP:PORT or `none`"))
}

/// Runs the subcommand; exit code 2 for a bad scenario file, 1 for a failed run.
pub fn main(args: RunArgs) -> ExitCode {
    let sc = match Scenario::from_file(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("sitl-bridge: {e}");
            return ExitCode::from(2);
        }
    };
    if args.check {
        print_check(&sc);
        return ExitCode::SUCCESS;
    }
    let clock = if args.realtime {
        match ClockMode::real_time(args.speedup) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("sitl-bridge: --speedup: {e}");
                return ExitCode::from(2);
            }
        }
    } else {
        ClockMode::Lockstep
    };
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&sc.name));
    let interrupt = Arc::new(AtomicBool::new(false));
    watch_signals(Arc::clone(&interrupt));
    let opts = RunOptions {
        out_dir: out_dir.clone(),
        clock,
        baseline: args.baseline,
        external: args.external,
        companion: args.companion.clone(),
        base_port: args.base_port,
        progress: !args.quiet,
        gcs_udp: args.gcs_udp.0,
    };
    match run(&sc, &opts, &interrupt) {
        Ok(summary) => {
            for v in &summary.vehicles {
                if let Some(e) = v.rms_offset_error_m {
                    let ratio = summary
                        .ratio_to_baseline
                        .iter()
                        .find(|r| r.vehicle == v.vehicle)
                        .and_then(|r| r.rms_offset_error_m)
                        .map_or(String::new(), |r| {
                            format!(", {r:.2}× the gps-only baseline")
                        });
                    println!(
                        "vehicle {} ({}): RMS offset error {e:.3} m{ratio}",
                        v.vehicle, v.ifc
                    );
                }
            }
            println!(
                "{:.1} s simulated in {:.1} s ({:.2}× real time); report: {}",
                summary.sim_time_s,
                summary.run.wall_time_s,
                summary.run.speed_factor,
                out_dir.join("summary.md").display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sitl-bridge: {}: {e}", sc.name);
            ExitCode::FAILURE
        }
    }
}

/// The formation as the runner will fly it.
fn print_check(sc: &Scenario) {
    println!(
        "{}: {} vehicles, {:.0} s, airframe {}, GPS {:?}, {} interferers, {} events",
        sc.name,
        sc.vehicles.len(),
        sc.duration_s,
        sc.airframe_name,
        sc.gps,
        sc.interferers.len(),
        sc.events.len()
    );
    let slots = sc.slots_frd_m();
    for (i, v) in sc.vehicles.iter().enumerate() {
        let role = match (v.leader, v.offset) {
            (Some(l), Some(o)) => {
                let p = super::spec::Preset::of_offset(&o);
                format!(
                    "follows vehicle {l} at offset ({:.2}, {:.2}, {:.2}) m = {:.2} m, az {:.1}°, el {:.1}°",
                    o.x, o.y, o.z, p.distance_m, p.az_deg, p.el_deg
                )
            }
            _ => "leads".to_string(),
        };
        println!(
            "  vehicle {i} IFC {}: {role}; slot ({:.1}, {:.1}) m, altitude {:.1} m",
            v.ifc,
            slots[i].x,
            slots[i].y,
            sc.altitude_m(i)
        );
    }
}

/// Sets `flag` on Ctrl-C or SIGTERM (the runner then stops the world and its
/// companions).
fn watch_signals(flag: Arc<AtomicBool>) {
    let spawned = std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            else {
                return;
            };
            rt.block_on(async {
                #[cfg(unix)]
                {
                    let Ok(mut term) =
                        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    else {
                        let _ = tokio::signal::ctrl_c().await;
                        flag.store(true, Ordering::Relaxed);
                        return;
                    };
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term.recv() => {}
                    }
                }
                #[cfg(not(unix))]
                let _ = tokio::signal::ctrl_c().await;
                flag.store(true, Ordering::Relaxed);
            });
        });
    if let Err(e) = spawned {
        tracing::warn!("Ctrl-C will not stop the companions cleanly: {e}");
    }
}
