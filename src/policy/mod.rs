//! Controllers as policies: the fixed-pole PID, the learning-based controller (a SAC policy tunes the
//! PID's poles) and the model-free controller (a SAC policy flies roll, pitch and thrust). All map the
//! task's observation of the vehicle and the target to the same low-level command.

mod kind;
pub mod net;

pub use kind::{ControllerChoice, UnknownController};

use std::path::{Path, PathBuf};

use crate::control::{ControlLimits, LowLevel, MAX_INCREMENT, PolePlacementPid};
use crate::policy::net::PolicyNet;
use crate::task::{
    DIRECT_OBS, LB_OBS, MF_OBS, Outcome, RewardConfig, StateStack, VehicleObs, direct_observation,
    lb_observation, mf_observation,
};

/// Why a controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Poles out of range.
    #[error(transparent)]
    Taus(#[from] crate::control::ControlError),
    /// The policy file's tau start names no setting.
    #[error("the policy file's {key} is `{value}`; expected one of {expected}", key = TauStart::METADATA_KEY)]
    TauStart {
        /// The value in the file.
        value: String,
        /// The settings there are.
        expected: String,
    },
    /// The policy file's decision interval is not a whole number of steps from 1 up.
    #[error("the policy file's {key} is `{0}`; expected a whole number of steps, 1 or more", key = DecisionHold::METADATA_KEY)]
    DecisionSteps(String),
    /// A policy file for the other controller.
    #[error("the policy file is for the {file} controller, not {expected}")]
    WrongKind {
        /// What the file is for.
        file: ControllerChoice,
        /// What was asked for.
        expected: ControllerChoice,
    },
    /// A policy file of other sizes.
    #[error(
        "the {kind} policy must take {inputs} inputs and give {actions} actions; this one takes \
         {got_inputs} and gives {got_actions}"
    )]
    WrongSizes {
        /// The controller.
        kind: ControllerChoice,
        /// Inputs it needs.
        inputs: usize,
        /// Actions it gives.
        actions: usize,
        /// Inputs of the file.
        got_inputs: usize,
        /// Actions of the file.
        got_actions: usize,
    },
    /// A scripted controller has no policy file.
    #[error("the {0} controller has no policy file")]
    NoPolicyFile(&'static str),
    /// The policy file could not be loaded.
    #[error(
        "loading the {controller} policy {} (train one with `gustpilot train`, or pass --policy): {error}",
        path.display()
    )]
    Load {
        /// The controller.
        controller: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        error: crate::policy::net::PolicyFileError,
    },
}

/// A controller that flies the task.
pub trait Policy: Send {
    /// Short name for reports ("pid", "lb", "mf").
    fn name(&self) -> &str;
    /// Starts an episode (clears integrators, histories, the last action).
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]);
    /// The command for this agent step, `dt_s` after the previous one.
    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel;
    /// Ends an episode with its outcome (an LB controller under
    /// [`TauStart::CarryUntilFailure`] goes back to the nominal poles after a failure). Called by
    /// the evaluation after the last step; a flight that never ends an episode need not call it.
    fn end_episode(&mut self, _outcome: Outcome) {}
    /// Whether an episode depends on the ones flown before it (an LB controller that carries its
    /// taus over): such a policy is evaluated in order, on one thread.
    fn sequential(&self) -> bool {
        false
    }
}

fn error(obs: &VehicleObs, target: [f64; 3]) -> [f64; 3] {
    [
        obs.pos[0] - target[0],
        obs.pos[1] - target[1],
        obs.pos[2] - target[2],
    ]
}

/// One step of `pid` towards `target` from `obs`: the clamped command.
fn pid_command(
    pid: &mut PolePlacementPid,
    obs: &VehicleObs,
    target: [f64; 3],
    dt_s: f64,
    limits: &ControlLimits,
) -> LowLevel {
    pid.step(error(obs, target), obs.vel, obs.euler[2], dt_s, limits)
        .0
}

/// The PID with constant poles: the paper's nominal ("fixed") ones, or the best constant ones of a
/// scenario's pole search (`pid-best`).
pub struct FixedPid {
    name: &'static str,
    taus: [f64; 9],
    pid: PolePlacementPid,
    limits: ControlLimits,
}

impl FixedPid {
    /// With the paper's nominal taus (1, 2.5, 0.875) on every axis.
    pub fn new(limits: &ControlLimits) -> Self {
        let pid = PolePlacementPid::nominal();
        Self {
            name: ControllerChoice::Pid.name(),
            taus: pid.taus(),
            pid,
            limits: limits.clone(),
        }
    }

    /// With constant `taus` (`[roll.., pitch.., thrust..]`, s), reported as `name`.
    ///
    /// # Errors
    /// On a tau outside `[TAU_MIN, TAU_MAX]`.
    pub fn with_taus(
        name: &'static str,
        taus: &[f64; 9],
        limits: &ControlLimits,
    ) -> Result<Self, PolicyError> {
        let pid = PolePlacementPid::with_taus(taus)?;
        Ok(Self {
            name,
            taus: pid.taus(),
            pid,
            limits: limits.clone(),
        })
    }
}

