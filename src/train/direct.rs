//! `gustpilot train --controller direct`: the `direct` controller's own recipe, built to train in
//! minutes on two cores.
//!
//! What differs from the paper's recipe ([`super::train`]):
//! - **many vehicles as one batch**: `num_envs` in-process vehicles ([`VecTaskEnv`], the batch the
//!   Python vector env steps), one policy forward pass for all of them per step;
//! - **updates every k env steps**: `updates_per_env_step` SAC updates per env step (a fraction:
//!   the default 1/16 is one update per 16 transitions), not one per step;
//! - **an asymmetric critic**: the critics see the actor's observation and the privileged state
//!   ([`crate::task::privileged_state`]: the wind velocity and force at the vehicle, the unclipped
//!   error, the altitude), which the actor never sees;
//! - **small networks**, SAC v2 (automatic temperature), hand-scaled observations (no running
//!   statistics: the policy file's standardisation is the identity), rewards scaled by
//!   `reward_scale`;
//! - **targets where the evaluation flies**: by default the evaluation area (20-50 m) with the
//!   training run's own episode streams; the reach radius follows a curriculum over the run's steps.
//!
//! The held-out curve: every `eval_every` env steps the policy of the moment flies `eval_episodes`
//! episodes of the evaluation area drawn with `eval_seed` (by default the scenario's
//! `[baselines] search_seed`, never the evaluation's own seed), at the evaluation's radius and
//! step limit, and `curve.csv` gets a row (training seconds, env steps, updates, success). The
//! best of them is `best.safetensors`; the last policy `policy.safetensors`.
//!
//! Reproducible: the same config and seed give the same run bit for bit when the torch thread count
//! is the same and no `max_minutes` cut ends it (the env batch is the same at any thread count).

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::error::{Result, TrainError, io};
use super::write_policy;
use crate::agent::random::uniform_index;
use crate::agent::{Batch, Replay, Sac, SacConfig, Standardizer, Variant};
use crate::env::InProcess;
use crate::eval::{self, EpisodeResult};
use crate::gym::{Area, AutoReset, GymOptions, GymTask, VecTaskEnv};
use crate::policy::net::PolicyNet;
use crate::policy::{ControllerChoice, DecisionHold, Direct, Policy};
use crate::scenario::Scenario;
use crate::task::{Curriculum, DIRECT_PRIVILEGED, EpisodeSpec, episode_set};

/// The `direct` recipe's settings (TOML-ready: every field optional, `config/direct.example.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DirectConfig {
    /// Environment steps in all (every vehicle's steps counted); the curriculum scales with it.
    pub steps: u64,
    /// Stop early so that the whole run, held-out evaluations included, takes at most this many
    /// minutes of wall time (0: no limit). A run cut by it is not bit-for-bit reproducible.
    pub max_minutes: f64,
    /// Seed of the run: networks, exploration, episode streams, batches.
    pub seed: u64,
    /// Torch threads.
    pub threads: usize,
    /// Vehicles stepped as one batch.
    pub num_envs: usize,
    /// SAC updates per environment step (0.0625: one update per 16 transitions).
    pub updates_per_env_step: f64,
    /// Rewards are multiplied by this before they are stored.
    pub reward_scale: f64,
    /// Where training targets come from: `eval` (20-50 m, the evaluation's distances) or `train`.
    pub area: String,
    /// Step limit of a training episode (default: the evaluation's 1000).
    pub max_steps: Option<u32>,
    /// The reach-radius curriculum over the run's steps.
    pub curriculum: Curriculum,
    /// The critics see the privileged state too.
    pub asymmetric: bool,
    /// Env steps between held-out evaluations (and at the end).
    pub eval_every: u64,
    /// Episodes of a held-out evaluation.
    pub eval_episodes: usize,
    /// Seed of the held-out episodes (default: the scenario's `[baselines] search_seed`); never the
    /// evaluation's own seed.
    pub eval_seed: Option<u64>,
    /// SAC (default here: v2, 64 x 64, lr 1e-3, no CER).
    pub sac: SacConfig,
}

