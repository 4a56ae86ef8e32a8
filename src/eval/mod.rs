//! The evaluation protocol (the paper's Table 1): every controller on the same fixed set of episodes.

pub mod headroom;
pub mod pole_search;
pub mod run;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::env::{Backend, Env, EnvError, Rules};
use crate::policy::{ControllerChoice, Policy};
use crate::scenario::Scenario;
use crate::task::{EpisodeSpec, Outcome, episode_set};

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A backend could not be built.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A controller could not be built.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// An episode failed.
    #[error("episode {index}: {error}")]
    Episode {
        /// Its index in the set.
        index: usize,
        /// Why.
        error: EnvError,
    },
    /// A policy that carries state between episodes on several threads.
    #[error(
        "the {0} policy carries state from one episode to the next; evaluate it on one thread so \
         that the episodes run in order"
    )]
    Sequential(String),
    /// A worker thread panicked.
    /// No vehicle instance left for a worker over MAVLink (more workers than the eval pool has).
    #[error("{0} (one lockstep vehicle per evaluation thread: use fewer --threads)")]
    Ports(gustpilot_bridge::ports::PortError),
    #[error("an evaluation worker panicked")]
    WorkerPanicked,
    /// A file, a folder or the binary's path.
    #[error("{what}: {error}")]
    Io {
        /// What was being done.
        what: String,
        /// Why it failed.
        error: std::io::Error,
    },
    /// The vehicles' simulator settings could not be written as TOML.
    #[error("encoding the sim config: {0}")]
    SimConfig(toml::ser::Error),
    /// A result file.
    #[error(transparent)]
    Write(#[from] crate::util::fs::WriteError),
}

/// One step of a recorded trajectory.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct TrajPoint {
    /// Position, mission frame ENU, m.
    pub pos: [f64; 3],
    /// Wind at the vehicle, ENU, m/s (when the backend sees it).
    pub wind: Option<[f64; 3]>,
}

/// What one episode gave.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Index in the episode set.
    pub index: usize,
    /// Target, mission frame ENU, m.
    pub target: [f64; 3],
    /// Steps taken.
    pub steps: u32,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Steps with a positive reward.
    pub positive_steps: u32,
    /// How it ended.
    pub outcome: Outcome,
    /// Distance to the target at the end, m.
    pub final_distance_m: f64,
    /// Closest approach to the target during the episode, m.
    #[serde(default)]
    pub closest_m: f64,
    /// Altitude above the mission origin at the end, m.
    #[serde(default)]
    pub final_altitude_m: f64,
    /// The trajectory, when recorded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Vec<TrajPoint>>,
}

/// An episode that did not reach its target came "near" it when its closest approach was within this
/// distance, m (the first curriculum stage's reach radius): the paper's "close to the steady-state but
/// deviated by the wind gust", as against failing "on the way".
pub const NEAR_TARGET_M: f64 = 3.0;

/// How an episode ended, in more detail than [`Outcome`]: which side of the altitude band a failure
/// left, and whether an unsuccessful episode had come near its target first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Reached.
    Success,
    /// Left the band above (`near`: it had come within [`NEAR_TARGET_M`]).
    Above { near: bool },
    /// Left the band below.
    Below { near: bool },
    /// Cut at the step limit.
    Truncated { near: bool },
}

impl EpisodeResult {
    /// Whether the target was reached.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Success
    }

    /// How it ended; `max_altitude_m` is the band's top (a failure above or below it).
    pub fn ending(&self, max_altitude_m: f64) -> Ending {
        let near = self.closest_m <= NEAR_TARGET_M;
        match self.outcome {
            Outcome::Success => Ending::Success,
            Outcome::Failure if self.final_altitude_m > max_altitude_m => Ending::Above { near },
            Outcome::Failure => Ending::Below { near },
            _ => Ending::Truncated { near },
        }
    }
}

