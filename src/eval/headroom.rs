//! `gustpilot headroom`: how much any pole schedule, and any controller within the limits, can gain
//! over the best constant poles of a scenario.
//!
//! Everything runs on the scenario's search episodes (`[baselines] search_seed`, targets drawn from
//! the evaluation area like Table 1's; never the evaluation's own seed), with the evaluation's reach
//! radius and step limit.
//! - **Pole schedules**: a grid of constant pole sets (the pole search's last two stages around the
//!   scenario's best poles: every thrust triple with roll and pitch at their best, every roll-and-pitch
//!   triple with thrust at its best) flown on the same episodes. From each episode's outcome under
//!   each set: the best single set, the greedy cover by 1-5 sets (each added set wins the most
//!   episodes not yet won), the clairvoyant choice (an episode counts when any set wins it: what a
//!   schedule that picks the right constant poles for each episode in hindsight reaches), the episodes
//!   few sets win, and success by the target's altitude and distance.
//! - **The authority ceiling**: the PID with the best poles told the true wind force at the vehicle
//!   at every step (feed-forward: `-F / m` added to its acceleration, within its limits), and the same
//!   with a wider thrust box ([`WIDE_BOX_M_S2`] around hover): what is left when the disturbance is
//!   known, and when the authority is not the limit.

use std::sync::{Arc, Mutex};

use serde::Serialize;

use crate::control::{ControlLimits, LowLevel, PolePlacementPid};
use crate::env::{Backend, EnvError, InProcess};
use crate::eval::pole_search::{self, Stage};
use crate::eval::{self, EpisodeResult, EvalError, SuccessBin};
use crate::policy::Policy;
use crate::scenario::Scenario;
use crate::task::{EpisodeSpec, VehicleObs, distance, episode_set};

/// The thrust box of the ceiling's wider-authority rows: this much above and below hover, m/s^2.
pub const WIDE_BOX_M_S2: f64 = 9.0;

/// The largest cover reported.
pub const MAX_COVER: usize = 5;

/// A pole set "rarely" wins an episode when fewer than this fraction of the grid's sets win it.
pub const RARE_FRACTION: f64 = 0.1;

/// The wind force at the vehicle after the latest step (world ENU, N), shared between the backend
/// that reads it and the policy that cancels it.
type ForceCell = Arc<Mutex<[f64; 3]>>;

/// The in-process vehicle, publishing the true wind force at the vehicle after each reset and step.
struct ForceProbe {
    inner: InProcess,
    force: ForceCell,
}

impl ForceProbe {
    fn publish(&self) {
        let f = self.inner.autopilot().state().wind_force_enu;
        if let Ok(mut cell) = self.force.lock() {
            *cell = f.into();
        }
    }
}

impl Backend for ForceProbe {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        let obs = self.inner.reset(start, gust_seed)?;
        self.publish();
        Ok(obs)
    }

    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        let obs = self.inner.step(cmd)?;
        self.publish();
        Ok(obs)
    }

    fn wind(&self) -> Option<[f64; 3]> {
        self.inner.wind()
    }
}

/// The PID with constant poles (as `pid` and `pid-best` fly it) and, given the backend's wind force,
/// that force fed forward: `-F / m` added to its acceleration.
struct HeadroomPid {
    taus: [f64; 9],
    pid: PolePlacementPid,
    limits: ControlLimits,
    force: Option<ForceCell>,
}

impl Policy for HeadroomPid {
    fn name(&self) -> &str {
        "headroom"
    }

    fn reset(&mut self, _first: &VehicleObs, _target: [f64; 3]) {
        if let Ok(pid) = PolePlacementPid::with_taus(&self.taus) {
            self.pid = pid;
        }
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let m = self.limits.mass_kg;
        let ff = self.force.as_ref().map(|cell| {
            let f = cell.lock().map(|f| *f).unwrap_or([0.0; 3]);
            [-f[0] / m, -f[1] / m, -f[2] / m]
        });
        let e = [
            obs.pos[0] - target[0],
            obs.pos[1] - target[1],
            obs.pos[2] - target[2],
        ];
        self.pid
            .step_with_feedforward(e, obs.vel, obs.euler[2], dt_s, &self.limits, ff)
            .0
    }
}

/// One row of the authority ceiling.
#[derive(Debug, Clone, Serialize)]
pub struct CeilingRow {
    /// What flies.
    pub controller: String,
    /// Whether the true wind force is fed forward.
    pub feedforward: bool,
    /// Thrust box above / below hover, m/s^2.
    pub thrust_box_m_s2: (f64, f64),
    /// Success on the episodes, %.
    pub success_pct: f64,
}

