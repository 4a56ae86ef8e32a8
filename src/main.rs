//! The `gustpilot` command line: parse, set up logging, dispatch, print the error chain, set the exit code.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use gustpilot::flight::simulate::{self, SimulateOptions};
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
    /// The SITL vehicle: a simulated PX4 hexacopter on MAVLink 2 over UDP (see docs/vehicle.md).
    /// Links as PX4 SITL: GCS local 18570 -> 127.0.0.1:14550 (QGroundControl, MAVProxy, pymavlink),
    /// offboard local 14580 -> 127.0.0.1:14540 (MAVSDK, offboard controllers); every port + --instance.
    Sim(SimArgs),
    /// The controller process: connects to a MAVLink vehicle (ours or any PX4) on its offboard link,
    /// reads MPC_THR_HOVER, arms, takes OFFBOARD and streams SET_ATTITUDE_TARGET at the agent rate
    /// (20 Hz) towards each target, then lands. Exit codes: 2 no heartbeat, 3 refused, 4 link lost.
    Fly(FlyArgs),
    /// The paper's evaluation protocol (Table 1): the chosen controllers on the same fixed episodes
    /// (500 by default), in process (both cores) or through lockstep vehicles (--over-mavlink).
    Eval(EvalArgs),
    /// The main job: a vehicle process and a controller process talking MAVLink over loopback fly a
    /// short mission through the gusty lee of the hemicyl ridge; prints progress, writes a plot.
    Demo(DemoArgs),
    /// Train the learning-based or model-free controller with SAC (the paper's protocol by default:
    /// 1,000,000 steps, reach radius 3 -> 2 -> 1 m). Checkpoints, CSV logs and the training curve go
    /// to --out; --resume continues a stopped run. Needs the `train` feature (libtorch).
    Train(TrainArgs),
    /// The best constant poles of a scenario (grid search on its search episodes, never Table 1's):
    /// what `pid-best` and `lb-script` fly once written into the scenario's `[baselines] best_taus`.
    PoleSearch(PoleSearchArgs),
    /// Write the policy file `fly` and `eval` load from a training run (its last checkpoint, or with
    /// --best its best periodic evaluation).
    Export(ExportArgs),
}

