//! The command line: one module per command (its arguments, progress bars and printing). The only
//! place for `anyhow` and `println!`; the library returns typed errors and reports through values.

use clap::{Parser, Subcommand};

pub(crate) mod demo;
pub(crate) mod eval;
pub(crate) mod fly;
pub(crate) mod headroom;
pub(crate) mod pole_search;
pub(crate) mod sim;
pub(crate) mod simulate;
pub(crate) mod train;

#[derive(Parser)]
#[command(
    name = "gustpilot",
    version,
    about = "A MAVLink-native SITL hexacopter in wind, and learned controllers that fly it"
)]
pub(crate) struct Cli {
    /// Log filter (tracing's EnvFilter syntax), e.g. `info` or `gustpilot=debug`. Default: `info`, or RUST_LOG.
    #[arg(long, global = true)]
    pub(crate) log: Option<String>,
    #[command(subcommand)]
    pub(crate) command: Cmd,
}

#[derive(Subcommand)]
pub(crate) enum Cmd {
    /// Run the simulator open loop (the hover command held) and write the trajectory and the wind along
    /// it as CSV and SVG. Defaults: the hemicyl wind field with random gusts, starting 3 m above flat
    /// ground in the ridge's lee at (260, 0) m.
    Simulate(simulate::SimulateArgs),
    /// The SITL vehicle: a simulated PX4 hexacopter on MAVLink 2 over UDP (see docs/vehicle.md).
    /// Links as PX4 SITL: GCS local 18570 -> 127.0.0.1:14550 (QGroundControl, MAVProxy, pymavlink),
    /// offboard local 14580 -> 127.0.0.1:14540 (MAVSDK, offboard controllers); every port + --instance.
    Sim(sim::SimArgs),
    /// The controller process: connects to a MAVLink vehicle (ours or any PX4) on its offboard link,
    /// reads MPC_THR_HOVER, arms, takes OFFBOARD and streams SET_ATTITUDE_TARGET at the agent rate
    /// (20 Hz) towards each target, then lands. Exit codes: 2 no heartbeat, 3 refused, 4 link lost.
    Fly(fly::FlyArgs),
    /// The paper's evaluation protocol (Table 1): the chosen controllers on the same fixed episodes
    /// (500 by default), in process (both cores) or through lockstep vehicles (--over-mavlink).
    Eval(eval::EvalArgs),
    /// The main job: a vehicle process and a controller process talking MAVLink over loopback fly a
    /// short mission through the gusty lee of the hemicyl ridge; prints progress, writes a plot.
    Demo(demo::DemoArgs),
    /// Train the learning-based or model-free controller with SAC (the paper's protocol by default:
    /// 1,000,000 steps, reach radius 3 -> 2 -> 1 m). Checkpoints, CSV logs and the training curve go
    /// to --out; --resume continues a stopped run. Needs the `train` feature (libtorch).
    Train(train::TrainArgs),
    /// The best constant poles of a scenario (grid search on its search episodes, never Table 1's):
    /// what `pid-best` and `lb-script` fly once written into the scenario's `[baselines] best_taus`.
    PoleSearch(pole_search::PoleSearchArgs),
    /// How much any pole schedule, and any controller within the limits, can gain over the best
    /// constant poles (on the search episodes): the best single set, greedy covers, the clairvoyant
    /// choice, and the PID told the true wind force, in the scenario's and in a wider thrust box.
    Headroom(headroom::HeadroomArgs),
    /// Write the policy file `fly` and `eval` load from a training run (its last checkpoint, or with
    /// --best its best periodic evaluation).
    Export(train::ExportArgs),
}

/// The simulated link faults of `sim` (and of the vehicles `eval --over-mavlink` starts).
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct LinkFaultArgs {
    /// Simulated link faults: probability that a datagram is lost (every link, both directions).
    #[arg(long, default_value_t = 0.0)]
    link_loss: f64,
    /// Simulated link faults: added latency, e.g. 50ms or 20ms..80ms (uniform jitter in the range).
    #[arg(long, value_parser = parse_link_delay)]
    link_delay: Option<(f64, f64)>,
    /// Simulated link faults: probability that a datagram arrives twice.
    #[arg(long, default_value_t = 0.0)]
    link_dup: f64,
    /// Simulated link faults: probability that a datagram is overtaken by later ones.
    #[arg(long, default_value_t = 0.0)]
    link_reorder: f64,
    /// Seed of the simulated link faults.
    #[arg(long, default_value_t = 0)]
    link_seed: u64,
}

impl LinkFaultArgs {
    pub(crate) fn faults(&self) -> gustpilot_bridge::faults::LinkFaults {
        gustpilot_bridge::faults::LinkFaults {
            loss: self.link_loss,
            delay_s: self.link_delay.unwrap_or((0.0, 0.0)),
            duplicate: self.link_dup,
            reorder: self.link_reorder,
            seed: self.link_seed,
        }
    }
}

pub(crate) fn parse_link_delay(s: &str) -> Result<(f64, f64), String> {
    gustpilot_bridge::faults::LinkFaults::parse_delay(s).map_err(|e| e.to_string())
}

/// A timeout: `500ms`, `0.5s` (a bare number is milliseconds), above 0 and at most 10 s.
pub(crate) fn parse_timeout(s: &str) -> Result<f64, String> {
    match gustpilot_bridge::faults::LinkFaults::parse_delay(s) {
        Ok((t, hi)) if t == hi && t > 0.0 => Ok(t),
        _ => Err(format!(
            "`{s}`: expected one duration above 0 and at most 10 s, e.g. 500ms"
        )),
    }
}

pub(crate) fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected x,y,z, got `{s}`"));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.trim().parse::<f64>().map_err(|e| format!("`{p}`: {e}"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(out)
}

impl Cmd {
    /// The log filter when neither --log nor RUST_LOG names one: `info`; for `train`, without the
    /// in-process vehicles' STATUSTEXT chatter (every episode arms, and every crash says so).
    pub(crate) fn default_log(&self) -> &'static str {
        match self {
            Cmd::Train(_) => "info,gustpilot_bridge::telemetry::statustext=warn",
            _ => "info",
        }
    }
}

pub(crate) fn init_logging(filter: Option<&str>, default: &str) {
    let filter = filter
        .map(tracing_subscriber::EnvFilter::new)
        .or_else(|| tracing_subscriber::EnvFilter::try_from_default_env().ok())
        .unwrap_or_else(|| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

/// Restores the default action of SIGPIPE (end the process quietly), as command-line tools do:
/// `gustpilot eval | head` then stops when `head` does, instead of panicking in `println!`
/// (Rust ignores SIGPIPE, so a write to a closed pipe is an error that `println!` panics on).
pub(crate) fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(test)]
mod tests {
    use super::parse_timeout;

    #[test]
    fn a_timeout_is_one_positive_duration_of_at_most_10_s() {
        assert_eq!(parse_timeout("500ms"), Ok(0.5));
        assert_eq!(parse_timeout("0.2s"), Ok(0.2));
        assert_eq!(parse_timeout("100"), Ok(0.1));
        for bad in ["0", "0ms", "-1s", "11s", "20ms..80ms", "soon", "nan"] {
            assert!(parse_timeout(bad).is_err(), "{bad}");
        }
    }
}
