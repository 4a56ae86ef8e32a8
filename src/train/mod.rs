//! `gustpilot train`: SAC on the paper's task, in process or through the lockstep vehicle.
//!
//! The loop reads like the paper's protocol: an episode starts at the mission origin (3 m up) with a
//! target drawn from the training area and its own gust seed, runs until success, failure or 300
//! steps, and every environment step stores one transition and makes one SAC update (after the
//! initial random exploration). The reach radius follows the curriculum 3 -> 2 -> 1 m at 25 % and
//! 50 % of the run. Observation statistics are running (Welford) over every state seen; the replay
//! stores raw states and each batch is standardised with the statistics of the moment, so the
//! exported policy carries exactly the statistics its last updates saw.
//!
//! Files under the run folder: `config.json`, `episodes.csv`, `losses.csv`, `eval.csv`,
//! `training_curve.svg`, `policy.safetensors` (latest), `best.safetensors` (best periodic
//! evaluation), and `checkpoint.json` naming the newest complete checkpoint folder
//! (`ckpt-<step>/`: `agent.safetensors`, `replay.bin`, `state.json`). A checkpoint is taken at an
//! episode boundary, written in full, then published by renaming `checkpoint.json`; a run killed at
//! any moment resumes (`--resume`) from the last published one, and the CSV rows written after it
//! are dropped, so the logs match the state.

use std::fmt::Write as _;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::env::{Backend, Env, InProcess, Rules};
use crate::eval::{self, EpisodeResult};
use crate::learn::sac::{Replay, Sac, SacConfig, Standardizer, uniform_index};
use crate::policy::net::PolicyNet;
use crate::policy::{Agent, ControllerChoice, LbAgent, Learned, MfAgent, TauStart};
use crate::scenario::Scenario;
use crate::task::{self, Outcome, RunningNorm, episode_set, sample_target};
use crate::util::fs::write_atomic;

/// Settings of a training run (the paper's protocol as defaults; TOML-ready).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Environment steps (paper: 1,000,000); the curriculum scales with it.
    pub steps: u64,
    /// Seed of the run: network initialisation, exploration, targets, gusts, batches.
    pub seed: u64,
    /// Torch threads.
    pub threads: usize,
    /// Steps between checkpoints (taken at the next episode boundary).
    pub checkpoint_every: u64,
    /// Keep the replay in checkpoints (needed for an exact resume; large: about 2.3 KB per LB
    /// transition).
    pub checkpoint_replay: bool,
    /// Steps between periodic evaluations (at the next episode boundary); 0: none.
    pub eval_every: u64,
    /// Episodes of the periodic evaluation (held out: evaluation area, its own seed).
    pub eval_episodes: usize,
    /// Seed of the periodic evaluation's episodes (not the Table 1 seed).
    pub eval_seed: u64,
    /// Updates averaged into one row of `losses.csv`.
    pub log_every: u64,
    /// Where the LB controller's taus start each episode: `nominal` (every episode, the default)
    /// or `carry` (from where the previous episode left them). LB only.
    pub lb_taus: TauStart,
    /// SAC.
    pub sac: SacConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 1_000_000,
            seed: 0,
            threads: 2,
            checkpoint_every: 50_000,
            checkpoint_replay: true,
            eval_every: 25_000,
            eval_episodes: 100,
            eval_seed: 7,
            log_every: 1000,
            lb_taus: TauStart::Nominal,
            sac: SacConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML file (every field optional).
    ///
    /// # Errors
    /// If the file cannot be read or parsed, naming it.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let cfg: Self =
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        cfg.validate()
            .with_context(|| format!("checking {}", path.display()))?;
        Ok(cfg)
    }

    /// Checks the values a run cannot work without.
    ///
    /// # Errors
    /// Naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            bail!("steps must be > 0");
        }
        if self.threads == 0 {
            bail!("threads must be > 0");
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            bail!("checkpoint_every and log_every must be > 0");
        }
        if self.eval_every > 0 && self.eval_episodes == 0 {
            bail!("eval_episodes must be > 0 when eval_every > 0");
        }
        self.sac.validate().map_err(anyhow::Error::msg)
    }
}

