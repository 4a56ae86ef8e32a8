//! `gustpilot sim`: the SITL vehicle on its UDP ports.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use super::simulate::load_sim_config;
use super::{LinkFaultArgs, parse_timeout, parse_vec3};

#[derive(clap::Args)]
pub(crate) struct SimArgs {
    /// Simulator config (TOML, see config/sim.example.toml). Without it: the built-in Firefly in the
    /// hemicyl wind field with random gusts.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Instance number N, added to every local and remote port (PX4 convention).
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// IP address both links bind and send to.
    #[arg(long, default_value = "127.0.0.1")]
    bind: std::net::IpAddr,
    /// GCS link: local UDP port (before --instance).
    #[arg(long, default_value_t = 18570)]
    gcs_local: u16,
    /// GCS link: where the vehicle sends first (before --instance is added to the port).
    #[arg(long, default_value = "127.0.0.1:14550")]
    gcs_remote: std::net::SocketAddr,
    /// Offboard link: local UDP port (before --instance).
    #[arg(long, default_value_t = 14580)]
    offboard_local: u16,
    /// Offboard link: where the vehicle sends first (before --instance is added to the port).
    #[arg(long, default_value = "127.0.0.1:14540")]
    offboard_remote: std::net::SocketAddr,
    /// Run N times faster than real time (sim time = wall time x N): the vehicle's clock, and with it
    /// every flight timeout and failsafe delay, which run on sim time. PX4's name, `--speed-factor`, and
    /// its environment variable PX4_SIM_SPEED_FACTOR give the same.
    #[arg(
        long,
        visible_alias = "speed-factor",
        env = "PX4_SIM_SPEED_FACTOR",
        default_value_t = 1.0
    )]
    speedup: f64,
    /// Lockstep: advance one agent period of sim time per SET_ATTITUDE_TARGET received, then publish
    /// the new state (ODOMETRY last, as the end-of-step marker). The speed factor does not apply:
    /// the setpoints are the clock.
    #[arg(long)]
    lockstep: bool,
    /// Agent period for --lockstep, seconds (a whole number of 0.01 s controller ticks).
    #[arg(long, default_value_t = 0.05)]
    agent_period: f64,
    /// With --lockstep: the vehicle drives time, as PX4's lockstep SITL does. It awaits the client's
    /// setpoint for at most this long (wall time, e.g. 0.5s or 200ms) after each step, then steps one
    /// agent period by itself (no proof of life), so that a client that stops sending meets the
    /// offboard-loss failsafe after COM_OF_LOSS_T of sim time. Without it time stops with the stream.
    #[arg(long, value_parser = parse_timeout, requires = "lockstep")]
    lockstep_timeout: Option<f64>,
    /// Start point (the local NED origin) "x,y,z" in the simulator's ENU world, metres; z is the height
    /// above the ground the vehicle starts at (0: standing on it).
    #[arg(long, default_value = "260,0,0", value_parser = parse_vec3)]
    start: [f64; 3],
    /// Geodetic origin of the local frame "lat,lon,alt" (degrees, degrees, metres AMSL).
    #[arg(long, default_value = "47.397742,8.545594,488.0", value_parser = parse_vec3)]
    home: [f64; 3],
    /// Gust seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write a telemetry log in the .tlog format (pymavlink's mavlogdump.py reads it).
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// Exit after this many seconds of sim time (default: run until interrupted).
    #[arg(long)]
    duration: Option<f64>,
    /// MAVLink 2 signing key: 64 hex digits, or a file of 32 bytes or 64 hex digits (see
    /// docs/vehicle.md).
    #[arg(long)]
    signing_key: Option<String>,
    /// Refuse unsigned or badly signed frames (counted, never acted on).
    #[arg(long)]
    require_signing: bool,
    /// Directory served over MAVLink FTP (paths are taken inside it; `..` and symbolic links out of
    /// it are refused). Default: a fresh directory per run, `$TMPDIR/gustpilot-ftp-<instance>-<pid>`
    /// holding PX4's storage directory `fs/microsd/`, removed when the vehicle stops.
    #[arg(long)]
    ftp_root: Option<PathBuf>,
    #[command(flatten)]
    faults: LinkFaultArgs,
}

/// The default FTP root: made at start, removed when the vehicle stops.
struct TempFtpRoot(PathBuf);

impl TempFtpRoot {
    fn create(instance: u16) -> Result<Self> {
        let dir =
            std::env::temp_dir().join(format!("gustpilot-ftp-{instance}-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("fs/microsd"))
            .with_context(|| format!("creating the FTP root {}", dir.display()))?;
        Ok(Self(dir))
    }
}

impl Drop for TempFtpRoot {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.0) {
            tracing::warn!(root = %self.0.display(), "removing the FTP root: {e}");
        }
    }
}

