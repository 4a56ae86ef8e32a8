//! How far does a learning-based policy actually move its poles in an episode? Flies an LB policy on a
//! scenario's evaluation episodes, records the 9 taus after every step, and prints per tau: the mean
//! net move from the nominal poles at the episode's end, the mean path length (the sum of |increment|),
//! their ratio (1: every increment goes the same way; near 0: a random walk), and the mean share of the
//! 0.01-per-step limit used. The scripted tau schedule (`lb-script`) is printed beside it on the same
//! episodes: it moves every tau at the limit, straight towards the scenario's best constant poles.
//!
//!   cargo run --release --example tau_motion -- [POLICY] [EPISODES] [SCENARIO]
//!
//! Defaults: policies/lb.safetensors, 100 episodes, `paper` (paper-literal).

use anyhow::{Context, Result};
use gustpilot::control::{LowLevel, MAX_INCREMENT, PolePlacementPid};
use gustpilot::env::InProcess;
use gustpilot::eval::{evaluation_episodes, run_episode};
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{LearningBased, Policy, ScriptedTaus};
use gustpilot::scenario::Scenario;
use gustpilot::task::{Outcome, VehicleObs};

/// A policy whose taus are read after every step.
struct Recorder<P> {
    inner: P,
    taus: fn(&P) -> [f64; 9],
    episode: Vec<[f64; 9]>,
    episodes: Vec<Vec<[f64; 9]>>,
}

impl<P: Policy> Policy for Recorder<P> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        self.inner.reset(first, target);
        self.episode = vec![PolePlacementPid::nominal().taus()];
    }
    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let cmd = self.inner.act(obs, target, dt_s);
        self.episode.push((self.taus)(&self.inner));
        cmd
    }
    fn end_episode(&mut self, outcome: Outcome) {
        self.inner.end_episode(outcome);
        self.episodes.push(std::mem::take(&mut self.episode));
    }
}

/// Per tau: (mean net move, mean path, mean net/path, mean share of the limit per step).
fn motion(episodes: &[Vec<[f64; 9]>]) -> [[f64; 4]; 9] {
    let mut out = [[0.0; 4]; 9];
    let n = episodes.len().max(1) as f64;
    for ep in episodes {
        let (first, last) = (ep[0], ep[ep.len() - 1]);
        let steps = (ep.len() - 1).max(1) as f64;
        for (i, o) in out.iter_mut().enumerate() {
            let net = last[i] - first[i];
            let path: f64 = ep.windows(2).map(|w| (w[1][i] - w[0][i]).abs()).sum();
            o[0] += net / n;
            o[1] += path / n;
            o[2] += if path > 0.0 { net.abs() / path } else { 0.0 } / n;
            o[3] += path / steps / MAX_INCREMENT / n;
        }
    }
    out
}

fn print(name: &str, m: &[[f64; 4]; 9]) {
    const AXES: [&str; 3] = ["roll", "pitch", "thrust"];
    println!(
        "\n{name}\n\n| tau | mean net move [s] | mean path [s] | net / path | share of the limit used |"
    );
    println!("|---|---|---|---|---|");
    for (i, r) in m.iter().enumerate() {
        println!(
            "| {} tau{} | {:+.3} | {:.3} | {:.2} | {:.0}% |",
            AXES[i / 3],
            i % 3 + 1,
            r[0],
            r[1],
            r[2],
            100.0 * r[3]
        );
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let policy = args
        .get(1)
        .map_or("policies/lb.safetensors", String::as_str);
    let n: usize = args
        .get(2)
        .map_or(Ok(100), |s| s.parse())
        .context("EPISODES")?;
    let scenario_name = args.get(3).map_or("paper", String::as_str);
    let scenario = Scenario::load(scenario_name)?;
    let episodes = evaluation_episodes(&scenario, Some(n));
    let (d, max) = (scenario.task.eval_d_reached_m, scenario.task.eval_max_steps);
    let mut env = InProcess::new(&scenario)?;
    let net = PolicyNet::load(std::path::Path::new(policy))
        .with_context(|| format!("loading {policy}"))?;
    let mut lb = Recorder {
        inner: LearningBased::new(net, &scenario.limits)?,
        taus: |p: &LearningBased| p.taus(),
        episode: Vec::new(),
        episodes: Vec::new(),
    };
    let mut script = Recorder {
        inner: ScriptedTaus::new(&scenario.baselines.best_taus, &scenario.limits)?,
        taus: |p: &ScriptedTaus| p.taus(),
        episode: Vec::new(),
        episodes: Vec::new(),
    };
    let (mut lb_steps, mut lb_ok, mut sc_ok) = (0u64, 0, 0);
    for spec in &episodes {
        let r = run_episode(&mut env, &mut lb, spec, &scenario, d, max, false)?;
        lb_steps += u64::from(r.steps);
        lb_ok += usize::from(r.success());
        let r = run_episode(&mut env, &mut script, spec, &scenario, d, max, false)?;
        sc_ok += usize::from(r.success());
    }
    println!(
        "{policy} on {n} evaluation episodes of `{scenario_name}` ({} m, at most {max} steps): success {:.1}%, \
         {:.0} steps per episode; lb-script {:.1}%",
        d,
        100.0 * lb_ok as f64 / n as f64,
        lb_steps as f64 / n as f64,
        100.0 * sc_ok as f64 / n as f64
    );
    print("LB policy", &motion(&lb.episodes));
    print("lb-script (towards best_taus)", &motion(&script.episodes));
    Ok(())
}
