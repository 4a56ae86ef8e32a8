//! The paper's waypoint-rallying task: what the controllers observe, the stacked state, the
//! observation normaliser, the reward and its outcome, the curriculum, and the target sets.
//!
//! Spec: the paper's LB and MF controllers and its training and evaluation protocols, as
//! `docs/scenario.md` resolves them. The choices made here:
//! - **Mission frame**: world ENU axes, origin at the mission origin on the ground, so an episode
//!   starts at `(0, 0, 3)` and `pos[2]` is the altitude.
//! - **Observations**: MF has the paper's 19 fields ([`mf_observation`]); LB has 46, not the paper's
//!   37 (its own list adds up to 46; all 46 are used, [`lb_observation`]). The layout lives here, in
//!   the builders and in [`mf_field_names`] / [`lb_field_names`], nowhere else. The `direct`
//!   controller's 16 (no absolute position, hand-scaled) and its critic's privileged state live in
//!   `direct.rs` ([`direct_observation`], [`privileged_state`]).
//! - **State**: six blocks `[o_t; o_{t-1}; o_{t-2}; o_t - o_{t-1}; o_{t-1} - o_{t-2};
//!   (o_t - o_{t-1}) - (o_{t-1} - o_{t-2})]` ([`StateStack`]): 114 for MF, 276 for LB (the paper's
//!   222 = 6 x 37). At reset the history is filled with the first observation (differences 0).
//! - **Normalisation**: running mean and population variance (Welford, f64), `(x - mean) /
//!   sqrt(var + 1e-8)` clipped to `[-10, 10]`, frozen for evaluation and saved with the policy
//!   ([`RunningNorm`]).
//! - **Reward** ([`reward`]): progress `p = d_{t-1} - d_t` (the paper's `d_rate` sign slip resolved
//!   in favour of progress towards the target, `docs/scenario.md`): `-20` if `p <= 0`,
//!   `20 exp(-((d_t / (1 + p)) / 20)^2)` if `p > 0`, `+1000` and success if `d_t <= d_reached`, `-550` and failure if the altitude leaves
//!   `[0.25, 20]` m. Failure is checked first (a success inside the failure band is a failure).
//!   Termination ([`Outcome::Success`], [`Outcome::Failure`]) is kept apart from truncation at the
//!   step limit ([`Outcome::Truncated`], the caller's), which is not a terminal state.
//! - **Curriculum** ([`Curriculum`]): by default 3 m, 2 m from 25 % of the training steps, 1 m from
//!   50 %; a run's config may name other stages.
//! - **Targets** ([`sample_target`], [`episode_set`]): x and y each in `[-hi, -lo) U (lo, hi]`, z in
//!   `[z_lo, z_hi]`; training `lo = 5, hi = 20`, evaluation (areas never seen in training)
//!   `lo = 20, hi = 50`, z in `[2, 20]` m. The evaluation set is fixed by a seed alone, identical for
//!   every controller.
//! - **Limits of an episode**: 300 steps in training, 1000 in evaluation, at 20 Hz (0.05 s).

use serde::{Deserialize, Serialize};
use thiserror::Error;

mod direct;
mod targets;

pub use direct::{
    DIRECT_OBS, DIRECT_PRIVILEGED, direct_field_names, direct_observation, privileged_state,
    to_heading,
};
pub use targets::{EpisodeSpec, TargetArea, episode_set, sample_target};

/// Why a task configuration, a target area or a saved normaliser was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TaskError {
    /// A configuration field is out of its range.
    #[error("task config: {field} = {value} is invalid ({why})")]
    InvalidField {
        /// The field's name (dotted path).
        field: &'static str,
        /// The offending value.
        value: f64,
        /// The range it must lie in.
        why: &'static str,
    },
    /// A [`RunningNorm`] whose vectors do not have the expected length.
    #[error("normaliser: {what} has length {got}, expected {expected}")]
    NormLength {
        /// Which vector.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length it must have.
        expected: usize,
    },
    /// A [`RunningNorm`] with a non-finite or negative statistic.
    #[error("normaliser: {what} is not finite or is negative")]
    NormValue {
        /// Which statistic.
        what: &'static str,
    },
}

/// What the controllers see of the vehicle, in the mission frame: world ENU axes, origin at the
/// mission origin (so the start is `(0, 0, 3)` and `pos[2]` is the altitude).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleObs {
    /// Position, mission frame (world ENU), m.
    pub pos: [f64; 3],
    /// Velocity, world ENU, m/s.
    pub vel: [f64; 3],
    /// Roll, pitch, yaw, rad (Z-Y-X Euler angles of body FLU in world ENU; positive pitch = nose
    /// down).
    pub euler: [f64; 3],
    /// Angular velocity, body FLU, rad/s.
    pub omega: [f64; 3],
}

/// Length of the MF observation.
pub const MF_OBS: usize = 19;
/// Length of the LB observation (the paper says 37; its own field list gives 46).
pub const LB_OBS: usize = 46;
/// Number of blocks of the stacked state ([`StateStack`]).
pub const HISTORY_BLOCKS: usize = 6;

/// `e = pos - target` (mission frame, m) and `d = |e|` (m).
fn error_and_distance(s: &VehicleObs, target: [f64; 3]) -> ([f64; 3], f64) {
    let e = [
        s.pos[0] - target[0],
        s.pos[1] - target[1],
        s.pos[2] - target[2],
    ];
    (e, distance(s.pos, target))
}

/// Writes the vehicle part shared by MF and LB: euler, vel, omega, pos, e (3 each), d (16 values).
fn write_vehicle(out: &mut [f64], s: &VehicleObs, target: [f64; 3]) {
    let (e, d) = error_and_distance(s, target);
    out[0..3].copy_from_slice(&s.euler);
    out[3..6].copy_from_slice(&s.vel);
    out[6..9].copy_from_slice(&s.omega);
    out[9..12].copy_from_slice(&s.pos);
    out[12..15].copy_from_slice(&e);
    out[15] = d;
}