/// One pole set's line of a report: its taus and success.
#[derive(Debug, Clone, Serialize)]
pub struct PoleSet {
    /// `[roll.., pitch.., thrust..]`, s.
    pub taus: [f64; 9],
    /// Success on the episodes, %.
    pub success_pct: f64,
}

/// Success by a binned quantity for the best single set and the clairvoyant choice.
#[derive(Debug, Clone, Serialize)]
pub struct Breakdown {
    /// The quantity ("target altitude [m]", "target distance [m]").
    pub quantity: &'static str,
    /// The best single set's bins.
    pub best: Vec<SuccessBin>,
    /// The clairvoyant choice's bins.
    pub clairvoyant: Vec<SuccessBin>,
}

/// What `gustpilot headroom` measured.
#[derive(Debug, Clone, Serialize)]
pub struct HeadroomReport {
    /// The scenario.
    pub scenario: String,
    /// The episodes' seed (the scenario's search seed).
    pub seed: u64,
    /// Episodes.
    pub episodes: usize,
    /// Pole sets in the grid.
    pub sets: usize,
    /// The nominal poles.
    pub nominal: PoleSet,
    /// The scenario's best constant poles (`pid-best`).
    pub pid_best: PoleSet,
    /// The grid's best single set.
    pub best: PoleSet,
    /// The greedy cover by 1..=[`MAX_COVER`] sets: the sets and the success of the union.
    pub cover: Vec<(Vec<[f64; 9]>, f64)>,
    /// Success when each episode gets the set that wins it, if any, %.
    pub clairvoyant_pct: f64,
    /// Episodes won by at least one set but by fewer than [`RARE_FRACTION`] of the sets.
    pub rare_episodes: usize,
    /// Success by target altitude and distance.
    pub breakdowns: Vec<Breakdown>,
    /// The authority ceiling.
    pub ceiling: Vec<CeilingRow>,
}

/// The default grid around `best`: every thrust triple with roll and pitch at `best`'s, and every
/// roll-and-pitch triple with thrust at `best`'s.
pub fn stage_grid(best: &[f64; 9]) -> Vec<[f64; 9]> {
    [Stage::Thrust, Stage::Tilt]
        .iter()
        .flat_map(|stage| {
            pole_search::triples()
                .into_iter()
                .map(|t| stage.place(t, best))
        })
        .collect()
}

/// The sets flown: the nominal poles, `best`, then `extra` (each set once).
pub fn grid(best: &[f64; 9], extra: &[[f64; 9]]) -> Vec<[f64; 9]> {
    let mut out = vec![PolePlacementPid::nominal().taus(), *best];
    for taus in extra {
        if !out.contains(taus) {
            out.push(*taus);
        }
    }
    out
}

/// The greedy cover of `wins` (one row of per-episode wins per set) by up to `k` sets: each step
/// adds the set that wins the most episodes not yet won (the lower index on a tie). Returns the sets'
/// indices and the number of episodes won by the union after each step; it stops early when no set
/// adds an episode.
pub fn greedy_cover(wins: &[Vec<bool>], k: usize) -> Vec<(usize, usize)> {
    let n = wins.first().map_or(0, Vec::len);
    let mut won = vec![false; n];
    let mut out = Vec::new();
    for _ in 0..k {
        let gain = |row: &Vec<bool>| row.iter().zip(&won).filter(|(w, d)| **w && !**d).count();
        let Some((i, g)) = wins
            .iter()
            .enumerate()
            .map(|(i, r)| (i, gain(r)))
            .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
        else {
            break;
        };
        if g == 0 {
            break;
        }
        for (d, w) in won.iter_mut().zip(&wins[i]) {
            *d |= *w;
        }
        out.push((i, won.iter().filter(|w| **w).count()));
    }
    out
}

fn pct(k: usize, n: usize) -> f64 {
    if n == 0 {
        0.0
    } else {
        100.0 * k as f64 / n as f64
    }
}

fn rate(results: &[EpisodeResult]) -> f64 {
    pct(
        results.iter().filter(|r| r.success()).count(),
        results.len(),
    )
}

/// The limits with a thrust box of `WIDE_BOX_M_S2` above and below hover.
fn wide(limits: &ControlLimits) -> ControlLimits {
    ControlLimits {
        max_extra_accel_m_s2: WIDE_BOX_M_S2,
        max_descent_accel_m_s2: WIDE_BOX_M_S2,
        ..limits.clone()
    }
}