#[derive(clap::Args)]
struct TrainArgs {
    /// lb (SAC tunes the PID's poles) or mf (SAC flies roll, pitch, thrust).
    #[arg(long, value_enum)]
    controller: gustpilot::policy::ControllerChoice,
    /// Environment steps (default 1,000,000); the curriculum scales with it.
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of the run (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Training settings (TOML; see config/train.example.toml). Flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Torch threads (default 2).
    #[arg(long)]
    threads: Option<usize>,
    /// SAC variant: original (the paper's, with V and a fixed alpha) or v2 (no V, automatic alpha).
    #[arg(long, value_parser = ["original", "v2"])]
    variant: Option<String>,
    /// LB: where the taus start each episode: nominal (every episode) or carry (where the previous
    /// episode left them).
    #[arg(long, value_enum)]
    lb_taus: Option<gustpilot::policy::TauStart>,
    /// Run folder (default runs/train-<controller>-s<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Stop (with a checkpoint) after this many steps of this invocation.
    #[arg(long)]
    stop_after: Option<u64>,
    /// Fly through a `gustpilot sim --lockstep` process over MAVLink instead of in process.
    #[arg(long)]
    over_mavlink: bool,
    /// Instance of the lockstep vehicle (--over-mavlink).
    #[arg(long, default_value_t = 90)]
    instance: u16,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct ExportArgs {
    /// The run folder.
    #[arg(long)]
    run: PathBuf,
    /// The best periodic evaluation instead of the last checkpoint.
    #[arg(long)]
    best: bool,
    /// Policy file to write (default policies/<controller>.safetensors).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[cfg(not(feature = "train"))]
fn train(_: TrainArgs) -> Result<()> {
    bail!(
        "this gustpilot was built without training; run tools/setup-libtorch.sh, then \
         `cargo run --release --features train -- train ...`"
    )
}

#[cfg(not(feature = "train"))]
fn export(_: ExportArgs) -> Result<()> {
    bail!("this gustpilot was built without training (the `train` feature); see `train --help`")
}

#[cfg(feature = "train")]
fn train(args: TrainArgs) -> Result<()> {
    use gustpilot::train::{TrainConfig, TrainOptions};
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let mut cfg = match &args.config {
        Some(p) => TrainConfig::load(p)?,
        None => TrainConfig::default(),
    };
    if let Some(n) = args.steps {
        cfg.steps = n;
    }
    if let Some(n) = args.seed {
        cfg.seed = n;
    }
    if let Some(n) = args.threads {
        cfg.threads = n;
    }
    if let Some(t) = args.lb_taus {
        cfg.lb_taus = t;
    }
    if let Some(v) = &args.variant {
        cfg.sac.variant = if v == "v2" {
            gustpilot::learn::sac::Variant::V2
        } else {
            gustpilot::learn::sac::Variant::Original
        };
    }
    cfg.validate()?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/train-{}-s{}",
            args.controller.name(),
            cfg.seed
        ))
    });
    let opts = TrainOptions {
        controller: args.controller,
        scenario: scenario.clone(),
        scenario_name: args.scenario.clone(),
        cfg,
        out: out.clone(),
        resume: args.resume,
        stop_after: args.stop_after,
        progress: !args.quiet,
        stop: Some(stop_flag()?),
    };
    let exe = std::env::current_exe().context("locating the gustpilot binary")?;
    let mut keep: Vec<gustpilot::util::process::KillOnDrop> = Vec::new();
    let mut factory = || -> Result<Box<dyn gustpilot::env::Backend>> {
        if args.over_mavlink {
            // The vehicle's settings, kept in the run folder beside config.json.
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let cfg_path = out.join("sim.toml");
            std::fs::write(
                &cfg_path,
                toml::to_string(&scenario.sim).context("encoding the sim config")?,
            )?;
            let (child, backend) = gustpilot::env::spawn_lockstep(
                &exe,
                &cfg_path,
                &scenario,
                args.instance,
                &gustpilot_bridge::faults::LinkFaults::default(),
            )?;
            keep.push(child);
            Ok(Box::new(backend))
        } else {
            Ok(Box::new(gustpilot::env::InProcess::new(&scenario)?))
        }
    };
    let summary = gustpilot::train::train(&opts, &mut factory)?;
    println!(
        "{} steps, {} episodes, {} updates; last 100 episodes: success {:.1}%, mean reward {:.1}; {:.0} steps/s",
        summary.steps,
        summary.episodes,
        summary.updates,
        100.0 * summary.recent_success,
        summary.recent_reward,
        summary.steps_per_s
    );
    println!(
        "time: {:.1} s in all, {:.1} s in SAC updates, {:.1} s gathering batches",
        summary.wall_s, summary.update_s, summary.batch_s
    );
    println!(
        "run folder: {} (policy.safetensors, training_curve.svg, episodes.csv); {}",
        out.display(),
        if summary.finished {
            "finished"
        } else {
            "stopped: continue with --resume"
        }
    );
    Ok(())
}

/// A flag set by the first SIGINT or SIGTERM (the run then stops at the next episode boundary with a
/// checkpoint); a second one ends the process at once.
#[cfg(feature = "train")]
fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, std::sync::Arc::clone(&flag))
            .context("installing the signal handler")?;
        signal_hook::flag::register(sig, std::sync::Arc::clone(&flag))
            .context("installing the signal handler")?;
    }
    Ok(flag)
}

#[cfg(feature = "train")]
fn export(args: ExportArgs) -> Result<()> {
    let tmp = args.run.join("export.tmp.safetensors");
    let net = gustpilot::train::export(&args.run, args.best, &tmp)?;
    let dest = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("policies/{}.safetensors", net.kind)));
    if let Some(p) = dest.parent() {
        std::fs::create_dir_all(p)?;
    }
    std::fs::rename(&tmp, &dest).with_context(|| format!("writing {}", dest.display()))?;
    println!(
        "wrote {} ({} policy, {} inputs, {} actions, trained {} steps)",
        dest.display(),
        net.kind,
        net.obs_dim(),
        net.act_dim(),
        net.metadata.get("steps").map_or("?", String::as_str)
    );
    Ok(())
}

