//! The held-out curves of several `direct` runs on one plot: success against minutes since each run
//! started, with `pid-best` on the same held-out episodes as the dashed line. Reads each run's
//! `curve.csv` and `summary.json` (`gustpilot train --controller direct` writes them) and writes
//! `OUT.svg` and `OUT.csv` (one row per run and evaluation).
//!
//!   cargo run --release --example direct_curves -- OUT CAPTION RUN_DIR...
//!
//! e.g. the three lee-gust seeds of `config/sweep.direct.toml`:
//!   cargo run --release --example direct_curves -- results/direct/lee-gust/curve "direct, lee-gust" \
//!     runs/sweep-direct/direct-lee-gust-s0 runs/sweep-direct/direct-lee-gust-s1 runs/sweep-direct/direct-lee-gust-s2

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// One held-out evaluation: minutes since the run started, success %, env steps.
type Point = (f64, f64, u64);

/// The points of one run's `curve.csv` and its `pid-best` level from `summary.json`.
fn read_run(dir: &Path) -> Result<(Vec<Point>, f64)> {
    let path = dir.join("curve.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .context("an empty curve.csv")?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (wall, steps, success) = (col("wall_s")?, col("env_steps")?, col("success_pct")?);
    let mut points = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64> {
            f.get(i)
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("{}: bad row {line:?}", path.display()))
        };
        points.push((num(wall)? / 60.0, num(success)?, num(steps)? as u64));
    }
    let summary = dir.join("summary.json");
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary)
            .with_context(|| format!("reading {}", summary.display()))?,
    )
    .with_context(|| format!("parsing {}", summary.display()))?;
    let pid_best = s["pid_best_pct"]
        .as_f64()
        .with_context(|| format!("{}: no pid_best_pct", summary.display()))?;
    Ok((points, pid_best))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        bail!("usage: direct_curves OUT CAPTION RUN_DIR...");
    }
    let out = PathBuf::from(&args[0]);
    let caption = &args[1];
    let mut series = Vec::new();
    let mut csv = String::from("run,minutes,env_steps,success_pct\n");
    let mut pid_best = None;
    for dir in &args[2..] {
        let dir = Path::new(dir);
        let (points, level) = read_run(dir)?;
        if pid_best.is_some_and(|p: f64| p != level) {
            bail!(
                "{}: pid-best {level} % on its held-out episodes, another run's {pid_best:?}: not the same episodes",
                dir.display()
            );
        }
        pid_best = Some(level);
        let name = dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        for (m, s, steps) in &points {
            csv.push_str(&format!("{name},{m:.3},{steps},{s:.2}\n"));
        }
        series.push((name, points.iter().map(|(m, s, _)| (*m, *s)).collect()));
    }
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let csv_path = out.with_extension("csv");
    gustpilot::util::fs::write_atomic(&csv_path, csv.as_bytes())?;
    let svg = out.with_extension("svg");
    gustpilot::plot::wall_time_curve_svg(
        &svg,
        &series,
        pid_best.map(|p| ("pid-best", p)),
        &format!(
            "{caption}: held-out success vs minutes ({})",
            gustpilot::util::machine::machine()
        ),
    )?;
    println!("wrote {} and {}", csv_path.display(), svg.display());
    Ok(())
}
