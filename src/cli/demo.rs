//! `gustpilot demo`: the vehicle and the controller as two processes over loopback.

use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args)]
pub(crate) struct DemoArgs {
    /// Which controller flies the mission (default: the learning-based controller with the shipped
    /// policy, policies/lb.safetensors).
    #[arg(long, value_enum, default_value = "lb")]
    controller: gustpilot::policy::ControllerChoice,
    /// Instance number for the UDP ports (5: ports 14545, 14555, 14585, 18575).
    #[arg(long, default_value_t = 5)]
    instance: u16,
    /// Gust seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Real time instead of lockstep (about a minute).
    #[arg(long)]
    real_time: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
}

pub(crate) fn demo(args: DemoArgs) -> Result<()> {
    use gustpilot::flight::demo::{self, DemoOptions};
    let opts = DemoOptions {
        controller: args.controller,
        instance: args.instance,
        seed: args.seed,
        out_dir: args.out.clone(),
        real_time: args.real_time,
    };
    let s = demo::run(&opts, &mut |e| println!("{e}"))?;
    let reached = s.legs.iter().filter(|l| l.reached).count();
    println!(
        "demo summary: {} flew {reached}/{} mission targets through the gusty lee, {} agent steps, {}",
        s.controller,
        s.legs.len(),
        s.legs.iter().map(|l| l.steps).sum::<u32>(),
        if s.landed {
            "landed and disarmed"
        } else {
            "did not land"
        }
    );
    for (i, l) in s.legs.iter().enumerate() {
        println!(
            "  {}: ({:.0}, {:.0}, {:.0}) m {} in {} steps, closest {:.2} m",
            i + 1,
            l.target[0],
            l.target[1],
            l.target[2],
            if l.reached { "reached" } else { "missed" },
            l.steps,
            l.closest_m
        );
    }
    println!(
        "plot: {}; telemetry log: {}",
        args.out.join("flight.svg").display(),
        args.out.join("vehicle.tlog").display()
    );
    Ok(())
}
