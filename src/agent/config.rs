//! SAC's settings: the variant and the hyper-parameters, with the paper's values as defaults.

use serde::{Deserialize, Serialize};

/// Which SAC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The paper's: V and its Polyak target, fixed alpha.
    Original,
    /// SAC v2: no V, Polyak targets of both Q networks, alpha tuned towards a target entropy.
    V2,
}

/// SAC hyper-parameters (the paper's and the SAC reference code's values as defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// The algorithm.
    pub variant: Variant,
    /// Hidden layer widths of every network.
    pub hidden: Vec<i64>,
    /// Adam learning rate of every network.
    pub lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak factor of the target networks.
    pub tau: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Temperature alpha: fixed in the original variant, the initial value in v2. The reference code
    /// expresses it as a reward scale (alpha = 1 / scale). Default 0.2, SAC's usual value: the task's
    /// rewards are O(20) per step and O(1000) at the end, so the entropy bonus stays a minor term.
    pub alpha: f64,
    /// v2: the target entropy (default: minus the number of actions).
    pub target_entropy: Option<f64>,
    /// Uniformly random actions before learning starts.
    pub initial_random_steps: u64,
    /// Policy mean and log-std regularisation (reference code: 1e-3).
    pub policy_reg: f64,
    /// Log-std clamp.
    pub log_std_min: f64,
    /// Log-std clamp.
    pub log_std_max: f64,
    /// Combined Experience Replay: the newest transition in every batch.
    pub cer: bool,
    /// The critics and the entropy see the action in the unit box [-1, 1]^n, whatever the action
    /// bounds, as in the original SAC (rllab's normalised environments) and Stable-Baselines3. Off,
    /// the Q networks take the action in its own units and log pi is the density of the scaled
    /// action: with fixed alpha the entropy term then shifts every reward by -alpha sum log scale
    /// (for LB's +-0.01 increments, 9 ln 100 = 41.4 nats: about -8.3 per step at alpha 0.2, which
    /// makes ending an episode early pay). Default on; runs saved before this setting existed
    /// resume with it off (issue 6: the seed-0 MF run and the first LB run).
    pub unit_actions: bool,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            variant: Variant::Original,
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 5e-3,
            batch: 256,
            replay_capacity: 1_000_000,
            alpha: 0.2,
            target_entropy: None,
            initial_random_steps: 1000,
            policy_reg: 1e-3,
            log_std_min: -20.0,
            log_std_max: 2.0,
            cer: true,
            unit_actions: true,
        }
    }
}

impl SacConfig {
    /// Checks the values a run cannot work without.
    ///
    /// # Errors
    /// A message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [("lr", self.lr), ("alpha", self.alpha), ("tau", self.tau)];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("sac.{name} = {v}: must be finite and > 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return Err("sac.gamma and sac.tau must lie in [0, 1]".into());
        }
        if self.batch < 2 || self.replay_capacity < self.batch {
            return Err(format!(
                "sac.batch = {} must be >= 2 and at most sac.replay_capacity = {}",
                self.batch, self.replay_capacity
            ));
        }
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h < 1) {
            return Err(format!(
                "sac.hidden = {:?}: widths >= 1, at least one",
                self.hidden
            ));
        }
        if self.log_std_min.partial_cmp(&self.log_std_max) != Some(std::cmp::Ordering::Less) {
            return Err("sac.log_std_min must be below sac.log_std_max".into());
        }
        Ok(())
    }
}