/// What the loop needs to know about the run, beyond the config.
pub struct TrainOptions {
    /// LB or MF.
    pub controller: ControllerChoice,
    /// The scenario (wind, gusts, limits, task).
    pub scenario: Scenario,
    /// Scenario name or file (recorded).
    pub scenario_name: String,
    /// Settings.
    pub cfg: TrainConfig,
    /// Run folder.
    pub out: PathBuf,
    /// Continue from the run folder's last checkpoint.
    pub resume: bool,
    /// Stop (with a checkpoint) after this many steps of this invocation (tests, time-boxed runs).
    pub stop_after: Option<u64>,
    /// Show a progress bar.
    pub progress: bool,
    /// Set from outside (SIGINT, SIGTERM) to stop at the next episode boundary, with a checkpoint.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

/// The loop's counters and random streams: everything beyond the networks and the replay that a
/// resumed run needs to continue exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// Format marker.
    pub format: String,
    /// The controller.
    pub controller: ControllerChoice,
    /// The settings the run started with.
    pub cfg: TrainConfig,
    /// Environment steps taken.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// SAC updates made.
    pub updates: u64,
    /// Targets and gust seeds.
    pub env_rng: ChaCha8Rng,
    /// Exploration, batches and the policy's noise.
    pub learn_rng: ChaCha8Rng,
    /// Observation statistics (of the six-block state).
    pub norm: RunningNorm,
    /// The step of the next checkpoint.
    pub next_checkpoint: u64,
    /// The step of the next periodic evaluation.
    pub next_eval: u64,
    /// Best periodic evaluation so far: (success rate, mean reward).
    pub best_eval: Option<(f64, f64)>,
    /// Wall time spent in the loop, s (all invocations).
    pub wall_s: f64,
    /// Whether the replay file is part of the checkpoint.
    pub with_replay: bool,
    /// Loss sums of the `losses.csv` row in progress (q1, q2, v, pi, alpha_loss, alpha, log_pi).
    pub loss_acc: [f64; 7],
    /// Updates summed in `loss_acc`.
    pub loss_n: u64,
    /// The scenario's name or file, as given.
    pub scenario: String,
    /// The vehicle limits of the run (the MF action bounds).
    pub limits: crate::control::ControlLimits,
    /// What the agent carries into the next episode (the LB taus under `lb_taus = "carry"`), as
    /// of this checkpoint.
    #[serde(default)]
    pub carried: Option<[f64; 9]>,
}

const STATE_FORMAT: &str = "gustpilot-train/1";

static TORCH_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The pointer to the newest complete checkpoint.
#[derive(Debug, Serialize, Deserialize)]
struct Pointer {
    dir: String,
    step: u64,
}

/// One finished episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Episode number (from 1).
    pub episode: u64,
    /// Environment step at its end.
    pub step: u64,
    /// Its length.
    pub steps: u32,
    /// Sum of rewards.
    pub reward: f64,
    /// How it ended (`success`, `failure` or `truncated` in the CSV).
    pub outcome: Outcome,
    /// The reach radius it ran with, m.
    pub d_reached: f64,
    /// Distance to the target at its end, m.
    pub final_distance_m: f64,
}

/// One periodic evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRow {
    /// Environment step.
    pub step: u64,
    /// Episodes finished by then.
    pub episode: u64,
    /// Success rate.
    pub success: f64,
    /// Mean steps.
    pub mean_steps: f64,
    /// Mean total reward.
    pub mean_reward: f64,
}

fn make_agent(
    c: ControllerChoice,
    scenario: &Scenario,
    lb_taus: TauStart,
) -> Result<Box<dyn Agent>> {
    Ok(match c {
        ControllerChoice::Lb => Box::new(LbAgent::with_tau_start(&scenario.limits, lb_taus)),
        ControllerChoice::Mf if lb_taus != TauStart::Nominal => {
            bail!(
                "lb_taus = \"{}\" is for the LB controller only",
                lb_taus.name()
            )
        }
        ControllerChoice::Mf => Box::new(MfAgent::new(&scenario.mf_limits)),
        c => bail!(
            "the {} controller is scripted and has nothing to train; use lb or mf",
            c.name()
        ),
    })
}

