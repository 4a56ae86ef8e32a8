//! A run's logs: the CSV files (`episodes.csv`, `losses.csv`, `eval.csv`) appended row by row and cut
//! back to a checkpoint on resume, the loss sums of the row in progress, the recent-episodes window
//! of the progress bar, and the training curve redrawn from the files.

use std::fmt::Write as _;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::Path;

use super::error::{TrainError, io};
use serde::{Deserialize, Serialize};

use super::TrainState;
use crate::agent::Losses;
use crate::task::Outcome;
use crate::util::fs::write_atomic;

/// Header of `episodes.csv`.
pub(super) const EPISODES_HEADER: &str =
    "episode,step,steps,reward,outcome,d_reached,final_distance_m";
/// Header of `eval.csv`.
pub(super) const EVAL_HEADER: &str = "step,episode,success,mean_steps,mean_reward";

/// Sums of the SAC losses over the updates of the `losses.csv` row in progress. A checkpoint's
/// `state.json` holds them as the array `[q1, q2, v, pi, alpha_loss, alpha, log_pi]`, the column
/// order of `losses.csv` ([`LossSums::COLUMNS`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 7]", into = "[f64; 7]")]
pub struct LossSums(pub Losses);

impl LossSums {
    /// The `losses.csv` columns after `step,updates`, in order.
    pub const COLUMNS: [&'static str; 7] = Losses::NAMES;

    /// Adds one update's losses.
    pub fn add(&mut self, l: &Losses) {
        let mut sum = self.0.to_array();
        for (s, x) in sum.iter_mut().zip(l.to_array()) {
            *s += x;
        }
        self.0 = Losses::from_array(sum);
    }

    /// The `losses.csv` header.
    pub fn header() -> String {
        format!("step,updates,{}", Self::COLUMNS.join(","))
    }

    /// The `losses.csv` row of `n` updates summed here, at `step` after `updates` updates.
    pub fn row(&self, step: u64, updates: u64, n: u64) -> String {
        let mut line = format!("{step},{updates}");
        for v in self.0.to_array() {
            let _ = write!(line, ",{:.6}", v / n as f64);
        }
        line
    }
}

impl From<[f64; 7]> for LossSums {
    fn from(a: [f64; 7]) -> Self {
        Self(Losses::from_array(a))
    }
}

impl From<LossSums> for [f64; 7] {
    fn from(l: LossSums) -> Self {
        l.0.to_array()
    }
}

/// One finished episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Episode number (from 1).
    pub episode: u64,
    /// Environment step at its end.
    pub step: u64,
    /// Its length.
    pub steps: u32,
    /// Sum of rewards.
    pub reward: f64,
    /// How it ended (`success`, `failure` or `truncated` in the CSV).
    pub outcome: Outcome,
    /// The reach radius it ran with, m.
    pub d_reached: f64,
    /// Distance to the target at its end, m.
    pub final_distance_m: f64,
}

/// One periodic evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRow {
    /// Environment step.
    pub step: u64,
    /// Episodes finished by then.
    pub episode: u64,
    /// Success rate.
    pub success: f64,
    /// Mean steps.
    pub mean_steps: f64,
    /// Mean total reward.
    pub mean_reward: f64,
}

/// A CSV file that rows are appended to, flushed row by row.
pub(super) struct Csv {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl Csv {
    pub(super) fn open(path: &Path, header: &str) -> Result<Self, TrainError> {
        let what = || format!("writing {}", path.display());
        let fresh = !path.exists();
        let mut file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io(format!("opening {}", path.display())))?;
        if fresh {
            writeln!(file, "{header}").map_err(io(what()))?;
        }
        Ok(Self {
            file,
            path: path.to_owned(),
        })
    }

    pub(super) fn row(&mut self, line: &str) -> Result<(), TrainError> {
        let what = || format!("writing {}", self.path.display());
        writeln!(self.file, "{line}").map_err(io(what()))?;
        self.file.flush().map_err(io(what()))
    }
}

