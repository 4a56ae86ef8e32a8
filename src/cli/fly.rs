//! `gustpilot fly`: the controller process.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use super::parse_vec3;

#[derive(clap::Args)]
pub(crate) struct FlyArgs {
    /// Which controller flies.
    #[arg(long, value_enum, default_value = "pid")]
    controller: gustpilot::policy::ControllerChoice,
    /// Policy file of a learned controller (default: policies/lb.safetensors or policies/mf.safetensors).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// A target "x,y,z" in the vehicle's local frame, metres, ENU (x east, y north, z up); repeat for
    /// several.
    #[arg(long, value_parser = parse_vec3)]
    target: Vec<[f64; 3]>,
    /// Fly the mission uploaded to the vehicle (takeoff and waypoint items; a final land item lands).
    #[arg(long)]
    mission: bool,
    /// Where the vehicle sends (its offboard link's remote address).
    #[arg(long, default_value = "127.0.0.1:14540")]
    listen: std::net::SocketAddr,
    /// The vehicle runs --lockstep: every setpoint is one step.
    #[arg(long)]
    lockstep: bool,
    /// The scenario whose controller limits and baseline poles the controller uses (a preset or a TOML
    /// file; see `gustpilot eval --help` for the presets).
    #[arg(long, default_value = "lee-gust")]
    scenario: String,
    /// Reach radius, metres.
    #[arg(long, default_value_t = 1.0)]
    d_reached: f64,
    /// Agent steps allowed per target.
    #[arg(long, default_value_t = 1000)]
    max_steps: u32,
    /// Stay in the air at the end (default: switch to AUTO.LAND and wait for the disarm).
    #[arg(long)]
    no_land: bool,
    /// Seconds to wait for the vehicle's heartbeat.
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Folder for flight.json, flight.csv and flight.svg.
    #[arg(long, default_value = "runs/fly")]
    out: PathBuf,
}

pub(crate) fn fly(args: FlyArgs) -> Result<()> {
    use gustpilot::flight::fly::{self, FlyOptions};
    let scenario = gustpilot::scenario::Scenario::load(&args.scenario)?;
    let mut policy = gustpilot::policy::build(args.controller, args.policy.as_deref(), &scenario)?;
    if args.target.is_empty() && !args.mission {
        bail!("give --target X,Y,Z (one or more) or --mission");
    }
    let opts = FlyOptions {
        listen: args.listen,
        targets: args.target.clone(),
        mission: args.mission,
        lockstep: args.lockstep,
        d_reached: args.d_reached,
        max_steps: args.max_steps,
        land: !args.no_land,
        connect_timeout_s: args.connect_timeout,
        out_dir: Some(args.out.clone()),
    };
    let summary = fly::run(&opts, policy.as_mut(), &scenario, &mut |e| println!("{e}"))?;
    let reached = summary.legs.iter().filter(|l| l.reached).count();
    println!(
        "summary: {} reached {reached}/{} targets in {} steps; {}",
        summary.controller,
        summary.legs.len(),
        summary.legs.iter().map(|l| l.steps).sum::<u32>(),
        if summary.landed {
            "landed"
        } else {
            "not landed"
        }
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = serde_json::to_string_pretty(&summary).context("encoding the summary")?;
    gustpilot::util::fs::write_atomic(&args.out.join("flight.json"), json.as_bytes())?;
    let traj: Vec<[f64; 3]> = summary.trajectory.iter().map(|(p, _)| *p).collect();
    let mut csv = String::from("step,x_m,y_m,z_m\n");
    for (i, p) in traj.iter().enumerate() {
        csv.push_str(&format!("{i},{:.4},{:.4},{:.4}\n", p[0], p[1], p[2]));
    }
    gustpilot::util::fs::write_atomic(&args.out.join("flight.csv"), csv.as_bytes())?;
    let targets: Vec<[f64; 3]> = summary.legs.iter().map(|l| l.target).collect();
    let caption = format!(
        "gustpilot fly --controller {}{}: {reached}/{} targets (local ENU frame)",
        summary.controller,
        if args.mission { " --mission" } else { "" },
        summary.legs.len()
    );
    gustpilot::plot::flight_svg(&args.out.join("flight.svg"), &traj, &targets, &caption)?;
    println!("wrote {}", args.out.join("flight.svg").display());
    Ok(())
}
