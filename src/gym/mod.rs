//! The task as a Gymnasium-style environment, for learners outside this crate (the Python package's
//! `gustpilot/Waypoint-v0`): a flat observation vector in, a flat action vector out, and the episode
//! rules of [`Env`] unchanged.
//!
//! - [`TaskEnv`]: one vehicle. The observation is the controller's six-block state ([`Agent::state`],
//!   raw, not standardised: MF 114 values, LB 276, `direct` 96); the action is what the controller's
//!   network outputs (MF and `direct` roll, pitch, thrust in rad, rad, N; LB the nine tau increments
//!   in s), clipped to the
//!   controller's box as the controller clips it. Rewards, terminations (success, failure) and
//!   truncations are the [`Env`]'s.
//! - [`VecTaskEnv`] (in `batch`): many vehicles stepped as one batch on a thread pool, each with its
//!   own episode stream, with Gymnasium 1.x's autoreset modes.
//!
//! Episodes: each reset draws the target from the area, then the gust seed, from the env's ChaCha8
//! stream ([`sample_target`], then one `u64`), the order [`crate::task::episode_set`] draws them in. An
//! env seeded with the scenario's `eval_seed` on the evaluation area therefore flies the evaluation
//! set's episodes in order, the same ones `gustpilot eval` flies. A reset may also name its episode
//! (target and gust seed).

mod batch;

pub use batch::{AutoReset, BatchStep, VecTaskEnv};

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::Duration;

use gustpilot_bridge::faults::LinkFaults;
use gustpilot_bridge::ports::{InstancePool, PYTHON_INSTANCES};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use crate::env::{Backend, Env, EnvError, Episode, InProcess, OverMavlink, Rules, spawn_lockstep};
use crate::policy::{Agent, ControllerChoice, DirectAgent, LbAgent, MfAgent};
use crate::scenario::Scenario;
use crate::task::{
    DIRECT_PRIVILEGED, Outcome, TargetArea, VehicleObs, privileged_state, sample_target,
};
use crate::util::process::KillOnDrop;

/// Which controller's observation and action the env speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GymTask {
    /// The model-free controller: the 19-field observation, the roll, pitch and thrust box (the
    /// scenario's `[mf_limits]`).
    Mf,
    /// The learning-based controller: the 46-field observation, the nine tau increments; the PID
    /// flies (the scenario's `[limits]`).
    Lb,
    /// The `direct` controller: the 16-field observation without absolute position, the roll,
    /// pitch and thrust box of the scenario's `[limits]` (the PID's authority).
    Direct,
}

impl GymTask {
    /// Every task.
    pub const ALL: [GymTask; 3] = [GymTask::Mf, GymTask::Lb, GymTask::Direct];

    /// Its name (`mf`, `lb`).
    pub fn name(self) -> &'static str {
        self.controller().name()
    }

    /// The controller it is.
    pub fn controller(self) -> ControllerChoice {
        match self {
            GymTask::Mf => ControllerChoice::Mf,
            GymTask::Lb => ControllerChoice::Lb,
            GymTask::Direct => ControllerChoice::Direct,
        }
    }

    /// A new agent for it (every episode from the nominal poles, for LB).
    pub fn agent(self, scenario: &Scenario) -> Box<dyn Agent> {
        let limits = self.controller().limits(scenario);
        match self {
            GymTask::Mf => Box::new(MfAgent::new(limits)),
            GymTask::Lb => Box::new(LbAgent::new(limits)),
            GymTask::Direct => Box::new(DirectAgent::new(limits, &scenario.task.reward)),
        }
    }
}

impl std::str::FromStr for GymTask {
    type Err = GymError;
    fn from_str(s: &str) -> Result<Self, GymError> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| GymError::Unknown {
                what: "task",
                value: s.to_owned(),
                expected: "mf, lb, direct",
            })
    }
}

/// Where targets come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    /// The scenario's training area (5-20 m by default), 300-step episodes.
    Train,
    /// The scenario's evaluation area (20-50 m), 1000-step episodes: Table 1's.
    Eval,
}

impl Area {
    /// Its name (`train`, `eval`).
    pub fn name(self) -> &'static str {
        match self {
            Area::Train => "train",
            Area::Eval => "eval",
        }
    }

    /// The scenario's area.
    pub fn targets(self, scenario: &Scenario) -> TargetArea {
        match self {
            Area::Train => scenario.task.training_area,
            Area::Eval => scenario.task.evaluation_area,
        }
    }

    /// The scenario's step limit for it.
    pub fn max_steps(self, scenario: &Scenario) -> u32 {
        match self {
            Area::Train => scenario.task.train_max_steps,
            Area::Eval => scenario.task.eval_max_steps,
        }
    }
}

