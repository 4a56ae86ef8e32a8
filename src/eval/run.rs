//! `gustpilot eval`: runs the evaluation protocol and writes the table, the per-episode CSV, JSON
//! and the plots.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use gustpilot_bridge::faults::LinkFaults;

use crate::env::{InProcess, spawn_lockstep};
use crate::eval::{self, EpisodeResult, Summary};
use crate::policy::{self, ControllerChoice, Policy};
use crate::scenario::Scenario;

/// Options of `gustpilot eval`.
pub struct EvalOptions {
    /// Controllers to evaluate.
    pub controllers: Vec<ControllerChoice>,
    /// Scenario name or file.
    pub scenario: String,
    /// Fly the scenario with every wind source off.
    pub calm: bool,
    /// Episodes (default: the scenario's).
    pub episodes: Option<usize>,
    /// Episode-set seed (default: the scenario's).
    pub seed: Option<u64>,
    /// Workers.
    pub threads: usize,
    /// Through lockstep vehicle processes.
    pub over_mavlink: bool,
    /// Link faults of those vehicles (`sim --link-*`); off by default.
    pub link_faults: LinkFaults,
    /// "lb=PATH" / "mf=PATH".
    pub policies: Vec<String>,
    /// Output folder.
    pub out: PathBuf,
}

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

