//! `gustpilot pole-search`: the best constant poles of a scenario, the ones a one-off tuning would
//! give. They become the scenario's `[baselines] best_taus`, which the scripted baselines `pid-best`
//! and `lb-script` fly, so that every learned controller is shown beside what a script achieves.
//!
//! The search never sees the evaluation's episodes: it runs on the scenario's search set
//! (`[baselines] search_seed`, `search_episodes`: targets drawn from the evaluation area like Table 1's,
//! with another seed), with the evaluation's reach radius and step limit. Each axis's triple is drawn
//! with repetition from [`VALUES`] and sorted descending (the gains are symmetric in the taus): 120
//! triples. Three stages, each keeping the best so far (success rate, then reward per step):
//! 1. one triple for every axis;
//! 2. the thrust (z) triple, roll and pitch at stage 1's best;
//! 3. the roll and pitch triple (shared: the task is symmetric in x and y), thrust at stage 2's best.

use crate::env::InProcess;
use crate::eval::{self, Summary};
use crate::policy::FixedPid;
use crate::scenario::Scenario;
use crate::task::{EpisodeSpec, episode_set};

/// The tau values a triple is drawn from, s.
pub const VALUES: [f64; 8] = [0.1, 0.25, 0.5, 0.875, 1.0, 1.5, 2.5, 3.0];

/// Every descending triple drawn with repetition from [`VALUES`] (120).
pub fn triples() -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for (i, &a) in VALUES.iter().enumerate() {
        for (j, &b) in VALUES.iter().enumerate().take(i + 1) {
            for &c in VALUES.iter().take(j + 1) {
                out.push([a, b, c]);
            }
        }
    }
    out
}

/// A stage of the search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// One triple for every axis.
    All,
    /// The thrust triple; roll and pitch fixed.
    Thrust,
    /// The roll and pitch triple; thrust fixed.
    Tilt,
}

impl Stage {
    /// The stages in search order.
    pub const ORDER: [Stage; 3] = [Stage::All, Stage::Thrust, Stage::Tilt];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::All => "all axes",
            Stage::Thrust => "thrust",
            Stage::Tilt => "roll and pitch",
        }
    }

    /// The 9 taus with `t` placed on this stage's axes over `base`.
    pub fn place(self, t: [f64; 3], base: &[f64; 9]) -> [f64; 9] {
        let mut out = *base;
        let axes: &[usize] = match self {
            Stage::All => &[0, 1, 2],
            Stage::Thrust => &[2],
            Stage::Tilt => &[0, 1],
        };
        for &a in axes {
            out[3 * a..3 * a + 3].copy_from_slice(&t);
        }
        out
    }
}

/// One evaluated set of poles.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// `[roll.., pitch.., thrust..]`, s.
    pub taus: [f64; 9],
    /// Its metrics on the search set.
    pub summary: Summary,
}

/// What the search found.
#[derive(Debug, Clone)]
pub struct SearchReport {
    /// The nominal PID on the search set.
    pub nominal: Candidate,
    /// Per stage, every candidate, best first.
    pub stages: Vec<(Stage, Vec<Candidate>)>,
    /// The best of all.
    pub best: Candidate,
    /// The episodes searched on.
    pub episodes: usize,
}

/// Better: a higher success rate, then a higher reward per step.
fn better(a: &Summary, b: &Summary) -> std::cmp::Ordering {
    b.success_rate_pct
        .total_cmp(&a.success_rate_pct)
        .then(b.mean_reward_per_step.total_cmp(&a.mean_reward_per_step))
}

/// The search's episode set: targets from the evaluation area, the search seed.
pub fn search_episodes(scenario: &Scenario) -> Vec<EpisodeSpec> {
    episode_set(
        scenario.baselines.search_seed,
        scenario.baselines.search_episodes,
        &scenario.task.evaluation_area,
    )
}

/// Formats a triple, `(3, 3, 0.1)`.
pub fn triple(t: &[f64]) -> String {
    format!("({}, {}, {})", t[0], t[1], t[2])
}

/// Formats 9 taus per axis.
pub fn describe(taus: &[f64; 9]) -> String {
    format!(
        "roll {} pitch {} thrust {}",
        triple(&taus[0..3]),
        triple(&taus[3..6]),
        triple(&taus[6..9])
    )
}

