//! Running the evaluation protocol: one controller on a set of episodes, in process (worker threads)
//! or through lockstep vehicle processes over MAVLink.

use indicatif::ProgressBar;

use gustpilot_bridge::faults::LinkFaults;

use crate::env::{InProcess, spawn_lockstep};
use crate::eval::{self, EpisodeResult, EvalError};
use crate::policy::{self, ControllerChoice, Policy};
use crate::scenario::Scenario;

/// A boxed policy is a policy.
struct Boxed(Box<dyn Policy>);

impl Policy for Boxed {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn reset(&mut self, first: &crate::task::VehicleObs, target: [f64; 3]) {
        self.0.reset(first, target)
    }
    fn act(
        &mut self,
        obs: &crate::task::VehicleObs,
        target: [f64; 3],
        dt_s: f64,
    ) -> crate::control::LowLevel {
        self.0.act(obs, target, dt_s)
    }
    fn end_episode(&mut self, outcome: crate::task::Outcome) {
        self.0.end_episode(outcome)
    }
    fn sequential(&self) -> bool {
        self.0.sequential()
    }
}

/// How to run an evaluation.
pub struct Runner<'a> {
    /// Worker threads (or vehicle processes).
    pub threads: usize,
    /// Through lockstep vehicle processes over MAVLink.
    pub over_mavlink: bool,
    /// Link faults of those vehicles.
    pub link_faults: LinkFaults,
    /// Progress, one tick per episode.
    pub bar: &'a ProgressBar,
}

/// Evaluates one controller on `episodes` (in process, or over MAVLink).
pub fn evaluate(
    scenario: &Scenario,
    choice: ControllerChoice,
    policy_file: Option<&std::path::Path>,
    episodes: &[crate::task::EpisodeSpec],
    runner: &Runner<'_>,
    record: impl Fn(usize) -> bool + Sync,
) -> Result<Vec<EpisodeResult>, EvalError> {
    let (mut threads, over_mavlink, bar) = (runner.threads, runner.over_mavlink, runner.bar);
    // Fail early (and once) on a missing policy file.
    if policy::build(choice, policy_file, scenario)?.sequential() && threads > 1 {
        tracing::info!(
            controller = choice.name(),
            "this policy carries its taus from one episode to the next: evaluating in order on one thread"
        );
        threads = 1;
    }
    let progress = || bar.inc(1);
    if !over_mavlink {
        return eval::run_parallel(
            episodes,
            scenario,
            threads,
            record,
            || {
                Ok((
                    InProcess::new(scenario)?,
                    Boxed(policy::build(choice, policy_file, scenario)?),
                ))
            },
            progress,
        );
    }
    let io = |what: String| move |error| EvalError::Io { what, error };
    let exe = std::env::current_exe().map_err(io("locating the gustpilot binary".into()))?;
    let dir = std::env::temp_dir().join(format!("gustpilot-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(io(format!("creating {}", dir.display())))?;
    let cfg_path = dir.join("sim.toml");
    std::fs::write(
        &cfg_path,
        toml::to_string(&scenario.sim).map_err(EvalError::SimConfig)?,
    )
    .map_err(io(format!("writing {}", cfg_path.display())))?;
    let pool = gustpilot_bridge::ports::InstancePool::Eval;
    let instance = std::sync::atomic::AtomicU16::new(pool.first());
    let children = std::sync::Mutex::new(Vec::new());
    let result = eval::run_parallel(
        episodes,
        scenario,
        threads,
        record,
        || {
            let n = instance.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let ports = pool.ports(n).map_err(EvalError::Ports)?;
            let (child, backend) =
                spawn_lockstep(&exe, &cfg_path, scenario, ports, &runner.link_faults)?;
            if let Ok(mut c) = children.lock() {
                c.push(child);
            }
            Ok((
                backend,
                Boxed(policy::build(choice, policy_file, scenario)?),
            ))
        },
        progress,
    );
    drop(children);
    let _ = std::fs::remove_dir_all(&dir);
    result
}
