//! Flies one Table 1 evaluation episode with a learned controller (lb or mf) and prints, every EVERY
//! steps, the altitude, the vertical speed, the horizontal distance, the thrust, the horizontal speed
//! and (lb) the taus of every axis, beside the fixed-pole PID on the same episode: what the agent does differently.
//!
//!   cargo run --release --example probe -- [EPISODE] [EVERY] [lb|mf] [POLICY]
use anyhow::{Context, Result};
use gustpilot::env::{Backend, InProcess};
use gustpilot::eval::evaluation_episodes;
use gustpilot::policy::net::PolicyNet;
use gustpilot::policy::{FixedPid, LearningBased, ModelFree, Policy};
use gustpilot::scenario::Scenario;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, default: &str| args.get(i).map_or(default.to_owned(), Clone::clone);
    let index: usize = arg(1, "0").parse().context("EPISODE")?;
    let every: u32 = arg(2, "20").parse().context("EVERY")?;
    let which = arg(3, "lb");
    let policy = arg(4, &format!("policies/{which}.safetensors"));
    let scenario = Scenario::paper_literal();
    let spec = evaluation_episodes(&scenario, Some(index + 1))
        .pop()
        .context("no episode")?;
    println!("episode {index}: target {:.1?}", spec.target);
    let net = PolicyNet::load(std::path::Path::new(&policy))?;
    match which.as_str() {
        "lb" => {
            let lb = LearningBased::new(net, &scenario.limits)?;
            fly(
                "lb",
                lb,
                |p: &LearningBased| Some(p.taus()),
                &scenario,
                &spec,
                every,
            )?;
        }
        "mf" => {
            let mf = ModelFree::new(net, &scenario.limits)?;
            fly("mf", mf, |_: &ModelFree| None, &scenario, &spec, every)?;
        }
        other => anyhow::bail!("controller `{other}`: lb or mf"),
    }
    let pid = FixedPid::new(&scenario.limits);
    fly("pid", pid, |_: &FixedPid| None, &scenario, &spec, every)
}

fn fly<P: Policy>(
    name: &str,
    mut p: P,
    taus: impl Fn(&P) -> Option<[f64; 9]>,
    scenario: &Scenario,
    spec: &gustpilot::task::EpisodeSpec,
    every: u32,
) -> Result<()> {
    let mut env = InProcess::new(scenario)?;
    let mut obs = env.reset([0.0, 0.0, scenario.task.start_altitude_m], spec.gust_seed)?;
    p.reset(&obs, spec.target);
    println!("{name}: step  z[m]  vz[m/s]  horiz[m]  T[N]  vh[m/s]  (lb: the taus of each axis)");
    for step in 1..=scenario.task.eval_max_steps {
        let cmd = p.act(&obs, spec.target, scenario.task.agent_dt_s);
        obs = env.step(&cmd)?;
        let horiz =
            ((obs.pos[0] - spec.target[0]).powi(2) + (obs.pos[1] - spec.target[1]).powi(2)).sqrt();
        let d = (horiz.powi(2) + (obs.pos[2] - spec.target[2]).powi(2)).sqrt();
        let r = &scenario.task.reward;
        let done = d <= scenario.task.eval_d_reached_m
            || !(r.min_altitude_m..=r.max_altitude_m).contains(&obs.pos[2]);
        if step % every == 0 || done {
            print!(
                "{name}: {step:4} {:5.2} {:6.2} {:7.2} {:5.2}",
                obs.pos[2], obs.vel[2], horiz, cmd.thrust_n
            );
            let vh = obs.vel[0].hypot(obs.vel[1]);
            print!(" {vh:6.2}");
            if let Some(t) = taus(&p) {
                print!(
                    "  roll {:.3} {:.3} {:.3}  pitch {:.3} {:.3} {:.3}  thrust {:.3} {:.3} {:.3}",
                    t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8]
                );
            }
            println!();
        }
        if done {
            println!("{name}: ended at step {step}, distance {d:.2} m");
            break;
        }
    }
    Ok(())
}
