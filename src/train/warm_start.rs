//! A warm start: the run's first environment steps are flown by a teacher (the scripted tau
//! schedule, `lb-script`), their transitions stored in the replay as any others; at the last of them
//! the actor is regressed onto the teacher's actions (behaviour cloning) and the critics are fitted
//! to the cloned actor (critic-only SAC updates); then SAC goes on as usual from there. The clone is
//! kept as `cloned.safetensors` in the run folder, to be flown and evaluated as any policy.
//!
//! The question it answers (issue 24): given a policy that already beats the nominal PID, does SAC
//! keep and improve it, or destroy it? A run without `[warm_start]` (teacher `none`, the default) is
//! the paper's protocol, bit for bit as before the option.

use serde::{Deserialize, Serialize};

use super::Logs;
use super::error::Result;
use crate::agent::random::{standard_normal, uniform_index};
use crate::agent::{Batch, Replay, Sac, Standardizer};
use crate::control::{MAX_INCREMENT, PolePlacementPid};
use crate::policy::script_increments;
use crate::scenario::Scenario;
use crate::train::TrainState;
use crate::util::fs::write_atomic;

/// Who flies the warm start's steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Teacher {
    /// No warm start: the paper's protocol (uniform random actions, then SAC).
    #[default]
    None,
    /// The scripted tau schedule towards the scenario's `[baselines] best_taus` (LB only).
    LbScript,
}

/// The warm start's settings (`[warm_start]` of a training config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WarmStart {
    /// The teacher (`none`: no warm start).
    pub teacher: Teacher,
    /// Environment steps the teacher flies at the start of the run (part of the run's steps).
    pub steps: u64,
    /// Standard deviation of the Gaussian noise added to the teacher's actions, in units of the
    /// action's limit (the [-1, 1] box), so the critics see actions around the teacher's.
    pub noise: f64,
    /// Behaviour-cloning steps of the actor (mini-batches of `sac.batch` from the teacher's
    /// transitions).
    pub clone_updates: u64,
    /// Critic-only SAC updates after the cloning, the actor fixed.
    pub critic_updates: u64,
    /// Give the policy a fresh Adam after the cloning (`Sac::reset_policy_optimizer`), so SAC's
    /// policy steps start from its own gradients' moments. With false, SAC inherits the cloning's
    /// moments.
    pub reset_optimizer: bool,
}

impl Default for WarmStart {
    fn default() -> Self {
        Self {
            teacher: Teacher::None,
            steps: 20_000,
            noise: 0.3,
            clone_updates: 5_000,
            critic_updates: 5_000,
            reset_optimizer: true,
        }
    }
}

impl WarmStart {
    /// Whether the run has a warm start.
    pub fn active(&self) -> bool {
        self.teacher != Teacher::None
    }

    /// Checks the values (for a run with a teacher).
    ///
    /// # Errors
    /// Naming the field.
    pub fn validate(&self, batch: usize, steps: u64) -> std::result::Result<(), String> {
        if !self.active() {
            return Ok(());
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return Err(format!("warm_start.noise = {} must be >= 0", self.noise));
        }
        if self.steps < batch as u64 || self.steps >= steps {
            return Err(format!(
                "warm_start.steps = {} must be at least the batch ({batch}) and below the run's steps ({steps})",
                self.steps
            ));
        }
        Ok(())
    }
}

/// The teacher's action at the LB taus `now`, with the warm start's noise: the scripted schedule's
/// increments towards `target`, plus `noise * MAX_INCREMENT` times a standard normal draw per
/// element, within the action's limit.
pub(super) fn teacher_action(
    ws: &WarmStart,
    target: &[f64; 9],
    now: &[f64; 9],
    rng: &mut rand_chacha::ChaCha8Rng,
    out: &mut [f64],
) {
    let inc = script_increments(target, now);
    for (o, d) in out.iter_mut().zip(inc) {
        let n = if ws.noise > 0.0 {
            ws.noise * MAX_INCREMENT * f64::from(standard_normal(rng))
        } else {
            0.0
        };
        *o = (d + n).clamp(-MAX_INCREMENT, MAX_INCREMENT);
    }
}

/// The teacher's target taus for `scenario` (sorted as the PID holds them).
///
/// # Errors
/// If the scenario's `best_taus` are out of range.
pub(super) fn teacher_target(scenario: &Scenario) -> Result<[f64; 9]> {
    PolePlacementPid::with_taus(&scenario.baselines.best_taus)
        .map(|p| p.taus())
        .map_err(|e| super::TrainError::Refused(format!("warm start: [baselines] best_taus: {e}")))
}

/// What the warm start did (`warm_start.json` in the run folder).
#[derive(Debug, Clone, Serialize)]
struct Report {
    step: u64,
    transitions: usize,
    clone_updates: u64,
    clone_loss_first: f64,
    clone_loss_last: f64,
    critic_updates: u64,
}

/// At the teacher's last step: behaviour cloning of the actor on the replay (the teacher's
/// transitions), then critic-only updates, their losses logged as any update's. Writes
/// `warm_start.json` and the cloned policy, `cloned.safetensors`.
pub(super) fn pretrain(
    out: &std::path::Path,
    st: &mut TrainState,
    sac: &mut Sac,
    replay: &Replay,
    std: &Standardizer,
    batch: &mut Batch,
    logs: &mut Logs,
) -> Result<()> {
    let ws = st.cfg.warm_start;
    let n = st.cfg.sac.batch;
    let mut first = f64::NAN;
    let mut last = f64::NAN;
    for i in 0..ws.clone_updates {
        let idx = replay.sample_indices(n, false, |k| uniform_index(&mut st.learn_rng, k));
        replay.batch_into(&idx, std, batch);
        last = sac.clone_step(&batch.s, &batch.a);
        if i == 0 {
            first = last;
        }
    }
    tracing::info!(
        step = st.step,
        first,
        last,
        "warm start: the actor cloned from the teacher"
    );
    if ws.reset_optimizer {
        sac.reset_policy_optimizer();
    }
    for _ in 0..ws.critic_updates {
        let idx = replay.sample_indices(n, st.cfg.sac.cer, |k| uniform_index(&mut st.learn_rng, k));
        replay.batch_into(&idx, std, batch);
        let l = sac.update_critics(batch, &mut st.learn_rng);
        st.updates += 1;
        logs.record_update(st, &l)?;
    }
    // The clone as it is before SAC touches it, beside the run's own policy files.
    let path = out.join("cloned.safetensors");
    super::export_policy(sac, st.controller, &st.norm, &super::run_metadata(st))?
        .save(&path)
        .map_err(|error| super::TrainError::PolicyFile {
            what: "writing",
            path,
            error,
        })?;
    let report = Report {
        step: st.step,
        transitions: replay.len(),
        clone_updates: ws.clone_updates,
        clone_loss_first: first,
        clone_loss_last: last,
        critic_updates: ws.critic_updates,
    };
    let path = out.join("warm_start.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(super::error::json("encoding warm_start.json"))?;
    write_atomic(&path, text.as_bytes())?;
    Ok(())
}