#[derive(clap::Args)]
struct FlyArgs {
    /// Which controller flies.
    #[arg(long, value_enum, default_value = "pid")]
    controller: gustpilot::policy::ControllerChoice,
    /// Policy file of a learned controller (default: policies/lb.safetensors or policies/mf.safetensors).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// A target "x,y,z" in the vehicle's local frame, metres, ENU (x east, y north, z up); repeat for
    /// several.
    #[arg(long, value_parser = parse_vec3)]
    target: Vec<[f64; 3]>,
    /// Fly the mission uploaded to the vehicle (takeoff and waypoint items; a final land item lands).
    #[arg(long)]
    mission: bool,
    /// Where the vehicle sends (its offboard link's remote address).
    #[arg(long, default_value = "127.0.0.1:14540")]
    listen: std::net::SocketAddr,
    /// The vehicle runs --lockstep: every setpoint is one step.
    #[arg(long)]
    lockstep: bool,
    /// The scenario whose controller limits and baseline poles the controller uses (a preset or a TOML
    /// file; see `gustpilot eval --help` for the presets).
    #[arg(long, default_value = "lee-gust")]
    scenario: String,
    /// Reach radius, metres.
    #[arg(long, default_value_t = 1.0)]
    d_reached: f64,
    /// Agent steps allowed per target.
    #[arg(long, default_value_t = 1000)]
    max_steps: u32,
    /// Stay in the air at the end (default: switch to AUTO.LAND and wait for the disarm).
    #[arg(long)]
    no_land: bool,
    /// Seconds to wait for the vehicle's heartbeat.
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Folder for flight.json, flight.csv and flight.svg.
    #[arg(long, default_value = "runs/fly")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// Controllers, comma-separated: pid (nominal poles), pid-best (the scenario's best constant poles),
    /// lb-script (the scripted tau schedule towards them), lb, mf.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "pid")]
    controllers: Vec<gustpilot::policy::ControllerChoice>,
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Fly the scenario with every wind source off (field, gusts, turbulence): the calm-air twin.
    #[arg(long)]
    calm: bool,
    /// Number of episodes (default: the scenario's, 500).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the episode set (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (in process) or vehicle processes (--over-mavlink).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Fly every episode through `gustpilot sim --lockstep` processes over MAVLink.
    #[arg(long)]
    over_mavlink: bool,
    /// Link faults of those vehicles (with --over-mavlink; see `gustpilot sim --help`).
    #[command(flatten)]
    faults: LinkFaultArgs,
    /// Policy files, "lb=PATH,mf=PATH" (default: policies/lb.safetensors, policies/mf.safetensors).
    #[arg(long, value_delimiter = ',')]
    policy: Vec<String>,
    /// Output folder for summary.json, episodes.csv and the plots.
    #[arg(long, default_value = "runs/eval")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct PoleSearchArgs {
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output folder for search.md (the report) and baselines.toml (the lines for the scenario).
    #[arg(long, default_value = "runs/pole-search")]
    out: PathBuf,
}