/// The MF observation (19 values), in this order:
///
/// | index | field | unit, frame |
/// |---|---|---|
/// | 0..3 | last action: roll, pitch, thrust | rad, rad, N (FLU) |
/// | 3..6 | Euler angles: roll, pitch, yaw | rad |
/// | 6..9 | velocity | m/s, world ENU |
/// | 9..12 | angular velocity | rad/s, body FLU |
/// | 12..15 | position | m, mission frame |
/// | 15..18 | `e = pos - target` | m, mission frame |
/// | 18 | `d = abs(e)` | m |
///
/// `target`: mission frame, m.
pub fn mf_observation(last_action: [f64; 3], s: &VehicleObs, target: [f64; 3]) -> [f64; MF_OBS] {
    let mut o = [0.0; MF_OBS];
    o[0..3].copy_from_slice(&last_action);
    write_vehicle(&mut o[3..], s, target);
    o
}

/// The LB observation (46 values), in this order:
///
/// | index | field | unit, frame |
/// |---|---|---|
/// | 0..9 | last action: the 9 tau increments `[roll.., pitch.., thrust..]` | s |
/// | 9..18 | the 9 taus, same order | s |
/// | 18..21 | PID outputs: roll, pitch, thrust (`LowLevel::as_array` of the PID's command) | rad, rad, N |
/// | 21..30 | gains `[kp, ki, kd]` of roll, pitch, thrust | 1/s^2, 1/s^3, 1/s |
/// | 30..33 | Euler angles: roll, pitch, yaw | rad |
/// | 33..36 | velocity | m/s, world ENU |
/// | 36..39 | angular velocity | rad/s, body FLU |
/// | 39..42 | position | m, mission frame |
/// | 42..45 | `e = pos - target` | m, mission frame |
/// | 45 | `d = abs(e)` | m |
pub fn lb_observation(
    last_increments: &[f64; 9],
    taus: &[f64; 9],
    pid_out: [f64; 3],
    gains: &[f64; 9],
    s: &VehicleObs,
    target: [f64; 3],
) -> [f64; LB_OBS] {
    let mut o = [0.0; LB_OBS];
    o[0..9].copy_from_slice(last_increments);
    o[9..18].copy_from_slice(taus);
    o[18..21].copy_from_slice(&pid_out);
    o[21..30].copy_from_slice(gains);
    write_vehicle(&mut o[30..], s, target);
    o
}

/// Names of the 16 vehicle fields shared by both observations.
const VEHICLE_NAMES: [&str; 16] = [
    "roll", "pitch", "yaw", "vel_x", "vel_y", "vel_z", "omega_x", "omega_y", "omega_z", "pos_x",
    "pos_y", "pos_z", "e_x", "e_y", "e_z", "d",
];

/// Names of the MF observation's fields, in order (CSV headers, docs): `last_roll, last_pitch,
/// last_thrust, roll, pitch, yaw, vel_x.., omega_x.., pos_x.., e_x.., d`.
pub fn mf_field_names() -> [&'static str; MF_OBS] {
    let mut n = [""; MF_OBS];
    n[0..3].copy_from_slice(&["last_roll", "last_pitch", "last_thrust"]);
    n[3..].copy_from_slice(&VEHICLE_NAMES);
    n
}

/// Names of the LB observation's fields, in order: `last_inc_roll_tau1.., roll_tau1..,
/// pid_roll, pid_pitch, pid_thrust, roll_kp, roll_ki, roll_kd.., roll, pitch, yaw, vel_x.., d`.
pub fn lb_field_names() -> [&'static str; LB_OBS] {
    let mut n = [""; LB_OBS];
    n[0..9].copy_from_slice(&[
        "last_inc_roll_tau1",
        "last_inc_roll_tau2",
        "last_inc_roll_tau3",
        "last_inc_pitch_tau1",
        "last_inc_pitch_tau2",
        "last_inc_pitch_tau3",
        "last_inc_thrust_tau1",
        "last_inc_thrust_tau2",
        "last_inc_thrust_tau3",
    ]);
    n[9..18].copy_from_slice(&[
        "roll_tau1",
        "roll_tau2",
        "roll_tau3",
        "pitch_tau1",
        "pitch_tau2",
        "pitch_tau3",
        "thrust_tau1",
        "thrust_tau2",
        "thrust_tau3",
    ]);
    n[18..21].copy_from_slice(&["pid_roll", "pid_pitch", "pid_thrust"]);
    n[21..30].copy_from_slice(&[
        "roll_kp",
        "roll_ki",
        "roll_kd",
        "pitch_kp",
        "pitch_ki",
        "pitch_kd",
        "thrust_kp",
        "thrust_ki",
        "thrust_kd",
    ]);
    n[30..].copy_from_slice(&VEHICLE_NAMES);
    n
}

/// The six-block state `[o_t; o_{t-1}; o_{t-2}; o_t - o_{t-1}; o_{t-1} - o_{t-2};
/// (o_t - o_{t-1}) - (o_{t-1} - o_{t-2})]` of observations of length `dim` (state length
/// `6 dim`). At reset the history is filled with the first observation; before any reset it is 0.
#[derive(Debug, Clone, PartialEq)]
pub struct StateStack {
    /// Observation length.
    dim: usize,
    /// `[o_t, o_{t-1}, o_{t-2}]`, each of length `dim`.
    hist: [Vec<f64>; 3],
}

