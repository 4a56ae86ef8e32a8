//! An ablation of the learning-based controller on Table 1's evaluation episodes: the LB policy
//! flies as trained, but the tau increments of the chosen axes are dropped, so those axes keep the
//! nominal poles. It tells which axes' adaptation helps and which hurts (the fixed-pole PID is the
//! case "all frozen"; "none frozen" is the LB row of Table 1).
//!
//!   cargo run --release --example ablate -- [POLICY] [EPISODES] [THREADS] [SCENARIO] [D_REACHED]
//!
//! D_REACHED overrides the scenario's reach radius (m): training used 3, 2 and then 1 m.
//!
//! The frozen axes' taus stay nominal, so the policy also sees other taus and gains than it would
//! have made itself: this is a diagnostic, not a controller.
mod common;

use anyhow::{Context, Result};
use common::{Episodes, Positions};
use gustpilot::control::LowLevel;
use gustpilot::eval::table;
use gustpilot::policy::ControllerChoice;
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{Agent, LbAgent, Learned};
use gustpilot::task::{Outcome, StateStack, VehicleObs};

/// The LB agent with the increments of some axes (roll, pitch, thrust) set to zero.
struct Frozen {
    inner: LbAgent,
    frozen: [bool; 3],
}

impl Agent for Frozen {
    fn kind(&self) -> ControllerChoice {
        self.inner.kind()
    }
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.inner.action_bounds()
    }
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        self.inner.reset(first, target);
    }
    fn observe(&mut self, obs: &VehicleObs, target: [f64; 3]) {
        self.inner.observe(obs, target);
    }
    fn state(&self) -> &StateStack {
        self.inner.state()
    }
    fn end_episode(&mut self, outcome: Outcome) {
        self.inner.end_episode(outcome);
    }
    fn apply(&mut self, action: &[f64], obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let mut a = action.to_vec();
        for (axis, &f) in self.frozen.iter().enumerate() {
            if f {
                for v in a.iter_mut().skip(3 * axis).take(3) {
                    *v = 0.0;
                }
            }
        }
        self.inner.apply(&a, obs, target, dt_s)
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let policy = args
        .get(1)
        .map_or("policies/lb.safetensors", String::as_str);
    let at = Positions {
        episodes: 2,
        threads: Some(3),
        scenario: 4,
        d_reached: 5,
    };
    let ep = Episodes::from_args(&args, &at, 2)?;
    let net = PolicyNet::load(std::path::Path::new(policy))
        .with_context(|| format!("loading {policy}"))?;
    let cases: [(&str, [bool; 3]); 5] = [
        ("lb (nothing frozen)", [false; 3]),
        ("lb, thrust frozen", [false, false, true]),
        ("lb, roll+pitch frozen", [true, true, false]),
        ("lb, all frozen (= pid)", [true; 3]),
        ("lb, roll frozen", [true, false, false]),
    ];
    let mut rows = Vec::new();
    for (name, frozen) in cases {
        rows.push(ep.summary(name, || {
            let agent = Frozen {
                inner: LbAgent::new(&ep.scenario.limits),
                frozen,
            };
            Learned::with_agent(net.clone(), agent)
        })?);
    }
    println!(
        "{policy}, {} episodes of scenario {}, reach radius {} m",
        ep.episodes.len(),
        ep.scenario_name,
        ep.scenario.task.eval_d_reached_m
    );
    print!("{}", table(&rows));
    Ok(())
}
