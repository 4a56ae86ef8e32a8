//! Does a learned LB policy lose on far targets because it has never seen them? Flies an LB policy
//! on a scenario's evaluation episodes twice: as it is, and with its network shown the target at
//! most RADIUS metres away along the true direction (`Learned::act_viewing`; the PID still flies to
//! the true target). If the far targets' inputs are what defeats the network, the near view flies
//! them better. The scripted tau schedule and the nominal PID fly the same episodes.
//!
//!   cargo run --release --example near_view -- POLICY [EPISODES] [SCENARIO] [SEED] [RADIUS]
//!
//! Defaults: 100 episodes of `lee-gust`, seed 7 (the periodic evaluation's, not Table 1's), 25 m.

use anyhow::{Context, Result};
use gustpilot::control::LowLevel;
use gustpilot::env::InProcess;
use gustpilot::eval::{evaluation_episodes, run_episode};
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{FixedPid, LearningBased, Policy, ScriptedTaus};
use gustpilot::scenario::Scenario;
use gustpilot::task::{Outcome, VehicleObs};

/// An LB policy whose network sees the target at most `radius` away.
struct NearView {
    inner: LearningBased,
    radius: f64,
}

impl NearView {
    fn view(&self, obs: &VehicleObs, target: [f64; 3]) -> [f64; 3] {
        let d: [f64; 3] = std::array::from_fn(|i| target[i] - obs.pos[i]);
        let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        let k = if n > self.radius {
            self.radius / n
        } else {
            1.0
        };
        std::array::from_fn(|i| obs.pos[i] + k * d[i])
    }
}

impl Policy for NearView {
    fn name(&self) -> &str {
        "lb-near-view"
    }
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        let view = self.view(first, target);
        self.inner.reset(first, view);
    }
    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let view = self.view(obs, target);
        self.inner.act_viewing(obs, target, view, dt_s)
    }
    fn end_episode(&mut self, outcome: Outcome) {
        self.inner.end_episode(outcome);
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let policy = args
        .get(1)
        .context("usage: near_view POLICY [EPISODES] [SCENARIO] [SEED] [RADIUS]")?;
    let parse = |i: usize, default: f64| -> Result<f64> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse().with_context(|| format!("argument {i}: {s}"))
        })
    };
    let n = parse(2, 100.0)? as usize;
    let scenario_name = args.get(3).map_or("lee-gust", String::as_str);
    let mut scenario = Scenario::load(scenario_name)?;
    scenario.eval_seed = parse(4, 7.0)? as u64;
    let radius = parse(5, 25.0)?;
    let episodes = evaluation_episodes(&scenario, Some(n));
    let (d, max) = (scenario.task.eval_d_reached_m, scenario.task.eval_max_steps);
    let mut env = InProcess::new(&scenario)?;
    let net = PolicyNet::load(std::path::Path::new(policy))
        .with_context(|| format!("loading {policy}"))?;
    let mut lb = LearningBased::new(net.clone(), &scenario.limits)?;
    let mut near = NearView {
        inner: LearningBased::new(net, &scenario.limits)?,
        radius,
    };
    let mut script = ScriptedTaus::new(&scenario.baselines.best_taus, &scenario.limits)?;
    let mut pid = FixedPid::new(&scenario.limits);
    let mut ok = [0usize; 4];
    for spec in &episodes {
        let ps: [&mut dyn Policy; 4] = [&mut lb, &mut near, &mut script, &mut pid];
        for (k, p) in ps.into_iter().enumerate() {
            ok[k] +=
                usize::from(run_episode(&mut env, p, spec, &scenario, d, max, false)?.success());
        }
    }
    let pct = |k: usize| 100.0 * ok[k] as f64 / n.max(1) as f64;
    println!(
        "{policy} on {n} evaluation episodes of `{scenario_name}` (seed {}, {d} m, at most {max} steps)\n\n\
         | controller | success |\n|---|---|\n| lb | {:.1}% |\n| lb, its network shown the target at most {radius} m away | {:.1}% |\n\
         | lb-script | {:.1}% |\n| pid | {:.1}% |",
        scenario.eval_seed,
        pct(0),
        pct(1),
        pct(2),
        pct(3)
    );
    Ok(())
}