/// Runs the headroom study of `scenario` on `episodes` search episodes with `threads` workers, over
/// the grid of the nominal poles, the scenario's best and `extra` ([`stage_grid`] for the study
/// `gustpilot headroom` runs); `progress(done, total)` after each flown configuration.
///
/// # Errors
/// If the environment cannot be built or a pole set is invalid.
pub fn headroom(
    scenario: &Scenario,
    episodes: usize,
    threads: usize,
    extra: &[[f64; 9]],
    progress: impl Fn(usize, usize),
) -> Result<HeadroomReport, EvalError> {
    let specs: Vec<EpisodeSpec> = episode_set(
        scenario.baselines.search_seed,
        episodes,
        &scenario.task.evaluation_area,
    );
    let best_taus = scenario.baselines.best_taus;
    let sets = grid(&best_taus, extra);
    let total = sets.len() + 6;
    // Every configuration flies the same PID; `feedforward` adds the wind force's cancellation.
    let fly = |taus: [f64; 9], limits: &ControlLimits, feedforward: bool| {
        let mut s = scenario.clone();
        s.limits = limits.clone();
        eval::run_parallel(
            &specs,
            &s,
            threads,
            |_| false,
            || {
                let force: ForceCell = Arc::new(Mutex::new([0.0; 3]));
                let backend = ForceProbe {
                    inner: InProcess::new(&s)?,
                    force: force.clone(),
                };
                let policy = HeadroomPid {
                    taus,
                    pid: PolePlacementPid::with_taus(&taus)
                        .map_err(|e| EvalError::Policy(e.into()))?,
                    limits: limits.clone(),
                    force: feedforward.then_some(force),
                };
                Ok((backend, policy))
            },
            || {},
        )
    };
    let limits = &scenario.limits;
    let mut wins: Vec<Vec<bool>> = Vec::with_capacity(sets.len());
    for (k, taus) in sets.iter().enumerate() {
        let r = fly(*taus, limits, false)?;
        wins.push(r.iter().map(EpisodeResult::success).collect());
        progress(k + 1, total);
    }
    let n = specs.len();
    let count = |row: &Vec<bool>| row.iter().filter(|w| **w).count();
    let best_index = (0..sets.len())
        .max_by(|&a, &b| count(&wins[a]).cmp(&count(&wins[b])).then(b.cmp(&a)))
        .unwrap_or(0);
    let winners: Vec<usize> = (0..n)
        .map(|e| wins.iter().filter(|row| row[e]).count())
        .collect();
    let clairvoyant: Vec<bool> = winners.iter().map(|&w| w > 0).collect();
    let rare_below = RARE_FRACTION * sets.len() as f64;
    let rare_episodes = winners
        .iter()
        .filter(|&&w| w > 0 && (w as f64) < rare_below)
        .count();
    let cover = greedy_cover(&wins, MAX_COVER)
        .into_iter()
        .scan(Vec::new(), |chosen, (i, won)| {
            chosen.push(sets[i]);
            Some((chosen.clone(), pct(won, n)))
        })
        .collect();
    let area = &scenario.task.evaluation_area;
    let start = [0.0, 0.0, scenario.task.start_altitude_m];
    let best_wins = &wins[best_index];
    let bins = |value: &dyn Fn(&EpisodeSpec) -> f64, won: &[bool], lo: f64, hi: f64, w: f64| {
        let points: Vec<(f64, bool)> = specs.iter().zip(won).map(|(s, &x)| (value(s), x)).collect();
        eval::success_bins(&points, lo, hi, w)
    };
    let altitude = |s: &EpisodeSpec| s.target[2];
    let dist = |s: &EpisodeSpec| distance(s.target, start);
    let max_d = specs.iter().map(dist).fold(0.0, f64::max).ceil();
    let min_d = specs.iter().map(dist).fold(f64::MAX, f64::min).floor();
    let breakdowns = vec![
        Breakdown {
            quantity: "target altitude [m]",
            best: bins(&altitude, best_wins, area.z_lo, area.z_hi, 4.0),
            clairvoyant: bins(&altitude, &clairvoyant, area.z_lo, area.z_hi, 4.0),
        },
        Breakdown {
            quantity: "target distance [m]",
            best: bins(&dist, best_wins, min_d, max_d.max(min_d + 10.0), 10.0),
            clairvoyant: bins(&dist, &clairvoyant, min_d, max_d.max(min_d + 10.0), 10.0),
        },
    ];
    let wide_limits = wide(limits);
    let box_of = |l: &ControlLimits| (l.max_extra_accel_m_s2, l.max_descent_accel_m_s2);
    let mut ceiling = Vec::new();
    let mut done = sets.len();
    for (i, name) in [(0, "pid"), (1, "pid-best")] {
        ceiling.push(CeilingRow {
            controller: name.to_owned(),
            feedforward: false,
            thrust_box_m_s2: box_of(limits),
            success_pct: pct(count(&wins[i]), n),
        });
        for (l, ff) in [(limits, true), (&wide_limits, false), (&wide_limits, true)] {
            let r = fly(sets[i], l, ff)?;
            ceiling.push(CeilingRow {
                controller: name.to_owned(),
                feedforward: ff,
                thrust_box_m_s2: box_of(l),
                success_pct: rate(&r),
            });
            done += 1;
            progress(done, total);
        }
    }
    let set = |i: usize| PoleSet {
        taus: sets[i],
        success_pct: pct(count(&wins[i]), n),
    };
    Ok(HeadroomReport {
        scenario: scenario.name.clone(),
        seed: scenario.baselines.search_seed,
        episodes: n,
        sets: sets.len(),
        nominal: set(0),
        pid_best: set(1),
        best: set(best_index),
        cover,
        clairvoyant_pct: pct(count(&clairvoyant), n),
        rare_episodes,
        breakdowns,
        ceiling,
    })
}

