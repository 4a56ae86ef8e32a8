//! `gustpilot eval`: runs the evaluation protocol and writes the table, the per-episode CSV, JSON
//! and the plots.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gustpilot::eval::run::{Runner, evaluate};
use gustpilot::eval::{self, EpisodeResult, Summary};
use gustpilot::policy::ControllerChoice;
use gustpilot::scenario::Scenario;
use gustpilot_bridge::faults::LinkFaults;
use indicatif::{ProgressBar, ProgressStyle};

use super::LinkFaultArgs;

#[derive(clap::Args)]
pub(crate) struct EvalArgs {
    /// Controllers, comma-separated: pid (nominal poles), pid-best (the scenario's best constant poles),
    /// lb-script (the scripted tau schedule towards them), lb, mf.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "pid")]
    controllers: Vec<gustpilot::policy::ControllerChoice>,
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Fly the scenario with every wind source off (field, gusts, turbulence): the calm-air twin.
    #[arg(long)]
    calm: bool,
    /// Number of episodes (default: the scenario's, 500).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the episode set (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (in process) or vehicle processes (--over-mavlink).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Fly every episode through `gustpilot sim --lockstep` processes over MAVLink.
    #[arg(long)]
    over_mavlink: bool,
    /// Link faults of those vehicles (with --over-mavlink; see `gustpilot sim --help`).
    #[command(flatten)]
    faults: LinkFaultArgs,
    /// Policy files, "lb=PATH,mf=PATH" (default: policies/lb.safetensors, policies/mf.safetensors).
    #[arg(long, value_delimiter = ',', value_parser = parse_policy)]
    policy: Vec<(ControllerChoice, PathBuf)>,
    /// Output folder for summary.json, episodes.csv and the plots.
    #[arg(long, default_value = "runs/eval")]
    out: PathBuf,
}

impl From<EvalArgs> for EvalOptions {
    fn from(a: EvalArgs) -> Self {
        Self {
            controllers: a.controllers,
            scenario: a.scenario,
            calm: a.calm,
            episodes: a.episodes,
            seed: a.seed,
            threads: a.threads,
            over_mavlink: a.over_mavlink,
            link_faults: a.faults.faults(),
            policies: a.policy,
            out: a.out,
        }
    }
}

/// Options of `gustpilot eval`.
pub(crate) struct EvalOptions {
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
    pub policies: Vec<(ControllerChoice, PathBuf)>,
    /// Output folder.
    pub out: PathBuf,
}

/// `--policy NAME=PATH`: a learned controller and its policy file.
fn parse_policy(s: &str) -> Result<(ControllerChoice, PathBuf), String> {
    let Some((k, v)) = s.split_once('=') else {
        return Err(format!("--policy takes NAME=PATH, got `{s}`"));
    };
    let c: ControllerChoice = k.parse().map_err(|e| format!("{e}"))?;
    if !c.learned() {
        return Err(format!("the {c} controller has no policy file"));
    }
    Ok((c, PathBuf::from(v)))
}

fn policy_path(opts: &EvalOptions, c: ControllerChoice) -> Option<PathBuf> {
    opts.policies
        .iter()
        .find(|(k, _)| *k == c)
        .map(|(_, p)| p.clone())
}

/// Runs `gustpilot eval`.
pub(crate) fn run(opts: EvalOptions) -> Result<()> {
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
        let path = policy_path(&opts, c);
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
        "paper": opts.controllers.iter().filter_map(|&c| eval::paper_row(c)).collect::<Vec<_>>(),
    });
    gustpilot::util::fs::write_atomic(
        &opts.out.join("summary.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    gustpilot::util::fs::write_atomic(&opts.out.join("table.md"), table.as_bytes())?;
    // Plots.
    let field = scenario.plot_field();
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
            gustpilot::util::machine::machine()
        );
        gustpilot::plot::trajectories_over_wind_svg(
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
    let distance = |r: &eval::EpisodeResult| gustpilot::task::distance(r.target, start);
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
            gustpilot::util::machine::machine()
        )
    };
    gustpilot::plot::success_binned_svg(
        &opts.out.join("success_vs_distance.svg"),
        &binned(&distance, (area.lo / 5.0).floor() * 5.0, max_distance, 5.0),
        ((area.lo / 5.0).floor() * 5.0, max_distance),
        "distance from the start to the target [m]",
        &caption("target distance"),
    )?;
    gustpilot::plot::success_binned_svg(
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
