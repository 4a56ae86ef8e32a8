//! `gustpilot pole-search`: the best constant poles of a scenario.

use std::path::PathBuf;

use anyhow::{Context, Result};

#[derive(clap::Args)]
pub(crate) struct PoleSearchArgs {
    #[arg(long, default_value = "lee-gust", help = gustpilot::scenario::scenario_help())]
    scenario: String,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output folder for search.md (the report) and baselines.toml (the lines for the scenario).
    #[arg(long, default_value = "runs/pole-search")]
    out: PathBuf,
}

pub(crate) fn pole_search(args: PoleSearchArgs) -> Result<()> {
    use gustpilot::eval::pole_search;
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let total = (pole_search::triples().len() * pole_search::Stage::ORDER.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "pole search [{bar:40}] {pos}/{len} candidates {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let report = pole_search::search(&scenario, args.threads, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let command = format!("gustpilot pole-search --scenario {}", args.scenario);
    let md = report.markdown(&scenario, &command);
    gustpilot::util::fs::write_atomic(&args.out.join("search.md"), md.as_bytes())?;
    let toml_lines = format!(
        "# gustpilot pole-search --scenario {}: {}\n[baselines]\nbest_taus = {:?}\n",
        args.scenario,
        pole_search::describe(&report.best.taus),
        report.best.taus
    );
    gustpilot::util::fs::write_atomic(&args.out.join("baselines.toml"), toml_lines.as_bytes())?;
    println!("{md}");
    println!("wrote {}", args.out.display());
    Ok(())
}
