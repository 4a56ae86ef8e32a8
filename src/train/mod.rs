//! `gustpilot train`: SAC on the paper's task, in process or through the lockstep vehicle.
//!
//! The loop reads like the paper's protocol: an episode starts at the mission origin (3 m up) with a
//! target drawn from the training area and its own gust seed, runs until success, failure or 300
//! steps, and every environment step stores one transition and makes one SAC update (after the
//! initial random exploration). The reach radius follows the config's curriculum (by default
//! 3 -> 2 -> 1 m at 25 % and 50 % of the run). Observation statistics are running (Welford) over every state seen; the replay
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

/// `return Err(TrainError::Refused(format!(...)))`: a run folder or controller this run cannot use.
macro_rules! refuse {
    ($($t:tt)*) => {
        return Err($crate::train::TrainError::Refused(format!($($t)*)))
    };
}

mod config;
mod direct;
mod error;
mod logs;
mod periodic;
mod run_dir;
mod warm_start;

pub use config::{TrainConfig, TrainOptions};
pub use direct::{CurvePoint, DirectConfig, DirectSummary, train_direct};
pub use error::TrainError;
pub use logs::{EpisodeRow, EvalRow, LossSums, moving_mean, plot_run};
pub use run_dir::TrainState;
pub use warm_start::{Teacher, WarmStart};

use std::path::Path;
use std::time::{Duration, Instant};

use error::{Result, io};
use indicatif::{ProgressBar, ProgressStyle};
use rand_core::Rng;
use serde::Serialize;

use crate::agent::random::uniform_index;
use crate::agent::{Batch, Losses, Replay, Sac, Standardizer};
use crate::env::{Backend, Env, Rules, Step};
use crate::policy::net::PolicyNet;
use crate::policy::{Agent, ControllerChoice, DecisionHold, LbAgent, MfAgent, TauStart};
use crate::scenario::Scenario;
use crate::task::{self, RunningNorm, VehicleObs, sample_target};
use logs::{Csv, EPISODES_HEADER, EVAL_HEADER, Recent, read_episodes, run_caption};
use periodic::PeriodicEval;
use run_dir::{Pointer, read_state};

