//! The `gustpilot` command line: parse, set up logging, dispatch, print the error chain, set the exit code.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use gustpilot::simulate::{self, SimulateOptions};
use gustpilot_sim::{FieldSource, InitialState, RandomGustConfig, SimConfig};

#[derive(Parser)]
#[command(
    name = "gustpilot",
    version,
    about = "A MAVLink-native SITL hexacopter in wind, and learned controllers that fly it"
)]
struct Cli {
    /// Log filter (tracing's EnvFilter syntax), e.g. `info` or `gustpilot=debug`. Default: `info`, or RUST_LOG.
    #[arg(long, global = true)]
    log: Option<String>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the simulator open loop (the hover command held) and write the trajectory and the wind along
    /// it as CSV and SVG. Defaults: the hemicyl wind field with random gusts, starting 3 m above flat
    /// ground in the ridge's lee at (260, 0) m.
    Simulate(SimulateArgs),
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Simulator config (TOML, see config/sim.example.toml). Without it: the built-in defaults plus the
    /// hemicyl field and random gusts.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Start position "x,y,z" in metres, world ENU (x east, y north, z up).
    #[arg(long, default_value = "260,0,3", value_parser = parse_vec3)]
    start: [f64; 3],
    /// Seed of the random gust schedule.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated time, seconds.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Output folder for trajectory.csv and trajectory.svg.
    #[arg(long, default_value = "runs/simulate")]
    out: PathBuf,
}

fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected x,y,z, got `{s}`"));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.trim().parse::<f64>().map_err(|e| format!("`{p}`: {e}"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(out)
}

fn init_logging(filter: Option<&str>) {
    let filter = filter
        .map(tracing_subscriber::EnvFilter::new)
        .or_else(|| tracing_subscriber::EnvFilter::try_from_default_env().ok())
        .unwrap_or_else(|| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

fn simulate(args: SimulateArgs) -> Result<()> {
    let config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            SimConfig::from_toml_str(&text).with_context(|| format!("config {}", path.display()))?
        }
        None => {
            let mut c = SimConfig::default();
            c.wind.field = Some(FieldSource::Hemicyl);
            c.wind.random_gusts = Some(RandomGustConfig::default());
            c
        }
    };
    if !(args.duration > 0.0 && args.duration.is_finite()) {
        bail!("--duration must be a positive number of seconds");
    }
    let opts = SimulateOptions {
        config,
        initial: InitialState {
            position_enu: args.start,
            ..Default::default()
        },
        seed: args.seed,
        duration_s: args.duration,
        sample_s: 0.05,
        out_dir: args.out,
    };
    tracing::info!(start = ?opts.initial.position_enu, seed = opts.seed, "simulating {} s", opts.duration_s);
    let summary = simulate::run(&opts)?;
    let first = summary.samples.first().map(|s| s.state.position_enu);
    let last = summary.samples.last().map(|s| s.state);
    if let (Some(p0), Some(end)) = (first, last) {
        let d = end.position_enu - p0;
        println!(
            "after {:.1} s: moved ({:+.2}, {:+.2}, {:+.2}) m ENU; wind at the vehicle ({:+.2}, {:+.2}, {:+.2}) m/s; crashes: {}",
            end.time_s,
            d.x,
            d.y,
            d.z,
            end.wind_velocity_enu.x,
            end.wind_velocity_enu.y,
            end.wind_velocity_enu.z,
            summary.crashes
        );
    }
    println!(
        "wrote {} and {}",
        summary.csv.display(),
        summary.svg.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.log.as_deref());
    let result = match cli.command {
        Cmd::Simulate(args) => simulate(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
