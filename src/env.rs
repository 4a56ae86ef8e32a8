//! The environment: one task episode on a vehicle, through either backend.
//!
//! Both backends fly the same code path: a SET_ATTITUDE_TARGET message goes into the autopilot, five
//! 100 Hz ticks run, and the observation comes back out of an ODOMETRY message.
//! - [`InProcess`] holds the [`Autopilot`] (and its simulator) in this process and hands it the
//!   messages as values: fast, for training and evaluation.
//! - [`OverMavlink`] sends the same messages over UDP to a `gustpilot sim --lockstep` (or in real
//!   time to any PX4-like vehicle) through the bridge's [`Client`].
//!
//! Hence one seed gives the same episode on both, bit for bit (a test holds it): the only lossy steps,
//! f32 fields on the wire, are taken by both.

use std::time::Duration;

use gustpilot_bridge::autopilot::{Autopilot, AutopilotConfig, FlightMode, LinkId, Out};
use gustpilot_bridge::client::{Client, ClientError};
use gustpilot_bridge::codec::{self, Incoming};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::{UnitQuaternion, Vector3};

use crate::control::{ControlLimits, LowLevel};
use crate::scenario::Scenario;
use crate::task::{Outcome, RewardConfig, VehicleObs, distance, reward};

/// Environment errors.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The vehicle could not be built.
    #[error("building the vehicle: {0}")]
    Vehicle(#[from] gustpilot_bridge::BridgeError),
    /// The vehicle refused something the environment needs (arming, OFFBOARD, the reset).
    #[error("the vehicle refused {what}: {result:?}")]
    Refused {
        /// What was asked.
        what: &'static str,
        /// The answer.
        result: MavResult,
    },
    /// The link failed.
    #[error(transparent)]
    Link(#[from] ClientError),
    /// A command is not finite.
    #[error("non-finite command {0:?}")]
    NonFinite(LowLevel),
    /// The backend cannot do this (a live vehicle has no simulation reset).
    #[error("the backend cannot {0}")]
    Unsupported(&'static str),
}

/// A vehicle the task can fly.
pub trait Backend {
    /// Starts an episode: the vehicle at `start` (mission frame ENU, m), level, facing east, still,
    /// with gust seed `gust_seed`. Returns the first observation.
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError>;
    /// Applies one command for one agent period; returns the next observation.
    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError>;
    /// The wind at the vehicle (ENU, m/s), if the backend can see it (for plots).
    fn wind(&self) -> Option<[f64; 3]> {
        None
    }
}

impl<B: Backend + ?Sized> Backend for Box<B> {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        (**self).reset(start, gust_seed)
    }
    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        (**self).step(cmd)
    }
    fn wind(&self) -> Option<[f64; 3]> {
        (**self).wind()
    }
}

impl<B: Backend + ?Sized> Backend for &mut B {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        (**self).reset(start, gust_seed)
    }
    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        (**self).step(cmd)
    }
    fn wind(&self) -> Option<[f64; 3]> {
        (**self).wind()
    }
}

/// The rules of an episode: when it ends and what it scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    /// Reach radius, m (the curriculum's in training, the scenario's in evaluation and flight).
    pub d_reached: f64,
    /// Step limit: the episode is truncated (not terminated) at this many steps.
    pub max_steps: u32,
    /// The reward's constants and the altitude band.
    pub reward: RewardConfig,
}

/// Where the running (or last) episode stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// Target, mission frame ENU, m.
    pub target: [f64; 3],
    /// Steps taken.
    pub steps: u32,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Steps with a positive reward.
    pub positive_steps: u32,
    /// Distance to the target now, m.
    pub distance_m: f64,
    /// Closest approach so far, m.
    pub closest_m: f64,
    /// How it stands: [`Outcome::Running`] until it ends.
    pub outcome: Outcome,
}

/// One step of an [`Env`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: VehicleObs,
    /// Its reward.
    pub reward: f64,
    /// How the episode stands after it: terminated ([`Outcome::Success`], [`Outcome::Failure`]),
    /// truncated at the step limit ([`Outcome::Truncated`]) or [`Outcome::Running`].
    pub outcome: Outcome,
}

/// The task on a backend: the one place that starts, steps, scores and ends episodes (training,
/// evaluation and flight all run theirs through it).
///
/// - An episode starts at [`Env::reset`] (the simulation reset to a start, then [`Env::begin`]) or,
///   on a vehicle already flying (a mission's next target), at [`Env::begin`] from where it is. It is
///   over at once ([`Outcome::Success`], no step) if it starts within the reach radius.
/// - Each [`Env::step`] scores the new state with [`reward`] (failure outside the altitude band
///   first, then success within the reach radius, else the progress shaping) and truncates at
///   [`Rules::max_steps`].
pub struct Env<B> {
    backend: B,
    rules: Rules,
    obs: VehicleObs,
    episode: Episode,
}