/// Rewrites `path` (atomically) without the rows whose first column (a step) is above `step`, and
/// without a torn last line.
pub(super) fn truncate_csv(path: &Path, step_col: usize, step: u64) -> Result<(), TrainError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let mut out = String::new();
    for (i, line) in text.split_inclusive('\n').enumerate() {
        if !line.ends_with('\n') {
            break; // torn
        }
        let keep = i == 0
            || line
                .split(',')
                .nth(step_col)
                .and_then(|v| v.trim().parse::<u64>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
        }
    }
    Ok(write_atomic(path, out.as_bytes())?)
}

/// The data rows of one of the run's CSV files (none if it is missing), each parsed by `row`;
/// a row that does not parse is skipped.
pub(super) fn read_rows<T>(path: &Path, row: impl Fn(&[&str]) -> Option<T>) -> Vec<T> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| row(&l.split(',').collect::<Vec<_>>()))
        .collect()
}

pub(super) fn read_episodes(path: &Path) -> Vec<EpisodeRow> {
    read_rows(path, |f| {
        Some(EpisodeRow {
            episode: f.first()?.parse().ok()?,
            step: f.get(1)?.parse().ok()?,
            steps: f.get(2)?.parse().ok()?,
            reward: f.get(3)?.parse().ok()?,
            outcome: f.get(4)?.parse().ok()?,
            d_reached: f.get(5)?.parse().ok()?,
            final_distance_m: f.get(6)?.parse().ok()?,
        })
    })
}

pub(super) fn read_evals(path: &Path) -> Vec<EvalRow> {
    read_rows(path, |f| {
        Some(EvalRow {
            step: f.first()?.parse().ok()?,
            episode: f.get(1)?.parse().ok()?,
            success: f.get(2)?.parse().ok()?,
            mean_steps: f.get(3)?.parse().ok()?,
            mean_reward: f.get(4)?.parse().ok()?,
        })
    })
}

/// Mean over the last `window` values at each index (the paper's "per 100 episodes over a moving
/// window of 100").
pub fn moving_mean(v: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len());
    let mut sum = 0.0;
    for i in 0..v.len() {
        sum += v[i];
        if i >= window {
            sum -= v[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    out
}

/// The figure caption of a run: the command, how far it got, the machine.
pub(super) fn run_caption(st: &TrainState) -> String {
    format!(
        "gustpilot train --controller {} --seed {} --threads {} ({:?} SAC): {} steps, {} episodes; {}",
        st.controller.name(),
        st.cfg.seed,
        st.cfg.threads,
        st.cfg.sac.variant,
        st.step,
        st.episodes,
        crate::util::machine::machine()
    )
}

/// Redraws `training_curve.svg` from the run's CSVs.
pub fn plot_run(out: &Path, caption: &str) -> Result<(), TrainError> {
    let eps = read_episodes(&out.join("episodes.csv"));
    let evals = read_evals(&out.join("eval.csv"));
    let rewards: Vec<f64> = eps.iter().map(|e| e.reward).collect();
    let success: Vec<f64> = eps
        .iter()
        .map(|e| {
            if e.outcome == Outcome::Success {
                100.0
            } else {
                0.0
            }
        })
        .collect();
    let evals: Vec<(f64, f64)> = evals
        .iter()
        .map(|e| (e.episode as f64, e.success))
        .collect();
    Ok(crate::plot::training_curve_svg(
        &out.join("training_curve.svg"),
        &moving_mean(&rewards, 100),
        &moving_mean(&success, 100),
        &evals,
        caption,
    )?)
}

pub(super) struct Recent {
    pub(super) rewards: std::collections::VecDeque<f64>,
    pub(super) success: std::collections::VecDeque<f64>,
}

impl Recent {
    pub(super) fn push(&mut self, r: f64, s: bool) {
        if self.rewards.len() == 100 {
            self.rewards.pop_front();
            self.success.pop_front();
        }
        self.rewards.push_back(r);
        self.success.push_back(f64::from(u8::from(s)));
    }
    pub(super) fn mean(v: &std::collections::VecDeque<f64>) -> f64 {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }
}