impl StateStack {
    /// An all-zero history of observations of length `dim`.
    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            hist: std::array::from_fn(|_| vec![0.0; dim]),
        }
    }

    /// Observation length.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// State length, `6 dim`.
    pub fn state_len(&self) -> usize {
        HISTORY_BLOCKS * self.dim
    }

    /// Starts an episode: `o_t = o_{t-1} = o_{t-2} = first`.
    ///
    /// # Panics
    /// If `first.len() != dim` (a programming error: the layouts are fixed).
    pub fn reset(&mut self, first: &[f64]) {
        assert_eq!(
            first.len(),
            self.dim,
            "StateStack::reset: wrong observation length"
        );
        for h in &mut self.hist {
            h.copy_from_slice(first);
        }
    }

    /// Appends the newest observation: the oldest drops out.
    ///
    /// # Panics
    /// If `obs.len() != dim`.
    pub fn push(&mut self, obs: &[f64]) {
        assert_eq!(
            obs.len(),
            self.dim,
            "StateStack::push: wrong observation length"
        );
        self.hist.rotate_right(1);
        self.hist[0].copy_from_slice(obs);
    }

    /// The state, `6 dim` values.
    pub fn state(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.state_len()];
        self.write_state(&mut out);
        out
    }

    /// Writes the state into `out` (no allocation).
    ///
    /// # Panics
    /// If `out.len() != 6 dim`.
    pub fn write_state(&self, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.state_len(),
            "StateStack::write_state: wrong length"
        );
        let n = self.dim;
        let [o0, o1, o2] = &self.hist;
        for i in 0..n {
            let d1 = o0[i] - o1[i];
            let d2 = o1[i] - o2[i];
            out[i] = o0[i];
            out[n + i] = o1[i];
            out[2 * n + i] = o2[i];
            out[3 * n + i] = d1;
            out[4 * n + i] = d2;
            out[5 * n + i] = d1 - d2;
        }
    }
}

/// Variance floor of the normaliser.
pub(crate) const NORM_EPS: f64 = 1e-8;
/// Clip of the normalised values.
pub(crate) const NORM_CLIP: f64 = 10.0;

/// Running mean and population variance of a vector (Welford, f64), frozen for evaluation and
/// saved with a policy (serde).
///
/// `normalize` gives `(x - mean) / sqrt(var + 1e-8)` clipped to `[-10, 10]`; with `count == 0` it
/// uses mean 0 and variance 1 (the identity, clipped). Check a loaded one with
/// [`RunningNorm::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunningNorm {
    /// Number of samples taken in.
    pub count: f64,
    /// Mean per element.
    pub mean: Vec<f64>,
    /// Population variance per element (`sum (x - mean)^2 / count`).
    pub var: Vec<f64>,
    /// When true, [`RunningNorm::update`] changes nothing (evaluation).
    pub frozen: bool,
}

impl RunningNorm {
    /// Empty statistics of a vector of length `dim`, not frozen.
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0.0,
            mean: vec![0.0; dim],
            var: vec![0.0; dim],
            frozen: false,
        }
    }

    /// Vector length.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Checks a loaded normaliser against the expected length: `mean` and `var` of length `dim`,
    /// every value finite, `count >= 0` and `var >= 0`.
    ///
    /// # Errors
    /// [`TaskError::NormLength`] or [`TaskError::NormValue`].
    pub fn validate(&self, dim: usize) -> Result<(), TaskError> {
        for (what, v) in [("mean", &self.mean), ("var", &self.var)] {
            if v.len() != dim {
                return Err(TaskError::NormLength {
                    what,
                    got: v.len(),
                    expected: dim,
                });
            }
        }
        if !(self.count.is_finite() && self.count >= 0.0) {
            return Err(TaskError::NormValue { what: "count" });
        }
        if !self.mean.iter().all(|m| m.is_finite()) {
            return Err(TaskError::NormValue { what: "mean" });
        }
        if !self.var.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(TaskError::NormValue { what: "var" });
        }
        Ok(())
    }

    /// Takes one sample in (Welford's update). Does nothing when frozen, and skips a sample with a
    /// non-finite element (so one bad observation cannot poison the saved statistics).
    ///
    /// # Panics
    /// If `x.len() != dim`.
    pub fn update(&mut self, x: &[f64]) {
        assert_eq!(x.len(), self.dim(), "RunningNorm::update: wrong length");
        if self.frozen || !x.iter().all(|v| v.is_finite()) {
            return;
        }
        let n = self.count + 1.0;
        for ((m, v), &xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = xi - *m;
            *m += delta / n;
            // m2_n = m2_{n-1} + delta (x - mean_n), var = m2 / n.
            *v = (*v * self.count + delta * (xi - *m)) / n;
        }
        self.count = n;
    }

    /// Normalises `x` into `out`: `(x - mean) / sqrt(var + 1e-8)`, clipped to `[-10, 10]` (mean 0,
    /// var 1 while `count == 0`). A NaN stays NaN.
    ///
    /// # Panics
    /// If `x.len()` or `out.len()` differs from `dim`.
    pub fn normalize_into(&self, x: &[f64], out: &mut [f32]) {
        assert_eq!(x.len(), self.dim(), "RunningNorm::normalize: wrong length");
        assert_eq!(
            out.len(),
            self.dim(),
            "RunningNorm::normalize: wrong output length"
        );
        let empty = self.count <= 0.0;
        for (i, (o, &xi)) in out.iter_mut().zip(x).enumerate() {
            let z = if empty {
                xi
            } else {
                (xi - self.mean[i]) / (self.var[i] + NORM_EPS).sqrt()
            };
            *o = z.clamp(-NORM_CLIP, NORM_CLIP) as f32;
        }
    }

    /// Normalises `x` (see [`RunningNorm::normalize_into`]).
    ///
    /// # Panics
    /// If `x.len() != dim`.
    pub fn normalize(&self, x: &[f64]) -> Vec<f32> {
        let mut out = vec![0.0; x.len()];
        self.normalize_into(x, &mut out);
        out
    }
}