impl std::str::FromStr for Area {
    type Err = GymError;
    fn from_str(s: &str) -> Result<Self, GymError> {
        [Area::Train, Area::Eval]
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| GymError::Unknown {
                what: "area",
                value: s.to_owned(),
                expected: "train, eval",
            })
    }
}

/// How an env is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GymOptions {
    /// Which controller's observation and action.
    pub task: GymTask,
    /// Where targets come from.
    pub area: Area,
    /// Reach radius, m (default: the scenario's evaluation radius, the curriculum's last stage).
    pub d_reached_m: Option<f64>,
    /// Step limit (default: the area's, 300 in training, 1000 in evaluation).
    pub max_steps: Option<u32>,
}

impl GymOptions {
    /// The episode rules these options give in `scenario`.
    ///
    /// # Errors
    /// [`GymError::Invalid`] for a radius that is not finite and positive, or so large that an
    /// episode could start inside it (at least `sqrt(2)` times the area's inner bound), or a step
    /// limit of 0.
    pub fn rules(&self, scenario: &Scenario) -> Result<Rules, GymError> {
        let d = self.d_reached_m.unwrap_or(scenario.task.eval_d_reached_m);
        check_d_reached(d, &self.area.targets(scenario))?;
        let max_steps = self.max_steps.unwrap_or(self.area.max_steps(scenario));
        if max_steps == 0 {
            return Err(GymError::Invalid(
                "max_steps = 0: must be at least 1".into(),
            ));
        }
        Ok(Rules {
            d_reached: d,
            max_steps,
            reward: scenario.task.reward,
        })
    }
}

/// A reach radius an episode of `area` can have: finite, positive, and less than `sqrt(2)` times the
/// area's inner bound, so that no episode starts inside it.
fn check_d_reached(d: f64, area: &TargetArea) -> Result<(), GymError> {
    let lo = area.lo;
    if d.is_finite() && d > 0.0 && d < lo * std::f64::consts::SQRT_2 {
        Ok(())
    } else {
        Err(GymError::Invalid(format!(
            "d_reached = {d}: must be finite, > 0 and < sqrt(2) x the area's inner bound ({lo} m), \
             so that no episode starts inside the radius"
        )))
    }
}

/// Why an env refused something.
#[derive(Debug, thiserror::Error)]
pub enum GymError {
    /// A name that names nothing.
    #[error("unknown {what} `{value}`; expected one of {expected}")]
    Unknown {
        /// What was named.
        what: &'static str,
        /// The name given.
        value: String,
        /// The names there are.
        expected: &'static str,
    },
    /// An option out of its range.
    #[error("{0}")]
    Invalid(String),
    /// An action of the wrong length.
    #[error("action has {got} values; the {task} task's action has {expected}")]
    ActionShape {
        /// The task.
        task: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
    },
    /// An action with a NaN or an infinity (nothing is applied).
    #[error("action {0:?} is not finite")]
    NonFinite(Vec<f64>),
    /// A step before the first reset, or after the episode ended.
    #[error("the episode is over ({0}); call reset() before step()")]
    NeedsReset(&'static str),
    /// The environment's.
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// The outcome of one [`TaskEnv::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GymStep {
    /// The step's reward.
    pub reward: f64,
    /// How the episode stands: success and failure terminate it, the step limit truncates it.
    pub outcome: Outcome,
    /// The distance to the target now, m.
    pub distance_m: f64,
}

impl GymStep {
    /// Gymnasium's `terminated`: success or failure.
    pub fn terminated(&self) -> bool {
        self.outcome.is_terminal()
    }

    /// Gymnasium's `truncated`: the step limit.
    pub fn truncated(&self) -> bool {
        self.outcome == Outcome::Truncated
    }
}

/// A vehicle behind the env: in process, or over MAVLink (with the process, if the env started it).
pub type BoxedBackend = Box<dyn Backend + Send>;

/// Where an over-MAVLink env's vehicle is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Vehicle {
    /// Start `EXE sim --lockstep` (the `gustpilot` binary) on the next instance of
    /// [`InstancePool::Python`], with the scenario's simulator config; the env owns the process.
    Spawn {
        /// The `gustpilot` binary.
        exe: PathBuf,
    },
    /// A lockstep vehicle already running that sends its offboard link to this address (the
    /// `listen` address of `gustpilot fly`, e.g. 127.0.0.1:14540 for instance 0).
    Connect(SocketAddr),
}