impl Policy for FixedPid {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self, _first: &VehicleObs, _target: [f64; 3]) {
        self.pid.reset();
        // Valid by construction: the same taus were accepted when this was built.
        if let Ok(pid) = PolePlacementPid::with_taus(&self.taus) {
            self.pid = pid;
        }
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        pid_command(&mut self.pid, obs, target, dt_s, &self.limits)
    }
}

/// The scripted tau schedule (`lb-script`): the learning-based controller's PID whose taus start every
/// episode at the nominal poles and move, open loop, at the LB action's limit ([`MAX_INCREMENT`] per
/// step) towards `target` taus, then stay there. What a learned pole schedule must beat.
pub struct ScriptedTaus {
    target: [f64; 9],
    pid: PolePlacementPid,
    limits: ControlLimits,
}

impl ScriptedTaus {
    /// Towards `target` (`[roll.., pitch.., thrust..]`, s; each axis sorted descending on use).
    ///
    /// # Errors
    /// On a tau outside `[TAU_MIN, TAU_MAX]`.
    pub fn new(target: &[f64; 9], limits: &ControlLimits) -> Result<Self, PolicyError> {
        let sorted = PolePlacementPid::with_taus(target)?.taus();
        Ok(Self {
            target: sorted,
            pid: PolePlacementPid::nominal(),
            limits: limits.clone(),
        })
    }

    /// The taus now.
    pub fn taus(&self) -> [f64; 9] {
        self.pid.taus()
    }
}

impl Policy for ScriptedTaus {
    fn name(&self) -> &str {
        ControllerChoice::LbScript.name()
    }

    fn reset(&mut self, _first: &VehicleObs, _target: [f64; 3]) {
        self.pid.reset();
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        // The increments an LB action would carry, applied before the PID step as LbAgent does.
        let inc = script_increments(&self.target, &self.pid.taus());
        self.pid.apply_increments(&inc);
        pid_command(&mut self.pid, obs, target, dt_s, &self.limits)
    }
}

/// The scripted schedule's step: at taus `now`, the LB action that moves each tau towards `target`
/// (both sorted descending per axis, as [`PolePlacementPid::taus`] gives them) at the action's limit,
/// `MAX_INCREMENT` per step, and stops on it. The one home of the script's rule: `lb-script` flies it
/// and a training run's warm start (`[warm_start] teacher = "lb-script"`) imitates it.
pub fn script_increments(target: &[f64; 9], now: &[f64; 9]) -> [f64; 9] {
    std::array::from_fn(|i| (target[i] - now[i]).clamp(-MAX_INCREMENT, MAX_INCREMENT))
}

/// The part of a learned controller around its network: it builds the observation, keeps the
/// six-block state and turns the network's action into the low-level command. The same code runs
/// in flight ([`Learned`], with the exported network) and in training (with the SAC actor), so the
/// two cannot drift apart.
pub trait Agent: Send {
    /// Which controller.
    fn kind(&self) -> ControllerChoice;
    /// Length of one observation block (MF 19, LB 46).
    fn obs_dim(&self) -> usize;
    /// The action's bounds, per element.
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>);
    /// Starts an episode: clears the controller's memory and fills the history with the first
    /// observation.
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]);
    /// Takes the observation of a new step into the history.
    fn observe(&mut self, obs: &VehicleObs, target: [f64; 3]);
    /// The six-block state now (raw, not standardised).
    fn state(&self) -> &StateStack;
    /// Applies the network's action at `obs`: the command for this step.
    fn apply(&mut self, action: &[f64], obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel;
    /// Ends an episode with its outcome, before what it carries over is read.
    fn end_episode(&mut self, _outcome: Outcome) {}
    /// What the agent carries from one episode into the next (the LB taus under
    /// [`TauStart::Carry`] and [`TauStart::CarryUntilFailure`]); `None` when every episode starts
    /// afresh.
    fn carried(&self) -> Option<[f64; 9]> {
        None
    }
    /// Takes back what [`Agent::carried`] gave (a resumed training run).
    ///
    /// # Errors
    /// On values the agent cannot take (a tau out of range).
    fn restore_carried(&mut self, _values: &[f64; 9]) -> Result<(), PolicyError> {
        Ok(())
    }
    /// The LB controller's taus now (`[roll.., pitch.., thrust..]`, s); `None` for an agent without
    /// poles.
    fn current_taus(&self) -> Option<[f64; 9]> {
        None
    }
}

/// Where the learning-based controller's taus start an episode. The paper says only that they
/// "are initialized to the nominal configuration" and that the agent auto-tunes them "online".
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum TauStart {
    /// Every episode starts from the nominal poles (the default; every run before this option).
    #[default]
    Nominal,
    /// The first episode starts from the nominal poles; each later one from where the previous
    /// episode left them. Episodes then depend on the ones before, so an evaluation runs them in
    /// order on one thread.
    Carry,
    /// As [`TauStart::Carry`], except that an episode that ends in failure (the altitude band
    /// left) sends the next one back to the nominal poles: a crash does not hand its poles on.
    CarryUntilFailure,
}

