//! Gymnasium's `Pendulum-v1`, written in Rust: a standard benchmark on which the SAC code is checked
//! against published results (Stable-Baselines3's SAC reaches a mean return of about -150 to -200
//! within 20,000 steps). Same dynamics, reward, reset distribution and 200-step truncation as
//! `gymnasium/envs/classic_control/pendulum.py`; there is no termination.
//!
//! State `(theta, theta_dot)`, `theta = 0` upright; observation `[cos theta, sin theta, theta_dot]`;
//! action: a torque, clipped to `[-2, 2]`. Per step (`dt = 0.05`, `g = 10`, `m = l = 1`):
//! cost `= normalize(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2` (reward `-cost`, computed on the state
//! before the step), `theta_dot += (3 g / (2 l) sin theta + 3 / (m l^2) u) dt` clipped to `[-8, 8]`,
//! `theta += theta_dot dt`. Reset: `theta ~ U(-pi, pi)`, `theta_dot ~ U(-1, 1)`.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

/// Largest |torque|.
pub const MAX_TORQUE: f64 = 2.0;
/// Largest |theta_dot|, rad/s.
pub const MAX_SPEED: f64 = 8.0;
/// Steps before the episode is truncated (gymnasium's TimeLimit).
pub const MAX_STEPS: u32 = 200;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// The angle in `[-pi, pi)`, as gymnasium's `angle_normalize` (Python's modulo is never negative).
pub fn angle_normalize(x: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    (x + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI
}

/// One pendulum with its own seeded RNG for resets.
#[derive(Debug, Clone)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: u32,
    rng: ChaCha8Rng,
}

/// What a step gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: [f64; 3],
    /// The reward (minus the cost of the state before the step and the action).
    pub reward: f64,
    /// The 200-step limit was reached (a truncation: the value bootstraps).
    pub truncated: bool,
}

impl Pendulum {
    /// A pendulum whose resets draw from `seed`; reset it before the first step.
    pub fn new(seed: u64) -> Self {
        let mut p = Self {
            theta: 0.0,
            theta_dot: 0.0,
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        p.reset();
        p
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        lo + (hi - lo) * u
    }

    /// Starts an episode at a random state; the first observation.
    pub fn reset(&mut self) -> [f64; 3] {
        self.theta = self.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        self.theta_dot = self.uniform(-1.0, 1.0);
        self.steps = 0;
        self.obs()
    }

    /// Starts an episode at a given state (tests).
    pub fn reset_to(&mut self, theta: f64, theta_dot: f64) -> [f64; 3] {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.steps = 0;
        self.obs()
    }

    /// The observation `[cos theta, sin theta, theta_dot]`.
    pub fn obs(&self) -> [f64; 3] {
        [self.theta.cos(), self.theta.sin(), self.theta_dot]
    }

    /// Applies the torque `u` (clipped; NaN counts as 0) for one step.
    pub fn step(&mut self, u: f64) -> Step {
        let u = if u.is_nan() {
            0.0
        } else {
            u.clamp(-MAX_TORQUE, MAX_TORQUE)
        };
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.steps += 1;
        Step {
            obs: self.obs(),
            reward: -cost,
            truncated: self.steps >= MAX_STEPS,
        }
    }

    /// The return of one whole episode under `policy` (observation -> torque), from a reset.
    pub fn episode_return(&mut self, mut policy: impl FnMut(&[f64; 3]) -> f64) -> f64 {
        let mut obs = self.reset();
        let mut total = 0.0;
        loop {
            let s = self.step(policy(&obs));
            total += s.reward;
            obs = s.obs;
            if s.truncated {
                return total;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn one_step_matches_gymnasium_by_hand() {
        // theta = 1, theta_dot = 0.5, u = 1.5:
        // cost = 1 + 0.025 + 0.00225; theta_dot' = 0.5 + (15 sin 1 + 4.5) 0.05; theta' = 1 + theta_dot' 0.05.
        let mut p = Pendulum::new(0);
        p.reset_to(1.0, 0.5);
        let s = p.step(1.5);
        let thdot = 0.5 + (15.0 * 1f64.sin() + 4.5) * 0.05;
        let th = 1.0 + thdot * 0.05;
        assert!((s.reward + 1.02725).abs() < 1e-12, "{}", s.reward);
        assert!((s.obs[2] - thdot).abs() < 1e-12);
        assert!((s.obs[0] - th.cos()).abs() < 1e-12 && (s.obs[1] - th.sin()).abs() < 1e-12);
        assert!(!s.truncated);
    }

    #[test]
    fn torque_and_speed_are_clipped_and_nan_is_no_torque() {
        let mut p = Pendulum::new(0);
        p.reset_to(0.0, 7.9);
        let s = p.step(100.0);
        assert_eq!(s.obs[2], MAX_SPEED);
        // The cost counts the clipped torque: 0.1 * 7.9^2 + 0.001 * 4.
        assert!((s.reward + (0.1 * 7.9 * 7.9 + 0.004)).abs() < 1e-12);
        let mut a = Pendulum::new(0);
        let mut b = Pendulum::new(0);
        a.reset_to(0.3, 0.0);
        b.reset_to(0.3, 0.0);
        assert_eq!(a.step(f64::NAN), b.step(0.0));
    }

    #[test]
    fn angles_normalise_like_python_and_episodes_truncate_at_200() {
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!(angle_normalize(PI) == -PI);
        let mut p = Pendulum::new(5);
        p.reset();
        for k in 1..=MAX_STEPS {
            assert_eq!(p.step(0.0).truncated, k == MAX_STEPS);
        }
        // Without torque the pendulum swings about the bottom, where a step costs up to pi^2: a
        // return far below the -200 a learned policy reaches.
        let r = Pendulum::new(1).episode_return(|_| 0.0);
        assert!(r < -500.0, "{r}");
        // Resets are seeded.
        assert_eq!(Pendulum::new(3).obs(), Pendulum::new(3).obs());
        assert_ne!(Pendulum::new(3).obs(), Pendulum::new(4).obs());
    }
}