/// Runs one episode of `spec` to success, failure or `max_steps`, through the [`Env`].
pub fn run_episode(
    backend: &mut dyn Backend,
    policy: &mut dyn Policy,
    spec: &EpisodeSpec,
    scenario: &Scenario,
    d_reached: f64,
    max_steps: u32,
    record: bool,
) -> Result<EpisodeResult, EnvError> {
    let task = &scenario.task;
    let rules = Rules {
        d_reached,
        max_steps,
        reward: task.reward,
    };
    let mut env = Env::new(backend, rules);
    let mut obs = env.reset(task.start(), spec.target, spec.gust_seed)?;
    policy.reset(&obs, spec.target);
    let mut traj = record.then(Vec::new);
    if let Some(t) = &mut traj {
        t.push(TrajPoint {
            pos: obs.pos,
            wind: env.backend().wind(),
        });
    }
    while env.episode().outcome == Outcome::Running {
        let cmd = policy.act(&obs, spec.target, task.agent_dt_s);
        obs = env.step(&cmd)?.obs;
        if let Some(t) = &mut traj {
            t.push(TrajPoint {
                pos: obs.pos,
                wind: env.backend().wind(),
            });
        }
    }
    let ep = *env.episode();
    policy.end_episode(ep.outcome);
    Ok(EpisodeResult {
        index: spec.index,
        target: spec.target,
        steps: ep.steps,
        total_reward: ep.total_reward,
        positive_steps: ep.positive_steps,
        outcome: ep.outcome,
        final_distance_m: ep.distance_m,
        closest_m: ep.closest_m,
        final_altitude_m: obs.pos[2],
        trajectory: traj,
    })
}

/// The paper's metrics over a set of episodes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// Controller name.
    pub controller: String,
    /// Episodes.
    pub episodes: usize,
    /// Mean number of steps per episode.
    pub mean_steps: f64,
    /// Mean total reward per episode.
    pub mean_total_reward: f64,
    /// Total reward over total steps (the ratio of the two means above, as the paper's numbers are).
    pub mean_reward_per_step: f64,
    /// Share of episodes that reached the target, %.
    pub success_rate_pct: f64,
    /// Share of all steps with a positive reward, %.
    pub positive_reward_rate_pct: f64,
}

/// Summarises episode results.
pub fn summarize(controller: &str, results: &[EpisodeResult]) -> Summary {
    let n = results.len().max(1) as f64;
    let steps: f64 = results.iter().map(|r| f64::from(r.steps)).sum();
    let reward: f64 = results.iter().map(|r| r.total_reward).sum();
    let positive: f64 = results.iter().map(|r| f64::from(r.positive_steps)).sum();
    let success = results.iter().filter(|r| r.success()).count() as f64;
    Summary {
        controller: controller.to_owned(),
        episodes: results.len(),
        mean_steps: steps / n,
        mean_total_reward: reward / n,
        mean_reward_per_step: reward / steps.max(1.0),
        success_rate_pct: 100.0 * success / n,
        positive_reward_rate_pct: 100.0 * positive / steps.max(1.0),
    }
}

/// The paper's Table 1 row of `controller` (the PID, LB and MF have one).
pub fn paper_row(controller: ControllerChoice) -> Option<Summary> {
    let row = |mean_steps, mean_total_reward, mean_reward_per_step, success_rate_pct, positive| {
        Some(Summary {
            controller: controller.name().to_owned(),
            episodes: 500,
            mean_steps,
            mean_total_reward,
            mean_reward_per_step,
            success_rate_pct,
            positive_reward_rate_pct: positive,
        })
    };
    match controller {
        ControllerChoice::Pid => row(488.0, 710.797, 1.454, 50.6, 61.197),
        ControllerChoice::Mf => row(357.0, 2238.970, 6.256, 74.2, 86.056),
        ControllerChoice::Lb => row(281.0, 4034.434, 14.346, 91.6, 89.2),
        ControllerChoice::PidBest | ControllerChoice::LbScript | ControllerChoice::Direct => None,
    }
}

/// Runs `episodes` with one fresh backend and policy per worker thread (`make` builds them), in
/// episode order per worker; `progress` is called after each episode. Results come back sorted by index.
pub fn run_parallel<B, P>(
    episodes: &[EpisodeSpec],
    scenario: &Scenario,
    threads: usize,
    record: impl Fn(usize) -> bool + Sync,
    make: impl Fn() -> Result<(B, P), EvalError> + Sync,
    progress: impl Fn() + Sync,
) -> Result<Vec<EpisodeResult>, EvalError>
where
    B: Backend,
    P: Policy,
{
    let next = AtomicUsize::new(0);
    let d = scenario.task.eval_d_reached_m;
    let max = scenario.task.eval_max_steps;
    let threads = threads.max(1).min(episodes.len().max(1));
    let mut all: Vec<EpisodeResult> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| -> Result<Vec<EpisodeResult>, EvalError> {
                    let (mut backend, mut policy) = make()?;
                    if threads > 1 && policy.sequential() {
                        return Err(EvalError::Sequential(policy.name().to_owned()));
                    }
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(spec) = episodes.get(i) else { break };
                        let r = run_episode(
                            &mut backend,
                            &mut policy,
                            spec,
                            scenario,
                            d,
                            max,
                            record(i),
                        )
                        .map_err(|error| EvalError::Episode { index: i, error })?;
                        out.push(r);
                        progress();
                    }
                    Ok(out)
                })
            })
            .collect();
        let mut all = Vec::new();
        for w in workers {
            match w.join() {
                Ok(r) => all.extend(r?),
                Err(_) => return Err(EvalError::WorkerPanicked),
            }
        }
        Ok(all)
    })?;
    all.sort_by_key(|r| r.index);
    Ok(all)
}