impl Default for DirectConfig {
    fn default() -> Self {
        Self {
            steps: 2_500_000,
            max_minutes: 15.0,
            seed: 0,
            threads: 2,
            num_envs: 32,
            updates_per_env_step: 0.0625,
            reward_scale: 0.01,
            area: "eval".into(),
            max_steps: None,
            curriculum: Curriculum::stages(&[(0.0, 2.0), (0.15, 1.0)]),
            asymmetric: true,
            eval_every: 100_000,
            eval_episodes: 100,
            eval_seed: None,
            sac: SacConfig {
                variant: Variant::V2,
                hidden: vec![64, 64],
                lr: 1e-3,
                batch: 256,
                replay_capacity: 1_000_000,
                initial_random_steps: 20_000,
                cer: false,
                ..SacConfig::default()
            },
        }
    }
}

impl DirectConfig {
    /// Reads a TOML file (every field optional).
    ///
    /// # Errors
    /// If the file cannot be read or parsed, naming it.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(io(format!("reading {}", path.display())))?;
        toml::from_str(&text).map_err(|error| TrainError::Toml {
            path: path.to_path_buf(),
            error,
        })
    }

    /// Checks the values a run cannot work without.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the bad field.
    pub fn validate(&self, scenario: &Scenario) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(m));
        self.sac.validate().map_err(TrainError::Config)?;
        self.curriculum.validate()?;
        if self.steps == 0 || self.num_envs == 0 || self.eval_every == 0 {
            return bad("steps, num_envs and eval_every must be at least 1".into());
        }
        if !(self.updates_per_env_step.is_finite() && self.updates_per_env_step > 0.0) {
            return bad(format!(
                "updates_per_env_step = {}: must be finite and > 0",
                self.updates_per_env_step
            ));
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad(format!(
                "reward_scale = {}: must be finite and > 0",
                self.reward_scale
            ));
        }
        if !(self.max_minutes.is_finite() && self.max_minutes >= 0.0) {
            return bad(format!("max_minutes = {}: must be >= 0", self.max_minutes));
        }
        self.area()?;
        if self.held_out_seed(scenario) == scenario.eval_seed {
            return bad(format!(
                "eval_seed = {} is the evaluation's own seed: choose settings on other episodes",
                scenario.eval_seed
            ));
        }
        Ok(())
    }

    fn area(&self) -> Result<Area> {
        self.area
            .parse()
            .map_err(|e: crate::gym::GymError| TrainError::Config(format!("area: {e}")))
    }

    /// The held-out episodes' seed.
    pub fn held_out_seed(&self, scenario: &Scenario) -> u64 {
        self.eval_seed.unwrap_or(scenario.baselines.search_seed)
    }
}

/// One row of `curve.csv`: a held-out evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Seconds since the run started (wall time, evaluations included), at this evaluation's start.
    pub wall_s: f64,
    /// Seconds of training so far (wall time, the evaluations' own time excluded).
    pub train_s: f64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// SAC updates so far.
    pub updates: u64,
    /// Held-out success rate, %.
    pub success_pct: f64,
    /// Held-out mean episode reward.
    pub mean_reward: f64,
}

/// What a finished run reports (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct DirectSummary {
    /// Environment steps in all.
    pub env_steps: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// SAC updates in all.
    pub updates: u64,
    /// Seconds of training (evaluations excluded).
    pub train_s: f64,
    /// Seconds of the whole run (evaluations included).
    pub wall_s: f64,
    /// Seconds in SAC updates.
    pub update_s: f64,
    /// Environment steps per second of training.
    pub env_steps_per_s: f64,
    /// Updates per second spent updating.
    pub updates_per_s: f64,
    /// The best held-out success, %, and where it was.
    pub best: Option<CurvePoint>,
    /// The held-out success of `pid-best` on the same episodes, %.
    pub pid_best_pct: f64,
    /// Stopped by `max_minutes` before `steps`.
    pub cut_by_time: bool,
    /// The machine.
    pub machine: String,
}

/// The held-out episodes and the vehicle they are flown on.
struct HeldOut {
    backend: InProcess,
    specs: Vec<EpisodeSpec>,
}

impl HeldOut {
    fn new(scenario: &Scenario, cfg: &DirectConfig) -> Result<Self> {
        Ok(Self {
            backend: InProcess::new(scenario)?,
            specs: episode_set(
                cfg.held_out_seed(scenario),
                cfg.eval_episodes,
                &scenario.task.evaluation_area,
            ),
        })
    }