/// How a step left the episode. Termination ([`Outcome::Success`], [`Outcome::Failure`]) is a
/// terminal state; truncation at the step limit ([`Outcome::Truncated`]) is not (bootstrap
/// through it).
///
/// Its text (serde, [`std::fmt::Display`], [`std::str::FromStr`]) is lower case: `running`, `success`,
/// `failure`, `truncated`, the `outcome` column of every CSV (`episodes*.csv`, a run's `episodes.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The episode goes on.
    Running,
    /// The target was reached (`d <= d_reached`).
    Success,
    /// The altitude left `[min_altitude_m, max_altitude_m]`.
    Failure,
    /// The step limit was hit (set by the caller, never by [`reward`]).
    Truncated,
}

impl Outcome {
    /// Whether the episode is over (any outcome but `Running`).
    pub fn is_done(self) -> bool {
        self != Outcome::Running
    }

    /// Whether the episode reached a terminal state (`Success` or `Failure`; not `Truncated`).
    pub fn is_terminal(self) -> bool {
        matches!(self, Outcome::Success | Outcome::Failure)
    }

    /// The outcome's text: `running`, `success`, `failure` or `truncated` (the one name table).
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Running => "running",
            Outcome::Success => "success",
            Outcome::Failure => "failure",
            Outcome::Truncated => "truncated",
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An outcome's text that is none of [`Outcome::as_str`]'s.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown outcome `{0}` (expected running, success, failure or truncated)")]
pub struct UnknownOutcome(pub String);

impl std::str::FromStr for Outcome {
    type Err = UnknownOutcome;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [
            Outcome::Running,
            Outcome::Success,
            Outcome::Failure,
            Outcome::Truncated,
        ]
        .into_iter()
        .find(|o| o.as_str() == s)
        .ok_or_else(|| UnknownOutcome(s.to_owned()))
    }
}

/// Distance between two points (mission frame, m): the one copy (observations, reward, episodes).
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let e = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
}

/// The reward's constants (the paper's as defaults; TOML-ready).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Peak of the progress reward (paper: 20).
    pub shaping_scale: f64,
    /// Width of the progress reward's Gaussian, m (paper: 20).
    pub shaping_width_m: f64,
    /// Reward of a step without progress (paper: -20).
    pub no_progress: f64,
    /// Reward of reaching the target (paper: 1000).
    pub success: f64,
    /// Reward of leaving the altitude band (paper: -550).
    pub failure: f64,
    /// Lowest allowed altitude, m, mission frame (paper: 0.25).
    pub min_altitude_m: f64,
    /// Highest allowed altitude, m, mission frame (paper: 20).
    pub max_altitude_m: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            shaping_scale: 20.0,
            shaping_width_m: 20.0,
            no_progress: -20.0,
            success: 1000.0,
            failure: -550.0,
            min_altitude_m: 0.25,
            max_altitude_m: 20.0,
        }
    }
}

impl RewardConfig {
    /// Checks: every value finite, width > 0, `min_altitude_m < max_altitude_m`.
    ///
    /// # Errors
    /// [`TaskError::InvalidField`] naming the first bad field.
    pub fn validate(&self) -> Result<(), TaskError> {
        let fields = [
            ("reward.shaping_scale", self.shaping_scale),
            ("reward.shaping_width_m", self.shaping_width_m),
            ("reward.no_progress", self.no_progress),
            ("reward.success", self.success),
            ("reward.failure", self.failure),
            ("reward.min_altitude_m", self.min_altitude_m),
            ("reward.max_altitude_m", self.max_altitude_m),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(invalid(field, value, "finite"));
            }
        }
        if self.shaping_width_m <= 0.0 {
            return Err(invalid(
                "reward.shaping_width_m",
                self.shaping_width_m,
                "> 0",
            ));
        }
        if self.min_altitude_m >= self.max_altitude_m {
            return Err(invalid(
                "reward.max_altitude_m",
                self.max_altitude_m,
                "> reward.min_altitude_m",
            ));
        }
        Ok(())
    }
}

/// A [`TaskError::InvalidField`].
fn invalid(field: &'static str, value: f64, why: &'static str) -> TaskError {
    TaskError::InvalidField { field, value, why }
}

/// The reward of one step and what it did to the episode (four cases, in priority, `docs/scenario.md`):
/// 1. altitude (m, mission frame) outside `[min_altitude_m, max_altitude_m]` (or NaN):
///    `failure` (-550), [`Outcome::Failure`];
/// 2. else `d <= d_reached` (m): `success` (+1000), [`Outcome::Success`];
/// 3. else progress `p = d_prev - d` (m): `p <= 0` (or NaN): `no_progress` (-20);
/// 4. `p > 0`: `shaping_scale exp(-((d / (1 + p)) / shaping_width_m)^2)`; both [`Outcome::Running`].
///
/// Truncation is the caller's: at `step == max_steps` it reports [`Outcome::Truncated`] and keeps
/// this step's reward unchanged.
pub fn reward(
    d_prev: f64,
    d: f64,
    altitude_m: f64,
    d_reached: f64,
    cfg: &RewardConfig,
) -> (f64, Outcome) {
    if !(cfg.min_altitude_m..=cfg.max_altitude_m).contains(&altitude_m) {
        return (cfg.failure, Outcome::Failure);
    }
    if d <= d_reached {
        return (cfg.success, Outcome::Success);
    }
    let p = d_prev - d;
    if p > 0.0 {
        let x = (d / (1.0 + p)) / cfg.shaping_width_m;
        (cfg.shaping_scale * (-x * x).exp(), Outcome::Running)
    } else {
        (cfg.no_progress, Outcome::Running)
    }
}

/// One stage of the reach-radius curriculum: from `from` (a fraction of the run's steps, in
/// `[0, 1)`) on, an episode succeeds within `d_reached_m` metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurriculumStage {
    /// Where the stage starts, as a fraction of the run's steps.
    pub from: f64,
    /// The reach radius of the stage, m.
    pub d_reached_m: f64,
}

