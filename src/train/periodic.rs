//! The periodic evaluation of a run: the policy of the moment on held-out episodes (the evaluation
//! area, the run's own evaluation seed), logged to `eval.csv`, the best kept as `best.safetensors`.

use super::error::Result;

use super::logs::{Csv, EvalRow};
use super::run_dir::TrainState;
use super::{TrainOptions, export_policy, run_metadata, write_policy};
use crate::agent::Sac;
use crate::env::InProcess;
use crate::eval::{self, EpisodeResult};
use crate::policy::net::PolicyNet;
use crate::policy::{ControllerChoice, LbAgent, Learned, MfAgent};
use crate::scenario::Scenario;
use crate::task::{self, episode_set};

/// The held-out episodes and the in-process vehicle they are flown on (built on first use).
pub(super) struct PeriodicEval {
    backend: Option<InProcess>,
    specs: Vec<task::EpisodeSpec>,
}

impl PeriodicEval {
    /// The episodes of `st`'s settings in `scenario`'s evaluation area.
    pub(super) fn new(st: &TrainState, scenario: &Scenario) -> Self {
        Self {
            backend: None,
            specs: episode_set(
                st.cfg.eval_seed,
                st.cfg.eval_episodes,
                &scenario.task.evaluation_area,
            ),
        }
    }

    /// Evaluates the policy of the moment when it is due (`st.next_eval`): one `eval.csv` row, and
    /// `best.safetensors` when it beats the best so far (success rate, then mean reward).
    pub(super) fn run_if_due(
        &mut self,
        opts: &TrainOptions,
        st: &mut TrainState,
        sac: &Sac,
        eval_csv: &mut Csv,
    ) -> Result<()> {
        if st.step < st.next_eval {
            return Ok(());
        }
        let scenario = &opts.scenario;
        st.next_eval = st.step + st.cfg.eval_every;
        let net = export_policy(sac, opts.controller, &st.norm, &run_metadata(st))?;
        let eb = match &mut self.backend {
            Some(b) => b,
            None => self.backend.insert(InProcess::new(scenario)?),
        };
        let row = periodic_eval(eb, &net, opts.controller, scenario, &self.specs, st)?;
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
            write_policy(&net, &opts.out.join("best.safetensors"))?;
        }
        Ok(())
    }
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
