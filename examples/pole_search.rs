//! How good can a PID with *fixed* poles get in this scenario? A grid search over constant taus,
//! one group of axes at a time, on the evaluation episodes of a scenario. It bounds what the
//! learning-based controller could gain by merely moving its poles to better constant values, and
//! it tells whether some thrust poles avoid the altitude-band exits of the nominal PID (the
//! paper's thrust floor T >= m g, docs/scenario.md).
//!
//!   cargo run --release --example pole_search -- [AXES] [EPISODES] [THREADS] [SCENARIO] [D_REACHED]
//!
//! AXES: `thrust` (the thrust axis's taus vary, roll and pitch stay nominal), `tilt` (roll and pitch
//! vary together, thrust nominal) or `all` (one triple for every axis). Each axis's triple is drawn
//! with repetition from a fixed set of values in [0.1, 3] s, sorted descending (the gains are
//! symmetric in the taus). The output is the nominal PID's row and the ten best triples by success,
//! as a Markdown table.
mod common;

use anyhow::{Result, bail};
use common::{Episodes, Positions};
use gustpilot::control::{ControlLimits, LowLevel, PolePlacementPid};
use gustpilot::eval::{Summary, table};
use gustpilot::policy::Policy;
use gustpilot::task::VehicleObs;

/// The tau values a triple is drawn from, s.
const VALUES: [f64; 8] = [0.1, 0.25, 0.5, 0.875, 1.0, 1.5, 2.5, 3.0];

/// A PID whose poles stay at the given taus for the whole episode.
struct ConstantPoles {
    taus: [f64; 9],
    pid: PolePlacementPid,
    limits: ControlLimits,
}

impl ConstantPoles {
    fn new(taus: [f64; 9], limits: &ControlLimits) -> Result<Self> {
        Ok(Self {
            taus,
            pid: PolePlacementPid::with_taus(&taus)?,
            limits: limits.clone(),
        })
    }
}

impl Policy for ConstantPoles {
    fn name(&self) -> &str {
        "constant poles"
    }

    fn reset(&mut self, _first: &VehicleObs, _target: [f64; 3]) {
        // Valid by construction: the same taus were accepted in `new`.
        if let Ok(pid) = PolePlacementPid::with_taus(&self.taus) {
            self.pid = pid;
        }
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let e = [
            obs.pos[0] - target[0],
            obs.pos[1] - target[1],
            obs.pos[2] - target[2],
        ];
        self.pid
            .step(e, obs.vel, obs.euler[2], dt_s, &self.limits)
            .0
    }
}

/// Every descending triple drawn with repetition from [`VALUES`].
fn triples() -> Vec<[f64; 3]> {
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

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let axes = args.get(1).map_or("thrust", String::as_str);
    let at = Positions {
        episodes: 2,
        threads: Some(3),
        scenario: 4,
        d_reached: 5,
    };
    let ep = Episodes::from_args(&args, &at, 1)?;
    let nominal = [2.5, 1.0, 0.875];
    let place = |t: [f64; 3]| -> Result<[f64; 9]> {
        let per_axis = match axes {
            "thrust" => [nominal, nominal, t],
            "tilt" => [t, t, nominal],
            "all" => [t, t, t],
            other => bail!("AXES must be thrust, tilt or all, not {other:?}"),
        };
        Ok(std::array::from_fn(|i| per_axis[i / 3][i % 3]))
    };
    let evaluate = |taus: [f64; 9], name: String| -> Result<Summary> {
        ep.summary(&name, || ConstantPoles::new(taus, &ep.scenario.limits))
    };
    let fmt = |t: [f64; 3]| format!("({}, {}, {})", t[0], t[1], t[2]);
    let nominal_row = evaluate(place(nominal)?, format!("nominal {}", fmt(nominal)))?;
    let mut rows = Vec::new();
    for t in triples() {
        rows.push(evaluate(place(t)?, format!("{axes} {}", fmt(t)))?);
    }
    rows.sort_by(|a, b| {
        b.success_rate_pct
            .total_cmp(&a.success_rate_pct)
            .then(b.mean_reward_per_step.total_cmp(&a.mean_reward_per_step))
    });
    let searched = rows.len();
    rows.truncate(10);
    rows.insert(0, nominal_row);
    println!(
        "constant-pole PID, {axes} taus searched over {searched} triples, {} episodes of scenario \
         {}, reach radius {} m",
        ep.episodes.len(),
        ep.scenario_name,
        ep.scenario.task.eval_d_reached_m
    );
    print!("{}", table(&rows));
    Ok(())
}