fn policy_path(opts: &EvalOptions, c: ControllerChoice) -> Result<Option<PathBuf>> {
    for p in &opts.policies {
        let Some((k, v)) = p.split_once('=') else {
            bail!("--policy takes NAME=PATH, got `{p}`");
        };
        if k == c.name() {
            return Ok(Some(PathBuf::from(v)));
        }
    }
    Ok(None)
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
) -> Result<Vec<EpisodeResult>> {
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
    let exe = std::env::current_exe().context("locating the gustpilot binary")?;
    let dir = std::env::temp_dir().join(format!("gustpilot-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let cfg_path = dir.join("sim.toml");
    std::fs::write(
        &cfg_path,
        toml::to_string(&scenario.sim).context("encoding the sim config")?,
    )?;
    let instance = std::sync::atomic::AtomicU16::new(100);
    let children = std::sync::Mutex::new(Vec::new());
    let result = eval::run_parallel(
        episodes,
        scenario,
        threads,
        record,
        || {
            let n = instance.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let (child, backend) =
                spawn_lockstep(&exe, &cfg_path, scenario, n, &runner.link_faults)?;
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

/// Runs `gustpilot eval`.
pub fn run(opts: EvalOptions) -> Result<()> {
    let mut scenario = Scenario::load(&opts.scenario)?;
    if opts.calm {
        scenario = scenario.calm_twin();
    }
    opts.link_faults
        .validate()
        .context("link faults (--link-*)")?;
    if !opts.link_faults.is_off() && !opts.over_mavlink {
        bail!("link faults act on MAVLink links: add --over-mavlink");
    }
    if let Some(s) = opts.seed {
        scenario.eval_seed = s;
    }
    let episodes = eval::evaluation_episodes(&scenario, opts.episodes);
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut summaries: Vec<Summary> = Vec::new();
    let mut all: Vec<(ControllerChoice, Vec<EpisodeResult>)> = Vec::new();
    for &c in &opts.controllers {
        let bar = ProgressBar::new(episodes.len() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>4} [{bar:40}] {pos}/{len} episodes {elapsed} (eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(c.name());
        let path = policy_path(&opts, c)?;
        let results = evaluate(
            &scenario,
            c,
            path.as_deref(),
            &episodes,
            &Runner {
                threads: opts.threads,
                over_mavlink: opts.over_mavlink,
                link_faults: opts.link_faults,
                bar: &bar,
            },
            |i| i < 24,
        )?;
        bar.finish();
        let s = eval::summarize(c.name(), &results);
        summaries.push(s);
        eval::write_csv(
            &opts.out.join(format!("episodes_{}.csv", c.name())),
            c.name(),
            &results,
        )?;
        all.push((c, results));
    }
    let area = scenario.task.evaluation_area;
    let per_controller: Vec<(&str, &[EpisodeResult])> = all
        .iter()
        .map(|(c, rs)| (c.name(), rs.as_slice()))
        .collect();
    let table = format!(
        "{}\nHow the episodes ended (near: the episode came within {} m of its target first):\n\n{}\nSuccess by target altitude:\n\n{}",
        eval::table(&summaries),
        eval::NEAR_TARGET_M,
        eval::outcome_table(&per_controller, scenario.task.reward.max_altitude_m),
        eval::altitude_table(&per_controller, area.z_lo, area.z_hi)
    );
    let json = serde_json::json!({
        "scenario": scenario.name,
        "episodes": episodes.len(),
        "seed": scenario.eval_seed,
        "over_mavlink": opts.over_mavlink,
        "summaries": summaries,
        "paper": opts.controllers.iter().filter_map(|c| eval::paper_row(c.name())).collect::<Vec<_>>(),
    });
    crate::util::fs::write_atomic(
        &opts.out.join("summary.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    crate::util::fs::write_atomic(&opts.out.join("table.md"), table.as_bytes())?;
    // Plots.
    let field = scenario
        .sim
        .wind
        .field
        .as_ref()
        .map(|_| gustpilot_sim::WindField::hemicyl());
    for (c, results) in &all {
        let trajs: Vec<_> = results
            .iter()
            .filter_map(|r| {
                r.trajectory
                    .as_ref()
                    .map(|t| (t.iter().map(|p| p.pos).collect(), r.target, r.success()))
            })
            .collect();
        let caption = format!(
            "gustpilot eval: {} in `{}`, first {} of {} episodes (green: reached), side view ({})",
            c.name(),
            scenario.name,
            trajs.len(),
            results.len(),
            crate::util::machine::machine()
        );
        crate::plot::trajectories_over_wind_svg(
            &opts.out.join(format!("trajectories_{}.svg", c.name())),
            field.as_ref(),
            scenario.origin_enu,
            &trajs,
            &caption,
        )?;
    }
    let start = [0.0, 0.0, scenario.task.start_altitude_m];
    // Success per bin, as the plot's plain series: (bin centre, success %) of the non-empty bins.
    let binned = |value: &dyn Fn(&eval::EpisodeResult) -> f64, lo: f64, hi: f64, width: f64| {
        all.iter()
            .map(|(c, rs)| {
                let points: Vec<_> = rs.iter().map(|r| (value(r), r.success())).collect();
                let line = eval::success_bins(&points, lo, hi, width)
                    .iter()
                    .filter(|b| b.episodes > 0)
                    .map(|b| (0.5 * (b.lo + b.hi), b.rate_pct()))
                    .collect();
                (c.name().to_owned(), line)
            })
            .collect::<Vec<_>>()
    };
    let distance = |r: &eval::EpisodeResult| crate::task::distance(r.target, start);
    let max_distance = (2.0 * area.hi * area.hi
        + (area.z_hi - start[2])
            .abs()
            .max((area.z_lo - start[2]).abs())
            .powi(2))
    .sqrt()
    .ceil();
    let caption = |what: &str| {
        format!(
            "gustpilot eval: success against {what}, `{}`, {} episodes ({})",
            scenario.name,
            episodes.len(),
            crate::util::machine::machine()
        )
    };
    crate::plot::success_binned_svg(
        &opts.out.join("success_vs_distance.svg"),
        &binned(&distance, (area.lo / 5.0).floor() * 5.0, max_distance, 5.0),
        ((area.lo / 5.0).floor() * 5.0, max_distance),
        "distance from the start to the target [m]",
        &caption("target distance"),
    )?;
    crate::plot::success_binned_svg(
        &opts.out.join("success_vs_altitude.svg"),
        &binned(&|r| r.target[2], area.z_lo, area.z_hi, 2.0),
        (area.z_lo, area.z_hi),
        "target altitude [m]",
        &caption("target altitude"),
    )?;
    println!(
        "\nscenario `{}`, {} episodes (seed {}), {}:\n\n{table}",
        scenario.name,
        episodes.len(),
        scenario.eval_seed,
        if opts.over_mavlink {
            "over MAVLink (lockstep vehicles)"
        } else {
            "in process"
        }
    );
    println!("wrote {}", opts.out.display());
    Ok(())
}