pub(crate) fn sim_vehicle(args: SimArgs) -> Result<()> {
    use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig};
    use gustpilot_bridge::geo::GeoOrigin;
    use gustpilot_bridge::vehicle::{self, Clock, LinkConfig, VehicleConfig};
    let sim_config = load_sim_config(args.config.as_ref())?;
    if !(args.speedup > 0.0 && args.speedup.is_finite()) {
        bail!("--speedup must be a positive number");
    }
    let n = args.instance;
    let port = |base: u16| {
        base.checked_add(n)
            .with_context(|| format!("port {base} + instance {n} overflows"))
    };
    let gcs = LinkConfig {
        local: std::net::SocketAddr::new(args.bind, port(args.gcs_local)?),
        remote: std::net::SocketAddr::new(args.gcs_remote.ip(), port(args.gcs_remote.port())?),
    };
    let offboard = LinkConfig {
        local: std::net::SocketAddr::new(args.bind, port(args.offboard_local)?),
        remote: std::net::SocketAddr::new(
            args.offboard_remote.ip(),
            port(args.offboard_remote.port())?,
        ),
    };
    let ap_config = AutopilotConfig {
        origin_enu: [args.start[0], args.start[1], 0.0],
        geo: GeoOrigin {
            lat_deg: args.home[0],
            lon_deg: args.home[1],
            alt_m: args.home[2],
        },
        seed: args.seed,
        start_altitude_m: args.start[2].max(0.0),
        // PX4 SITL: MAV_SYS_ID = instance + 1.
        system_id: u8::try_from(u32::from(n) + 1)
            .ok()
            .filter(|id| *id <= 250)
            .with_context(|| {
                format!("--instance {n}: the system id {n} + 1 must be at most 250")
            })?,
    };
    let mut autopilot = Autopilot::new(&ap_config, sim_config).context("building the vehicle")?;
    let temp_root = match &args.ftp_root {
        Some(_) => None,
        None => Some(TempFtpRoot::create(n)?),
    };
    let ftp_root = args
        .ftp_root
        .clone()
        .or_else(|| temp_root.as_ref().map(|t| t.0.clone()))
        .context("no FTP root")?;
    let sandbox = gustpilot_bridge::ftp::Sandbox::new(&ftp_root)?;
    tracing::info!(root = %sandbox.root().display(), "MAVLink FTP");
    autopilot.serve_ftp(gustpilot_bridge::ftp::FtpServer::new(sandbox));
    let clock = if args.lockstep {
        if args.speedup != 1.0 {
            tracing::warn!(
                "--lockstep: the speed factor {} (--speedup, --speed-factor or \
                 PX4_SIM_SPEED_FACTOR) does not apply, the setpoints are the clock",
                args.speedup
            );
        }
        Clock::Lockstep {
            agent_period_s: args.agent_period,
        }
    } else {
        Clock::RealTime {
            speedup: args.speedup,
        }
    };
    let signing_key = args
        .signing_key
        .as_deref()
        .map(gustpilot_bridge::signing::parse_key)
        .transpose()?;
    let faults = args.faults.faults();
    faults.validate()?;
    let config = VehicleConfig {
        clock,
        tlog: args.tlog.clone(),
        duration_s: args.duration,
        signing_key,
        require_signing: args.require_signing,
        faults,
        lockstep_setpoint_timeout_s: args.lockstep_timeout,
        ..Default::default()
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = rt.block_on(async move {
        let links = vehicle::bind(gcs, offboard).await?;
        tracing::info!(
            gcs = %gcs.local, gcs_remote = %gcs.remote, offboard = %offboard.local,
            offboard_remote = %offboard.remote, ?clock, "vehicle up"
        );
        // SIGINT or SIGTERM: a clean stop (the summary, the default FTP root removed).
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .map_err(|source| gustpilot_bridge::BridgeError::Io {
                context: "installing the SIGTERM handler".into(),
                source,
            })?;
        let shutdown = async move {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        };
        vehicle::run(links, autopilot, config, shutdown).await
    })?;
    tracing::info!(
        datagrams = summary.datagrams,
        frames = summary.frames.ok,
        bad_crc = summary.frames.bad_crc,
        sim_time_s = summary.sim_time_s,
        signing_rejected = summary.signing_rejected,
        fault_lost = summary.fault_lost,
        "vehicle stopped"
    );
    drop(temp_root);
    Ok(())
}