fn to_f32(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

/// The policy file of the agent now: its actor and the observation statistics.
pub fn export_policy(
    sac: &Sac,
    controller: ControllerChoice,
    norm: &RunningNorm,
    meta: &[(&str, String)],
) -> Result<PolicyNet> {
    if !controller.learned() {
        bail!(
            "no policy for the scripted {} controller",
            controller.name()
        );
    }
    let kind = controller;
    let (mean, var): (Vec<f32>, Vec<f32>) = if norm.count > 0.0 {
        (to_f32(&norm.mean), to_f32(&norm.var))
    } else {
        (vec![0.0; norm.dim()], vec![1.0; norm.dim()])
    };
    let metadata = meta
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    Ok(sac.export(kind, &mean, &var, metadata)?)
}

/// What a policy file says about the run that made it.
fn run_metadata(st: &TrainState) -> Vec<(&'static str, String)> {
    let mut meta = vec![
        ("steps", st.step.to_string()),
        ("episodes", st.episodes.to_string()),
        ("seed", st.cfg.seed.to_string()),
        (
            "variant",
            format!("{:?}", st.cfg.sac.variant).to_lowercase(),
        ),
        ("alpha", st.cfg.sac.alpha.to_string()),
        ("scenario", st.scenario.clone()),
        (
            "trainer",
            format!("gustpilot {}", env!("CARGO_PKG_VERSION")),
        ),
    ];
    if st.controller == ControllerChoice::Lb {
        meta.push((TauStart::METADATA_KEY, st.cfg.lb_taus.name().to_owned()));
    }
    meta
}

/// A CSV file that rows are appended to, flushed row by row.
struct Csv {
    file: std::fs::File,
}

impl Csv {
    fn open(path: &Path, header: &str) -> Result<Self> {
        let fresh = !path.exists();
        let mut file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        if fresh {
            writeln!(file, "{header}")?;
        }
        Ok(Self { file })
    }

    fn row(&mut self, line: &str) -> Result<()> {
        writeln!(self.file, "{line}")?;
        self.file.flush()?;
        Ok(())
    }
}

/// Rewrites `path` (atomically) without the rows whose first column (a step) is above `step`, and
/// without a torn last line.
fn truncate_csv(path: &Path, step_col: usize, step: u64) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let mut out = String::new();
    for (i, line) in text.split_inclusive('\n').enumerate() {
        if !line.ends_with('\n') {
            break; // torn
        }
        let keep = i == 0
            || line
                .split(',')
                .nth(step_col)
                .and_then(|v| v.trim().parse::<u64>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
        }
    }
    Ok(write_atomic(path, out.as_bytes())?)
}

/// The data rows of one of the run's CSV files (none if it is missing), each parsed by `row`;
/// a row that does not parse is skipped.
fn read_rows<T>(path: &Path, row: impl Fn(&[&str]) -> Option<T>) -> Vec<T> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| row(&l.split(',').collect::<Vec<_>>()))
        .collect()
}

fn read_episodes(path: &Path) -> Vec<EpisodeRow> {
    read_rows(path, |f| {
        Some(EpisodeRow {
            episode: f.first()?.parse().ok()?,
            step: f.get(1)?.parse().ok()?,
            steps: f.get(2)?.parse().ok()?,
            reward: f.get(3)?.parse().ok()?,
            outcome: f.get(4)?.parse().ok()?,
            d_reached: f.get(5)?.parse().ok()?,
            final_distance_m: f.get(6)?.parse().ok()?,
        })
    })
}

fn read_evals(path: &Path) -> Vec<EvalRow> {
    read_rows(path, |f| {
        Some(EvalRow {
            step: f.first()?.parse().ok()?,
            episode: f.get(1)?.parse().ok()?,
            success: f.get(2)?.parse().ok()?,
            mean_steps: f.get(3)?.parse().ok()?,
            mean_reward: f.get(4)?.parse().ok()?,
        })
    })
}