fn make_agent(
    c: ControllerChoice,
    scenario: &Scenario,
    lb_taus: TauStart,
) -> Result<Box<dyn Agent>> {
    Ok(match c {
        ControllerChoice::Lb => Box::new(LbAgent::with_tau_start(&scenario.limits, lb_taus)),
        ControllerChoice::Mf if lb_taus != TauStart::Nominal => {
            refuse!(
                "lb_taus = \"{}\" is for the LB controller only",
                lb_taus.name()
            )
        }
        ControllerChoice::Mf => Box::new(MfAgent::new(&scenario.mf_limits)),
        c => refuse!(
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
        refuse!(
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
    sac.export(kind, &mean, &var, metadata)
        .map_err(TrainError::Export)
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
    meta.push((
        DecisionHold::METADATA_KEY,
        st.cfg.decision_steps.to_string(),
    ));
    meta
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

/// The backend a run flies: in process, or a lockstep vehicle process reached over MAVLink.
pub type BackendFactory<'a> = dyn FnMut() -> Result<Box<dyn Backend>> + 'a;

/// Runs (or resumes) a training run: one episode after another until the step budget (or
/// `stop_after`, or a stop request) is spent, every environment step stored and followed by one SAC
/// update, a periodic evaluation and a checkpoint at the episode boundaries they fall due at.
///
/// # Errors
/// On a broken run folder or checkpoint, a failed link, or a file that cannot be written.
pub fn train(opts: &TrainOptions, make_backend: &mut BackendFactory<'_>) -> Result<TrainSummary> {
    let out = &opts.out;
    std::fs::create_dir_all(out).map_err(io(format!("creating {}", out.display())))?;
    let pointer_path = out.join("checkpoint.json");
    let task_cfg = &opts.scenario.task;
    let mut agent = make_agent(opts.controller, &opts.scenario, opts.cfg.lb_taus)?;
    if opts.cfg.warm_start.active() && opts.controller != ControllerChoice::Lb {
        refuse!("warm_start.teacher = \"lb-script\" is for the LB controller only");
    }
    let (low, high) = agent.action_bounds();
    let obs_dim = 6 * agent.obs_dim();
    let (mut st, mut sac, mut replay) = if opts.resume && pointer_path.exists() {
        run_dir::resume(opts, &pointer_path, obs_dim, &low, &high)?
    } else {
        run_dir::start(opts, &pointer_path, obs_dim, &low, &high)?
    };
    let cfg = st.cfg.clone();
    // A resumed run keeps its own tau start, and its taus where they were.
    if cfg.lb_taus != opts.cfg.lb_taus {
        agent = make_agent(opts.controller, &opts.scenario, cfg.lb_taus)?;
    }
    if let Some(taus) = &st.carried {
        agent.restore_carried(taus).map_err(TrainError::Carried)?;
    }
    // The warm start's target poles, for a run that has one (its own settings, as resumed).
    let teacher = if cfg.warm_start.active() {
        Some(warm_start::teacher_target(&opts.scenario)?)
    } else {
        None
    };
    run_dir::write_config(opts, &cfg)?;
    let mut logs = Logs::open(out)?;
    let mut env = Env::new(
        make_backend()?,
        Rules {
            d_reached: cfg.curriculum.d_reached(st.step, cfg.steps),
            max_steps: task_cfg.train_max_steps,
            reward: task_cfg.reward,
        },
    );
    let mut periodic = PeriodicEval::new(&st, &opts.scenario);
    let bar = progress_bar(opts.progress, cfg.steps, st.step);
    let started = Instant::now();
    let mut last_wall = started;
    let mut timing = Timing::default();
    let start_step = st.step;
    let stop_at = opts
        .stop_after
        .map_or(cfg.steps, |n| (st.step + n).min(cfg.steps));
    let mut buf = StepBuffers::new(obs_dim, low.len());
    let mut batch = Batch::zeros(cfg.sac.batch, obs_dim, low.len());

    while st.step < stop_at {
        // One episode: a target from the training area, its own gusts, the curriculum's radius.
        let target = sample_target(&mut st.env_rng, &task_cfg.training_area);
        let gust_seed = st.env_rng.next_u64();
        let d_reached = cfg.curriculum.d_reached(st.step, cfg.steps);
        env.set_rules(Rules {
            d_reached,
            ..*env.rules()
        });
        let mut obs = env.reset(task_cfg.start(), target, gust_seed)?;
        agent.reset(&obs, target);
        agent.state().write_state(&mut buf.s);
        while !env.episode().outcome.is_done() {
            let Decision { step, steps, std } = rollout_step(
                &mut env,
                agent.as_mut(),
                &mut st,
                &sac,
                &mut replay,
                &mut buf,
                (&low, &high),
                (&obs, target, task_cfg.agent_dt_s),
                teacher.as_ref(),
            )?;
            // The teacher's last step is inside the decision just flown.
            let ws_steps = cfg.warm_start.steps;
            if cfg.warm_start.active() && st.step >= ws_steps && st.step - steps < ws_steps {
                warm_start::pretrain(out, &mut st, &mut sac, &replay, &std, &mut batch, &mut logs)?;
            }
            if let Some(l) = update(&mut st, &mut sac, &replay, &std, &mut batch, &mut timing) {
                logs.record_update(&mut st, &l)?;
            }
            bar.set_position(st.step);
            obs = step.obs;
            std::mem::swap(&mut buf.s, &mut buf.s2);
        }
        let outcome = env.episode().outcome;
        st.episodes += 1;
        agent.end_episode(outcome);
        logs.record_episode(&st, env.episode(), d_reached)?;
        bar.set_message(logs.message(st.episodes, d_reached));
        periodic.run_if_due(opts, &mut st, &sac, &mut logs.eval)?;
        let interrupted = opts
            .stop
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        if interrupted {
            tracing::warn!(step = st.step, "stopping on request: writing a checkpoint");
        }
        if st.step >= st.next_checkpoint || st.step >= stop_at || interrupted {
            st.wall_s += last_wall.elapsed().as_secs_f64();
            last_wall = Instant::now();
            st.carried = agent.carried();
            save(opts, &mut st, &sac, &replay)?;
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
        recent_success: Recent::mean(&logs.recent.success),
        recent_reward: Recent::mean(&logs.recent.rewards),
        steps_per_s: (st.step - start_step) as f64 / secs,
        finished: st.step >= cfg.steps,
        batch_s: timing.batch_s,
        update_s: timing.update_s,
        wall_s: secs,
    })
}

/// The loop's buffers: the stacked state before and after a step, the standardised state, the
/// action (no allocation per step beyond the replay's conversions).
struct StepBuffers {
    s: Vec<f64>,
    s2: Vec<f64>,
    s_norm: Vec<f32>,
    action: Vec<f64>,
}

impl StepBuffers {
    fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            s: vec![0.0; obs_dim],
            s2: vec![0.0; obs_dim],
            s_norm: Vec::with_capacity(obs_dim),
            action: vec![0.0; act_dim],
        }
    }
}

/// Seconds gathering batches and in SAC updates (this invocation).
#[derive(Default)]
struct Timing {
    batch_s: f64,
    update_s: f64,
}

/// One decision: the statistics take in the state; the action is the teacher's during a
/// warm start, uniform in the bounds during the initial exploration, else SAC's sample on the
/// standardised state; the agent applies it for `decision_steps` environment steps (fewer when the
/// episode ends first: [`DecisionHold`]), which the Env steps and scores; the transition goes into
/// the replay with the discounted sum of their rewards (terminal only on success or failure, never
/// on truncation). Returns the last step, the number of steps flown and the statistics of the
/// decision (the update's batch uses them).
#[allow(clippy::too_many_arguments)]
fn rollout_step(
    env: &mut Env<Box<dyn Backend>>,
    agent: &mut dyn Agent,
    st: &mut TrainState,
    sac: &Sac,
    replay: &mut Replay,
    buf: &mut StepBuffers,
    (low, high): (&[f32], &[f32]),
    (obs, target, dt): (&VehicleObs, [f64; 3], f64),
    teacher: Option<&[f64; 9]>,
) -> Result<Decision> {
    st.norm.update(&buf.s);
    // The statistics of this step, for the action and for the update's batch.
    let std = Standardizer::from_norm(&st.norm);
    let ws = st.cfg.warm_start;
    let teaching = teacher
        .filter(|_| st.step < ws.steps)
        .and_then(|t| Some((t, agent.current_taus()?)));
    if let Some((target, now)) = teaching {
        warm_start::teacher_action(&ws, target, &now, &mut st.learn_rng, &mut buf.action);
    } else if st.step < st.cfg.sac.initial_random_steps {
        for (a, (&lo, &hi)) in buf.action.iter_mut().zip(low.iter().zip(high)) {
            let u = (st.learn_rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            *a = f64::from(lo) + u * f64::from(hi - lo);
        }
    } else {
        buf.s_norm.clear();
        std.extend(&to_f32(&buf.s), &mut buf.s_norm);
        let a = sac.act(&buf.s_norm, &mut st.learn_rng);
        for (x, y) in buf.action.iter_mut().zip(&a) {
            *x = f64::from(*y);
        }
    }
    let gamma = st.cfg.sac.gamma;
    // This step decides; the hold says when the next one does.
    let mut hold = DecisionHold::new(st.cfg.decision_steps);
    hold.due();
    let mut obs = *obs;
    let (mut reward, mut discount, mut steps) = (0.0, 1.0, 0);
    let step = loop {
        let cmd = agent.apply(&buf.action, &obs, target, dt);
        let step = env.step(&cmd)?;
        st.step += 1;
        steps += 1;
        agent.observe(&step.obs, target);
        reward += discount * step.reward;
        discount *= gamma;
        if step.outcome.is_done() || hold.due() {
            break step;
        }
        obs = step.obs;
    };
    agent.state().write_state(&mut buf.s2);
    replay.push(
        &to_f32(&buf.s),
        &to_f32(&buf.action),
        reward as f32,
        &to_f32(&buf.s2),
        step.outcome.is_terminal(),
    );
    Ok(Decision { step, steps, std })
}

/// What one decision of the loop flew.
struct Decision {
    /// The last environment step.
    step: Step,
    /// Environment steps flown (at most `decision_steps`).
    steps: u64,
    /// The observation statistics of the decision.
    std: Standardizer,
}

/// One SAC update on a batch from the replay (with CER, gathered into `batch`, reused), once the
/// initial exploration is over and the replay holds a batch; `None` before.
fn update(
    st: &mut TrainState,
    sac: &mut Sac,
    replay: &Replay,
    std: &Standardizer,
    batch: &mut Batch,
    timing: &mut Timing,
) -> Option<Losses> {
    let c = &st.cfg.sac;
    let ws = &st.cfg.warm_start;
    let learning_starts = if ws.active() {
        c.initial_random_steps.max(ws.steps)
    } else {
        c.initial_random_steps
    };
    if !(st.step > learning_starts && replay.len() >= c.batch) {
        return None;
    }
    let idx = replay.sample_indices(c.batch, c.cer, |n| uniform_index(&mut st.learn_rng, n));
    let t0 = Instant::now();
    replay.batch_into(&idx, std, batch);
    let t1 = Instant::now();
    let l = sac.update(batch, &mut st.learn_rng);
    timing.batch_s += (t1 - t0).as_secs_f64();
    timing.update_s += t1.elapsed().as_secs_f64();
    st.updates += 1;
    Some(l)
}

/// A checkpoint, the policy file of the moment and the training curve.
fn save(opts: &TrainOptions, st: &mut TrainState, sac: &Sac, replay: &Replay) -> Result<()> {
    let out = &opts.out;
    while st.next_checkpoint <= st.step {
        st.next_checkpoint += st.cfg.checkpoint_every;
    }
    let cfg = st.cfg.clone();
    run_dir::checkpoint(out, st, sac, replay, &cfg)?;
    let net = export_policy(sac, opts.controller, &st.norm, &run_metadata(st))?;
    write_policy(&net, &out.join("policy.safetensors"))?;
    if let Err(e) = plot_run(out, &run_caption(st)) {
        tracing::warn!("training curve: {e:#}");
    }
    Ok(())
}

/// The progress bar (hidden with `show` false), at `pos` of `len` steps.
fn progress_bar(show: bool, len: u64, pos: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b.set_position(pos);
    b
}

/// The run's three CSV logs and the last 100 episodes (for the progress bar and the summary).
struct Logs {
    episodes: Csv,
    losses: Csv,
    eval: Csv,
    recent: Recent,
}

impl Logs {
    /// Opens (or creates) the logs of the run in `out`; the recent window from `episodes.csv`.
    fn open(out: &Path) -> Result<Self> {
        let mut recent = Recent {
            rewards: Default::default(),
            success: Default::default(),
        };
        for e in read_episodes(&out.join("episodes.csv")) {
            recent.push(e.reward, e.outcome == task::Outcome::Success);
        }
        Ok(Self {
            episodes: Csv::open(&out.join("episodes.csv"), EPISODES_HEADER)?,
            losses: Csv::open(&out.join("losses.csv"), &LossSums::header())?,
            eval: Csv::open(&out.join("eval.csv"), EVAL_HEADER)?,
            recent,
        })
    }

    /// Adds an update's losses to the row in progress; writes the row every `log_every` updates.
    fn record_update(&mut self, st: &mut TrainState, l: &Losses) -> Result<()> {
        st.loss_acc.add(l);
        st.loss_n += 1;
        if st.loss_n == st.cfg.log_every {
            self.losses
                .row(&st.loss_acc.row(st.step, st.updates, st.loss_n))?;
            st.loss_acc = LossSums::default();
            st.loss_n = 0;
        }
        Ok(())
    }

    /// One `episodes.csv` row for the episode just ended.
    fn record_episode(
        &mut self,
        st: &TrainState,
        ep: &crate::env::Episode,
        d_reached: f64,
    ) -> Result<()> {
        self.recent
            .push(ep.total_reward, ep.outcome == task::Outcome::Success);
        self.episodes.row(&format!(
            "{},{},{},{:.4},{},{},{:.4}",
            st.episodes, st.step, ep.steps, ep.total_reward, ep.outcome, d_reached, ep.distance_m
        ))
    }

    /// The progress bar's message.
    fn message(&self, episodes: u64, d_reached: f64) -> String {
        format!(
            "ep {episodes} | last 100: success {:.0}%, reward {:.0} | d_reached {d_reached} m",
            100.0 * Recent::mean(&self.recent.success),
            Recent::mean(&self.recent.rewards)
        )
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
        PolicyNet::load(&p).map_err(|error| TrainError::PolicyFile {
            what: "loading",
            path: p.clone(),
            error,
        })?
    } else {
        let pointer_path = run.join("checkpoint.json");
        let p: Pointer = serde_json::from_slice(&std::fs::read(&pointer_path).map_err(io(
            format!("reading {} (is this a run folder?)", pointer_path.display()),
        ))?)
        .map_err(error::json(format!("parsing {}", pointer_path.display())))?;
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
        let mut sac = Sac::new(6 * agent.obs_dim(), &low, &high, st.cfg.sac_per_decision())?;
        sac.load(&dir.join("agent.safetensors"))?;
        export_policy(&sac, st.controller, &st.norm, &run_metadata(&st))?
    };
    if let Some(parent) = dest.parent() {
        std::fs::create_dir_all(parent).map_err(io(format!("creating {}", parent.display())))?;
    }
    write_policy(&net, dest)?;
    Ok(net)
}

/// Writes a policy file (atomically), the error naming it.
fn write_policy(net: &PolicyNet, path: &Path) -> Result<()> {
    net.save(path).map_err(|error| TrainError::PolicyFile {
        what: "writing",
        path: path.to_owned(),
        error,
    })
}

/// How long to wait for a lockstep vehicle to answer.
pub const LINK_TIMEOUT: Duration = Duration::from_secs(10);

#[cfg(test)]
mod tests {
    use super::logs::truncate_csv;
    use super::run_dir::legacy_settings;
    use super::*;
    use crate::agent::SacConfig;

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
    fn a_decision_of_k_steps_discounts_its_bootstrap_by_gamma_to_the_k() {
        let mut cfg = TrainConfig::default();
        assert_eq!(
            cfg.sac_per_decision(),
            cfg.sac,
            "k = 1 is the per-step problem"
        );
        cfg.decision_steps = 10;
        let per = cfg.sac_per_decision();
        assert!(
            (per.gamma - 0.99f64.powi(10)).abs() < 1e-15,
            "{}",
            per.gamma
        );
        assert_eq!(
            SacConfig {
                gamma: cfg.sac.gamma,
                ..per
            },
            cfg.sac
        );
        cfg.decision_steps = 0;
        assert!(cfg.validate().is_err());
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