impl TauStart {
    /// The policy-file metadata key that records it.
    pub const METADATA_KEY: &'static str = "lb_tau_start";

    /// Its name in files (`nominal`, `carry`).
    pub fn name(self) -> &'static str {
        match self {
            TauStart::Nominal => "nominal",
            TauStart::Carry => "carry",
            TauStart::CarryUntilFailure => "carry-until-failure",
        }
    }

    /// What a policy file's metadata says (nominal when it says nothing: files made before the
    /// option).
    ///
    /// # Errors
    /// On a value that names no setting.
    pub fn from_metadata(
        meta: &std::collections::BTreeMap<String, String>,
    ) -> Result<Self, PolicyError> {
        let Some(value) = meta.get(Self::METADATA_KEY) else {
            return Ok(TauStart::Nominal);
        };
        Self::ALL
            .into_iter()
            .find(|t| t.name() == value)
            .ok_or_else(|| PolicyError::TauStart {
                value: value.clone(),
                expected: Self::ALL.map(TauStart::name).join(", "),
            })
    }

    /// Every setting.
    pub const ALL: [TauStart; 3] = [
        TauStart::Nominal,
        TauStart::Carry,
        TauStart::CarryUntilFailure,
    ];
}

/// The learning-based agent: the action is 9 tau increments; the PID flies.
pub struct LbAgent {
    pid: PolePlacementPid,
    limits: ControlLimits,
    stack: StateStack,
    last_increments: [f64; 9],
    last_output: [f64; 3],
    start: TauStart,
}

impl LbAgent {
    /// With the nominal taus, back to nominal at every episode.
    pub fn new(limits: &ControlLimits) -> Self {
        Self::with_tau_start(limits, TauStart::Nominal)
    }

    /// With the nominal taus; `start` says where later episodes begin.
    pub fn with_tau_start(limits: &ControlLimits, start: TauStart) -> Self {
        Self {
            pid: PolePlacementPid::nominal(),
            limits: limits.clone(),
            stack: StateStack::new(LB_OBS),
            last_increments: [0.0; 9],
            last_output: [0.0; 3],
            start,
        }
    }

    /// The PID's current taus (for logs).
    pub fn taus(&self) -> [f64; 9] {
        self.pid.taus()
    }

    fn observation(&self, obs: &VehicleObs, target: [f64; 3]) -> [f64; LB_OBS] {
        lb_observation(
            &self.last_increments,
            &self.pid.taus(),
            self.last_output,
            &self.pid.gains(),
            obs,
            target,
        )
    }
}

impl Agent for LbAgent {
    fn kind(&self) -> ControllerChoice {
        ControllerChoice::Lb
    }

    fn obs_dim(&self) -> usize {
        LB_OBS
    }

    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let m = MAX_INCREMENT as f32;
        (vec![-m; 9], vec![m; 9])
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        match self.start {
            TauStart::Nominal => self.pid.reset(),
            TauStart::Carry | TauStart::CarryUntilFailure => self.pid.reset_integral(),
        }
        self.last_increments = [0.0; 9];
        self.last_output = [0.0; 3];
        let o = self.observation(first, target);
        self.stack.reset(&o);
    }

    fn observe(&mut self, obs: &VehicleObs, target: [f64; 3]) {
        let o = self.observation(obs, target);
        self.stack.push(&o);
    }

    fn state(&self) -> &StateStack {
        &self.stack
    }

    fn end_episode(&mut self, outcome: Outcome) {
        if self.start == TauStart::CarryUntilFailure && outcome == Outcome::Failure {
            self.pid.reset();
        }
    }

    fn carried(&self) -> Option<[f64; 9]> {
        (self.start != TauStart::Nominal).then(|| self.pid.taus())
    }

    fn current_taus(&self) -> Option<[f64; 9]> {
        Some(self.pid.taus())
    }

    fn restore_carried(&mut self, taus: &[f64; 9]) -> Result<(), PolicyError> {
        if self.start != TauStart::Nominal {
            self.pid = PolePlacementPid::with_taus(taus)?;
        }
        Ok(())
    }

    fn apply(&mut self, action: &[f64], obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let mut inc = [0.0; 9];
        for (i, v) in inc.iter_mut().enumerate() {
            *v = action.get(i).copied().unwrap_or(0.0);
        }
        self.pid.apply_increments(&inc);
        self.last_increments = inc;
        let (cmd, _) = self.pid.step(
            error(obs, target),
            obs.vel,
            obs.euler[2],
            dt_s,
            &self.limits,
        );
        self.last_output = cmd.as_array();
        cmd
    }
}

/// The model-free agent: the action is roll, pitch and thrust.
pub struct MfAgent {
    limits: ControlLimits,
    stack: StateStack,
    last_action: [f64; 3],
}

impl MfAgent {
    /// With the vehicle limits.
    pub fn new(limits: &ControlLimits) -> Self {
        Self {
            limits: limits.clone(),
            stack: StateStack::new(MF_OBS),
            last_action: [0.0; 3],
        }
    }
}

impl Agent for MfAgent {
    fn kind(&self) -> ControllerChoice {
        ControllerChoice::Mf
    }