/// Mean over the last `window` values at each index (the paper's "per 100 episodes over a moving
/// window of 100").
pub fn moving_mean(v: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len());
    let mut sum = 0.0;
    for i in 0..v.len() {
        sum += v[i];
        if i >= window {
            sum -= v[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    out
}

/// The figure caption of a run: the command, how far it got, the machine.
fn run_caption(st: &TrainState) -> String {
    format!(
        "gustpilot train --controller {} --seed {} --threads {} ({:?} SAC): {} steps, {} episodes; {}",
        st.controller.name(),
        st.cfg.seed,
        st.cfg.threads,
        st.cfg.sac.variant,
        st.step,
        st.episodes,
        crate::util::machine::machine()
    )
}

/// Redraws `training_curve.svg` from the run's CSVs.
pub fn plot_run(out: &Path, caption: &str) -> Result<()> {
    let eps = read_episodes(&out.join("episodes.csv"));
    let evals = read_evals(&out.join("eval.csv"));
    let rewards: Vec<f64> = eps.iter().map(|e| e.reward).collect();
    let success: Vec<f64> = eps
        .iter()
        .map(|e| {
            if e.outcome == Outcome::Success {
                100.0
            } else {
                0.0
            }
        })
        .collect();
    let evals: Vec<(f64, f64)> = evals
        .iter()
        .map(|e| (e.episode as f64, e.success))
        .collect();
    Ok(crate::plot::training_curve_svg(
        &out.join("training_curve.svg"),
        &moving_mean(&rewards, 100),
        &moving_mean(&success, 100),
        &evals,
        caption,
    )?)
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    /// Steps taken in all.
    pub steps: u64,
    /// Episodes in all.
    pub episodes: u64,
    /// Updates in all.
    pub updates: u64,
    /// Success rate of the last 100 training episodes.
    pub recent_success: f64,
    /// Mean reward of the last 100 training episodes.
    pub recent_reward: f64,
    /// Environment steps per second in this invocation (with the updates).
    pub steps_per_s: f64,
    /// Whether the configured number of steps is reached.
    pub finished: bool,
    /// Seconds of this invocation spent gathering batches.
    pub batch_s: f64,
    /// Seconds of this invocation spent in SAC updates.
    pub update_s: f64,
    /// Seconds of this invocation in all.
    pub wall_s: f64,
}

struct Recent {
    rewards: std::collections::VecDeque<f64>,
    success: std::collections::VecDeque<f64>,
}

impl Recent {
    fn push(&mut self, r: f64, s: bool) {
        if self.rewards.len() == 100 {
            self.rewards.pop_front();
            self.success.pop_front();
        }
        self.rewards.push_back(r);
        self.success.push_back(f64::from(u8::from(s)));
    }
    fn mean(v: &std::collections::VecDeque<f64>) -> f64 {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}

/// The backend a run flies: in process, or a lockstep vehicle process reached over MAVLink.
pub type BackendFactory<'a> = dyn FnMut() -> Result<Box<dyn Backend>> + 'a;

/// Runs (or resumes) a training run.
///
/// # Errors
/// On a broken run folder or checkpoint, a failed link, or a file that cannot be written.
pub fn train(opts: &TrainOptions, make_backend: &mut BackendFactory<'_>) -> Result<TrainSummary> {
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let pointer_path = out.join("checkpoint.json");
    let scenario = &opts.scenario;
    let task_cfg = &scenario.task;

    let mut agent = make_agent(opts.controller, scenario, opts.cfg.lb_taus)?;
    let (low, high) = agent.action_bounds();
    let obs_dim = 6 * agent.obs_dim();
    let act_dim = low.len();

    let (mut st, mut sac, mut replay) = if opts.resume && pointer_path.exists() {
        let p: Pointer = serde_json::from_slice(&std::fs::read(&pointer_path)?)
            .with_context(|| format!("reading {}", pointer_path.display()))?;
        let dir = out.join(&p.dir);
        let st = read_state(&dir.join("state.json"))?;
        if st.format != STATE_FORMAT {
            bail!(
                "{}: format {}, expected {STATE_FORMAT}",
                dir.display(),
                st.format
            );
        }
        if st.controller != opts.controller {
            bail!(
                "{} holds a {} run, not {}",
                out.display(),
                st.controller.name(),
                opts.controller.name()
            );
        }
        let preset = crate::scenario::Preset::from_name;
        let same_scenario = st.scenario == opts.scenario_name
            || matches!(
                (preset(&st.scenario), preset(&opts.scenario_name)),
                (Some(a), Some(b)) if a == b
            );
        if !same_scenario {
            bail!(
                "{} was trained in scenario `{}`, not `{}`: resume it with --scenario {}",
                out.display(),
                st.scenario,
                opts.scenario_name,
                st.scenario
            );
        }
        st.norm.validate(obs_dim)?;
        tch::set_num_threads(st.cfg.threads as i32);
        let mut sac = Sac::new(obs_dim, &low, &high, st.cfg.sac.clone())?;
        sac.load(&dir.join("agent.safetensors"))?;
        let mut replay = Replay::new(st.cfg.sac.replay_capacity, obs_dim, act_dim);
        let replay_file = dir.join("replay.bin");
        if st.with_replay && replay_file.exists() {
            replay.load(&replay_file)?;
        } else {
            // A checkpoint copied without its (large) replay file still resumes: the networks,
            // optimisers, statistics and counters go on; the buffer refills from here.
            tracing::warn!(
                "the checkpoint has no replay file: resuming with an empty buffer (not bit-exact)"
            );
        }
        // The settings of the run stay; only the length may be extended.
        let mut st = st;
        if opts.cfg.steps != st.cfg.steps {
            tracing::info!(
                from = st.cfg.steps,
                to = opts.cfg.steps,
                "changing the run length"
            );
            st.cfg.steps = opts.cfg.steps;
        }
        for (file, col) in [("episodes.csv", 1), ("losses.csv", 0), ("eval.csv", 0)] {
            truncate_csv(&out.join(file), col, st.step)?;
        }
        tracing::info!(step = st.step, episodes = st.episodes, dir = %dir.display(), "resuming");
        (st, sac, replay)
    } else {
        if pointer_path.exists() {
            bail!(
                "{} already holds a run; pass --resume to continue it or choose another --out",
                out.display()
            );
        }
        for f in ["episodes.csv", "losses.csv", "eval.csv"] {
            let _ = std::fs::remove_file(out.join(f));
        }
        let cfg = opts.cfg.clone();
        cfg.validate()?;
        tch::set_num_threads(cfg.threads as i32);
        let sac = {
            // torch's generator is global: hold it while seeding and drawing the initial weights,
            // so runs started side by side (tests) still start from their own seed's networks.
            let _guard = TORCH_INIT
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            tch::manual_seed(cfg.seed as i64);
            Sac::new(obs_dim, &low, &high, cfg.sac.clone())?
        };
        let replay = Replay::new(cfg.sac.replay_capacity, obs_dim, act_dim);
        let mut env_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        env_rng.set_stream(1);
        let mut learn_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        learn_rng.set_stream(2);
        let st = TrainState {
            format: STATE_FORMAT.into(),
            controller: opts.controller,
            next_checkpoint: cfg.checkpoint_every,
            next_eval: if cfg.eval_every > 0 {
                cfg.eval_every
            } else {
                u64::MAX
            },
            cfg,
            step: 0,
            episodes: 0,
            updates: 0,
            env_rng,
            learn_rng,
            norm: RunningNorm::new(obs_dim),
            best_eval: None,
            wall_s: 0.0,
            with_replay: false,
            loss_acc: [0.0; 7],
            loss_n: 0,
            scenario: opts.scenario_name.clone(),
            limits: opts.controller.limits(scenario).clone(),
            carried: None,
        };
        (st, sac, replay)
    };
    let cfg = st.cfg.clone();
    // A resumed run keeps its own tau start, and its taus where they were.
    if cfg.lb_taus != opts.cfg.lb_taus {
        agent = make_agent(opts.controller, scenario, cfg.lb_taus)?;
    }
    if let Some(taus) = &st.carried {
        agent
            .restore_carried(taus)
            .context("restoring the taus carried over by the checkpoint")?;
    }
    let mut config_json = serde_json::json!({
        "controller": opts.controller.name(),
        "scenario": opts.scenario_name,
        "train": cfg,
        "task": scenario.task,
        "limits": opts.controller.limits(scenario),
    });
    if let Some(o) = config_json.as_object_mut() {
        o.insert("gustpilot".into(), env!("CARGO_PKG_VERSION").into());
    }
    write_atomic(
        &out.join("config.json"),
        serde_json::to_string_pretty(&config_json)?.as_bytes(),
    )?;

    let mut episodes_csv = Csv::open(
        &out.join("episodes.csv"),
        "episode,step,steps,reward,outcome,d_reached,final_distance_m",
    )?;
    let mut losses_csv = Csv::open(
        &out.join("losses.csv"),
        "step,updates,q1,q2,v,pi,alpha_loss,alpha,log_pi",
    )?;
    let mut eval_csv = Csv::open(
        &out.join("eval.csv"),
        "step,episode,success,mean_steps,mean_reward",
    )?;
    let mut recent = Recent {
        rewards: Default::default(),
        success: Default::default(),
    };
    for e in read_episodes(&out.join("episodes.csv")) {
        recent.push(e.reward, e.outcome == Outcome::Success);
    }

    let mut env = Env::new(
        make_backend()?,
        Rules {
            d_reached: task::d_reached(st.step, cfg.steps),
            max_steps: task_cfg.train_max_steps,
            reward: task_cfg.reward,
        },
    );
    let mut eval_backend: Option<InProcess> = None;
    let eval_specs = episode_set(cfg.eval_seed, cfg.eval_episodes, &task_cfg.evaluation_area);

    let bar = if opts.progress {
        let b = ProgressBar::new(cfg.steps);
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_position(st.step);
        b
    } else {
        ProgressBar::hidden()
    };

    let started = Instant::now();
    let mut last_wall = started;
    let (mut batch_s, mut update_s) = (0.0, 0.0);
    let start_step = st.step;
    let stop_at = opts
        .stop_after
        .map_or(cfg.steps, |n| (st.step + n).min(cfg.steps));
    let dt = task_cfg.agent_dt_s;
    let mut s = vec![0.0f64; obs_dim];
    let mut s2 = vec![0.0f64; obs_dim];
    let mut s_norm: Vec<f32> = Vec::with_capacity(obs_dim);
    let mut action = vec![0.0f64; act_dim];
    let meta = run_metadata;

    while st.step < stop_at {
        // One episode.
        let target = sample_target(&mut st.env_rng, &task_cfg.training_area);
        let gust_seed = st.env_rng.next_u64();
        let d_reached = task::d_reached(st.step, cfg.steps);
        env.set_rules(Rules {
            d_reached,
            ..*env.rules()
        });
        let mut obs = env.reset(task_cfg.start(), target, gust_seed)?;
        agent.reset(&obs, target);
        agent.state().write_state(&mut s);
        let outcome = loop {
            if env.episode().outcome.is_done() {
                break env.episode().outcome;
            }
            st.norm.update(&s);
            // The statistics of this step, for the action and for the update's batch.
            let std = Standardizer::from_norm(&st.norm);
            if st.step < cfg.sac.initial_random_steps {
                for (a, (&lo, &hi)) in action.iter_mut().zip(low.iter().zip(&high)) {
                    let u = (st.learn_rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                    *a = f64::from(lo) + u * f64::from(hi - lo);
                }
            } else {
                s_norm.clear();
                std.extend(&to_f32(&s), &mut s_norm);
                let a = sac.act(&s_norm, &mut st.learn_rng);
                for (x, y) in action.iter_mut().zip(&a) {
                    *x = f64::from(*y);
                }
            }
            let cmd = agent.apply(&action, &obs, target, dt);
            let step = env.step(&cmd)?;
            let (obs2, r) = (step.obs, step.reward);
            st.step += 1;
            agent.observe(&obs2, target);
            agent.state().write_state(&mut s2);
            replay.push(
                &to_f32(&s),
                &to_f32(&action),
                r as f32,
                &to_f32(&s2),
                step.outcome.is_terminal(),
            );
            if st.step > cfg.sac.initial_random_steps && replay.len() >= cfg.sac.batch {
                let idx = replay.sample_indices(cfg.sac.batch, cfg.sac.cer, |n| {
                    uniform_index(&mut st.learn_rng, n)
                });
                let t0 = Instant::now();
                let batch = replay.batch(&idx, &std);
                let t1 = Instant::now();
                let l = sac.update(&batch, &mut st.learn_rng);
                batch_s += (t1 - t0).as_secs_f64();
                update_s += t1.elapsed().as_secs_f64();
                st.updates += 1;
                for (acc, v) in st.loss_acc.iter_mut().zip([
                    l.q1,
                    l.q2,
                    l.v,
                    l.pi,
                    l.alpha_loss,
                    l.alpha,
                    l.log_pi,
                ]) {
                    *acc += v;
                }
                st.loss_n += 1;
                if st.loss_n == cfg.log_every {
                    let mut line = format!("{},{}", st.step, st.updates);
                    for v in st.loss_acc {
                        let _ = write!(line, ",{:.6}", v / st.loss_n as f64);
                    }
                    losses_csv.row(&line)?;
                    st.loss_acc = [0.0; 7];
                    st.loss_n = 0;
                }
            }
            bar.set_position(st.step);
            obs = obs2;
            std::mem::swap(&mut s, &mut s2);
        };
        st.episodes += 1;
        agent.end_episode(outcome);
        let ep = *env.episode();
        recent.push(ep.total_reward, outcome == Outcome::Success);
        episodes_csv.row(&format!(
            "{},{},{},{:.4},{},{},{:.4}",
            st.episodes, st.step, ep.steps, ep.total_reward, outcome, d_reached, ep.distance_m
        ))?;
        bar.set_message(format!(
            "ep {} | last 100: success {:.0}%, reward {:.0} | d_reached {d_reached} m",
            st.episodes,
            100.0 * Recent::mean(&recent.success),
            Recent::mean(&recent.rewards)
        ));

        if st.step >= st.next_eval {
            st.next_eval = st.step + cfg.eval_every;
            let net = export_policy(&sac, opts.controller, &st.norm, &meta(&st))?;
            let eb = match &mut eval_backend {
                Some(b) => b,
                None => eval_backend.insert(InProcess::new(scenario)?),
            };
            let row = periodic_eval(eb, &net, opts.controller, scenario, &eval_specs, &st)?;
            eval_csv.row(&format!(
                "{},{},{:.4},{:.2},{:.3}",
                row.step, row.episode, row.success, row.mean_steps, row.mean_reward
            ))?;
            tracing::info!(
                step = st.step,
                success = row.success,
                reward = row.mean_reward,
                "periodic evaluation"
            );
            let key = (row.success, row.mean_reward);
            if st.best_eval.is_none_or(|b| key > b) {
                st.best_eval = Some(key);
                net.save(&out.join("best.safetensors"))?;
            }
        }
        let interrupted = opts
            .stop
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        if interrupted {
            tracing::warn!(step = st.step, "stopping on request: writing a checkpoint");
        }
        let stopping = st.step >= stop_at || interrupted;
        if st.step >= st.next_checkpoint || stopping {
            while st.next_checkpoint <= st.step {
                st.next_checkpoint += cfg.checkpoint_every;
            }
            st.wall_s += last_wall.elapsed().as_secs_f64();
            last_wall = Instant::now();
            st.carried = agent.carried();
            checkpoint(out, &mut st, &sac, &replay, &cfg)?;
            export_policy(&sac, opts.controller, &st.norm, &meta(&st))?
                .save(&out.join("policy.safetensors"))?;
            if let Err(e) = plot_run(out, &run_caption(&st)) {
                tracing::warn!("training curve: {e:#}");
            }
        }
        if interrupted {
            break;
        }
    }
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64().max(1e-9);
    Ok(TrainSummary {
        steps: st.step,
        episodes: st.episodes,
        updates: st.updates,
        recent_success: Recent::mean(&recent.success),
        recent_reward: Recent::mean(&recent.rewards),
        steps_per_s: (st.step - start_step) as f64 / secs,
        finished: st.step >= cfg.steps,
        batch_s,
        update_s,
        wall_s: secs,
    })
}

fn periodic_eval(
    backend: &mut InProcess,
    net: &PolicyNet,
    controller: ControllerChoice,
    scenario: &Scenario,
    specs: &[task::EpisodeSpec],
    st: &TrainState,
) -> Result<EvalRow> {
    let mut policy: Box<dyn crate::policy::Policy> = match controller {
        ControllerChoice::Lb => Box::new(Learned::with_agent(
            net.clone(),
            LbAgent::with_tau_start(&scenario.limits, st.cfg.lb_taus),
        )?),
        _ => Box::new(Learned::with_agent(
            net.clone(),
            MfAgent::new(&scenario.mf_limits),
        )?),
    };
    let t = &scenario.task;
    let mut results: Vec<EpisodeResult> = Vec::with_capacity(specs.len());
    for spec in specs {
        results.push(eval::run_episode(
            backend,
            policy.as_mut(),
            spec,
            scenario,
            t.eval_d_reached_m,
            t.eval_max_steps,
            false,
        )?);
    }
    let s = eval::summarize(controller.name(), &results);
    Ok(EvalRow {
        step: st.step,
        episode: st.episodes,
        success: s.success_rate_pct / 100.0,
        mean_steps: s.mean_steps,
        mean_reward: s.mean_total_reward,
    })
}

fn checkpoint(
    out: &Path,
    st: &mut TrainState,
    sac: &Sac,
    replay: &Replay,
    cfg: &TrainConfig,
) -> Result<()> {
    let name = format!("ckpt-{:09}", st.step);
    let dir = out.join(&name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    sac.save(&dir.join("agent.safetensors"))?;
    st.with_replay = cfg.checkpoint_replay;
    if st.with_replay {
        replay.save(&dir.join("replay.bin"))?;
    }
    write_atomic(
        &dir.join("state.json"),
        serde_json::to_string(st)?.as_bytes(),
    )?;
    let ptr = Pointer {
        dir: name.clone(),
        step: st.step,
    };
    write_atomic(
        &out.join("checkpoint.json"),
        serde_json::to_string_pretty(&ptr)?.as_bytes(),
    )?;
    // Older checkpoints go once the new one is published.
    if let Ok(entries) = std::fs::read_dir(out) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("ckpt-") && n != name {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    tracing::info!(step = st.step, dir = %dir.display(), "checkpoint");
    Ok(())
}

/// A checkpoint's `state.json`. Settings added since a run was saved take the value that reproduces
/// how that run trained, not today's default: `sac.unit_actions` is off for runs saved before it
/// existed.
fn read_state(path: &Path) -> Result<TrainState> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut v: serde_json::Value =
        serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    legacy_settings(&mut v);
    serde_json::from_value(v).with_context(|| format!("parsing {}", path.display()))
}

/// Fills in, on a stored `state.json`, the settings its run trained with before they existed.
fn legacy_settings(state: &mut serde_json::Value) {
    if let Some(sac) = state
        .pointer_mut("/cfg/sac")
        .and_then(serde_json::Value::as_object_mut)
    {
        sac.entry("unit_actions")
            .or_insert(serde_json::Value::Bool(false));
    }
}

/// `gustpilot export`: the policy file of a run's last checkpoint (or its best periodic
/// evaluation) at `dest`.
///
/// # Errors
/// On a missing or broken run folder.
pub fn export(run: &Path, best: bool, dest: &Path) -> Result<PolicyNet> {
    let net = if best {
        let p = run.join("best.safetensors");
        PolicyNet::load(&p).with_context(|| format!("loading {}", p.display()))?
    } else {
        let pointer_path = run.join("checkpoint.json");
        let p: Pointer =
            serde_json::from_slice(&std::fs::read(&pointer_path).with_context(|| {
                format!("reading {} (is this a run folder?)", pointer_path.display())
            })?)
            .with_context(|| format!("parsing {}", pointer_path.display()))?;
        let dir = run.join(&p.dir);
        let st = read_state(&dir.join("state.json"))?;
        // The run's figure, redrawn with the current code and caption.
        if let Err(e) = plot_run(run, &run_caption(&st)) {
            tracing::warn!("training curve: {e:#}");
        }
        let scenario = Scenario {
            limits: st.limits.clone(),
            mf_limits: st.limits.clone(),
            ..Scenario::paper_literal()
        };
        let agent = make_agent(st.controller, &scenario, st.cfg.lb_taus)?;
        let (low, high) = agent.action_bounds();
        let mut sac = Sac::new(6 * agent.obs_dim(), &low, &high, st.cfg.sac.clone())?;
        sac.load(&dir.join("agent.safetensors"))?;
        export_policy(&sac, st.controller, &st.norm, &run_metadata(&st))?
    };
    if let Some(parent) = dest.parent() {
        std::fs::create_dir_all(parent)?;
    }
    net.save(dest)
        .with_context(|| format!("writing {}", dest.display()))?;
    Ok(net)
}

/// How long to wait for a lockstep vehicle to answer.
pub const LINK_TIMEOUT: Duration = Duration::from_secs(10);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_saved_before_unit_actions_resume_without_them() {
        let mut old = serde_json::json!({"cfg": {"sac": {"alpha": 0.2}}});
        legacy_settings(&mut old);
        assert_eq!(old["cfg"]["sac"]["unit_actions"], false);
        let mut new = serde_json::json!({"cfg": {"sac": {"unit_actions": true}}});
        legacy_settings(&mut new);
        assert_eq!(new["cfg"]["sac"]["unit_actions"], true);
        // New runs default to the unit box.
        assert!(TrainConfig::default().sac.unit_actions);
    }

    #[test]
    fn the_example_file_is_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/train.example.toml");
        assert_eq!(TrainConfig::load(&path).unwrap(), TrainConfig::default());
    }

    #[test]
    fn moving_mean_of_a_window() {
        let m = moving_mean(&[1.0, 2.0, 3.0, 4.0], 2);
        assert_eq!(m, vec![1.0, 1.5, 2.5, 3.5]);
    }

    #[test]
    fn truncating_a_csv_drops_later_and_torn_rows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.csv");
        std::fs::write(&p, "step,v\n10,a\n20,b\n30,c\n40,d").unwrap();
        truncate_csv(&p, 0, 20).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,v\n10,a\n20,b\n");
    }

    #[test]
    fn a_broken_config_names_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.toml");
        std::fs::write(&p, "steps = 10\n[sac]\nbatch = 1\n").unwrap();
        let e = format!("{:#}", TrainConfig::load(&p).unwrap_err());
        assert!(e.contains("sac.batch"), "{e}");
        std::fs::write(&p, "stepz = 10\n").unwrap();
        let e = format!("{:#}", TrainConfig::load(&p).unwrap_err());
        assert!(e.contains("stepz"), "{e}");
    }
}