/// The reach-radius curriculum of a training run: stages in order, the first from step 0. The
/// default is the paper's: 3 m, then 2 m from 25 % of the steps, then 1 m from 50 % (250k and 500k
/// of 1M).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Curriculum(pub Vec<CurriculumStage>);

impl Default for Curriculum {
    fn default() -> Self {
        Self::stages(&[(0.0, 3.0), (0.25, 2.0), (0.5, 1.0)])
    }
}

impl Curriculum {
    /// A curriculum from `(from, d_reached_m)` pairs.
    pub fn stages(stages: &[(f64, f64)]) -> Self {
        Self(
            stages
                .iter()
                .map(|&(from, d_reached_m)| CurriculumStage { from, d_reached_m })
                .collect(),
        )
    }

    /// One radius for the whole run.
    pub fn constant(d_reached_m: f64) -> Self {
        Self::stages(&[(0.0, d_reached_m)])
    }

    /// The reach radius, m, at training step `step` of `total_steps`: the last stage with
    /// `step >= from * total_steps` (exact for fractions such as 0.25 and 0.5; `total_steps = 0`
    /// gives the last stage).
    pub fn d_reached(&self, step: u64, total_steps: u64) -> f64 {
        // u64 -> f64 rounds only above 2^53 steps, far beyond any run.
        #[allow(clippy::cast_precision_loss)]
        let (s, t) = (step as f64, total_steps as f64);
        self.0
            .iter()
            .rev()
            .find(|st| s >= st.from * t)
            .or_else(|| self.0.first())
            .map_or(1.0, |st| st.d_reached_m)
    }

    /// Checks the stages: at least one, the first from 0, `from` strictly increasing in `[0, 1)`,
    /// every radius finite and > 0.
    ///
    /// # Errors
    /// [`TaskError::InvalidField`] naming the offending value.
    pub fn validate(&self) -> Result<(), TaskError> {
        let Some(first) = self.0.first() else {
            return Err(invalid("curriculum", 0.0, "needs at least one stage"));
        };
        if first.from != 0.0 {
            return Err(invalid(
                "curriculum.from",
                first.from,
                "the first stage starts at 0",
            ));
        }
        let mut prev = -1.0;
        for st in &self.0 {
            if !(st.from >= 0.0 && st.from < 1.0 && st.from > prev) {
                return Err(invalid(
                    "curriculum.from",
                    st.from,
                    "in [0, 1), strictly increasing",
                ));
            }
            if !(st.d_reached_m.is_finite() && st.d_reached_m > 0.0) {
                return Err(invalid(
                    "curriculum.d_reached_m",
                    st.d_reached_m,
                    "finite, > 0",
                ));
            }
            prev = st.from;
        }
        Ok(())
    }
}

/// The task's settings (the paper's as defaults; TOML-ready).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Start altitude above the mission origin, m (paper: 3; start level, yaw 0).
    pub start_altitude_m: f64,
    /// Step limit of a training episode (paper: 300 at 20 Hz).
    pub train_max_steps: u32,
    /// Step limit of an evaluation episode (paper: 1000).
    pub eval_max_steps: u32,
    /// Reach radius in evaluation, m (paper: 1).
    pub eval_d_reached_m: f64,
    /// Agent step, s (paper: 0.05, 20 Hz).
    pub agent_dt_s: f64,
    /// The reward's constants.
    pub reward: RewardConfig,
    /// Where training targets are drawn.
    pub training_area: TargetArea,
    /// Where evaluation targets are drawn.
    pub evaluation_area: TargetArea,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            start_altitude_m: 3.0,
            train_max_steps: 300,
            eval_max_steps: 1000,
            eval_d_reached_m: 1.0,
            agent_dt_s: 0.05,
            reward: RewardConfig::default(),
            training_area: TargetArea::TRAINING,
            evaluation_area: TargetArea::EVALUATION,
        }
    }
}

impl TaskConfig {
    /// Checks every field: start altitude inside the reward's altitude band, step limits > 0,
    /// reach radius and agent step finite and > 0, the reward and both areas valid.
    ///
    /// # Errors
    /// [`TaskError::InvalidField`] naming the first bad field.
    pub fn validate(&self) -> Result<(), TaskError> {
        self.reward.validate()?;
        self.training_area.validate()?;
        self.evaluation_area.validate()?;
        let r = &self.reward;
        if !(r.min_altitude_m..=r.max_altitude_m).contains(&self.start_altitude_m) {
            return Err(invalid(
                "start_altitude_m",
                self.start_altitude_m,
                "inside [reward.min_altitude_m, reward.max_altitude_m]",
            ));
        }
        if self.train_max_steps == 0 {
            return Err(invalid("train_max_steps", 0.0, "> 0"));
        }
        if self.eval_max_steps == 0 {
            return Err(invalid("eval_max_steps", 0.0, "> 0"));
        }
        for (field, value) in [
            ("eval_d_reached_m", self.eval_d_reached_m),
            ("agent_dt_s", self.agent_dt_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(field, value, "finite and > 0"));
            }
        }
        Ok(())
    }

    /// The start position, mission frame, m: `(0, 0, start_altitude_m)`.
    pub fn start(&self) -> [f64; 3] {
        [0.0, 0.0, self.start_altitude_m]
    }
}

#[cfg(test)]
mod tests {
    use super::targets::{ring_coordinate, unit_open};
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;
    use std::collections::HashSet;

    fn distinct_obs() -> VehicleObs {
        VehicleObs {
            pos: [101.0, 102.0, 103.0],
            vel: [201.0, 202.0, 203.0],
            euler: [301.0, 302.0, 303.0],
            omega: [401.0, 402.0, 403.0],
        }
    }