    fn obs_dim(&self) -> usize {
        MF_OBS
    }

    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        box_bounds(&self.limits)
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        let hover = self.limits.hover_thrust_n();
        self.last_action = [0.0, 0.0, hover];
        let o = mf_observation(self.last_action, first, target);
        self.stack.reset(&o);
    }

    fn observe(&mut self, obs: &VehicleObs, target: [f64; 3]) {
        let o = mf_observation(self.last_action, obs, target);
        self.stack.push(&o);
    }

    fn state(&self) -> &StateStack {
        &self.stack
    }

    fn apply(
        &mut self,
        action: &[f64],
        _obs: &VehicleObs,
        _target: [f64; 3],
        _dt_s: f64,
    ) -> LowLevel {
        let cmd = box_command(action, &self.limits);
        self.last_action = cmd.as_array();
        cmd
    }
}

/// A roll, pitch, thrust action (rad, rad, N) as the command: clamped into `limits` (a NaN angle
/// counts as 0), as MF and `direct` apply theirs.
fn box_command(action: &[f64], limits: &ControlLimits) -> LowLevel {
    LowLevel {
        roll_rad: action.first().copied().unwrap_or(0.0),
        pitch_rad: action.get(1).copied().unwrap_or(0.0),
        thrust_n: action.get(2).copied().unwrap_or(0.0),
    }
    .clamp(limits)
}

/// The action bounds of a roll, pitch, thrust box (MF's and `direct`'s).
fn box_bounds(l: &ControlLimits) -> (Vec<f32>, Vec<f32>) {
    let t = l.max_tilt_rad as f32;
    (
        vec![-t, -t, l.min_thrust_n() as f32],
        vec![t, t, l.max_thrust_n() as f32],
    )
}

/// The `direct` agent: the action is roll, pitch and thrust within the scenario's model-based
/// `[limits]` (the PID's authority); the observation is [`direct_observation`] (no absolute
/// position), six blocks of it.
pub struct DirectAgent {
    limits: ControlLimits,
    band: RewardConfig,
    stack: StateStack,
    last_unit: [f64; 3],
}

impl DirectAgent {
    /// With the vehicle limits and the task's altitude band (`reward`).
    pub fn new(limits: &ControlLimits, band: &RewardConfig) -> Self {
        Self {
            limits: limits.clone(),
            band: *band,
            stack: StateStack::new(DIRECT_OBS),
            last_unit: [0.0; 3],
        }
    }

    /// A command in the unit box of the limits (`[-1, 1]` per element).
    fn unit(&self, cmd: &LowLevel) -> [f64; 3] {
        let l = &self.limits;
        let (lo, hi) = (l.min_thrust_n(), l.max_thrust_n());
        let thrust = if hi > lo {
            2.0 * (cmd.thrust_n - lo) / (hi - lo) - 1.0
        } else {
            0.0
        };
        [
            cmd.roll_rad / l.max_tilt_rad,
            cmd.pitch_rad / l.max_tilt_rad,
            thrust,
        ]
    }
}

impl Agent for DirectAgent {
    fn kind(&self) -> ControllerChoice {
        ControllerChoice::Direct
    }

    fn obs_dim(&self) -> usize {
        DIRECT_OBS
    }

    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        box_bounds(&self.limits)
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        let hover = LowLevel {
            roll_rad: 0.0,
            pitch_rad: 0.0,
            thrust_n: self.limits.hover_thrust_n(),
        }
        .clamp(&self.limits);
        self.last_unit = self.unit(&hover);
        let o = direct_observation(self.last_unit, first, target, &self.band);
        self.stack.reset(&o);
    }

    fn observe(&mut self, obs: &VehicleObs, target: [f64; 3]) {
        let o = direct_observation(self.last_unit, obs, target, &self.band);
        self.stack.push(&o);
    }

    fn state(&self) -> &StateStack {
        &self.stack
    }

    fn apply(
        &mut self,
        action: &[f64],
        _obs: &VehicleObs,
        _target: [f64; 3],
        _dt_s: f64,
    ) -> LowLevel {
        let cmd = box_command(action, &self.limits);
        self.last_unit = self.unit(&cmd);
        cmd
    }
}

/// A learned controller in flight: an [`Agent`] and its exported network (pure-Rust forward pass).
pub struct Learned<A: Agent> {
    net: PolicyNet,
    agent: A,
    state: Vec<f64>,
    started: bool,
    hold: DecisionHold,
    action: Vec<f64>,
}

/// How often a learned controller's network decides: on an episode's first step and every
/// `every` steps after it; in between, the agent applies the last decision's action again (an LB
/// increment held for k steps moves a tau by up to k x 0.01). `every = 1`, the paper's setting
/// and every policy file's before the option, decides at every step. The one home of the rule:
/// flight ([`Learned`]) and training both ask [`DecisionHold::due`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecisionHold {
    every: u32,
    since: u32,
}

impl DecisionHold {
    /// The policy-file metadata key that records the interval.
    pub const METADATA_KEY: &'static str = "decision_steps";

