//! The MAVLink backend: a vehicle in lockstep (or any PX4-like vehicle in real time) through the
//! bridge's client.

use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;
use std::time::Duration;

use gustpilot_bridge::client::{Client, ClientError};
use gustpilot_bridge::faults::LinkFaults;
use gustpilot_bridge::mode::FlightMode;
use gustpilot_bridge::ports::InstancePorts;
use mavlink::dialects::common::*;

use super::{Backend, EnvError, observe, reset_params, setpoint};
use crate::control::{ControlLimits, LowLevel};
use crate::scenario::Scenario;
use crate::task::VehicleObs;
use crate::util::process::{KillOnDrop, spawn_sim_lockstep};

/// Setpoint steps `OverMavlink::connect` streams at most while OFFBOARD is refused (5 s at 20 Hz).
const OFFBOARD_TRIES: u32 = 100;

/// A vehicle in lockstep over MAVLink, through the bridge client.
pub struct OverMavlink {
    client: Client,
    limits: ControlLimits,
    hover: f64,
    yaw: f64,
    timeout: Duration,
}

impl OverMavlink {
    /// Connects to a lockstep vehicle that sends to `listen` (e.g. 127.0.0.1:14540), reads
    /// MPC_THR_HOVER, arms and switches to OFFBOARD.
    pub fn connect(
        listen: std::net::SocketAddr,
        limits: &ControlLimits,
        timeout: Duration,
    ) -> Result<Self, EnvError> {
        let mut client = Client::bind(listen)?;
        client.wait_heartbeat(timeout)?;
        let hover = f64::from(client.param_read("MPC_THR_HOVER", timeout)?);
        let mut env = Self {
            client,
            limits: limits.clone(),
            hover,
            yaw: 0.0,
            timeout,
        };
        let (q, t) = setpoint(&LowLevel::hover(limits), 0.0, hover, limits);
        env.client.lockstep_step(&q, t, timeout)?;
        env.client.arm(timeout)?;
        // PX4 takes OFFBOARD only while setpoints arrive: over a link that delays or drops them
        // (`sim --link-*`), keep streaming until it does, as PX4 offboard programs do.
        let mut tries = 0;
        loop {
            match env.client.set_px4_mode(FlightMode::Offboard, timeout) {
                Ok(()) => break,
                Err(ClientError::Refused {
                    result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    ..
                }) if tries < OFFBOARD_TRIES => {
                    tries += 1;
                    env.client.lockstep_step(&q, t, timeout)?;
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(env)
    }

    /// The client.
    pub fn client(&mut self) -> &mut Client {
        &mut self.client
    }
}

impl Backend for OverMavlink {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        let p = reset_params(start, gust_seed);
        self.client
            .reset_simulation([p[0], p[1], p[2]], p[3], p[4], self.timeout)?;
        // As in process: a crash may have disarmed the vehicle. Arming an armed vehicle and taking
        // the mode it is in are acknowledged and change nothing, so this runs every time, and the
        // second reset starts a re-armed vehicle with the rotors at hover.
        self.client.arm(self.timeout)?;
        self.client
            .set_px4_mode(FlightMode::Offboard, self.timeout)?;
        self.client
            .reset_simulation([p[0], p[1], p[2]], p[3], p[4], self.timeout)?;
        // The reset's effect shows in the next ODOMETRY: ask for it without stepping.
        self.client.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [331.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            self.timeout,
        )?;
        let o = self
            .client
            .wait_for("ODOMETRY after the reset", self.timeout, |m| match m {
                MavMessage::ODOMETRY(o) => Some(o.clone()),
                _ => None,
            })?;
        let obs = observe(&o);
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        let (q, t) = setpoint(cmd, self.yaw, self.hover, &self.limits);
        let o = self.client.lockstep_step(&q, t, self.timeout)?;
        let obs = observe(&o);
        self.yaw = obs.euler[2];
        Ok(obs)
    }
}

/// Starts `gustpilot sim --lockstep` (instance `n`, the sim config at `cfg_path`, the vehicle at the
/// scenario's origin, the link faults `faults`) and connects to its offboard link.
///
/// # Errors
/// If the process cannot start ([`EnvError::Spawn`]) or does not answer.
pub fn spawn_lockstep(
    exe: &Path,
    cfg_path: &Path,
    scenario: &Scenario,
    ports: InstancePorts,
    faults: &LinkFaults,
) -> Result<(KillOnDrop, OverMavlink), EnvError> {
    let child = spawn_sim_lockstep(exe, cfg_path, scenario.origin_enu, ports.instance, faults)
        .map_err(EnvError::Spawn)?;
    let listen = SocketAddr::from((Ipv4Addr::LOCALHOST, ports.offboard_remote));
    let backend = OverMavlink::connect(listen, &scenario.limits, Duration::from_secs(10))?;
    Ok((child, backend))
}
