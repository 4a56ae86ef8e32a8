//! The environment: one task episode on a vehicle, through either backend.
//!
//! Both backends fly the same code path: a SET_ATTITUDE_TARGET message goes into the autopilot, five
//! 100 Hz ticks run, and the observation comes back out of an ODOMETRY message.
//! - [`InProcess`] holds the [`Autopilot`] (and its simulator) in this process and hands it the
//!   messages as values: fast, for training and evaluation.
//! - [`OverMavlink`] sends the same messages over UDP to a `gustpilot sim --lockstep` through the
//!   bridge's [`Client`], and resets it between episodes.
//! - [`Live`] flies a vehicle that is already flying (ours or a PX4, in lockstep or in real time)
//!   through the same client, without resets: `gustpilot fly`'s backend.
//!
//! Hence one seed gives the same episode on both, bit for bit (a test holds it): the only lossy steps,
//! f32 fields on the wire, are taken by both.
//!
//! [`Env`] runs the task on a backend: the one copy of the episode rules (reset, step, reward,
//! termination vs truncation, the [`Outcome`]).

mod in_process;
mod live;
mod over_mavlink;

pub use in_process::InProcess;
pub use live::{Live, command_and_observe};
pub use over_mavlink::{OverMavlink, spawn_lockstep};

use gustpilot_bridge::client::ClientError;
use gustpilot_bridge::codec;
use mavlink::dialects::common::*;
use nalgebra::{UnitQuaternion, Vector3};

use crate::control::{ControlLimits, LowLevel};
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
    /// The lockstep vehicle process could not start.
    #[error("starting `gustpilot sim --lockstep`: {0}")]
    Spawn(#[source] std::io::Error),
    /// The backend cannot do this (a live vehicle has no simulation reset).
    #[error("the backend cannot {0}")]
    Unsupported(&'static str),
}

/// A vehicle the task can fly.
pub trait Backend {
    /// Starts an episode: the vehicle at `start` (mission frame ENU, m), level, facing east, still,
    /// with gust seed `gust_seed`. Returns the first observation.
    fn reset(&mut self, start: [f64; 3], gust_seed: u64) -> Result<VehicleObs, EnvError>;
    /// Applies one command for one agent period; returns the next observation. The command is
    /// finite ([`Env::step`] refuses any other).
    fn step(&mut self, cmd: &LowLevel) -> Result<VehicleObs, EnvError>;
    /// The wind at the vehicle (ENU, m/s), if the backend can see it (for plots).
    fn wind(&self) -> Option<[f64; 3]> {
        None
    }
    /// The wind force on the vehicle after the latest step (ENU, N), if the backend can see it
    /// (a `direct` critic's privileged state).
    fn wind_force(&self) -> Option<[f64; 3]> {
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
    fn wind_force(&self) -> Option<[f64; 3]> {
        (**self).wind_force()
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
    fn wind_force(&self) -> Option<[f64; 3]> {
        (**self).wind_force()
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
    /// [`EnvError::NonFinite`] for a command with a NaN or an infinity (nothing is sent); the
    /// backend's.
    pub fn step(&mut self, cmd: &LowLevel) -> Result<Step, EnvError> {
        if !cmd.as_array().iter().all(|v| v.is_finite()) {
            return Err(EnvError::NonFinite(*cmd));
        }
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

/// NED reset parameters for a mission-frame ENU start, facing east (ENU yaw 0 = NED yaw 90 deg).
pub(crate) fn reset_params(start: [f64; 3], gust_seed: u64) -> [f32; 7] {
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
