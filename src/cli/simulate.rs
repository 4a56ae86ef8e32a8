//! `gustpilot simulate`: the simulator open loop.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gustpilot::simulate::{self, SimulateOptions};
use gustpilot_sim::{FieldSource, InitialState, RandomGustConfig, SimConfig};

use super::parse_vec3;

#[derive(clap::Args)]
pub(crate) struct SimulateArgs {
    /// Simulator config (TOML, see config/sim.example.toml). Without it: the built-in defaults plus the
    /// hemicyl field and random gusts.
    #[arg(long, conflicts_with = "scenario")]
    config: Option<PathBuf>,
    /// Take the simulator settings (wind field, gusts, turbulence) of a scenario instead: a preset
    /// (lee-gust, paper-literal) or a scenario file.
    #[arg(long)]
    scenario: Option<String>,
    /// Start position "x,y,z" in metres, world ENU (x east, y north, z up).
    #[arg(long, default_value = "260,0,3", value_parser = parse_vec3)]
    start: [f64; 3],
    /// Seed of the random gust schedule.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated time, seconds.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// No vehicle: log the wind alone at the start point (velocity: field and turbulence; force:
    /// gusts) to wind.csv and wind.svg.
    #[arg(long)]
    probe: bool,
    /// Output folder for trajectory.csv and trajectory.svg (wind.csv and wind.svg with --probe).
    #[arg(long, default_value = "runs/simulate")]
    out: PathBuf,
}

pub(crate) fn simulate(args: SimulateArgs) -> Result<()> {
    let config = match &args.scenario {
        Some(name) => gustpilot::scenario::Scenario::load(name)?.sim,
        None => load_sim_config(args.config.as_ref())?,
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
    if args.probe {
        let p = simulate::probe(&opts)?;
        println!(
            "{} samples of the wind; wrote {} and {}",
            p.samples.len(),
            p.csv.display(),
            p.svg.display()
        );
        return Ok(());
    }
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

pub(crate) fn default_sim_config() -> SimConfig {
    let mut c = SimConfig::default();
    c.wind.field = Some(FieldSource::Hemicyl);
    c.wind.random_gusts = Some(RandomGustConfig::default());
    c
}

pub(crate) fn load_sim_config(path: Option<&PathBuf>) -> Result<SimConfig> {
    match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            SimConfig::from_toml_str(&text).with_context(|| format!("config {}", path.display()))
        }
        None => Ok(default_sim_config()),
    }
}