/// Runs the search on `threads` workers; `progress(done, total)` after each candidate.
///
/// # Errors
/// If the environment cannot be built.
pub fn search(
    scenario: &Scenario,
    threads: usize,
    progress: impl Fn(usize, usize),
) -> Result<SearchReport, eval::EvalError> {
    let episodes = search_episodes(scenario);
    let limits = &scenario.limits;
    let evaluate = |taus: [f64; 9], name: &str| -> Result<Candidate, eval::EvalError> {
        let results = eval::run_parallel(
            &episodes,
            scenario,
            threads,
            |_| false,
            || {
                Ok((
                    InProcess::new(scenario)?,
                    FixedPid::with_taus("pole-search", &taus, limits)?,
                ))
            },
            || {},
        )?;
        Ok(Candidate {
            taus,
            summary: eval::summarize(name, &results),
        })
    };
    let nominal_taus = crate::control::PolePlacementPid::nominal().taus();
    let nominal = evaluate(nominal_taus, "nominal")?;
    let all = triples();
    let total = all.len() * Stage::ORDER.len();
    let mut best = nominal.clone();
    let mut stages = Vec::new();
    let mut done = 0;
    for stage in Stage::ORDER {
        let base = best.taus;
        let mut rows = Vec::with_capacity(all.len());
        for t in &all {
            let taus = stage.place(*t, &base);
            rows.push(evaluate(taus, &format!("{} {}", stage.name(), triple(t)))?);
            done += 1;
            progress(done, total);
        }
        rows.sort_by(|a, b| better(&a.summary, &b.summary));
        if better(&rows[0].summary, &best.summary).is_lt() {
            best = rows[0].clone();
        }
        stages.push((stage, rows));
    }
    Ok(SearchReport {
        nominal,
        stages,
        best,
        episodes: episodes.len(),
    })
}

impl SearchReport {
    /// The report as Markdown: the winner, the `[baselines]` lines to put in the scenario, and each
    /// stage's ten best rows after the nominal PID.
    pub fn markdown(&self, scenario: &Scenario, command: &str) -> String {
        let b = &scenario.baselines;
        let mut s = format!(
            "# Constant-pole search: scenario `{}`\n\n`{command}`\n\nSearch set: {} episodes, seed {} (the \
             evaluation area; Table 1's seed is {}), reach radius {} m, at most {} steps. Best: {} \
             ({:.1}% success, {:.3} reward/step; nominal {:.1}%, {:.3}).\n\n```toml\n[baselines]\n\
             best_taus = {:?}\n```\n",
            scenario.name,
            self.episodes,
            b.search_seed,
            scenario.eval_seed,
            scenario.task.eval_d_reached_m,
            scenario.task.eval_max_steps,
            describe(&self.best.taus),
            self.best.summary.success_rate_pct,
            self.best.summary.mean_reward_per_step,
            self.nominal.summary.success_rate_pct,
            self.nominal.summary.mean_reward_per_step,
            self.best.taus,
        );
        for (stage, rows) in &self.stages {
            s.push_str(&format!(
                "\n## Stage: {} ({} triples)\n\n",
                stage.name(),
                rows.len()
            ));
            let mut table: Vec<Summary> = vec![self.nominal.summary.clone()];
            table.extend(rows.iter().take(10).map(|c| c.summary.clone()));
            s.push_str(&eval::table(&table));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_120_sorted_triples_and_stages_place_them() {
        let t = triples();
        assert_eq!(t.len(), 120);
        assert!(t.iter().all(|x| x[0] >= x[1] && x[1] >= x[2]));
        let base = [1.0; 9];
        let p = Stage::Thrust.place([3.0, 2.0, 0.1], &base);
        assert_eq!(&p[6..9], &[3.0, 2.0, 0.1]);
        assert_eq!(&p[0..6], &[1.0; 6]);
        let p = Stage::Tilt.place([3.0, 2.0, 0.1], &base);
        assert_eq!(&p[0..6], &[3.0, 2.0, 0.1, 3.0, 2.0, 0.1]);
        assert_eq!(&p[6..9], &[1.0; 3]);
    }

    #[test]
    fn the_search_set_is_not_the_evaluation_set() {
        let s = Scenario::default();
        let search = search_episodes(&s);
        let table1 = eval::evaluation_episodes(&s, Some(search.len()));
        assert_eq!(search.len(), s.baselines.search_episodes);
        assert!(
            search
                .iter()
                .zip(&table1)
                .all(|(a, b)| a.target != b.target)
        );
    }
}