    /// Success rate (%) and mean reward of `policy` on the held-out episodes.
    fn fly(&mut self, policy: &mut dyn Policy, scenario: &Scenario) -> Result<(f64, f64)> {
        let t = &scenario.task;
        let mut results: Vec<EpisodeResult> = Vec::with_capacity(self.specs.len());
        for spec in &self.specs {
            results.push(eval::run_episode(
                &mut self.backend,
                policy,
                spec,
                scenario,
                t.eval_d_reached_m,
                t.eval_max_steps,
                false,
            )?);
        }
        let s = eval::summarize(policy.name(), &results);
        Ok((s.success_rate_pct, s.mean_total_reward))
    }
}

/// The run's episode streams: env `i` of seed `s` draws from its own ChaCha8 stream, far from the
/// small seeds evaluation sets use.
fn env_seed(seed: u64, i: usize) -> u64 {
    0x6469_7265_6374_0000 ^ (seed << 16) ^ i as u64
}

/// The policy of the moment as a policy file (identity standardisation: the observation is scaled
/// by hand).
fn export(sac: &Sac, obs_dim: usize, meta: &[(&str, String)]) -> Result<PolicyNet> {
    let metadata = meta
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    sac.export(
        ControllerChoice::Direct,
        &vec![0.0; obs_dim],
        &vec![1.0; obs_dim],
        metadata,
    )
    .map_err(TrainError::Export)
}