    /// Deciding every `every` steps (at least 1).
    pub fn new(every: u32) -> Self {
        let every = every.max(1);
        Self {
            every,
            since: every,
        }
    }

    /// What a policy file's metadata says (every step when it says nothing).
    ///
    /// # Errors
    /// On a value that is not a whole number from 1 up.
    pub fn from_metadata(
        meta: &std::collections::BTreeMap<String, String>,
    ) -> Result<Self, PolicyError> {
        match meta.get(Self::METADATA_KEY) {
            None => Ok(Self::new(1)),
            Some(v) => match v.parse::<u32>() {
                Ok(n) if n >= 1 => Ok(Self::new(n)),
                _ => Err(PolicyError::DecisionSteps(v.clone())),
            },
        }
    }

    /// The interval, in steps.
    pub fn every(&self) -> u32 {
        self.every
    }

    /// Starts an episode: its first step decides.
    pub fn reset(&mut self) {
        self.since = self.every;
    }

    /// Whether this step decides (then the count starts again); call once per step.
    pub fn due(&mut self) -> bool {
        if self.since >= self.every {
            self.since = 1;
            true
        } else {
            self.since += 1;
            false
        }
    }
}

/// The learning-based controller: the policy outputs 9 tau increments per step; the PID flies.
pub type LearningBased = Learned<LbAgent>;

/// The model-free controller: the policy outputs roll, pitch and thrust.
pub type ModelFree = Learned<MfAgent>;

/// The `direct` controller: the policy outputs roll, pitch and thrust within the PID's limits.
pub type Direct = Learned<DirectAgent>;

fn check_net(
    net: &PolicyNet,
    kind: ControllerChoice,
    obs: usize,
    act: usize,
) -> Result<(), PolicyError> {
    if net.kind != kind {
        return Err(PolicyError::WrongKind {
            file: net.kind,
            expected: kind,
        });
    }
    if net.obs_dim() != 6 * obs || net.act_dim() != act {
        return Err(PolicyError::WrongSizes {
            kind,
            inputs: 6 * obs,
            actions: act,
            got_inputs: net.obs_dim(),
            got_actions: net.act_dim(),
        });
    }
    Ok(())
}

impl<A: Agent> Learned<A> {
    /// Around an agent and a loaded policy network made for it.
    ///
    /// # Errors
    /// If the network is for the other controller or has other sizes.
    pub fn with_agent(net: PolicyNet, agent: A) -> Result<Self, PolicyError> {
        check_net(
            &net,
            agent.kind(),
            agent.obs_dim(),
            agent.action_bounds().0.len(),
        )?;
        let hold = DecisionHold::from_metadata(&net.metadata)?;
        Ok(Self {
            state: vec![0.0; 6 * agent.obs_dim()],
            action: vec![0.0; net.act_dim()],
            net,
            agent,
            started: false,
            hold,
        })
    }

    /// The agent (for logs: the LB taus).
    pub fn agent(&self) -> &A {
        &self.agent
    }

    /// How often the network decides (from the policy file).
    pub fn decision_hold(&self) -> DecisionHold {
        self.hold
    }
}

impl LearningBased {
    /// Around a loaded policy network.
    ///
    /// # Errors
    /// If the network is not an LB policy of the right sizes.
    pub fn new(net: PolicyNet, limits: &ControlLimits) -> Result<Self, PolicyError> {
        let start = TauStart::from_metadata(&net.metadata)?;
        Self::with_agent(net, LbAgent::with_tau_start(limits, start))
    }

    /// The PID's current taus (for logs).
    pub fn taus(&self) -> [f64; 9] {
        self.agent.taus()
    }
}

impl ModelFree {
    /// Around a loaded policy network.
    ///
    /// # Errors
    /// If the network is not an MF policy of the right sizes.
    pub fn new(net: PolicyNet, limits: &ControlLimits) -> Result<Self, PolicyError> {
        Self::with_agent(net, MfAgent::new(limits))
    }
}

impl Direct {
    /// Around a loaded policy network.
    ///
    /// # Errors
    /// If the network is not a `direct` policy of the right sizes.
    pub fn new(
        net: PolicyNet,
        limits: &ControlLimits,
        band: &RewardConfig,
    ) -> Result<Self, PolicyError> {
        Self::with_agent(net, DirectAgent::new(limits, band))
    }
}

impl<A: Agent> Policy for Learned<A> {
    fn name(&self) -> &str {
        self.agent.kind().name()
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        self.agent.reset(first, target);
        self.hold.reset();
        self.started = true;
    }

    fn end_episode(&mut self, outcome: Outcome) {
        self.agent.end_episode(outcome);
    }

    fn sequential(&self) -> bool {
        self.agent.carried().is_some()
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        self.act_viewing(obs, target, target, dt_s)
    }
}

