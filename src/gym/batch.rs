//! Many vehicles stepped as one batch: [`VecTaskEnv`], the native vector env.
//!
//! The envs are independent (each its own vehicle and its own episode stream), so a batch step is the
//! same whatever the thread count: the pool only decides where each env runs.

use rayon::prelude::*;

use super::{GymError, GymOptions, TaskEnv};
use crate::scenario::Scenario;
use crate::task::Outcome;

/// What a sub-env does after its episode ends: Gymnasium 1.x's `AutoresetMode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutoReset {
    /// The step after the last one resets the env instead of stepping it (its action is ignored,
    /// its reward 0, neither terminated nor truncated): Gymnasium's default.
    #[default]
    NextStep,
    /// The step that ends an episode resets the env at once: the observation returned is the new
    /// episode's first, the last one goes to [`BatchStep::final_obs`] (Stable-Baselines3's way).
    SameStep,
}

impl AutoReset {
    /// Its Gymnasium name (`next_step`, `same_step`).
    pub fn name(self) -> &'static str {
        match self {
            AutoReset::NextStep => "next_step",
            AutoReset::SameStep => "same_step",
        }
    }
}

impl std::str::FromStr for AutoReset {
    type Err = GymError;
    fn from_str(s: &str) -> Result<Self, GymError> {
        [AutoReset::NextStep, AutoReset::SameStep]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| GymError::Unknown {
                what: "autoreset mode",
                value: s.to_owned(),
                expected: "next_step, same_step",
            })
    }
}

/// The arrays of one batch step, one row per env (observations row-major, `num_envs x obs_dim`).
#[derive(Debug, Clone, Default)]
pub struct BatchStep {
    /// The observations.
    pub obs: Vec<f64>,
    /// The rewards.
    pub reward: Vec<f64>,
    /// Success or failure.
    pub terminated: Vec<bool>,
    /// The step limit.
    pub truncated: Vec<bool>,
    /// How each env's episode stands after the step.
    pub outcome: Vec<Outcome>,
    /// Distance to the target, m.
    pub distance_m: Vec<f64>,
    /// [`AutoReset::SameStep`]: the last observation of each episode that ended on this step (other
    /// rows untouched); [`AutoReset::NextStep`]: unused.
    pub final_obs: Vec<f64>,
    /// [`AutoReset::NextStep`]: which envs were reset by this step instead of stepped.
    pub was_reset: Vec<bool>,
}

impl BatchStep {
    fn new(n: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![0.0; n * obs_dim],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            outcome: vec![Outcome::Running; n],
            distance_m: vec![0.0; n],
            final_obs: vec![0.0; n * obs_dim],
            was_reset: vec![false; n],
        }
    }
}

/// One env's row of a [`BatchStep`].
struct Row<'a> {
    obs: &'a mut [f64],
    final_obs: &'a mut [f64],
    reward: &'a mut f64,
    terminated: &'a mut bool,
    truncated: &'a mut bool,
    outcome: &'a mut Outcome,
    distance_m: &'a mut f64,
    was_reset: &'a mut bool,
}

/// `num_envs` vehicles on the task, stepped as one batch on a thread pool.
pub struct VecTaskEnv {
    envs: Vec<TaskEnv>,
    mode: AutoReset,
    pool: rayon::ThreadPool,
    out: BatchStep,
    obs_dim: usize,
    act_dim: usize,
}

impl VecTaskEnv {
    /// `num_envs` in-process vehicles of `scenario`, on `threads` worker threads (0: one per core).
    ///
    /// # Errors
    /// `num_envs = 0`; invalid options; the vehicle's.
    pub fn in_process(
        scenario: &Scenario,
        opts: &GymOptions,
        num_envs: usize,
        mode: AutoReset,
        threads: usize,
    ) -> Result<Self, GymError> {
        if num_envs == 0 {
            return Err(GymError::Invalid("num_envs = 0: must be at least 1".into()));
        }
        let envs = (0..num_envs)
            .map(|_| TaskEnv::in_process(scenario, opts))
            .collect::<Result<Vec<_>, _>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("gustpilot-vec-{i}"))
            .build()
            .map_err(|e| GymError::Invalid(format!("building the thread pool: {e}")))?;
        let (obs_dim, act_dim) = (envs[0].obs_dim(), envs[0].act_dim());
        Ok(Self {
            out: BatchStep::new(num_envs, obs_dim),
            envs,
            mode,
            pool,
            obs_dim,
            act_dim,
        })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Length of one observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Length of one action.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The autoreset mode.
    pub fn mode(&self) -> AutoReset {
        self.mode
    }

    /// The sub-envs (their episodes, their action box).
    pub fn envs(&self) -> &[TaskEnv] {
        &self.envs
    }

