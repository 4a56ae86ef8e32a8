//! A run's settings: the TOML-ready [`TrainConfig`] and the [`TrainOptions`] the loop is called with.

use std::path::{Path, PathBuf};

use super::error::{TrainError, io};
use serde::{Deserialize, Serialize};

use super::warm_start::WarmStart;
use crate::agent::SacConfig;
use crate::policy::{ControllerChoice, TauStart};
use crate::scenario::Scenario;
use crate::task::Curriculum;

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
    /// The reach-radius curriculum (default: the paper's 3 m, 2 m from 25 %, 1 m from 50 %).
    pub curriculum: Curriculum,
    /// A warm start by a teacher (default: none, the paper's protocol).
    pub warm_start: WarmStart,
    /// Environment steps per SAC decision (default 1, the paper's: the policy acts at every step).
    /// With k > 1 the action is held for k steps ([`crate::policy::DecisionHold`]), a transition
    /// spans them (reward sum_j gamma^j r_j, discount gamma^k) and one update follows each
    /// decision. Recorded in the policy file, so evaluation and flight hold it the same way.
    pub decision_steps: u32,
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
            curriculum: Curriculum::default(),
            warm_start: WarmStart::default(),
            decision_steps: 1,
            sac: SacConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML file (every field optional).
    ///
    /// # Errors
    /// If the file cannot be read or parsed, naming it.
    pub fn load(path: &Path) -> Result<Self, TrainError> {
        let text =
            std::fs::read_to_string(path).map_err(io(format!("reading {}", path.display())))?;
        let cfg: Self = toml::from_str(&text).map_err(|error| TrainError::Toml {
            path: path.to_owned(),
            error,
        })?;
        cfg.validate().map_err(|error| TrainError::ConfigFile {
            path: path.to_owned(),
            error: Box::new(error),
        })?;
        Ok(cfg)
    }

    /// Checks the values a run cannot work without.
    ///
    /// # Errors
    /// Naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |why: &str| Err(TrainError::Config(why.to_owned()));
        if self.steps == 0 {
            return bad("steps must be > 0");
        }
        if self.threads == 0 {
            return bad("threads must be > 0");
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            return bad("checkpoint_every and log_every must be > 0");
        }
        if self.eval_every > 0 && self.eval_episodes == 0 {
            return bad("eval_episodes must be > 0 when eval_every > 0");
        }
        if !(1..=1000).contains(&self.decision_steps) {
            return bad("decision_steps must lie in 1..=1000");
        }
        self.curriculum
            .validate()
            .map_err(|e| TrainError::Config(e.to_string()))?;
        self.warm_start
            .validate(self.sac.batch, self.steps)
            .map_err(TrainError::Config)?;
        self.sac.validate().map_err(TrainError::Config)
    }
}

impl TrainConfig {
    /// The SAC settings the updates run with: with `decision_steps` = k, a transition spans k
    /// steps, so its bootstrap is discounted by gamma^k (the same return as the per-step MDP's).
    pub fn sac_per_decision(&self) -> SacConfig {
        SacConfig {
            gamma: self.sac.gamma.powi(self.decision_steps as i32),
            ..self.sac.clone()
        }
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
