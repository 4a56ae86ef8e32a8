//! Controllers as policies: the fixed-pole PID, the learning-based controller (a SAC policy tunes the
//! PID's poles) and the model-free controller (a SAC policy flies roll, pitch and thrust). All map the
//! task's observation of the vehicle and the target to the same low-level command.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::control::{ControlLimits, LowLevel, PolePlacementPid};
use crate::nn::{ControllerKind, PolicyNet};
use crate::task::{LB_OBS, MF_OBS, StateStack, VehicleObs, lb_observation, mf_observation};

/// A controller that flies the task.
pub trait Policy: Send {
    /// Short name for reports ("pid", "lb", "mf").
    fn name(&self) -> &str;
    /// Starts an episode (clears integrators, histories, the last action).
    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]);
    /// The command for this agent step, `dt_s` after the previous one.
    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel;
}

fn error(obs: &VehicleObs, target: [f64; 3]) -> [f64; 3] {
    [
        obs.pos[0] - target[0],
        obs.pos[1] - target[1],
        obs.pos[2] - target[2],
    ]
}

/// The PID with the paper's nominal ("fixed") poles.
pub struct FixedPid {
    pid: PolePlacementPid,
    limits: ControlLimits,
}

impl FixedPid {
    /// With the paper's nominal taus (1, 2.5, 0.875) on every axis.
    pub fn new(limits: &ControlLimits) -> Self {
        Self {
            pid: PolePlacementPid::nominal(),
            limits: limits.clone(),
        }
    }
}

impl Policy for FixedPid {
    fn name(&self) -> &str {
        "pid"
    }

    fn reset(&mut self, _first: &VehicleObs, _target: [f64; 3]) {
        self.pid.reset();
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        self.pid
            .step(
                error(obs, target),
                obs.vel,
                obs.euler[2],
                dt_s,
                &self.limits,
            )
            .0
    }
}

/// The learning-based controller: the policy outputs 9 tau increments per step; the PID flies.
pub struct LearningBased {
    net: PolicyNet,
    pid: PolePlacementPid,
    limits: ControlLimits,
    stack: StateStack,
    last_increments: [f64; 9],
    last_output: [f64; 3],
    started: bool,
}

/// The model-free controller: the policy outputs roll, pitch and thrust.
pub struct ModelFree {
    net: PolicyNet,
    limits: ControlLimits,
    stack: StateStack,
    last_action: [f64; 3],
    started: bool,
}

fn check_net(net: &PolicyNet, kind: ControllerKind, obs: usize, act: usize) -> Result<()> {
    if net.kind != kind {
        bail!(
            "the policy file is for the {} controller, not {kind}",
            net.kind
        );
    }
    if net.obs_dim() != 6 * obs || net.act_dim() != act {
        bail!(
            "the {kind} policy must take {} inputs and give {act} actions; this one takes {} and gives {}",
            6 * obs,
            net.obs_dim(),
            net.act_dim()
        );
    }
    Ok(())
}

impl LearningBased {
    /// Around a loaded policy network.
    pub fn new(net: PolicyNet, limits: &ControlLimits) -> Result<Self> {
        check_net(&net, ControllerKind::Lb, LB_OBS, 9)?;
        Ok(Self {
            net,
            pid: PolePlacementPid::nominal(),
            limits: limits.clone(),
            stack: StateStack::new(LB_OBS),
            last_increments: [0.0; 9],
            last_output: [0.0; 3],
            started: false,
        })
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

impl Policy for LearningBased {
    fn name(&self) -> &str {
        "lb"
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        self.pid.reset();
        self.last_increments = [0.0; 9];
        self.last_output = [0.0; 3];
        let o = self.observation(first, target);
        self.stack.reset(&o);
        self.started = true;
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], dt_s: f64) -> LowLevel {
        let o = self.observation(obs, target);
        if self.started {
            // The first observation is already the whole history.
            self.started = false;
        } else {
            self.stack.push(&o);
        }
        let a = self.net.act(&self.stack.state());
        let mut inc = [0.0; 9];
        for (i, v) in inc.iter_mut().enumerate() {
            *v = a.get(i).copied().unwrap_or(0.0);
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

impl ModelFree {
    /// Around a loaded policy network.
    pub fn new(net: PolicyNet, limits: &ControlLimits) -> Result<Self> {
        check_net(&net, ControllerKind::Mf, MF_OBS, 3)?;
        Ok(Self {
            net,
            limits: limits.clone(),
            stack: StateStack::new(MF_OBS),
            last_action: [0.0; 3],
            started: false,
        })
    }
}

impl Policy for ModelFree {
    fn name(&self) -> &str {
        "mf"
    }

    fn reset(&mut self, first: &VehicleObs, target: [f64; 3]) {
        let hover = self.limits.mass_kg * self.limits.gravity_m_s2;
        self.last_action = [0.0, 0.0, hover];
        let o = mf_observation(self.last_action, first, target);
        self.stack.reset(&o);
        self.started = true;
    }

    fn act(&mut self, obs: &VehicleObs, target: [f64; 3], _dt_s: f64) -> LowLevel {
        let o = mf_observation(self.last_action, obs, target);
        if self.started {
            self.started = false;
        } else {
            self.stack.push(&o);
        }
        let a = self.net.act(&self.stack.state());
        let cmd = LowLevel {
            roll_rad: a.first().copied().unwrap_or(0.0),
            pitch_rad: a.get(1).copied().unwrap_or(0.0),
            thrust_n: a.get(2).copied().unwrap_or(0.0),
        }
        .clamp(&self.limits);
        self.last_action = cmd.as_array();
        cmd
    }
}

/// Which controller.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ControllerChoice {
    /// The fixed-pole PID.
    Pid,
    /// Learning-based: SAC tunes the PID's poles.
    Lb,
    /// Model-free: SAC flies roll, pitch and thrust.
    Mf,
}

impl ControllerChoice {
    /// The name used in reports and file names.
    pub fn name(self) -> &'static str {
        match self {
            ControllerChoice::Pid => "pid",
            ControllerChoice::Lb => "lb",
            ControllerChoice::Mf => "mf",
        }
    }

    /// The shipped policy file of a learned controller.
    pub fn default_policy_path(self) -> Option<&'static str> {
        match self {
            ControllerChoice::Pid => None,
            ControllerChoice::Lb => Some("policies/lb.safetensors"),
            ControllerChoice::Mf => Some("policies/mf.safetensors"),
        }
    }
}

/// Builds a controller; learned ones load `policy` (or their shipped file).
pub fn build(
    choice: ControllerChoice,
    policy: Option<&Path>,
    limits: &ControlLimits,
) -> Result<Box<dyn Policy>> {
    let load = |default: &str| -> Result<PolicyNet> {
        let path = policy.map_or_else(|| Path::new(default).to_path_buf(), Path::to_path_buf);
        PolicyNet::load(&path).with_context(|| {
            format!(
                "loading the {} policy {} (train one with `gustpilot train`, or pass --policy)",
                choice.name(),
                path.display()
            )
        })
    };
    Ok(match choice {
        ControllerChoice::Pid => Box::new(FixedPid::new(limits)),
        ControllerChoice::Lb => Box::new(LearningBased::new(
            load("policies/lb.safetensors")?,
            limits,
        )?),
        ControllerChoice::Mf => Box::new(ModelFree::new(load("policies/mf.safetensors")?, limits)?),
    })
}
