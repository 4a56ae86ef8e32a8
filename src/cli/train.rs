//! `gustpilot train` and `gustpilot export`.

use std::path::PathBuf;

#[cfg(feature = "train")]
use anyhow::Context;
use anyhow::Result;
#[cfg(not(feature = "train"))]
use anyhow::bail;

#[derive(clap::Args)]
pub(crate) struct TrainArgs {
    /// lb (SAC tunes the PID's poles), mf (SAC flies roll, pitch, thrust) or direct (roll, pitch,
    /// thrust within the PID's limits, its own recipe: docs/training.md).
    #[arg(long, value_enum)]
    controller: gustpilot::policy::ControllerChoice,
    /// Environment steps (default 1,000,000); the curriculum scales with it.
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of the run (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Training settings (TOML; see config/train.example.toml, for direct config/direct.example.toml).
    /// Flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Torch threads (default 2).
    #[arg(long)]
    threads: Option<usize>,
    /// SAC variant: original (the paper's, with V and a fixed alpha) or v2 (no V, automatic alpha).
    #[cfg(feature = "train")]
    #[arg(long, value_enum)]
    variant: Option<gustpilot::agent::Variant>,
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
    /// Instance of the lockstep vehicle (--over-mavlink): one of the training pool's, 150..159
    /// (`gustpilot_bridge::ports::InstancePool::Train`), whose ports no eval or interactive vehicle
    /// uses.
    #[arg(long, default_value_t = gustpilot_bridge::ports::TRAIN_INSTANCES.start)]
    instance: u16,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
pub(crate) struct ExportArgs {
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
pub(crate) fn train(_: TrainArgs) -> Result<()> {
    bail!(
        "this gustpilot was built without training; run tools/setup-libtorch.sh, then \
         `cargo run --release --features train -- train ...`"
    )
}

#[cfg(not(feature = "train"))]
pub(crate) fn export(_: ExportArgs) -> Result<()> {
    bail!("this gustpilot was built without training (the `train` feature); see `train --help`")
}

/// `train --controller direct`: its own recipe (`gustpilot::train::train_direct`).
#[cfg(feature = "train")]
fn train_direct(args: &TrainArgs, scenario: &gustpilot::scenario::Scenario) -> Result<()> {
    use gustpilot::train::DirectConfig;
    if args.resume || args.over_mavlink || args.lb_taus.is_some() || args.stop_after.is_some() {
        anyhow::bail!(
            "--resume, --over-mavlink, --lb-taus and --stop-after are for lb and mf; a direct run \
             is short and restarts from scratch (its policy files are written at every evaluation)"
        );
    }
    let mut cfg = match &args.config {
        Some(p) => DirectConfig::load(p)?,
        None => DirectConfig::default(),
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
    if let Some(v) = args.variant {
        cfg.sac.variant = v;
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/train-direct-s{}", cfg.seed)));
    let s = gustpilot::train::train_direct(scenario, &args.scenario, &cfg, &out, args.quiet)
        .with_context(|| format!("training direct into {}", out.display()))?;
    let best = s.best.map_or_else(
        || "none".to_owned(),
        |b| {
            format!(
                "{:.1} % at {:.0} s ({} steps)",
                b.success_pct, b.train_s, b.env_steps
            )
        },
    );
    println!(
        "{} env steps, {} episodes, {} updates in {:.0} s of training ({:.0} env steps/s, {:.0} updates/s)",
        s.env_steps, s.episodes, s.updates, s.train_s, s.env_steps_per_s, s.updates_per_s
    );
    println!(
        "held-out best {best}; pid-best on the same episodes {:.1} %{}",
        s.pid_best_pct,
        if s.cut_by_time {
            "; cut by max_minutes"
        } else {
            ""
        }
    );
    println!(
        "run folder: {} (best.safetensors, policy.safetensors, curve.csv, curve.svg)",
        out.display()
    );
    Ok(())
}

#[cfg(feature = "train")]
pub(crate) fn train(args: TrainArgs) -> Result<()> {
    use gustpilot::train::{TrainConfig, TrainError, TrainOptions};
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    if args.controller == gustpilot::policy::ControllerChoice::Direct {
        return train_direct(&args, &scenario);
    }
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
    if let Some(v) = args.variant {
        cfg.sac.variant = v;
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
    // The lockstep vehicle's ports, checked before anything starts.
    let ports = match args.over_mavlink {
        true => Some(
            gustpilot_bridge::ports::InstancePool::Train
                .ports(args.instance)
                .with_context(|| format!("--instance {}", args.instance))?,
        ),
        false => None,
    };
    let mut factory = || -> Result<Box<dyn gustpilot::env::Backend>, TrainError> {
        if let Some(ports) = ports {
            // The vehicle's settings, kept in the run folder beside config.json.
            let io = |what: String| move |error| TrainError::Io { what, error };
            std::fs::create_dir_all(&out).map_err(io(format!("creating {}", out.display())))?;
            let cfg_path = out.join("sim.toml");
            std::fs::write(
                &cfg_path,
                toml::to_string(&scenario.sim).map_err(TrainError::SimConfig)?,
            )
            .map_err(io(format!("writing {}", cfg_path.display())))?;
            let (child, backend) = gustpilot::env::spawn_lockstep(
                &exe,
                &cfg_path,
                &scenario,
                ports,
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
pub(crate) fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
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
pub(crate) fn export(args: ExportArgs) -> Result<()> {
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