/// Trains a `direct` policy into `out` (see the module docs).
///
/// # Errors
/// A bad config, a file that cannot be written, the vehicle's or libtorch's errors.
pub fn train_direct(
    scenario: &Scenario,
    scenario_name: &str,
    cfg: &DirectConfig,
    out: &Path,
    quiet: bool,
) -> Result<DirectSummary> {
    cfg.validate(scenario)?;
    std::fs::create_dir_all(out).map_err(io(format!("creating {}", out.display())))?;
    let config_json = serde_json::to_vec_pretty(cfg).map_err(|error| TrainError::Json {
        what: "encoding config.json".into(),
        error,
    })?;
    crate::util::fs::write_atomic(&out.join("config.json"), &config_json)?;
    tch::set_num_threads(cfg.threads as i32);
    tch::manual_seed(cfg.seed as i64);

    let area = cfg.area()?;
    let d0 = cfg.curriculum.d_reached(0, cfg.steps);
    let opts = GymOptions {
        task: GymTask::Direct,
        area,
        d_reached_m: Some(d0),
        max_steps: Some(cfg.max_steps.unwrap_or(scenario.task.eval_max_steps)),
    };
    let n = cfg.num_envs;
    let mut venv = VecTaskEnv::in_process(scenario, &opts, n, AutoReset::NextStep, 1)?;
    let seeds: Vec<Option<u64>> = (0..n).map(|i| Some(env_seed(cfg.seed, i))).collect();
    let obs_dim = venv.obs_dim();
    let act_dim = venv.act_dim();
    let priv_dim = if cfg.asymmetric { DIRECT_PRIVILEGED } else { 0 };
    let state_dim = obs_dim + priv_dim;
    let (low, high) = {
        let (l, h) = venv.envs()[0].action_bounds();
        (
            l.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            h.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        )
    };
    let mut sac = Sac::asymmetric(obs_dim, priv_dim, &low, &high, cfg.sac.clone())?;
    let mut replay = Replay::new(cfg.sac.replay_capacity, state_dim, act_dim);
    let identity = Standardizer::identity(state_dim);
    let mut batch = Batch::zeros(cfg.sac.batch, state_dim, act_dim);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5ac);

    let mut held_out = HeldOut::new(scenario, cfg)?;
    let pid_best_pct = {
        let mut pid = crate::policy::build(ControllerChoice::PidBest, None, scenario)?;
        held_out.fly(pid.as_mut(), scenario)?.0
    };
    let meta = |steps: u64| {
        vec![
            ("steps", steps.to_string()),
            ("seed", cfg.seed.to_string()),
            ("recipe", "direct".to_owned()),
            ("scenario", scenario_name.to_owned()),
            (
                "trainer",
                format!("gustpilot {}", env!("CARGO_PKG_VERSION")),
            ),
            (DecisionHold::METADATA_KEY, "1".to_owned()),
        ]
    };

    // The current state of every env: the actor's observation, then the privileged state.
    let mut state = vec![0f32; n * state_dim];
    let write_state = |venv: &VecTaskEnv, obs: &[f64], state: &mut [f32]| {
        for (i, row) in state.chunks_mut(state_dim).enumerate() {
            for (d, s) in row[..obs_dim].iter_mut().zip(&obs[i * obs_dim..]) {
                *d = *s as f32;
            }
            if priv_dim > 0 {
                let p = venv.envs()[i].privileged();
                for (d, s) in row[obs_dim..].iter_mut().zip(&p) {
                    *d = *s as f32;
                }
            }
        }
    };
    let first = venv.reset(Some(&seeds), None)?.obs.clone();
    write_state(&venv, &first, &mut state);
    let mut next_state = state.clone();
    let mut actor_obs = vec![0f32; n * obs_dim];
    let mut actions = vec![0f64; n * act_dim];

    let mut curve: Vec<CurvePoint> = Vec::new();
    let mut best: Option<CurvePoint> = None;
    let (mut steps, mut updates, mut episodes) = (0u64, 0u64, 0u64);
    let mut credit = 0.0f64;
    let (mut update_s, mut eval_s) = (0.0f64, 0.0f64);
    let mut next_eval = cfg.eval_every;
    let mut d_now = d0;
    let started = Instant::now();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.steps)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps {per_sec} {msg}",
        )
        .map_err(|e| TrainError::Config(e.to_string()))?,
    );
    let mut cut_by_time = false;
    // The last evaluation's duration: the time cut keeps room for one more.
    let mut last_eval_s = 0.0f64;
    loop {
        let wall_s = started.elapsed().as_secs_f64();
        let train_s = wall_s - eval_s;
        if steps >= next_eval || steps >= cfg.steps {
            let t0 = Instant::now();
            let net = export(&sac, obs_dim, &meta(steps))?;
            let mut policy = Direct::new(net.clone(), &scenario.limits, &scenario.task.reward)?;
            let (success_pct, mean_reward) = held_out.fly(&mut policy, scenario)?;
            let p = CurvePoint {
                wall_s,
                train_s,
                env_steps: steps,
                updates,
                success_pct,
                mean_reward,
            };
            tracing::info!(
                steps,
                updates,
                train_s = format!("{train_s:.0}"),
                success_pct,
                pid_best_pct,
                "held-out evaluation"
            );
            bar.set_message(format!(
                "held-out {success_pct:.1} % (pid-best {pid_best_pct:.1} %)"
            ));
            curve.push(p);
            write_curve(out, &curve, pid_best_pct, scenario_name)?;
            write_policy(&net, &out.join("policy.safetensors"))?;
            if best.is_none_or(|b| p.success_pct > b.success_pct) {
                best = Some(p);
                write_policy(&net, &out.join("best.safetensors"))?;
            }
            next_eval = steps + cfg.eval_every;
            last_eval_s = t0.elapsed().as_secs_f64();
            eval_s += last_eval_s;
            if steps >= cfg.steps {
                break;
            }
        }
        if cfg.max_minutes > 0.0 && wall_s + 1.5 * last_eval_s > cfg.max_minutes * 60.0 {
            cut_by_time = true;
            // One last evaluation of where it stopped.
            next_eval = steps;
            if curve.last().is_some_and(|p| p.env_steps == steps) {
                break;
            }
            continue;
        }
        // The curriculum's radius for the next steps.
        let d = cfg.curriculum.d_reached(steps, cfg.steps);
        if d != d_now {
            venv.set_d_reached(d)?;
            d_now = d;
        }
        // Act: uniformly at random at first, then the policy's sample, for every env at once.
        if steps < cfg.sac.initial_random_steps {
            for (j, a) in actions.iter_mut().enumerate() {
                let k = j % act_dim;
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                *a = f64::from(low[k]) + u * f64::from(high[k] - low[k]);
            }
        } else {
            for (i, row) in actor_obs.chunks_mut(obs_dim).enumerate() {
                row.copy_from_slice(&state[i * state_dim..i * state_dim + obs_dim]);
            }
            let a = sac.act_batch(&actor_obs, n, &mut rng);
            for (d, s) in actions.iter_mut().zip(&a) {
                *d = f64::from(*s);
            }
        }
        let step = venv.step(&actions)?;
        let (obs, reward, terminated, outcome, was_reset) = (
            step.obs.clone(),
            step.reward.clone(),
            step.terminated.clone(),
            step.outcome.clone(),
            step.was_reset.clone(),
        );
        write_state(&venv, &obs, &mut next_state);
        let a32: Vec<f32> = actions.iter().map(|&v| v as f32).collect();
        for i in 0..n {
            if was_reset[i] {
                continue;
            }
            let (s, s2) = (
                &state[i * state_dim..(i + 1) * state_dim],
                &next_state[i * state_dim..(i + 1) * state_dim],
            );
            replay.push(
                s,
                &a32[i * act_dim..(i + 1) * act_dim],
                (reward[i] * cfg.reward_scale) as f32,
                s2,
                terminated[i],
            );
            steps += 1;
            if outcome[i].is_done() {
                episodes += 1;
            }
        }
        std::mem::swap(&mut state, &mut next_state);
        bar.set_position(steps.min(cfg.steps));
        // Learn: `updates_per_env_step` updates per transition, once the random phase is over.
        if steps >= cfg.sac.initial_random_steps && replay.len() >= cfg.sac.batch {
            credit += cfg.updates_per_env_step * n as f64;
            let t0 = Instant::now();
            while credit >= 1.0 {
                let idx = replay
                    .sample_indices(cfg.sac.batch, cfg.sac.cer, |k| uniform_index(&mut rng, k));
                replay.batch_into(&idx, &identity, &mut batch);
                sac.update(&batch, &mut rng);
                updates += 1;
                credit -= 1.0;
            }
            update_s += t0.elapsed().as_secs_f64();
        }
    }
    bar.finish_and_clear();
    let train_s = curve.last().map_or(0.0, |p| p.train_s);
    let summary = DirectSummary {
        wall_s: started.elapsed().as_secs_f64(),
        env_steps: steps,
        episodes,
        updates,
        train_s,
        update_s,
        env_steps_per_s: steps as f64 / train_s.max(1e-9),
        updates_per_s: updates as f64 / update_s.max(1e-9),
        best,
        pid_best_pct,
        cut_by_time,
        machine: crate::util::machine::machine(),
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|error| TrainError::Json {
        what: "encoding summary.json".into(),
        error,
    })?;
    crate::util::fs::write_atomic(&out.join("summary.json"), &json)?;
    Ok(summary)
}