/// The next instance a spawning env takes (cycling through the pool).
static NEXT_INSTANCE: AtomicU16 = AtomicU16::new(0);

/// One vehicle on the task (see the module docs).
pub struct TaskEnv {
    env: Env<BoxedBackend>,
    agent: Box<dyn Agent>,
    task: GymTask,
    targets: TargetArea,
    start: [f64; 3],
    dt_s: f64,
    rng: ChaCha8Rng,
    started: bool,
    obs: VehicleObs,
    low: Vec<f64>,
    high: Vec<f64>,
    _child: Option<KillOnDrop>,
}

impl TaskEnv {
    /// The task on the scenario's vehicle, in this process. Seeded with 0 until [`TaskEnv::seed`].
    ///
    /// # Errors
    /// Invalid options; the vehicle's.
    pub fn in_process(scenario: &Scenario, opts: &GymOptions) -> Result<Self, GymError> {
        let backend: BoxedBackend = Box::new(InProcess::new(scenario)?);
        Self::with_backend(scenario, opts, backend, None)
    }

    /// The task on a lockstep vehicle over MAVLink: the same episodes, bit for bit, as in process.
    ///
    /// # Errors
    /// Invalid options; the process could not start, or the vehicle does not answer within 10 s.
    pub fn over_mavlink(
        scenario: &Scenario,
        opts: &GymOptions,
        vehicle: &Vehicle,
    ) -> Result<Self, GymError> {
        opts.rules(scenario)?;
        let timeout = Duration::from_secs(10);
        let (backend, child) = match vehicle {
            Vehicle::Connect(addr) => (
                OverMavlink::connect(*addr, &scenario.limits, timeout)?,
                None,
            ),
            Vehicle::Spawn { exe } => {
                let width = PYTHON_INSTANCES.end - PYTHON_INSTANCES.start;
                let n =
                    PYTHON_INSTANCES.start + NEXT_INSTANCE.fetch_add(1, Ordering::Relaxed) % width;
                let ports = InstancePool::Python
                    .ports(n)
                    .map_err(|e| GymError::Invalid(e.to_string()))?;
                let dir =
                    std::env::temp_dir().join(format!("gustpilot-gym-{}-{n}", std::process::id()));
                let cfg = dir.join("sim.toml");
                let text = toml::to_string(&scenario.sim)
                    .map_err(|e| GymError::Invalid(format!("encoding the sim config: {e}")))?;
                std::fs::create_dir_all(&dir)
                    .and_then(|()| std::fs::write(&cfg, text))
                    .map_err(EnvError::Spawn)?;
                let started = spawn_lockstep(exe, &cfg, scenario, ports, &LinkFaults::default());
                let _ = std::fs::remove_dir_all(&dir);
                let (child, backend) = started?;
                (backend, Some(child))
            }
        };
        Self::with_backend(scenario, opts, Box::new(backend), child)
    }

    /// The task on `backend` (a lockstep vehicle over MAVLink, for instance); `child` is the vehicle
    /// process the env owns (killed with it), if any.
    ///
    /// # Errors
    /// Invalid options.
    pub fn with_backend(
        scenario: &Scenario,
        opts: &GymOptions,
        backend: BoxedBackend,
        child: Option<KillOnDrop>,
    ) -> Result<Self, GymError> {
        let rules = opts.rules(scenario)?;
        let agent = opts.task.agent(scenario);
        let (low, high) = agent.action_bounds();
        Ok(Self {
            env: Env::new(backend, rules),
            agent,
            task: opts.task,
            targets: opts.area.targets(scenario),
            start: scenario.task.start(),
            dt_s: scenario.task.agent_dt_s,
            rng: ChaCha8Rng::seed_from_u64(0),
            started: false,
            obs: VehicleObs::default(),
            low: low.into_iter().map(f64::from).collect(),
            high: high.into_iter().map(f64::from).collect(),
            _child: child,
        })
    }

    /// Length of the observation (six blocks of the controller's observation).
    pub fn obs_dim(&self) -> usize {
        6 * self.agent.obs_dim()
    }

    /// Length of the action.
    pub fn act_dim(&self) -> usize {
        self.low.len()
    }