    #[test]
    fn mf_layout_is_pinned() {
        assert_eq!(MF_OBS, 19);
        let target = [1.0, 2.0, 3.0];
        let o = mf_observation([11.0, 12.0, 13.0], &distinct_obs(), target);
        assert_eq!(o[0..3], [11.0, 12.0, 13.0]);
        assert_eq!(o[3..6], [301.0, 302.0, 303.0]); // euler
        assert_eq!(o[6..9], [201.0, 202.0, 203.0]); // vel
        assert_eq!(o[9..12], [401.0, 402.0, 403.0]); // omega
        assert_eq!(o[12..15], [101.0, 102.0, 103.0]); // pos
        assert_eq!(o[15..18], [100.0, 100.0, 100.0]); // e = pos - target
        assert_eq!(o[18], (3.0_f64 * 100.0 * 100.0).sqrt()); // d, last
        let names = mf_field_names();
        assert_eq!(
            (names[0], names[12], names[15], names[18]),
            ("last_roll", "pos_x", "e_x", "d")
        );
    }

    #[test]
    fn lb_layout_is_pinned() {
        assert_eq!(LB_OBS, 46);
        let inc: [f64; 9] = std::array::from_fn(|i| 500.0 + i as f64);
        let taus: [f64; 9] = std::array::from_fn(|i| 600.0 + i as f64);
        let gains: [f64; 9] = std::array::from_fn(|i| 700.0 + i as f64);
        let s = distinct_obs();
        let o = lb_observation(
            &inc,
            &taus,
            [801.0, 802.0, 803.0],
            &gains,
            &s,
            [1.0, 2.0, 6.0],
        );
        assert_eq!(o[0..9], inc);
        assert_eq!(o[9..18], taus);
        assert_eq!(o[18..21], [801.0, 802.0, 803.0]);
        assert_eq!(o[21..30], gains);
        assert_eq!(o[30..33], s.euler);
        assert_eq!(o[33..36], s.vel);
        assert_eq!(o[36..39], s.omega);
        assert_eq!(o[39..42], s.pos);
        assert_eq!(o[42..45], [100.0, 100.0, 97.0]);
        assert_eq!(o[45], (2.0_f64 * 100.0 * 100.0 + 97.0 * 97.0).sqrt());
        let names = lb_field_names();
        assert_eq!(
            (
                names[0], names[9], names[18], names[21], names[39], names[45]
            ),
            (
                "last_inc_roll_tau1",
                "roll_tau1",
                "pid_roll",
                "roll_kp",
                "pos_x",
                "d"
            )
        );
        // The vehicle part is the same as MF's.
        let mf = mf_observation([0.0; 3], &s, [1.0, 2.0, 6.0]);
        assert_eq!(o[30..], mf[3..]);
    }

    #[test]
    fn field_names_count_and_unique() {
        let mf = mf_field_names();
        let lb = lb_field_names();
        assert_eq!(mf.len(), MF_OBS);
        assert_eq!(lb.len(), LB_OBS);
        for names in [&mf[..], &lb[..]] {
            let set: HashSet<_> = names.iter().collect();
            assert_eq!(set.len(), names.len(), "duplicates in {names:?}");
            assert!(names.iter().all(|n| !n.is_empty() && !n.contains(',')));
        }
    }

    #[test]
    fn state_stack_six_blocks_by_hand() {
        let mut st = StateStack::new(2);
        st.reset(&[1.0, 10.0]); // o1
        assert_eq!(
            st.state(),
            [
                1.0, 10.0, 1.0, 10.0, 1.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            ]
        );
        st.push(&[2.0, 30.0]); // o2
        st.push(&[5.0, 20.0]); // o3
        // o_t = o3, o_{t-1} = o2, o_{t-2} = o1; d1 = o3 - o2 = (3, -10); d2 = o2 - o1 = (1, 20);
        // d1 - d2 = (2, -30).
        let want = [
            5.0, 20.0, 2.0, 30.0, 1.0, 10.0, 3.0, -10.0, 1.0, 20.0, 2.0, -30.0,
        ];
        assert_eq!(st.state(), want);
        let mut buf = [0.0; 12];
        st.write_state(&mut buf);
        assert_eq!(buf, want);
        // A fourth push drops o1.
        st.push(&[5.0, 20.0]);
        assert_eq!(st.state()[..6], [5.0, 20.0, 5.0, 20.0, 2.0, 30.0]);
        assert_eq!(StateStack::new(MF_OBS).state().len(), 114);
        assert_eq!(StateStack::new(LB_OBS).state().len(), 276);
        assert_eq!(StateStack::new(LB_OBS).state_len(), 276);
    }

    #[test]
    fn reward_cases_and_priority() {
        let c = RewardConfig::default();
        // Failure, both sides of the band, and over a success.
        assert_eq!(reward(5.0, 4.0, 0.2, 1.0, &c), (-550.0, Outcome::Failure));
        assert_eq!(reward(5.0, 4.0, 20.5, 1.0, &c), (-550.0, Outcome::Failure));
        assert_eq!(reward(1.0, 0.5, 0.1, 1.0, &c), (-550.0, Outcome::Failure));
        assert_eq!(reward(5.0, 4.0, f64::NAN, 1.0, &c).1, Outcome::Failure);
        // The band's edges are inside.
        assert_eq!(reward(5.0, 4.0, 0.25, 1.0, &c).1, Outcome::Running);
        assert_eq!(reward(5.0, 4.0, 20.0, 1.0, &c).1, Outcome::Running);
        // Success, including exactly at d_reached and while moving away.
        assert_eq!(reward(1.5, 1.0, 5.0, 1.0, &c), (1000.0, Outcome::Success));
        assert_eq!(reward(0.2, 0.9, 5.0, 1.0, &c), (1000.0, Outcome::Success));
        // No progress: moving away or standing still.
        assert_eq!(reward(10.0, 10.5, 5.0, 1.0, &c), (-20.0, Outcome::Running));
        assert_eq!(reward(10.0, 10.0, 5.0, 1.0, &c), (-20.0, Outcome::Running));
        // Progress: 20 exp(-((d / (1 + p)) / 20)^2). d = 10, p = 1: 20 exp(-0.0625).
        let (r, o) = reward(11.0, 10.0, 5.0, 1.0, &c);
        assert_eq!(o, Outcome::Running);
        assert!((r - 20.0 * (-0.0625_f64).exp()).abs() < 1e-12, "{r}");
        // Closer and faster earns more.
        assert!(reward(5.5, 5.0, 5.0, 1.0, &c).0 > reward(40.5, 40.0, 5.0, 1.0, &c).0);
        assert!(reward(6.0, 5.0, 5.0, 1.0, &c).0 > reward(5.1, 5.0, 5.0, 1.0, &c).0);
        assert!(Outcome::Success.is_terminal() && !Outcome::Truncated.is_terminal());
        assert!(Outcome::Truncated.is_done() && !Outcome::Running.is_done());
        for o in [
            Outcome::Running,
            Outcome::Success,
            Outcome::Failure,
            Outcome::Truncated,
        ] {
            assert_eq!(o.to_string().parse::<Outcome>(), Ok(o));
            assert_eq!(serde_json::to_string(&o).unwrap(), format!("\"{o}\""));
        }
        assert!("Success".parse::<Outcome>().is_err());
    }