impl<B: Backend> Env<B> {
    /// The task on `backend` under `rules`; no episode yet (call [`Env::reset`] or [`Env::begin`]).
    pub fn new(backend: B, rules: Rules) -> Self {
        Self {
            backend,
            rules,
            obs: VehicleObs::default(),
            episode: Episode {
                target: [0.0; 3],
                steps: 0,
                total_reward: 0.0,
                positive_steps: 0,
                distance_m: 0.0,
                closest_m: 0.0,
                outcome: Outcome::Running,
            },
        }
    }

    /// Changes the rules from the next step on (the training curriculum sets its reach radius per
    /// episode).
    pub fn set_rules(&mut self, rules: Rules) {
        self.rules = rules;
    }

    /// The rules.
    pub fn rules(&self) -> &Rules {
        &self.rules
    }

    /// Resets the simulation (start: mission frame ENU, m; the gust seed) and begins an episode
    /// towards `target`. Returns the first observation.
    ///
    /// # Errors
    /// The backend's.
    pub fn reset(
        &mut self,
        start: [f64; 3],
        target: [f64; 3],
        gust_seed: u64,
    ) -> Result<VehicleObs, EnvError> {
        let obs = self.backend.reset(start, gust_seed)?;
        self.begin(obs, target);
        Ok(obs)
    }

    /// Begins an episode towards `target` from `obs`, the vehicle's state now (no reset).
    pub fn begin(&mut self, obs: VehicleObs, target: [f64; 3]) {
        let d = distance(obs.pos, target);
        self.obs = obs;
        self.episode = Episode {
            target,
            steps: 0,
            total_reward: 0.0,
            positive_steps: 0,
            distance_m: d,
            closest_m: d,
            outcome: if d <= self.rules.d_reached {
                Outcome::Success
            } else {
                Outcome::Running
            },
        };
    }

    /// Applies `cmd` for one agent period, scores the step and says whether the episode ended.
    ///
    /// # Errors
    /// The backend's.
    pub fn step(&mut self, cmd: &LowLevel) -> Result<Step, EnvError> {
        let obs = self.backend.step(cmd)?;
        let ep = &mut self.episode;
        ep.steps += 1;
        let d = distance(obs.pos, ep.target);
        let (r, o) = reward(
            ep.distance_m,
            d,
            obs.pos[2],
            self.rules.d_reached,
            &self.rules.reward,
        );
        ep.distance_m = d;
        ep.closest_m = ep.closest_m.min(d);
        ep.total_reward += r;
        ep.positive_steps += u32::from(r > 0.0);
        ep.outcome = if o == Outcome::Running && ep.steps >= self.rules.max_steps {
            Outcome::Truncated
        } else {
            o
        };
        self.obs = obs;
        Ok(Step {
            obs,
            reward: r,
            outcome: ep.outcome,
        })
    }

    /// The episode so far (or the last one, once over).
    pub fn episode(&self) -> &Episode {
        &self.episode
    }

    /// The latest observation.
    pub fn obs(&self) -> &VehicleObs {
        &self.obs
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, mutably.
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// The backend back.
    pub fn into_backend(self) -> B {
        self.backend
    }
}

/// ODOMETRY (NED/FRD, as the vehicle sends it) to the task's view (mission frame ENU, FLU rates).
pub fn observe(o: &ODOMETRY_DATA) -> VehicleObs {
    let (pos, vel, q, rates) = codec::decode_odometry(o);
    let (roll, pitch, yaw) = q.euler_angles();
    VehicleObs {
        pos: pos.into(),
        vel: vel.into(),
        euler: [roll, pitch, yaw],
        omega: rates.into(),
    }
}

/// The attitude setpoint for a command: RotorS's R_des = Rz(yaw) Rx(roll) Ry(pitch) about the current
/// heading, and the thrust as a fraction of the maximum through MPC_THR_HOVER, as a portable
/// controller does it: thrust / (m g) * hover.
pub fn setpoint(
    cmd: &LowLevel,
    yaw: f64,
    hover: f64,
    limits: &ControlLimits,
) -> (UnitQuaternion<f64>, f64) {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), cmd.roll_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), cmd.pitch_rad);
    let thrust = (cmd.thrust_n / limits.hover_thrust_n() * hover).clamp(0.0, 1.0);
    (q, thrust)
}

/// Setpoint steps `OverMavlink::connect` streams at most while OFFBOARD is refused (5 s at 20 Hz).
const OFFBOARD_TRIES: u32 = 100;

const ME: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

/// The autopilot and simulator in this process.
pub struct InProcess {
    ap: Autopilot,
    limits: ControlLimits,
    hover: f64,
    ticks: u32,
    yaw: f64,
    out: Vec<Out>,
}