/// The evaluation episodes of a scenario.
pub fn evaluation_episodes(scenario: &Scenario, n: Option<usize>) -> Vec<EpisodeSpec> {
    episode_set(
        scenario.eval_seed,
        n.unwrap_or(scenario.eval_episodes),
        &scenario.task.evaluation_area,
    )
}

/// The table, ours beside the paper's, as Markdown.
pub fn table(rows: &[Summary]) -> String {
    let mut s = String::from(
        "| controller | source | episodes | mean steps | mean total reward | mean reward/step | success | positive reward rate |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let line = |src: &str, x: &Summary| {
            format!(
                "| {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.1}% | {:.3}% |\n",
                x.controller,
                src,
                x.episodes,
                x.mean_steps,
                x.mean_total_reward,
                x.mean_reward_per_step,
                x.success_rate_pct,
                x.positive_reward_rate_pct
            )
        };
        s.push_str(&line("gustpilot", r));
        if let Some(p) = r
            .controller
            .parse::<ControllerChoice>()
            .ok()
            .and_then(paper_row)
        {
            s.push_str(&line("paper", &p));
        }
    }
    s
}

/// One bin of a success breakdown: the episodes whose value (distance, altitude) lies in
/// `[lo, hi)` (the last bin also takes `hi`), and how many of them reached the target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SuccessBin {
    /// Lower edge.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Episodes in the bin.
    pub episodes: usize,
    /// Of them, reached.
    pub successes: usize,
}

impl SuccessBin {
    /// Success rate, % (0 for an empty bin).
    pub fn rate_pct(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            100.0 * self.successes as f64 / self.episodes as f64
        }
    }
}

/// Bins `(value, reached)` pairs into `width`-wide bins from `lo` to `hi` (the last bin may be
/// narrower and is closed at `hi`); values outside `[lo, hi]` or NaN are left out.
pub fn success_bins(points: &[(f64, bool)], lo: f64, hi: f64, width: f64) -> Vec<SuccessBin> {
    if !(width > 0.0 && lo < hi) {
        return Vec::new();
    }
    let n = ((hi - lo) / width).ceil() as usize;
    let mut bins: Vec<SuccessBin> = (0..n)
        .map(|i| SuccessBin {
            lo: lo + width * i as f64,
            hi: (lo + width * (i + 1) as f64).min(hi),
            episodes: 0,
            successes: 0,
        })
        .collect();
    for &(v, ok) in points {
        if (lo..=hi).contains(&v) {
            let b = &mut bins[(((v - lo) / width).floor() as usize).min(n - 1)];
            b.episodes += 1;
            b.successes += usize::from(ok);
        }
    }
    bins
}

/// Success by target altitude in 4 m bands from `z_lo` to `z_hi`, one row per controller, as
/// Markdown. The fixed-pole PID fails by climbing out of the altitude band when the target is high
/// (docs/scenario.md); this table shows where each controller fails.
pub fn altitude_table(results: &[(&str, &[EpisodeResult])], z_lo: f64, z_hi: f64) -> String {
    let bins: Vec<_> = results
        .iter()
        .map(|(c, rs)| {
            let points: Vec<_> = rs.iter().map(|r| (r.target[2], r.success())).collect();
            (c, success_bins(&points, z_lo, z_hi, 4.0))
        })
        .collect();
    let Some((_, first)) = bins.first() else {
        return String::new();
    };
    let mut s = String::from("| controller |");
    for b in first {
        s.push_str(&format!(" z {:.0}-{:.0} m |", b.lo, b.hi));
    }
    s.push_str(&format!("\n|---|{}\n", "---|".repeat(first.len())));
    for (c, row) in &bins {
        s.push_str(&format!("| {c} |"));
        for b in row {
            s.push_str(&format!(
                " {:.1}% ({}/{}) |",
                b.rate_pct(),
                b.successes,
                b.episodes
            ));
        }
        s.push('\n');
    }
    s
}