fn pole_search(args: PoleSearchArgs) -> Result<()> {
    use gustpilot::eval::pole_search;
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let total = (pole_search::triples().len() * pole_search::Stage::ORDER.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "pole search [{bar:40}] {pos}/{len} candidates {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let report = pole_search::search(&scenario, args.threads, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let command = format!("gustpilot pole-search --scenario {}", args.scenario);
    let md = report.markdown(&scenario, &command);
    gustpilot::util::fs::write_atomic(&args.out.join("search.md"), md.as_bytes())?;
    let toml_lines = format!(
        "# gustpilot pole-search --scenario {}: {}\n[baselines]\nbest_taus = {:?}\n",
        args.scenario,
        pole_search::describe(&report.best.taus),
        report.best.taus
    );
    gustpilot::util::fs::write_atomic(&args.out.join("baselines.toml"), toml_lines.as_bytes())?;
    println!("{md}");
    println!("wrote {}", args.out.display());
    Ok(())
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Which controller flies the mission (default: the learning-based controller with the shipped
    /// policy, policies/lb.safetensors).
    #[arg(long, value_enum, default_value = "lb")]
    controller: gustpilot::policy::ControllerChoice,
    /// Instance number for the UDP ports (5: ports 14545, 14555, 14585, 18575).
    #[arg(long, default_value_t = 5)]
    instance: u16,
    /// Gust seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Real time instead of lockstep (about a minute).
    #[arg(long)]
    real_time: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct SimArgs {
    /// Simulator config (TOML, see config/sim.example.toml). Without it: the built-in Firefly in the
    /// hemicyl wind field with random gusts.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Instance number N, added to every local and remote port (PX4 convention).
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// IP address both links bind and send to.
    #[arg(long, default_value = "127.0.0.1")]
    bind: std::net::IpAddr,
    /// GCS link: local UDP port (before --instance).
    #[arg(long, default_value_t = 18570)]
    gcs_local: u16,
    /// GCS link: where the vehicle sends first (before --instance is added to the port).
    #[arg(long, default_value = "127.0.0.1:14550")]
    gcs_remote: std::net::SocketAddr,
    /// Offboard link: local UDP port (before --instance).
    #[arg(long, default_value_t = 14580)]
    offboard_local: u16,
    /// Offboard link: where the vehicle sends first (before --instance is added to the port).
    #[arg(long, default_value = "127.0.0.1:14540")]
    offboard_remote: std::net::SocketAddr,
    /// Run N times faster than real time (sim time = wall time x N).
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Lockstep: advance one agent period of sim time per SET_ATTITUDE_TARGET received, then publish
    /// the new state (ODOMETRY last, as the end-of-step marker).
    #[arg(long, conflicts_with = "speedup")]
    lockstep: bool,
    /// Agent period for --lockstep, seconds (a whole number of 0.01 s controller ticks).
    #[arg(long, default_value_t = 0.05)]
    agent_period: f64,
    /// Start point (the local NED origin) "x,y,z" in the simulator's ENU world, metres; z is the height
    /// above the ground the vehicle starts at (0: standing on it).
    #[arg(long, default_value = "260,0,0", value_parser = parse_vec3)]
    start: [f64; 3],
    /// Geodetic origin of the local frame "lat,lon,alt" (degrees, degrees, metres AMSL).
    #[arg(long, default_value = "47.397742,8.545594,488.0", value_parser = parse_vec3)]
    home: [f64; 3],
    /// Gust seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write a telemetry log in the .tlog format (pymavlink's mavlogdump.py reads it).
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// Exit after this many seconds of sim time (default: run until interrupted).
    #[arg(long)]
    duration: Option<f64>,
    /// MAVLink 2 signing key: a file of 32 bytes or 64 hex digits (see docs/vehicle.md).
    #[arg(long)]
    signing_key: Option<PathBuf>,
    /// Refuse unsigned or badly signed frames (counted, never acted on).
    #[arg(long)]
    require_signing: bool,
    #[command(flatten)]
    faults: LinkFaultArgs,
}

/// The simulated link faults of `sim` (and of the vehicles `eval --over-mavlink` starts).
#[derive(clap::Args, Clone, Debug)]
struct LinkFaultArgs {
    /// Simulated link faults: probability that a datagram is lost (every link, both directions).
    #[arg(long, default_value_t = 0.0)]
    link_loss: f64,
    /// Simulated link faults: added latency, e.g. 50ms or 20ms..80ms (uniform jitter in the range).
    #[arg(long, value_parser = parse_link_delay)]
    link_delay: Option<(f64, f64)>,
    /// Simulated link faults: probability that a datagram arrives twice.
    #[arg(long, default_value_t = 0.0)]
    link_dup: f64,
    /// Simulated link faults: probability that a datagram is overtaken by later ones.
    #[arg(long, default_value_t = 0.0)]
    link_reorder: f64,
    /// Seed of the simulated link faults.
    #[arg(long, default_value_t = 0)]
    link_seed: u64,
}

impl LinkFaultArgs {
    fn faults(&self) -> gustpilot_bridge::faults::LinkFaults {
        gustpilot_bridge::faults::LinkFaults {
            loss: self.link_loss,
            delay_s: self.link_delay.unwrap_or((0.0, 0.0)),
            duplicate: self.link_dup,
            reorder: self.link_reorder,
            seed: self.link_seed,
        }
    }
}

fn parse_link_delay(s: &str) -> Result<(f64, f64), String> {
    gustpilot_bridge::faults::LinkFaults::parse_delay(s).map_err(|e| e.to_string())
}

#[derive(clap::Args)]
struct SimulateArgs {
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

fn default_sim_config() -> SimConfig {
    let mut c = SimConfig::default();
    c.wind.field = Some(FieldSource::Hemicyl);
    c.wind.random_gusts = Some(RandomGustConfig::default());
    c
}

fn load_sim_config(path: Option<&PathBuf>) -> Result<SimConfig> {
    match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            SimConfig::from_toml_str(&text).with_context(|| format!("config {}", path.display()))
        }
        None => Ok(default_sim_config()),
    }
}

fn sim_vehicle(args: SimArgs) -> Result<()> {
    use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig};
    use gustpilot_bridge::geo::GeoOrigin;
    use gustpilot_bridge::vehicle::{self, Clock, LinkConfig, VehicleConfig};
    let sim_config = load_sim_config(args.config.as_ref())?;
    if !(args.speedup > 0.0 && args.speedup.is_finite()) {
        bail!("--speedup must be a positive number");
    }
    let n = args.instance;
    let port = |base: u16| {
        base.checked_add(n)
            .with_context(|| format!("port {base} + instance {n} overflows"))
    };
    let gcs = LinkConfig {
        local: std::net::SocketAddr::new(args.bind, port(args.gcs_local)?),
        remote: std::net::SocketAddr::new(args.gcs_remote.ip(), port(args.gcs_remote.port())?),
    };
    let offboard = LinkConfig {
        local: std::net::SocketAddr::new(args.bind, port(args.offboard_local)?),
        remote: std::net::SocketAddr::new(
            args.offboard_remote.ip(),
            port(args.offboard_remote.port())?,
        ),
    };
    let ap_config = AutopilotConfig {
        origin_enu: [args.start[0], args.start[1], 0.0],
        geo: GeoOrigin {
            lat_deg: args.home[0],
            lon_deg: args.home[1],
            alt_m: args.home[2],
        },
        seed: args.seed,
        start_altitude_m: args.start[2].max(0.0),
        // PX4 SITL: MAV_SYS_ID = instance + 1.
        system_id: u8::try_from(u32::from(n) + 1)
            .ok()
            .filter(|id| *id <= 250)
            .with_context(|| {
                format!("--instance {n}: the system id {n} + 1 must be at most 250")
            })?,
    };
    let autopilot = Autopilot::new(&ap_config, sim_config).context("building the vehicle")?;
    let clock = if args.lockstep {
        Clock::Lockstep {
            agent_period_s: args.agent_period,
        }
    } else {
        Clock::RealTime {
            speedup: args.speedup,
        }
    };
    let signing_key = args
        .signing_key
        .as_deref()
        .map(gustpilot_bridge::signing::read_key)
        .transpose()?;
    let faults = args.faults.faults();
    faults.validate()?;
    let config = VehicleConfig {
        clock,
        tlog: args.tlog.clone(),
        duration_s: args.duration,
        signing_key,
        require_signing: args.require_signing,
        faults,
        ..Default::default()
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = rt.block_on(async move {
        let links = vehicle::bind(gcs, offboard).await?;
        tracing::info!(
            gcs = %gcs.local, gcs_remote = %gcs.remote, offboard = %offboard.local,
            offboard_remote = %offboard.remote, ?clock, "vehicle up"
        );
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        vehicle::run(links, autopilot, config, shutdown).await
    })?;
    tracing::info!(
        datagrams = summary.datagrams,
        frames = summary.frames.ok,
        bad_crc = summary.frames.bad_crc,
        sim_time_s = summary.sim_time_s,
        signing_rejected = summary.signing_rejected,
        fault_lost = summary.fault_lost,
        "vehicle stopped"
    );
    Ok(())
}

fn fly(args: FlyArgs) -> Result<(), gustpilot::flight::fly::FlyError> {
    use gustpilot::flight::fly::{self, FlyOptions};
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let mut policy = gustpilot::policy::build(args.controller, args.policy.as_deref(), &scenario)?;
    if args.target.is_empty() && !args.mission {
        return Err(anyhow::anyhow!("give --target X,Y,Z (one or more) or --mission").into());
    }
    let opts = FlyOptions {
        listen: args.listen,
        targets: args.target.clone(),
        mission: args.mission,
        lockstep: args.lockstep,
        d_reached: args.d_reached,
        max_steps: args.max_steps,
        land: !args.no_land,
        connect_timeout_s: args.connect_timeout,
        out_dir: Some(args.out.clone()),
    };
    let summary = fly::run(&opts, policy.as_mut(), &scenario)?;
    let reached = summary.legs.iter().filter(|l| l.reached).count();
    println!(
        "summary: {} reached {reached}/{} targets in {} steps; {}",
        summary.controller,
        summary.legs.len(),
        summary.legs.iter().map(|l| l.steps).sum::<u32>(),
        if summary.landed {
            "landed"
        } else {
            "not landed"
        }
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = serde_json::to_string_pretty(&summary).context("encoding the summary")?;
    gustpilot::util::fs::write_atomic(&args.out.join("flight.json"), json.as_bytes())?;
    let traj: Vec<[f64; 3]> = summary.trajectory.iter().map(|(p, _)| *p).collect();
    let mut csv = String::from("step,x_m,y_m,z_m\n");
    for (i, p) in traj.iter().enumerate() {
        csv.push_str(&format!("{i},{:.4},{:.4},{:.4}\n", p[0], p[1], p[2]));
    }
    gustpilot::util::fs::write_atomic(&args.out.join("flight.csv"), csv.as_bytes())?;
    let targets: Vec<[f64; 3]> = summary.legs.iter().map(|l| l.target).collect();
    let caption = format!(
        "gustpilot fly --controller {}{}: {reached}/{} targets (local ENU frame)",
        summary.controller,
        if args.mission { " --mission" } else { "" },
        summary.legs.len()
    );
    gustpilot::plot::flight_svg(&args.out.join("flight.svg"), &traj, &targets, &caption)?;
    println!("wrote {}", args.out.join("flight.svg").display());
    Ok(())
}

impl From<EvalArgs> for gustpilot::eval::run::EvalOptions {
    fn from(a: EvalArgs) -> Self {
        Self {
            controllers: a.controllers,
            scenario: a.scenario,
            calm: a.calm,
            episodes: a.episodes,
            seed: a.seed,
            threads: a.threads,
            over_mavlink: a.over_mavlink,
            link_faults: a.faults.faults(),
            policies: a.policy,
            out: a.out,
        }
    }
}

fn demo(args: DemoArgs) -> Result<()> {
    use gustpilot::flight::demo::{self, DemoOptions};
    let opts = DemoOptions {
        controller: args.controller,
        instance: args.instance,
        seed: args.seed,
        out_dir: args.out.clone(),
        real_time: args.real_time,
    };
    let s = demo::run(&opts)?;
    let reached = s.legs.iter().filter(|l| l.reached).count();
    println!(
        "demo summary: {} flew {reached}/{} mission targets through the gusty lee, {} agent steps, {}",
        s.controller,
        s.legs.len(),
        s.legs.iter().map(|l| l.steps).sum::<u32>(),
        if s.landed {
            "landed and disarmed"
        } else {
            "did not land"
        }
    );
    for (i, l) in s.legs.iter().enumerate() {
        println!(
            "  {}: ({:.0}, {:.0}, {:.0}) m {} in {} steps, closest {:.2} m",
            i + 1,
            l.target[0],
            l.target[1],
            l.target[2],
            if l.reached { "reached" } else { "missed" },
            l.steps,
            l.closest_m
        );
    }
    println!(
        "plot: {}; telemetry log: {}",
        args.out.join("flight.svg").display(),
        args.out.join("vehicle.tlog").display()
    );
    Ok(())
}

/// Restores the default action of SIGPIPE (end the process quietly), as command-line tools do:
/// `gustpilot eval | head` then stops when `head` does, instead of panicking in `println!`
/// (Rust ignores SIGPIPE, so a write to a closed pipe is an error that `println!` panics on).
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    let cli = Cli::parse();
    init_logging(cli.log.as_deref());
    let result = match cli.command {
        Cmd::Simulate(args) => simulate(args),
        Cmd::Sim(args) => sim_vehicle(args),
        Cmd::Eval(args) => gustpilot::eval::run::run(args.into()),
        Cmd::Demo(args) => demo(args),
        Cmd::Train(args) => train(args),
        Cmd::Export(args) => export(args),
        Cmd::PoleSearch(args) => pole_search(args),
        Cmd::Fly(args) => {
            return match fly(args) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::from(e.exit_code())
                }
            };
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