    #[test]
    fn curriculum_schedule() {
        let c = Curriculum::default();
        let t = 1_000_000;
        assert_eq!(c.d_reached(0, t), 3.0);
        assert_eq!(c.d_reached(249_999, t), 3.0);
        assert_eq!(c.d_reached(250_000, t), 2.0);
        assert_eq!(c.d_reached(499_999, t), 2.0);
        assert_eq!(c.d_reached(500_000, t), 1.0);
        assert_eq!(c.d_reached(999_999, t), 1.0);
        assert_eq!(c.d_reached(u64::MAX, u64::MAX), 1.0);
        assert_eq!(c.d_reached(0, 0), 1.0);
        // The same thresholds as the integer rule 4 s >= t, 2 s >= t, for odd totals too.
        for t in [1u64, 3, 7, 999_999, 1_000_001] {
            for s in [0, t / 4, t / 4 + 1, t / 2, t / 2 + 1, t - 1] {
                let want = if 2 * s >= t {
                    1.0
                } else if 4 * s >= t {
                    2.0
                } else {
                    3.0
                };
                assert_eq!(c.d_reached(s, t), want, "step {s} of {t}");
            }
        }
        let one = Curriculum::constant(1.5);
        assert_eq!(one.d_reached(0, t), 1.5);
        assert_eq!(one.d_reached(t, t), 1.5);
        let two = Curriculum::stages(&[(0.0, 2.0), (0.3, 1.0)]);
        assert_eq!(two.d_reached(299_999, t), 2.0);
        assert_eq!(two.d_reached(300_000, t), 1.0);
    }

    #[test]
    fn curriculum_validation_names_the_bad_stage() {
        assert!(Curriculum::default().validate().is_ok());
        for bad in [
            Curriculum(vec![]),
            Curriculum::stages(&[(0.1, 3.0)]),
            Curriculum::stages(&[(0.0, 3.0), (0.0, 2.0)]),
            Curriculum::stages(&[(0.0, 3.0), (0.6, 2.0), (0.5, 1.0)]),
            Curriculum::stages(&[(0.0, 3.0), (1.0, 2.0)]),
            Curriculum::stages(&[(0.0, 0.0)]),
            Curriculum::stages(&[(0.0, f64::NAN)]),
            Curriculum::stages(&[(0.0, 3.0), (f64::NAN, 2.0)]),
        ] {
            let err = bad.validate().expect_err(&format!("{bad:?}"));
            assert!(err.to_string().contains("curriculum"), "{err}");
        }
    }

    #[test]
    fn targets_stay_in_the_ring() {
        for area in [TargetArea::TRAINING, TargetArea::EVALUATION] {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let (mut signs, mut zmin, mut zmax) = (HashSet::new(), f64::MAX, f64::MIN);
            let (mut near_lo, mut near_hi) = (false, false);
            for _ in 0..20_000 {
                let p = sample_target(&mut rng, &area);
                assert!(area.contains(p), "{p:?} outside {area:?}");
                for c in &p[..2] {
                    assert!(c.abs() > area.lo && c.abs() <= area.hi, "{p:?}");
                    near_lo |= c.abs() < area.lo + 0.05;
                    near_hi |= c.abs() > area.hi - 0.05;
                }
                signs.insert((p[0] > 0.0, p[1] > 0.0));
                zmin = zmin.min(p[2]);
                zmax = zmax.max(p[2]);
            }
            assert_eq!(signs.len(), 4, "all four quadrants");
            assert!(near_lo && near_hi, "the whole ring is covered");
            assert!(
                zmin < area.z_lo + 0.05 && zmax > area.z_hi - 0.05,
                "{zmin} {zmax}"
            );
        }
    }