/// How the episodes ended, one row per controller, as Markdown: reached; left the altitude band
/// above or below; cut at the step limit; each unsuccessful kind split into "near" (the episode had
/// come within [`NEAR_TARGET_M`] of its target) and "on the way". `max_altitude_m`: the band's top.
pub fn outcome_table(results: &[(&str, &[EpisodeResult])], max_altitude_m: f64) -> String {
    let mut s = String::from(
        "| controller | success | above the band: near / on the way | below the band: near / on the way | truncated: near / on the way |\n|---|---|---|---|---|\n",
    );
    for (c, rs) in results {
        let n = |e: Ending| rs.iter().filter(|r| r.ending(max_altitude_m) == e).count();
        let pair = |f: fn(bool) -> Ending| format!("{} / {}", n(f(true)), n(f(false)));
        s.push_str(&format!(
            "| {c} | {} | {} | {} | {} |\n",
            n(Ending::Success),
            pair(|near| Ending::Above { near }),
            pair(|near| Ending::Below { near }),
            pair(|near| Ending::Truncated { near }),
        ));
    }
    s
}

/// Writes `results` as CSV (one row per episode), atomically.
pub fn write_csv(
    path: &Path,
    controller: &str,
    results: &[EpisodeResult],
) -> Result<(), crate::util::fs::WriteError> {
    let mut s = String::from(
        "controller,episode,target_x_m,target_y_m,target_z_m,target_distance_m,steps,total_reward,positive_steps,outcome,final_distance_m,closest_m,final_altitude_m\n",
    );
    for r in results {
        let dist = crate::task::distance(r.target, [0.0; 3]);
        s.push_str(&format!(
            "{controller},{},{:.4},{:.4},{:.4},{:.4},{},{:.4},{},{},{:.4},{:.4},{:.4}\n",
            r.index,
            r.target[0],
            r.target[1],
            r.target[2],
            dist,
            r.steps,
            r.total_reward,
            r.positive_steps,
            r.outcome,
            r.final_distance_m,
            r.closest_m,
            r.final_altitude_m
        ));
    }
    crate::util::fs::write_atomic(path, s.as_bytes())
}