impl HeadroomReport {
    /// The report as Markdown, headed by `command`.
    pub fn markdown(&self, scenario: &Scenario, command: &str) -> String {
        let mut s = format!(
            "# Headroom: scenario `{}`\n\n`{command}`\n\n{} episodes of the search set (seed {}, the \
             evaluation area; Table 1's seed is {}), reach radius {} m, at most {} steps; {} constant \
             pole sets.\n\n## Pole schedules\n\n| what | poles | success |\n|---|---|---|\n",
            self.scenario,
            self.episodes,
            self.seed,
            scenario.eval_seed,
            scenario.task.eval_d_reached_m,
            scenario.task.eval_max_steps,
            self.sets,
        );
        let row = |s: &mut String, what: &str, poles: String, pct: f64| {
            s.push_str(&format!("| {what} | {poles} | {pct:.1}% |\n"));
        };
        row(
            &mut s,
            "nominal poles (`pid`)",
            pole_search::describe(&self.nominal.taus),
            self.nominal.success_pct,
        );
        row(
            &mut s,
            "the scenario's best poles (`pid-best`)",
            pole_search::describe(&self.pid_best.taus),
            self.pid_best.success_pct,
        );
        row(
            &mut s,
            "the grid's best single set",
            pole_search::describe(&self.best.taus),
            self.best.success_pct,
        );
        for (sets, pct) in self.cover.iter().skip(1) {
            let added = sets.last().map(pole_search::describe).unwrap_or_default();
            row(
                &mut s,
                &format!("greedy cover by {} sets", sets.len()),
                format!("adds {added}"),
                *pct,
            );
        }
        row(
            &mut s,
            "clairvoyant (each episode's winning set, in hindsight)",
            "-".into(),
            self.clairvoyant_pct,
        );
        s.push_str(&format!(
            "\n{} episodes are won by at least one set but by fewer than {:.0} % of the sets.\n",
            self.rare_episodes,
            100.0 * RARE_FRACTION
        ));
        for b in &self.breakdowns {
            s.push_str(&format!(
                "\n### Success by {}\n\n| bin | best single set | clairvoyant |\n|---|---|---|\n",
                b.quantity
            ));
            for (x, y) in b.best.iter().zip(&b.clairvoyant) {
                s.push_str(&format!(
                    "| {:.0}-{:.0} | {:.1}% ({}/{}) | {:.1}% ({}/{}) |\n",
                    x.lo,
                    x.hi,
                    x.rate_pct(),
                    x.successes,
                    x.episodes,
                    y.rate_pct(),
                    y.successes,
                    y.episodes
                ));
            }
        }
        s.push_str(
            "\n## The authority ceiling\n\n| controller | wind force fed forward | thrust box above / \
             below hover [m/s^2] | success |\n|---|---|---|---|\n",
        );
        for c in &self.ceiling {
            s.push_str(&format!(
                "| {} | {} | +{} / -{} | {:.1}% |\n",
                c.controller,
                if c.feedforward { "yes" } else { "no" },
                c.thrust_box_m_s2.0,
                c.thrust_box_m_s2.1,
                c.success_pct
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_holds_nominal_best_and_both_stages_once() {
        let best = Scenario::default().baselines.best_taus;
        assert_eq!(stage_grid(&best).len(), 240);
        let g = grid(&best, &stage_grid(&best));
        assert_eq!(g[0], PolePlacementPid::nominal().taus());
        assert_eq!(g[1], best);
        assert!(g.len() <= 2 + 240 && g.len() > 200, "{}", g.len());
        for (i, a) in g.iter().enumerate() {
            assert!(!g[i + 1..].contains(a), "set {i} twice");
            // Every set keeps either the best thrust triple or the best roll and pitch triples.
            assert!(a[6..9] == best[6..9] || a[0..6] == best[0..6] || i == 0);
        }
    }

    #[test]
    fn the_greedy_cover_adds_the_most_new_episodes_first() {
        let wins = vec![
            vec![true, true, false, false, false],
            vec![true, true, true, false, false],
            vec![false, false, false, true, true],
            vec![false, false, false, false, true],
        ];
        let c = greedy_cover(&wins, 5);
        // Set 1 wins 3; then set 2 adds 2; nothing adds more, so the cover stops.
        assert_eq!(c, vec![(1, 3), (2, 5)]);
        assert!(greedy_cover(&[], 3).is_empty());
        assert!(greedy_cover(&[vec![false; 4]], 3).is_empty());
    }

    #[test]
    fn feedforward_none_is_the_plain_step_and_some_moves_the_command() {
        let limits = Scenario::default().limits;
        let mut a = PolePlacementPid::nominal();
        let mut b = PolePlacementPid::nominal();
        let (e, v) = ([1.0, -2.0, 0.5], [0.3, 0.1, -0.2]);
        let plain = a.step(e, v, 0.3, 0.05, &limits);
        let none = b.step_with_feedforward(e, v, 0.3, 0.05, &limits, None);
        assert_eq!(plain.0, none.0);
        assert_eq!(plain.1, none.1);
        let mut c = PolePlacementPid::nominal();
        let up = c.step_with_feedforward(e, v, 0.3, 0.05, &limits, Some([0.0, 0.0, 1.0]));
        assert!((up.1[2] - plain.1[2] - 1.0).abs() < 1e-12);
        assert!(up.0.thrust_n > plain.0.thrust_n);
    }

    #[test]
    fn without_feedforward_it_flies_as_pid_best() {
        let s = Scenario::default();
        let specs = episode_set(s.baselines.search_seed, 3, &s.task.evaluation_area);
        let taus = s.baselines.best_taus;
        let fixed = eval::run_parallel(
            &specs,
            &s,
            1,
            |_| false,
            || {
                Ok((
                    InProcess::new(&s)?,
                    crate::policy::FixedPid::with_taus("pid-best", &taus, &s.limits)?,
                ))
            },
            || {},
        )
        .unwrap();
        let ours = eval::run_parallel(
            &specs,
            &s,
            1,
            |_| false,
            || {
                let force: ForceCell = Arc::new(Mutex::new([0.0; 3]));
                let backend = ForceProbe {
                    inner: InProcess::new(&s)?,
                    force,
                };
                let policy = HeadroomPid {
                    taus,
                    pid: PolePlacementPid::with_taus(&taus).unwrap(),
                    limits: s.limits.clone(),
                    force: None,
                };
                Ok((backend, policy))
            },
            || {},
        )
        .unwrap();
        for (a, b) in fixed.iter().zip(&ours) {
            assert_eq!((a.steps, a.outcome), (b.steps, b.outcome));
            assert_eq!(a.total_reward.to_bits(), b.total_reward.to_bits());
        }
    }

    #[test]
    fn a_small_study_reports_every_part() {
        let s = Scenario::default();
        let extra = stage_grid(&s.baselines.best_taus);
        let extra = [extra[0], extra[130]];
        let r = headroom(&s, 3, 2, &extra, |_, _| {}).unwrap();
        assert_eq!(r.episodes, 3);
        assert_eq!(r.sets, 4);
        assert!(r.clairvoyant_pct >= r.best.success_pct);
        assert!(r.best.success_pct >= r.pid_best.success_pct);
        assert!(r.cover.len() <= MAX_COVER);
        assert!(r.cover.windows(2).all(|w| w[1].1 > w[0].1));
        assert_eq!(r.ceiling.len(), 8);
        assert_eq!(r.breakdowns.len(), 2);
        let md = r.markdown(&s, "gustpilot headroom");
        assert!(md.contains("The authority ceiling") && md.contains("clairvoyant"));
    }
}