    #[test]
    fn ring_magnitude_never_lands_on_lo() {
        // Rings one or two floats wide: the magnitude is always in (lo, hi], never lo.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (lo, hi) in [
            (5.0_f64, 5.0_f64.next_up()),
            (5.0, 5.0_f64.next_up().next_up()),
            (0.0, 1e-300),
        ] {
            for _ in 0..1000 {
                let c = ring_coordinate(&mut rng, lo, hi);
                assert!(c.abs() > lo && c.abs() <= hi, "{c} in ({lo}, {hi}]");
            }
        }
    }

    #[test]
    fn episode_sets_are_fixed_by_the_seed() {
        let a = episode_set(42, 500, &TargetArea::EVALUATION);
        let b = episode_set(42, 500, &TargetArea::EVALUATION);
        let c = episode_set(43, 500, &TargetArea::EVALUATION);
        assert_eq!(a.len(), 500);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().enumerate().all(|(i, e)| e.index == i));
        assert!(a.iter().all(|e| TargetArea::EVALUATION.contains(e.target)));
        let seeds: HashSet<_> = a.iter().map(|e| e.gust_seed).collect();
        assert_eq!(seeds.len(), 500);
        // A shorter set is a prefix of a longer one.
        assert_eq!(episode_set(42, 10, &TargetArea::EVALUATION)[..], a[..10]);
        assert!(episode_set(42, 0, &TargetArea::EVALUATION).is_empty());
    }

    #[test]
    fn running_norm_matches_batch_statistics() {
        // A deterministic sample of 1000 three-vectors with different scales and offsets.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xs: Vec<[f64; 3]> = (0..1000)
            .map(|_| {
                let u = [
                    unit_open(&mut rng),
                    unit_open(&mut rng),
                    unit_open(&mut rng),
                ];
                [1e3 + 5.0 * u[0], -2.0 + 0.01 * u[1], 40.0 * u[2] * u[2]]
            })
            .collect();
        let mut n = RunningNorm::new(3);
        for x in &xs {
            n.update(x);
        }
        assert_eq!(n.count, 1000.0);
        for i in 0..3 {
            let mean = xs.iter().map(|x| x[i]).sum::<f64>() / 1000.0;
            let var = xs.iter().map(|x| (x[i] - mean).powi(2)).sum::<f64>() / 1000.0;
            assert!(
                (n.mean[i] - mean).abs() <= 1e-10 * mean.abs().max(1.0),
                "{i}"
            );
            assert!(
                (n.var[i] - var).abs() <= 1e-9 * var,
                "{i}: {} vs {var}",
                n.var[i]
            );
        }
        // Normalising the sample gives mean 0 and variance var / (var + 1e-8) (the floor shows on
        // the narrow element 1, var ~ 8e-6; nothing is clipped here).
        let z: Vec<Vec<f32>> = xs.iter().map(|x| n.normalize(x)).collect();
        for i in 0..3 {
            let m = z.iter().map(|v| f64::from(v[i])).sum::<f64>() / 1000.0;
            let v = z.iter().map(|v| f64::from(v[i]).powi(2)).sum::<f64>() / 1000.0;
            let want = n.var[i] / (n.var[i] + 1e-8);
            assert!(
                m.abs() < 1e-5 && (v - want).abs() < 1e-4,
                "{i}: {m} {v} {want}"
            );
        }
        // Clipping, freezing, skipping non-finite samples.
        assert_eq!(n.normalize(&[1e9, -1e9, 20.0])[..2], [10.0, -10.0]);
        let before = n.clone();
        n.update(&[f64::NAN, 0.0, 0.0]);
        assert_eq!(n, before);
        n.frozen = true;
        n.update(&[0.0, 0.0, 0.0]);
        assert_eq!(
            (n.count, &n.mean, &n.var),
            (before.count, &before.mean, &before.var)
        );
        // serde round trip.
        let json = serde_json::to_string(&n).expect("serialises");
        let back: RunningNorm = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, n);
        assert_eq!(back.validate(3), Ok(()));
        assert!(matches!(
            back.validate(4),
            Err(TaskError::NormLength { .. })
        ));
    }

    #[test]
    fn empty_norm_is_the_clipped_identity() {
        let n = RunningNorm::new(3);
        assert_eq!(n.normalize(&[0.5, -3.0, 42.0]), [0.5, -3.0, 10.0]);
        let bad = RunningNorm {
            var: vec![1.0, -1.0, 1.0],
            ..RunningNorm::new(3)
        };
        assert_eq!(bad.validate(3), Err(TaskError::NormValue { what: "var" }));
    }

    #[test]
    fn task_config_defaults_are_the_paper() {
        let t = TaskConfig::default();
        assert_eq!(t.validate(), Ok(()));
        assert_eq!(t.start(), [0.0, 0.0, 3.0]);
        assert_eq!((t.train_max_steps, t.eval_max_steps), (300, 1000));
        assert_eq!((t.eval_d_reached_m, t.agent_dt_s), (1.0, 0.05));
        assert_eq!(
            t.training_area,
            TargetArea {
                lo: 5.0,
                hi: 20.0,
                z_lo: 2.0,
                z_hi: 20.0
            }
        );
        assert_eq!(
            t.evaluation_area,
            TargetArea {
                lo: 20.0,
                hi: 50.0,
                z_lo: 2.0,
                z_hi: 20.0
            }
        );
        let r = t.reward;
        assert_eq!(
            [
                r.shaping_scale,
                r.shaping_width_m,
                r.no_progress,
                r.success,
                r.failure
            ],
            [20.0, 20.0, -20.0, 1000.0, -550.0]
        );
        assert_eq!((r.min_altitude_m, r.max_altitude_m), (0.25, 20.0));
        // Partial configs take the defaults; unknown fields and bad values are refused.
        let p: TaskConfig =
            serde_json::from_str(r#"{"eval_max_steps": 50, "reward": {"success": 10.0}}"#)
                .expect("parses");
        assert_eq!(p.eval_max_steps, 50);
        assert_eq!(p.reward.success, 10.0);
        assert_eq!(p.reward.failure, -550.0);
        assert!(serde_json::from_str::<TaskConfig>(r#"{"max_steps": 5}"#).is_err());
        let bad = TaskConfig {
            start_altitude_m: 30.0,
            ..t
        };
        assert!(bad.validate().is_err());
        let bad = TaskConfig {
            training_area: TargetArea {
                lo: 20.0,
                hi: 5.0,
                z_lo: 2.0,
                z_hi: 20.0,
            },
            ..t
        };
        assert!(matches!(
            bad.validate(),
            Err(TaskError::InvalidField {
                field: "area.hi",
                ..
            })
        ));
        let bad = TaskConfig {
            agent_dt_s: 0.0,
            ..t
        };
        assert!(bad.validate().is_err());
    }
}
