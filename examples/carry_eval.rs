//! An LB policy trained with `lb_taus = "carry"` or `"carry-until-failure"`, evaluated from two starting points: the nominal
//! poles (what `gustpilot eval` does) and the taus its training run carried at a checkpoint (the
//! poles the agent had tuned by then). The episodes run in order on one thread, each starting where
//! the previous one left the taus (or, under `carry-until-failure`, from nominal after a failure).
//!
//!   cargo run --release --example carry_eval -- RUN [SCENARIO] [D_REACHED] [EPISODES]
//!
//! RUN is a training run folder (`runs/train-lb-carry-s0`): its `policy.safetensors` and the
//! `carried` taus of its newest checkpoint's `state.json`.
mod common;

use anyhow::{Context, Result, bail};
use common::{Episodes, Positions};
use gustpilot::eval::table;
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{Agent, LbAgent, Learned, TauStart};
use std::path::Path;

fn carried_taus(run: &Path) -> Result<[f64; 9]> {
    let read = |p: &Path| -> Result<serde_json::Value> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
    };
    let ptr = read(&run.join("checkpoint.json"))?;
    let dir = ptr["dir"].as_str().context("checkpoint.json has no dir")?;
    let state = read(&run.join(dir).join("state.json"))?;
    let Some(values) = state["carried"].as_array() else {
        bail!("{}: this run does not carry its taus", run.display());
    };
    let v: Vec<f64> = values
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    v.try_into()
        .map_err(|v: Vec<f64>| anyhow::anyhow!("expected 9 carried taus, found {}", v.len()))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let run = Path::new(
        args.get(1)
            .context("usage: carry_eval RUN [SCENARIO] [D_REACHED] [EPISODES]")?,
    );
    let at = Positions {
        episodes: 4,
        threads: None,
        scenario: 2,
        d_reached: 3,
    };
    let ep = Episodes::from_args(&args, &at, 1)?;
    let policy = run.join("policy.safetensors");
    let net = PolicyNet::load(&policy).with_context(|| format!("loading {}", policy.display()))?;
    let taus = carried_taus(run)?;
    let setting = TauStart::from_metadata(&net.metadata)?;
    if setting == TauStart::Nominal {
        bail!("{}: this policy does not carry its taus", policy.display());
    }
    let mut rows = Vec::new();
    for (from, start) in [("from nominal", None), ("from the run's taus", Some(taus))] {
        let name = format!("lb {}, {from}", setting.name());
        rows.push(ep.summary(&name, || {
            let mut agent = LbAgent::with_tau_start(&ep.scenario.limits, setting);
            if let Some(t) = &start {
                agent.restore_carried(t)?;
            }
            Learned::with_agent(net.clone(), agent)
        })?);
    }
    println!(
        "{}, {} episodes of scenario {} in order, reach radius {} m; the run's taus: {:?}",
        policy.display(),
        ep.episodes.len(),
        ep.scenario_name,
        ep.scenario.task.eval_d_reached_m,
        taus.map(|t| (t * 1000.0).round() / 1000.0)
    );
    print!("{}", table(&rows));
    Ok(())
}