impl<A: Agent> Learned<A> {
    /// [`Policy::act`] with the network's observation built for the target `view` while the
    /// controller flies to `target` (a diagnostic: `examples/near_view.rs` shows the network a
    /// far target as if it were nearer; `act` is `act_viewing(obs, target, target, dt_s)`). Start
    /// the episode with `reset(first, view)`.
    pub fn act_viewing(
        &mut self,
        obs: &VehicleObs,
        target: [f64; 3],
        view: [f64; 3],
        dt_s: f64,
    ) -> LowLevel {
        if self.started {
            // The first observation is already the whole history.
            self.started = false;
        } else {
            self.agent.observe(obs, view);
        }
        if self.hold.due() {
            self.agent.state().write_state(&mut self.state);
            self.action = self.net.act(&self.state);
        }
        self.agent.apply(&self.action, obs, target, dt_s)
    }
}

/// Where a learned controller's shipped policy is found: `policies/<name>.safetensors` in the
/// working directory, else in the source tree the binary was built from (so `gustpilot demo` works
/// from any directory on the machine that built it).
fn shipped_policy(relative: &str) -> PathBuf {
    let here = PathBuf::from(relative);
    if here.exists() {
        return here;
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    if built.exists() { built } else { here }
}

/// Builds a controller for `scenario` (its limits for that controller, its baselines' poles); learned
/// ones load `policy` (or their shipped file).
pub fn build(
    choice: ControllerChoice,
    policy: Option<&Path>,
    scenario: &crate::scenario::Scenario,
) -> Result<Box<dyn Policy>, PolicyError> {
    let limits = choice.limits(scenario);
    let best = &scenario.baselines.best_taus;
    let load = || -> Result<PolicyNet, PolicyError> {
        let path = match (policy, choice.default_policy_path()) {
            (Some(p), _) => p.to_path_buf(),
            (None, Some(shipped)) => shipped_policy(shipped),
            (None, None) => return Err(PolicyError::NoPolicyFile(choice.name())),
        };
        PolicyNet::load(&path).map_err(|error| PolicyError::Load {
            controller: choice.name(),
            path,
            error,
        })
    };
    Ok(match choice {
        ControllerChoice::Pid => Box::new(FixedPid::new(limits)),
        ControllerChoice::PidBest => Box::new(FixedPid::with_taus(choice.name(), best, limits)?),
        ControllerChoice::LbScript => Box::new(ScriptedTaus::new(best, limits)?),
        ControllerChoice::Lb => Box::new(LearningBased::new(load()?, limits)?),
        ControllerChoice::Mf => Box::new(ModelFree::new(load()?, limits)?),
        ControllerChoice::Direct => Box::new(Direct::new(load()?, limits, &scenario.task.reward)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover() -> VehicleObs {
        VehicleObs {
            pos: [0.0, 0.0, 3.0],
            ..Default::default()
        }
    }

    /// One episode of `steps` steps with all nine increments at `inc`; the taus after it.
    fn fly(agent: &mut LbAgent, inc: f64, steps: usize) -> [f64; 9] {
        let target = [10.0, 5.0, 8.0];
        agent.reset(&hover(), target);
        for _ in 0..steps {
            agent.observe(&hover(), target);
            agent.apply(&[inc; 9], &hover(), target, 0.05);
        }
        agent.taus()
    }

    #[test]
    fn the_direct_agent_flies_the_pid_box_and_sees_its_last_action_in_unit_terms() {
        let s = crate::scenario::Scenario::lee_gust();
        let l = &s.limits;
        let mut agent = DirectAgent::new(l, &s.task.reward);
        let (lo, hi) = agent.action_bounds();
        assert_eq!(
            lo,
            vec![
                -(l.max_tilt_rad as f32),
                -(l.max_tilt_rad as f32),
                l.min_thrust_n() as f32
            ]
        );
        assert_eq!(hi[2], l.max_thrust_n() as f32);
        let target = [30.0, -25.0, 8.0];
        agent.reset(&hover(), target);
        assert_eq!(agent.state().state_len(), 6 * DIRECT_OBS);
        // Out-of-box and NaN actions are clamped as the PID's commands are.
        let cmd = agent.apply(&[9.0, f64::NAN, 1e6], &hover(), target, 0.05);
        assert_eq!(cmd.roll_rad, l.max_tilt_rad);
        assert_eq!(cmd.pitch_rad, 0.0);
        assert_eq!(cmd.thrust_n, l.max_thrust_n());
        agent.observe(&hover(), target);
        let o = agent.state().state();
        assert_eq!(&o[0..3], &[1.0, 0.0, 1.0]);
    }

    #[test]
    fn a_decision_hold_decides_on_the_first_step_and_every_k_after_it() {
        let pattern = |mut h: DecisionHold, n: usize| (0..n).map(|_| h.due()).collect::<Vec<_>>();
        let (t, f) = (true, false);
        assert_eq!(pattern(DecisionHold::new(3), 7), [t, f, f, t, f, f, t]);
        assert_eq!(pattern(DecisionHold::new(1), 3), [t, t, t]);
        // A new episode decides at once, wherever the count was.
        let mut h = DecisionHold::new(4);
        h.due();
        h.due();
        h.reset();
        assert!(h.due());
        let meta = |v: Option<&str>| {
            v.map(|v| (DecisionHold::METADATA_KEY.to_owned(), v.to_owned()))
                .into_iter()
                .collect::<std::collections::BTreeMap<_, _>>()
        };
        assert_eq!(DecisionHold::from_metadata(&meta(None)).unwrap().every(), 1);
        assert_eq!(
            DecisionHold::from_metadata(&meta(Some("10")))
                .unwrap()
                .every(),
            10
        );
        for bad in ["0", "-2", "x", "1.5"] {
            let e = DecisionHold::from_metadata(&meta(Some(bad))).unwrap_err();
            assert!(e.to_string().contains("decision_steps"), "{e}");
        }
    }

    /// The increments an LB policy applies over `steps` steps of a moving vehicle, its file
    /// saying `decision_steps` = `k`.
    fn increments_flown(k: u32, steps: usize) -> Vec<[f64; 9]> {
        let m = MAX_INCREMENT as f32;
        let mut net = PolicyNet::random(
            ControllerChoice::Lb,
            6 * LB_OBS,
            9,
            &[32, 32],
            5,
            vec![-m; 9],
            vec![m; 9],
        );
        net.metadata
            .insert(DecisionHold::METADATA_KEY.into(), k.to_string());
        let mut lb = LearningBased::new(net, &ControlLimits::default()).unwrap();
        assert_eq!(lb.decision_hold().every(), k);
        let target = [10.0, 5.0, 8.0];
        let at = |i: usize| VehicleObs {
            pos: [0.1 * i as f64, -0.05 * i as f64, 3.0 + 0.2 * i as f64],
            vel: [0.3, -0.2 * i as f64, 0.1],
            ..Default::default()
        };
        lb.reset(&at(0), target);
        let mut before = lb.taus();
        (0..steps)
            .map(|i| {
                lb.act(&at(i), target, 0.05);
                let now = lb.taus();
                let inc = std::array::from_fn(|j| now[j] - before[j]);
                before = now;
                inc
            })
            .collect()
    }

    #[test]
    fn a_learned_controller_holds_its_action_between_decisions() {
        let held = increments_flown(4, 12);
        for (i, inc) in held.iter().enumerate() {
            assert!(
                inc.iter().all(|x| x.abs() <= MAX_INCREMENT + 1e-12),
                "{inc:?}"
            );
            if i % 4 != 0 {
                assert_eq!(inc, &held[i - 1], "step {i} is not a decision");
            }
        }
        // The decisions see different states and decide differently.
        assert_ne!(held[0], held[4]);
        assert_ne!(held[4], held[8]);
        // Deciding at every step, the same network changes its increments at every step.
        let every = increments_flown(1, 12);
        assert_eq!(every[0], held[0], "the first decision is the same");
        assert!(every.windows(2).all(|w| w[0] != w[1]), "{every:?}");
    }

    #[test]
    fn carried_taus_start_the_next_episode_and_nominal_ones_start_afresh() {
        let lim = ControlLimits::default();
        let nominal = PolePlacementPid::nominal().taus();
        let mut plain = LbAgent::new(&lim);
        let moved = fly(&mut plain, 0.01, 20);
        assert_ne!(moved, nominal);
        plain.reset(&hover(), [1.0, 1.0, 3.0]);
        assert_eq!(plain.taus(), nominal);
        assert_eq!(plain.carried(), None);

        let mut carry = LbAgent::with_tau_start(&lim, TauStart::Carry);
        let after_one = fly(&mut carry, 0.01, 20);
        assert_eq!(after_one, moved, "the first episode starts from nominal");
        carry.reset(&hover(), [1.0, 1.0, 3.0]);
        assert_eq!(carry.taus(), after_one);
        assert_eq!(carry.carried(), Some(after_one));
        // The last increments of the previous episode are not part of the new one's observation.
        assert_eq!(carry.last_increments, [0.0; 9]);
        // A second episode moves on from there.
        let after_two = fly(&mut carry, 0.01, 20);
        assert!(after_two[0] > after_one[0], "{after_two:?} {after_one:?}");

        // A restored agent continues where the saved one was; a bad tau is refused.
        let mut restored = LbAgent::with_tau_start(&lim, TauStart::Carry);
        restored.restore_carried(&after_two).unwrap();
        assert_eq!(restored.taus(), after_two);
        assert!(restored.restore_carried(&[f64::NAN; 9]).is_err());
        // Without carrying there is nothing to restore.
        let mut plain = LbAgent::new(&lim);
        plain.restore_carried(&after_two).unwrap();
        assert_eq!(plain.taus(), nominal);
    }

    #[test]
    fn carrying_until_failure_keeps_the_taus_until_an_episode_fails() {
        let lim = ControlLimits::default();
        let nominal = PolePlacementPid::nominal().taus();
        let mut agent = LbAgent::with_tau_start(&lim, TauStart::CarryUntilFailure);
        let after_one = fly(&mut agent, 0.01, 20);
        assert_ne!(after_one, nominal);
        // A success and a truncation hand the taus on, as under `carry`.
        for outcome in [Outcome::Success, Outcome::Truncated] {
            agent.end_episode(outcome);
            assert_eq!(agent.carried(), Some(after_one));
            agent.reset(&hover(), [1.0, 1.0, 3.0]);
            assert_eq!(agent.taus(), after_one, "{outcome:?}");
        }
        let after_two = fly(&mut agent, 0.01, 20);
        assert!(after_two[0] > after_one[0]);
        // A failure sends the next episode back to nominal, and a checkpoint taken then says so.
        agent.end_episode(Outcome::Failure);
        assert_eq!(agent.carried(), Some(nominal));
        agent.reset(&hover(), [1.0, 1.0, 3.0]);
        assert_eq!(agent.taus(), nominal);
        // Under plain `carry` a failure hands them on too.
        let mut carry = LbAgent::with_tau_start(&lim, TauStart::Carry);
        let moved = fly(&mut carry, 0.01, 20);
        carry.end_episode(Outcome::Failure);
        carry.reset(&hover(), [1.0, 1.0, 3.0]);
        assert_eq!(carry.taus(), moved);
        // Restoring works as under `carry`.
        let mut restored = LbAgent::with_tau_start(&lim, TauStart::CarryUntilFailure);
        restored.restore_carried(&after_two).unwrap();
        assert_eq!(restored.taus(), after_two);
    }

    #[test]
    fn the_tau_start_is_read_from_the_policy_metadata() {
        let mut meta = std::collections::BTreeMap::new();
        assert_eq!(TauStart::from_metadata(&meta).unwrap(), TauStart::Nominal);
        meta.insert(TauStart::METADATA_KEY.to_owned(), "carry".to_owned());
        assert_eq!(TauStart::from_metadata(&meta).unwrap(), TauStart::Carry);
        meta.insert(TauStart::METADATA_KEY.to_owned(), "nominal".to_owned());
        assert_eq!(TauStart::from_metadata(&meta).unwrap(), TauStart::Nominal);
        meta.insert(
            TauStart::METADATA_KEY.to_owned(),
            "carry-until-failure".to_owned(),
        );
        assert_eq!(
            TauStart::from_metadata(&meta).unwrap(),
            TauStart::CarryUntilFailure
        );
        meta.insert(TauStart::METADATA_KEY.to_owned(), "sometimes".to_owned());
        let e = TauStart::from_metadata(&meta).unwrap_err();
        assert!(format!("{e}").contains("sometimes"), "{e}");
    }

    #[test]
    fn the_tau_script_moves_at_the_lb_limit_holds_and_restarts_each_episode() {
        let lim = ControlLimits::default();
        let target = [3.0, 3.0, 0.1, 3.0, 3.0, 0.1, 1.5, 1.5, 0.1];
        let mut script = ScriptedTaus::new(&target, &lim).unwrap();
        let goal = [10.0, 5.0, 8.0];
        script.reset(&hover(), goal);
        let nominal = PolePlacementPid::nominal().taus();
        script.act(&hover(), goal, 0.05);
        for (i, (now, start)) in script.taus().iter().zip(nominal).enumerate() {
            let want = (target[i] - start).clamp(-MAX_INCREMENT, MAX_INCREMENT);
            assert!(
                (now - start - want).abs() < 1e-12,
                "tau {i}: {now} from {start}"
            );
        }
        // tau2 of roll and pitch needs the longest way: 2.0 s at 0.01 per step = 200 steps.
        for _ in 1..199 {
            script.act(&hover(), goal, 0.05);
        }
        assert!(script.taus()[1] < 3.0 - 1e-9, "{:?}", script.taus());
        for _ in 0..5 {
            script.act(&hover(), goal, 0.05);
        }
        let held = script.taus();
        for (a, b) in held.iter().zip(target) {
            assert!((a - b).abs() < 1e-9, "{held:?}");
        }
        script.reset(&hover(), goal);
        assert_eq!(
            script.taus(),
            nominal,
            "every episode starts at the nominal poles"
        );
        assert_eq!(script.name(), "lb-script");
        assert!(ScriptedTaus::new(&[9.0; 9], &lim).is_err());
    }

    #[test]
    fn every_controller_builds_from_a_scenario_with_its_own_limits() {
        let s = crate::scenario::Scenario::lee_gust();
        for c in [
            ControllerChoice::Pid,
            ControllerChoice::PidBest,
            ControllerChoice::LbScript,
        ] {
            let p = build(c, None, &s).unwrap();
            assert_eq!(p.name(), c.name());
            assert!(!c.learned());
        }
        assert_eq!(ControllerChoice::Mf.limits(&s), &s.mf_limits);
        assert_eq!(ControllerChoice::Lb.limits(&s), &s.limits);
        // pid-best flies the scenario's best poles, the same from every reset.
        let mut best = FixedPid::with_taus("pid-best", &s.baselines.best_taus, &s.limits).unwrap();
        let goal = [0.3, 0.2, 3.1]; // near: no command saturates
        best.reset(&hover(), goal);
        let first = best.act(&hover(), goal, 0.05);
        best.reset(&hover(), goal);
        assert_eq!(best.act(&hover(), goal, 0.05), first);
        let mut nominal = FixedPid::new(&s.limits);
        nominal.reset(&hover(), goal);
        assert_ne!(nominal.act(&hover(), goal, 0.05), first);
    }
}
