//! What the diagnostic examples (`ablate`, `carry_eval`) share: reading their
//! EPISODES, THREADS, SCENARIO and D_REACHED arguments, and flying one controller over the
//! evaluation episodes in process. (A folder without `main.rs`, so Cargo does not take it for an
//! example of its own.)
use anyhow::{Context, Result};
use gustpilot::env::InProcess;
use gustpilot::eval::{Summary, evaluation_episodes, run_parallel, summarize};
use gustpilot::policy::Policy;
use gustpilot::scenario::Scenario;
use gustpilot::task::EpisodeSpec;

/// A scenario's evaluation episodes, and how many threads fly them.
pub struct Episodes {
    /// The scenario, its reach radius overridden by D_REACHED.
    pub scenario: Scenario,
    /// Its name as given (a built-in name or a TOML path).
    pub scenario_name: String,
    /// The first EPISODES evaluation episodes (all of them without EPISODES).
    pub episodes: Vec<EpisodeSpec>,
    /// Worker threads.
    pub threads: usize,
}

/// Where each argument stands on the command line (index into `std::env::args()`); `None` for one
/// the example does not take.
pub struct Positions {
    pub episodes: usize,
    pub threads: Option<usize>,
    pub scenario: usize,
    pub d_reached: usize,
}

impl Episodes {
    /// Reads the arguments at `at`: EPISODES (default all), THREADS (default `threads`),
    /// SCENARIO (default `paper`, i.e. `paper-literal`), D_REACHED (default the scenario's), each optional.
    pub fn from_args(args: &[String], at: &Positions, threads: usize) -> Result<Self> {
        let n: Option<usize> = args
            .get(at.episodes)
            .map(|s| s.parse())
            .transpose()
            .context("EPISODES")?;
        let threads = match at.threads.and_then(|i| args.get(i)) {
            Some(s) => s.parse().context("THREADS")?,
            None => threads,
        };
        let scenario_name = args.get(at.scenario).map_or("paper", String::as_str);
        let mut scenario = Scenario::load(scenario_name)?;
        if let Some(d) = args.get(at.d_reached) {
            scenario.task.eval_d_reached_m = d.parse().context("D_REACHED")?;
        }
        let episodes = evaluation_episodes(&scenario, n);
        Ok(Self {
            scenario,
            scenario_name: scenario_name.to_owned(),
            episodes,
            threads,
        })
    }

    /// The controller `make` builds, over the episodes in process, summarised under `name`.
    pub fn summary<P: Policy>(
        &self,
        name: &str,
        make: impl Fn() -> Result<P, gustpilot::policy::PolicyError> + Sync,
    ) -> Result<Summary> {
        let results = run_parallel(
            &self.episodes,
            &self.scenario,
            self.threads,
            |_| false,
            || Ok((InProcess::new(&self.scenario)?, make()?)),
            || {},
        )?;
        Ok(summarize(name, &results))
    }
}