    /// Changes every env's reach radius from the next step on (a curriculum's stage), m.
    ///
    /// # Errors
    /// As [`TaskEnv::set_d_reached`]; then no env changes.
    pub fn set_d_reached(&mut self, d: f64) -> Result<(), GymError> {
        // The envs share their area: the first one's check is every one's.
        self.envs[0].set_d_reached(d)?;
        self.envs.iter_mut().try_for_each(|e| e.set_d_reached(d))
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Reseeds the envs (`seeds[i]` for env `i`; `None` leaves that env's stream as it is) and resets
    /// every env where `mask` is true (all when `None`). Returns the batch arrays, the reset rows'
    /// observations written; other rows keep what they had.
    ///
    /// # Errors
    /// Seeds or mask of the wrong length; the backend's.
    pub fn reset(
        &mut self,
        seeds: Option<&[Option<u64>]>,
        mask: Option<&[bool]>,
    ) -> Result<&BatchStep, GymError> {
        let n = self.envs.len();
        for (what, len) in [
            ("seeds", seeds.map(<[_]>::len)),
            ("reset mask", mask.map(<[_]>::len)),
        ] {
            if let Some(len) = len.filter(|&l| l != n) {
                return Err(GymError::Invalid(format!(
                    "{what} has {len} entries for {n} envs"
                )));
            }
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            if let Some(Some(s)) = seeds.map(|s| s[i]) {
                env.seed(s);
            }
        }
        let d = self.obs_dim;
        let envs = &mut self.envs;
        let out = &mut self.out;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(out.obs.par_chunks_mut(d))
                .enumerate()
                .filter(|(i, _)| mask.is_none_or(|m| m[*i]))
                .try_for_each(|(_, (env, obs))| env.reset(None, obs))
        })?;
        for i in 0..n {
            if mask.is_none_or(|m| m[i]) {
                out.reward[i] = 0.0;
                out.terminated[i] = false;
                out.truncated[i] = false;
                out.outcome[i] = Outcome::Running;
                out.distance_m[i] = self.envs[i].episode().distance_m;
                out.was_reset[i] = true;
            }
        }
        Ok(&self.out)
    }

    /// Steps every env with its row of `actions` (row-major, `num_envs x act_dim`), resetting the
    /// envs whose episodes are over as the autoreset mode says.
    ///
    /// # Errors
    /// `actions` of the wrong length, a non-finite action (nothing is stepped); an env that has not
    /// been reset; the backend's.
    pub fn step(&mut self, actions: &[f64]) -> Result<&BatchStep, GymError> {
        let (n, a, d) = (self.envs.len(), self.act_dim, self.obs_dim);
        if actions.len() != n * a {
            return Err(GymError::Invalid(format!(
                "actions have {} values; {n} envs x {a} expected",
                actions.len()
            )));
        }
        if let Some(row) = actions
            .chunks(a)
            .find(|row| !row.iter().all(|v| v.is_finite()))
        {
            return Err(GymError::NonFinite(row.to_vec()));
        }
        let mode = self.mode;
        let out = &mut self.out;
        let rows = out
            .obs
            .par_chunks_mut(d)
            .zip(out.final_obs.par_chunks_mut(d))
            .zip(out.reward.par_iter_mut())
            .zip(out.terminated.par_iter_mut())
            .zip(out.truncated.par_iter_mut())
            .zip(out.outcome.par_iter_mut())
            .zip(out.distance_m.par_iter_mut())
            .zip(out.was_reset.par_iter_mut())
            .map(
                |(((((((obs, final_obs), reward), terminated), truncated), outcome), dist), r)| {
                    Row {
                        obs,
                        final_obs,
                        reward,
                        terminated,
                        truncated,
                        outcome,
                        distance_m: dist,
                        was_reset: r,
                    }
                },
            );
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(actions.par_chunks(a))
                .zip(rows)
                .try_for_each(|((env, action), row)| step_one(env, action, row, mode))
        })?;
        Ok(&self.out)
    }
}

/// One env's part of a batch step.
fn step_one(
    env: &mut TaskEnv,
    action: &[f64],
    row: Row<'_>,
    mode: AutoReset,
) -> Result<(), GymError> {
    *row.was_reset = false;
    if mode == AutoReset::NextStep && env.episode().outcome.is_done() {
        env.reset(None, row.obs)?;
        *row.reward = 0.0;
        *row.terminated = false;
        *row.truncated = false;
        *row.outcome = Outcome::Running;
        *row.distance_m = env.episode().distance_m;
        *row.was_reset = true;
        return Ok(());
    }
    let s = env.step(action, row.obs)?;
    *row.reward = s.reward;
    *row.terminated = s.terminated();
    *row.truncated = s.truncated();
    *row.outcome = s.outcome;
    *row.distance_m = s.distance_m;
    if mode == AutoReset::SameStep && s.outcome.is_done() {
        row.final_obs.copy_from_slice(row.obs);
        env.reset(None, row.obs)?;
    }
    Ok(())
}
