//! `gustpilot headroom`: how much any pole schedule, and any controller within the limits, can gain.

use std::path::PathBuf;

use anyhow::{Context, Result};

#[derive(clap::Args)]
pub(crate) struct HeadroomArgs {
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Episodes of the search set (the scenario's `[baselines] search_seed`; never Table 1's).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output folder for headroom.md (the report) and headroom.json.
    #[arg(long, default_value = "runs/headroom")]
    out: PathBuf,
}

pub(crate) fn headroom(args: HeadroomArgs) -> Result<()> {
    use gustpilot::eval::headroom;
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let extra = headroom::stage_grid(&scenario.baselines.best_taus);
    let total = (headroom::grid(&scenario.baselines.best_taus, &extra).len() + 6) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "headroom [{bar:40}] {pos}/{len} configurations {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let report = headroom::headroom(&scenario, args.episodes, args.threads, &extra, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let command = format!(
        "gustpilot headroom --scenario {} --episodes {} ({})",
        args.scenario,
        args.episodes,
        gustpilot::util::machine::machine()
    );
    let md = report.markdown(&scenario, &command);
    gustpilot::util::fs::write_atomic(&args.out.join("headroom.md"), md.as_bytes())?;
    let json = serde_json::to_vec_pretty(&report).context("encoding headroom.json")?;
    gustpilot::util::fs::write_atomic(&args.out.join("headroom.json"), &json)?;
    println!("{md}");
    println!("wrote {}", args.out.display());
    Ok(())
}