fn odometry(ap: &Autopilot) -> ODOMETRY_DATA {
    match ap.odometry() {
        MavMessage::ODOMETRY(o) => o,
        _ => unreachable!("Autopilot::odometry returns ODOMETRY"),
    }
}

impl InProcess {
    /// Builds the vehicle of `scenario`, armed in OFFBOARD, ready for [`Backend::reset`].
    pub fn new(scenario: &Scenario) -> Result<Self, EnvError> {
        let cfg = AutopilotConfig {
            origin_enu: scenario.origin_enu,
            start_altitude_m: scenario.task.start_altitude_m,
            ..Default::default()
        };
        let ap = Autopilot::new(&cfg, scenario.sim.clone())?;
        let af = &scenario.sim.airframe;
        let hover = af.mass_kg * scenario.sim.gravity_m_s2 / af.max_thrust_n();
        let ticks = (scenario.task.agent_dt_s / ap.tick_s()).round().max(1.0) as u32;
        let mut env = Self {
            ap,
            limits: scenario.limits.clone(),
            // What MPC_THR_HOVER says (an f32 parameter), as a client reads it.
            hover: f64::from(hover as f32),
            ticks,
            yaw: 0.0,
            out: Vec::new(),
        };
        env.send_setpoint(&LowLevel::hover(&scenario.limits));
        env.arm_offboard()?;
        Ok(env)
    }

    fn arm_offboard(&mut self) -> Result<(), EnvError> {
        self.command(
            "arming",
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )?;
        self.command(
            "OFFBOARD",
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    /// The autopilot (for tests and plots).
    pub fn autopilot(&self) -> &Autopilot {
        &self.ap
    }

    fn command(&mut self, what: &'static str, cmd: MavCmd, p: [f32; 7]) -> Result<(), EnvError> {
        let (result, _) = self.ap.command_long(LinkId::Offboard, ME, cmd, p);
        if result == MavResult::MAV_RESULT_ACCEPTED {
            Ok(())
        } else {
            Err(EnvError::Refused { what, result })
        }
    }

    fn send_setpoint(&mut self, cmd: &LowLevel) {
        let (q, thrust) = setpoint(cmd, self.yaw, self.hover, &self.limits);
        let msg = codec::encode_attitude_target(0, &q, thrust, 1, 1);
        self.out.clear();
        self.ap
            .handle(LinkId::Offboard, Incoming::Message(ME, msg), &mut self.out);
    }
}

/// NED reset parameters for a mission-frame ENU start, facing east (ENU yaw 0 = NED yaw 90 deg).
fn reset_params(start: [f64; 3], gust_seed: u64) -> [f32; 7] {
    let ned = gustpilot_sim::frames::enu_to_ned(&Vector3::from(start));
    [
        ned.x as f32,
        ned.y as f32,
        ned.z as f32,
        std::f32::consts::FRAC_PI_2,
        (gust_seed % (1 << 24)) as f32,
        0.0,
        0.0,
    ]
}

impl Backend for InProcess {
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError> {
        let p = reset_params(start, gust_seed);
        self.command("the simulation reset", MavCmd::MAV_CMD_USER_1, p)?;
        // A crash in the last episode disarmed the vehicle (and a failsafe leaves OFFBOARD), and the
        // reset keeps that: re-arm, take OFFBOARD, and reset again so the episode starts with the
        // rotors at hover like every other. Over MAVLink the same sequence runs unconditionally;
        // on an armed vehicle in OFFBOARD it changes nothing (a reset is idempotent).
        if !(self.ap.armed() && self.ap.mode() == FlightMode::Offboard) {
            self.arm_offboard()?;
            self.command("the simulation reset", MavCmd::MAV_CMD_USER_1, p)?;
        }
        let obs = observe(&odometry(&self.ap));
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError> {
        if !cmd.as_array().iter().all(|v| v.is_finite()) {
            return Err(EnvError::NonFinite(*cmd));
        }
        self.send_setpoint(cmd);
        for _ in 0..self.ticks {
            self.out.clear();
            self.ap.tick(&mut self.out);
        }
        let obs = observe(&odometry(&self.ap));
        self.yaw = obs.euler[2];
        Ok(obs)
    }

    fn wind(&self) -> Option<[f64; 3]> {
        Some(self.ap.state().wind_velocity_enu.into())
    }
}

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
            match env.client.set_px4_mode(6, 0, timeout) {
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
        self.client.set_px4_mode(6, 0, self.timeout)?;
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
        if !cmd.as_array().iter().all(|v| v.is_finite()) {
            return Err(EnvError::NonFinite(*cmd));
        }
        let (q, t) = setpoint(cmd, self.yaw, self.hover, &self.limits);
        let o = self.client.lockstep_step(&q, t, self.timeout)?;
        let obs = observe(&o);
        self.yaw = obs.euler[2];
        Ok(obs)
    }
}
