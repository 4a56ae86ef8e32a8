//! The live backend: a vehicle already flying (ours, or a PX4) that the controller process flies
//! through the bridge's client, in lockstep or in real time. It has no simulation reset: an episode
//! on it begins from where the vehicle is ([`super::Env::begin`]).

use std::time::{Duration, Instant};

use gustpilot_bridge::client::{Client, ClientError};
use gustpilot_sim::frames::ned_to_enu;
use nalgebra::Vector3;

use super::{Backend, EnvError, observe, setpoint};
use crate::control::{ControlLimits, LowLevel};
use crate::task::VehicleObs;

/// A live vehicle as the [`super::Env`]'s backend: a step is one setpoint, paced at the agent rate in
/// real time (in lockstep the setpoint is the clock).
pub struct Live {
    client: Client,
    lockstep: bool,
    hover: f64,
    limits: ControlLimits,
    yaw: f64,
    period: Duration,
    /// When the next real-time step is due.
    next: Instant,
    timeout: Duration,
}

impl Live {
    /// Flies the vehicle behind `client` (MPC_THR_HOVER `hover`, heading `yaw` now) with steps of
    /// `period`, waiting at most `timeout` for an answer.
    pub fn new(
        client: Client,
        lockstep: bool,
        hover: f64,
        limits: &ControlLimits,
        yaw: f64,
        period: Duration,
        timeout: Duration,
    ) -> Self {
        Self {
            client,
            lockstep,
            hover,
            limits: limits.clone(),
            yaw,
            period,
            next: Instant::now(),
            timeout,
        }
    }

    /// Starts the real-time pacing afresh: the next step is due one period from now.
    pub fn restart_clock(&mut self) {
        self.next = Instant::now();
    }

    /// The client back.
    pub fn into_client(self) -> Client {
        self.client
    }
}

impl Backend for Live {
    fn reset(&mut self, _start: [f64; 3], _gust_seed: u64) -> Result<VehicleObs, EnvError> {
        Err(EnvError::Unsupported("reset a live vehicle"))
    }

    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        if !self.lockstep {
            self.next += self.period;
            while Instant::now() < self.next {
                let _ = self
                    .client
                    .recv(self.next.saturating_duration_since(Instant::now()));
            }
        }
        let obs = command_and_observe(
            &mut self.client,
            self.lockstep,
            cmd,
            self.yaw,
            self.hover,
            &self.limits,
            self.timeout,
        )?;
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn wind(&self) -> Option<[f64; 3]> {
        self.client.telemetry.wind.as_ref().map(|w| {
            let ned = Vector3::new(
                f64::from(w.wind_x),
                f64::from(w.wind_y),
                f64::from(w.wind_z),
            );
            ned_to_enu(&ned).into()
        })
    }
}

/// Sends `cmd` (about heading `yaw`) and returns the vehicle's state: in lockstep the end-of-step
/// ODOMETRY, in real time the latest ODOMETRY received (the link counts as lost when none has arrived
/// for 2 s).
///
/// # Errors
/// The link's ([`EnvError::Link`]).
pub fn command_and_observe(
    c: &mut Client,
    lockstep: bool,
    cmd: &LowLevel,
    yaw: f64,
    hover: f64,
    limits: &ControlLimits,
    t: Duration,
) -> Result<VehicleObs, EnvError> {
    let (q, thrust) = setpoint(cmd, yaw, hover, limits);
    if lockstep {
        let o = c.lockstep_step(&q, thrust, t)?;
        return Ok(observe(&o));
    }
    c.set_attitude(&q, thrust)?;
    // Take in everything that has arrived, so the state is the newest, not the oldest queued.
    while c.recv(Duration::from_micros(200))?.is_some() {}
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        let fresh = c
            .telemetry
            .odometry_at
            .is_some_and(|at| at.elapsed() < Duration::from_secs(2));
        if fresh && let Some(o) = &c.telemetry.odometry {
            return Ok(observe(o));
        }
        if Instant::now() > deadline {
            return Err(EnvError::Link(ClientError::Timeout {
                what: "fresh ODOMETRY".to_owned(),
                timeout_s: 2.0,
            }));
        }
        let _ = c.recv(Duration::from_millis(20))?;
    }
}