    /// The action box: lower and upper bounds per element.
    pub fn action_bounds(&self) -> (&[f64], &[f64]) {
        (&self.low, &self.high)
    }

    /// The task.
    pub fn task(&self) -> GymTask {
        self.task
    }

    /// The episode rules.
    pub fn rules(&self) -> &Rules {
        self.env.rules()
    }

    /// Changes the reach radius from the next step on (a training curriculum's stage), m.
    ///
    /// # Errors
    /// [`GymError::Invalid`] as [`GymOptions::rules`] says.
    pub fn set_d_reached(&mut self, d: f64) -> Result<(), GymError> {
        check_d_reached(d, &self.targets)?;
        let rules = Rules {
            d_reached: d,
            ..*self.env.rules()
        };
        self.env.set_rules(rules);
        Ok(())
    }

    /// Restarts the episode stream from `seed` (the next reset draws its first episode).
    pub fn seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Starts an episode and writes its first observation into `obs` (length [`TaskEnv::obs_dim`]):
    /// the next episode of the stream, or `episode` (target, gust seed) if given, which leaves the
    /// stream where it is.
    ///
    /// # Errors
    /// The backend's; [`GymError::Invalid`] for a non-finite target.
    pub fn reset(
        &mut self,
        episode: Option<([f64; 3], u64)>,
        obs: &mut [f64],
    ) -> Result<(), GymError> {
        let (target, gust_seed) = match episode {
            Some((t, _)) if !t.iter().all(|v| v.is_finite()) => {
                return Err(GymError::Invalid(format!("target {t:?} is not finite")));
            }
            Some(e) => e,
            None => {
                let t = sample_target(&mut self.rng, &self.targets);
                (t, self.rng.next_u64())
            }
        };
        self.started = false;
        let first = self.env.reset(self.start, target, gust_seed)?;
        self.agent.reset(&first, target);
        self.obs = first;
        self.started = true;
        self.agent.state().write_state(obs);
        Ok(())
    }

    /// Applies `action` for one agent period, writes the next observation into `obs` and scores the
    /// step.
    ///
    /// # Errors
    /// [`GymError::ActionShape`], [`GymError::NonFinite`] (nothing applied, the episode goes on),
    /// [`GymError::NeedsReset`] before the first reset or after the episode ended; the backend's.
    pub fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<GymStep, GymError> {
        if action.len() != self.act_dim() {
            return Err(GymError::ActionShape {
                task: self.task.name(),
                got: action.len(),
                expected: self.act_dim(),
            });
        }
        if !action.iter().all(|v| v.is_finite()) {
            return Err(GymError::NonFinite(action.to_vec()));
        }
        if !self.started {
            return Err(GymError::NeedsReset("no episode has started"));
        }
        let outcome = self.env.episode().outcome;
        if outcome.is_done() {
            return Err(GymError::NeedsReset(outcome.as_str()));
        }
        let target = self.env.episode().target;
        let cmd = self.agent.apply(action, &self.obs, target, self.dt_s);
        let step = self.env.step(&cmd)?;
        self.obs = step.obs;
        self.agent.observe(&step.obs, target);
        self.agent.state().write_state(obs);
        if step.outcome.is_done() {
            self.agent.end_episode(step.outcome);
        }
        Ok(GymStep {
            reward: step.reward,
            outcome: step.outcome,
            distance_m: self.env.episode().distance_m,
        })
    }

    /// The episode so far (or the last one).
    pub fn episode(&self) -> &Episode {
        self.env.episode()
    }

    /// The vehicle's state now (mission frame ENU).
    pub fn vehicle(&self) -> &VehicleObs {
        &self.obs
    }

    /// The wind at the vehicle (ENU, m/s), where the backend sees it (in process).
    pub fn wind(&self) -> Option<[f64; 3]> {
        self.env.backend().wind()
    }

    /// The privileged state now ([`privileged_state`]: wind velocity and force at the vehicle, the
    /// unclipped target error, the altitude), what a `direct` critic sees and its actor does not.
    /// Zero wind where the backend cannot see it (over MAVLink).
    pub fn privileged(&self) -> [f64; DIRECT_PRIVILEGED] {
        let backend = self.env.backend();
        privileged_state(
            &self.obs,
            self.env.episode().target,
            backend.wind().unwrap_or_default(),
            backend.wind_force().unwrap_or_default(),
        )
    }
}

#[cfg(test)]
mod tests;