/// Where an evaluation writes.
pub fn out_paths(dir: &Path) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    (
        dir.join("summary.json"),
        dir.join("episodes.csv"),
        dir.join("trajectories.svg"),
        dir.join("success_vs_distance.svg"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::task::VehicleObs;

    fn result(z: f64, outcome: &str) -> EpisodeResult {
        EpisodeResult {
            index: 0,
            target: [30.0, 30.0, z],
            steps: 1,
            total_reward: 0.0,
            positive_steps: 0,
            outcome: outcome.parse().unwrap(),
            final_distance_m: 0.0,
            closest_m: 10.0,
            final_altitude_m: z,
            trajectory: None,
        }
    }

    /// A policy that says its episodes depend on each other.
    struct Sequential;
    impl Policy for Sequential {
        fn name(&self) -> &str {
            "seq"
        }
        fn reset(&mut self, _: &VehicleObs, _: [f64; 3]) {}
        fn act(&mut self, _: &VehicleObs, _: [f64; 3], _: f64) -> crate::control::LowLevel {
            crate::control::LowLevel {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                thrust_n: 15.2,
            }
        }
        fn sequential(&self) -> bool {
            true
        }
    }

    #[test]
    fn a_sequential_policy_is_refused_on_several_threads_and_runs_in_order_on_one() {
        let scenario = Scenario::paper_literal();
        let episodes = evaluation_episodes(&scenario, Some(3));
        let make = || Ok((crate::env::InProcess::new(&scenario)?, Sequential));
        let e = run_parallel(&episodes, &scenario, 2, |_| false, make, || {}).unwrap_err();
        assert!(format!("{e:#}").contains("one thread"), "{e:#}");
        let r = run_parallel(&episodes, &scenario, 1, |_| false, make, || {}).unwrap();
        let order: Vec<usize> = r.iter().map(|x| x.index).collect();
        assert_eq!(order, [0, 1, 2]);
    }

    /// The PID on `n` evaluation episodes of `scenario`, in process.
    fn pid_episodes(scenario: &Scenario, n: usize) -> Vec<EpisodeResult> {
        let episodes = evaluation_episodes(scenario, Some(n));
        let make = || {
            Ok((
                crate::env::InProcess::new(scenario)?,
                crate::policy::FixedPid::new(&scenario.limits),
            ))
        };
        run_parallel(&episodes, scenario, 1, |_| true, make, || {}).unwrap()
    }

    fn trajectory_bits(r: &EpisodeResult) -> Vec<u64> {
        let t = r.trajectory.as_ref().expect("recorded");
        t.iter()
            .flat_map(|p| p.pos.iter().map(|x| x.to_bits()))
            .chain([r.total_reward.to_bits(), r.final_distance_m.to_bits()])
            .collect()
    }

    #[test]
    fn an_evaluation_on_a_plant_with_a_motor_fault_runs_replays_and_differs_from_nominal() {
        let nominal = Scenario::lee_gust();
        let mut faulty = nominal.clone();
        faulty.sim.faults = gustpilot_sim::FaultConfig {
            motor: Some(2),
            efficiency: 0.0,
            at_s: [1.0, 4.0],
        };
        faulty.validate().unwrap();
        let n = 3;
        let a = pid_episodes(&faulty, n);
        let b = pid_episodes(&faulty, n);
        let c = pid_episodes(&nominal, n);
        assert_eq!(a.len(), n);
        for ((ra, rb), rc) in a.iter().zip(&b).zip(&c) {
            assert_eq!(trajectory_bits(ra), trajectory_bits(rb), "a seed replays");
            assert_ne!(trajectory_bits(ra), trajectory_bits(rc), "the fault acts");
            // Until the earliest fault time (1 s: 20 steps) the episode is the nominal one.
            let (ta, tc) = (
                ra.trajectory.as_ref().unwrap(),
                rc.trajectory.as_ref().unwrap(),
            );
            for (pa, pc) in ta.iter().zip(tc).take(20) {
                assert_eq!(pa.pos, pc.pos);
            }
        }
    }

    #[test]
    fn success_bins_count_each_value_once_and_close_the_last_bin() {
        let points = [
            (2.0, true),
            (5.9, false),
            (6.0, true),
            (19.0, true),
            (20.0, false), // the upper edge belongs to the last bin
            (20.5, true),  // outside
            (f64::NAN, true),
        ];
        let bins = success_bins(&points, 2.0, 20.0, 4.0);
        let edges: Vec<_> = bins.iter().map(|b| (b.lo, b.hi)).collect();
        assert_eq!(
            edges,
            [
                (2.0, 6.0),
                (6.0, 10.0),
                (10.0, 14.0),
                (14.0, 18.0),
                (18.0, 20.0)
            ]
        );
        let counts: Vec<_> = bins.iter().map(|b| (b.episodes, b.successes)).collect();
        assert_eq!(counts, [(2, 1), (1, 1), (0, 0), (0, 0), (2, 1)]);
        assert_eq!(bins[0].rate_pct(), 50.0);
        assert_eq!(bins[2].rate_pct(), 0.0);
        assert!(success_bins(&points, 2.0, 2.0, 4.0).is_empty());
        assert!(success_bins(&points, 2.0, 20.0, 0.0).is_empty());
    }

    #[test]
    fn the_altitude_table_has_a_row_per_controller_and_a_column_per_band() {
        let pid = [result(3.0, "success"), result(15.0, "failure")];
        let lb = [result(3.0, "success"), result(15.0, "success")];
        let t = altitude_table(&[("pid", &pid), ("lb", &lb)], 2.0, 20.0);
        let lines: Vec<_> = t.lines().collect();
        assert_eq!(lines.len(), 4, "{t}");
        assert!(lines[0].contains("z 2-6 m") && lines[0].contains("z 18-20 m"));
        assert!(
            lines[2].starts_with("| pid | 100.0% (1/1) | 0.0% (0/0) | 0.0% (0/0) | 0.0% (0/1) |")
        );
        assert!(lines[3].contains("| 100.0% (1/1) | 0.0% (0/0) |"));
        assert!(altitude_table(&[], 2.0, 20.0).is_empty());
        let t = outcome_table(&[("pid", &pid), ("lb", &lb)], 20.0);
        assert!(
            t.contains("| pid | 1 | 0 / 0 | 0 / 1 | 0 / 0 |") && t.contains("| lb | 2 | 0 / 0 |"),
            "{t}"
        );
    }

    #[test]
    fn endings_tell_the_side_of_the_band_and_near_from_on_the_way() {
        let mut r = result(15.0, "failure");
        r.final_altitude_m = 20.3;
        assert_eq!(r.ending(20.0), Ending::Above { near: false });
        r.closest_m = NEAR_TARGET_M;
        assert_eq!(r.ending(20.0), Ending::Above { near: true });
        r.final_altitude_m = 0.1;
        assert_eq!(r.ending(20.0), Ending::Below { near: true });
        let mut t = result(5.0, "truncated");
        t.closest_m = 1.2;
        assert_eq!(t.ending(20.0), Ending::Truncated { near: true });
        assert_eq!(result(5.0, "success").ending(20.0), Ending::Success);
    }
}