/// `curve.csv` and `curve.svg` of the held-out evaluations so far.
fn write_curve(out: &Path, curve: &[CurvePoint], pid_best_pct: f64, scenario: &str) -> Result<()> {
    let mut csv = String::from("wall_s,train_s,env_steps,updates,success_pct,mean_reward\n");
    for p in curve {
        csv.push_str(&format!(
            "{:.1},{:.1},{},{},{:.2},{:.2}\n",
            p.wall_s, p.train_s, p.env_steps, p.updates, p.success_pct, p.mean_reward
        ));
    }
    crate::util::fs::write_atomic(&out.join("curve.csv"), csv.as_bytes())?;
    let series: Vec<(f64, f64)> = curve
        .iter()
        .map(|p| (p.wall_s / 60.0, p.success_pct))
        .collect();
    crate::plot::wall_time_curve_svg(
        &out.join("curve.svg"),
        &[("direct".to_owned(), series)],
        Some(("pid-best", pid_best_pct)),
        &format!(
            "direct, {scenario}: held-out success vs minutes of training ({})",
            crate::util::machine::machine()
        ),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_file_is_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/direct.example.toml");
        assert_eq!(DirectConfig::load(&path).unwrap(), DirectConfig::default());
    }

    #[test]
    fn the_episode_streams_are_the_runs_own() {
        let seeds: std::collections::HashSet<u64> = (0..3)
            .flat_map(|s| (0..64).map(move |i| env_seed(s, i)))
            .collect();
        assert_eq!(seeds.len(), 3 * 64);
        assert!(
            seeds.iter().all(|&s| s > 1 << 40),
            "far from evaluation seeds"
        );
    }
}
