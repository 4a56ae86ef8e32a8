//! The paper's guidance-level controller: the pole-placement PID and the conversion of a commanded
//! acceleration to the low-level command (roll, pitch, collective thrust) that the RotorS attitude
//! controller takes.
//!
//! Spec: the paper's "Guidance model and the fixed-pole PID" and "Learning-based (LB) controller", as
//! `docs/scenario.md` resolves them. The choices made here:
//! - **Guidance model**: a double integrator per world axis, `zeta' = v, v' = u`, with the augmented
//!   state `X = [z, e, v]`, `e = zeta - zeta_ref` and `z` the integral of `e`; the PID is the state
//!   feedback `u = -ki z - kp e - kd v`, closed-loop polynomial `l^3 + kd l^2 + kp l + ki`.
//! - **Pole placement**: three real poles `-1/tau_i` per axis, [`gains_from_taus`].
//! - **Axes**: the paper names the three loops after the inputs they drive: *roll* is the world-y loop
//!   (roll accelerates along y), *pitch* the world-x loop, *thrust* the world-z loop. Every 9-vector of
//!   taus, increments or gains here is ordered `[roll.., pitch.., thrust..]`.
//! - **Nominal taus**: the paper's `(1, 2.5, 0.875)` on every axis breaks its own ordering constraint
//!   `3 >= tau1 >= tau2 >= tau3 >= 5e-3`; the gains are symmetric in the taus, so the taus are kept
//!   sorted descending, and the nominal becomes [`NOMINAL_TAUS`] `= (2.5, 1, 0.875)`, same gains.
//! - **LB action**: 9 increments, each clamped to `+-`[`MAX_INCREMENT`] (a NaN counts as 0), added,
//!   then each axis is re-sorted and clamped to `[TAU_MIN, TAU_MAX]` ([`TAU_MIN`], [`TAU_MAX`]).
//! - **Integral**: the rectangle rule `z += e dt`, applied *before* `u` is computed, with no
//!   anti-windup (the paper gives none).
//! - **Acceleration to attitude** ([`accel_to_low_level`]): the paper's small-angle inversion
//!   `T = m (uz + g)`, `theta = m/T (cos psi ux + sin psi uy)`, `phi = m/T (sin psi ux - cos psi uy)`.
//!   Project choice: the angles use the thrust *after* its clamp to `[m g, m (g + 3)]`, i.e. the tilt
//!   is the one that gives the requested horizontal acceleration with the thrust actually applied;
//!   this also removes the singularity (and the sign flip) of `m/T` at `uz <= -g`. The result is
//!   then clamped to the action limits ([`LowLevel::clamp`]).
//! - **Limits**: roll and pitch in `[-pi/6, pi/6]`, `T` in `[m g, m (g + 3)]`, `m = 1.544` kg,
//!   `g = 9.81` m/s^2 (the paper's control model; the plant in `gustpilot_sim` has its own RotorS
//!   values, the integral absorbs the difference). Applied to every controller.
//!
//! Frames: world ENU (x east, y north, z up); attitude angles in the FLU/ENU (RotorS) convention: a
//! positive pitch puts the nose down and accelerates along body +x, a positive roll accelerates along
//! body -y. Yaw `psi` is the ENU heading (0 = body x east, counter-clockwise positive).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a controller configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlError {
    /// A [`ControlLimits`] field is out of its range.
    #[error("control limits: {field} = {value} is invalid ({why})")]
    InvalidLimit {
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// The range it must lie in.
        why: &'static str,
    },
    /// A tau is not finite or outside `[TAU_MIN, TAU_MAX]`.
    #[error("tau #{index} = {value} is outside [{TAU_MIN}, {TAU_MAX}] s or not finite")]
    InvalidTau {
        /// Index in the `[roll.., pitch.., thrust..]` order.
        index: usize,
        /// The offending value, s.
        value: f64,
    },
}

/// Vehicle model and action limits the controllers use (the paper's values as defaults).
///
/// TOML-ready: every field is optional (defaults below) and unknown fields are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlLimits {
    /// Vehicle mass of the control model, kg (paper: 1.544).
    pub mass_kg: f64,
    /// Gravity of the control model, m/s^2 (paper: 9.81).
    pub gravity_m_s2: f64,
    /// Largest |roll| and largest |pitch|, each on its own, rad (paper: pi/6).
    pub max_tilt_rad: f64,
    /// Thrust headroom above hover, m/s^2: `T` in `[m g, m (g + max_extra_accel_m_s2)]` (paper: 3).
    pub max_extra_accel_m_s2: f64,
    /// Thrust margin below hover, m/s^2: the lower bound is `m (g - max_descent_accel_m_s2)`. The paper
    /// (and the default) has 0: `T >= m g`, so the vehicle can descend only by tilting.
    pub max_descent_accel_m_s2: f64,
    /// PID integrator clamping (conditional integration) while an axis saturates. The paper says
    /// nothing; off by default is the paper's plain integral (see docs/scenario.md for both).
    pub anti_windup: bool,
}

impl Default for ControlLimits {
    fn default() -> Self {
        Self {
            mass_kg: 1.544,
            gravity_m_s2: 9.81,
            max_tilt_rad: std::f64::consts::FRAC_PI_6,
            max_extra_accel_m_s2: 3.0,
            max_descent_accel_m_s2: 0.0,
            anti_windup: false,
        }
    }
}

impl ControlLimits {
    /// Checks every field: mass and gravity finite and > 0, tilt in `(0, pi/2)`, headroom finite, >= 0.
    ///
    /// # Errors
    /// [`ControlError::InvalidLimit`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |field, value, why| Err(ControlError::InvalidLimit { field, value, why });
        if !(self.mass_kg.is_finite() && self.mass_kg > 0.0) {
            return bad("mass_kg", self.mass_kg, "finite and > 0");
        }
        if !(self.gravity_m_s2.is_finite() && self.gravity_m_s2 > 0.0) {
            return bad("gravity_m_s2", self.gravity_m_s2, "finite and > 0");
        }
        if !(self.max_tilt_rad > 0.0 && self.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return bad("max_tilt_rad", self.max_tilt_rad, "in (0, pi/2)");
        }
        if !(self.max_extra_accel_m_s2.is_finite() && self.max_extra_accel_m_s2 >= 0.0) {
            return bad(
                "max_extra_accel_m_s2",
                self.max_extra_accel_m_s2,
                "finite and >= 0",
            );
        }
        if !(self.max_descent_accel_m_s2.is_finite()
            && (0.0..self.gravity_m_s2).contains(&self.max_descent_accel_m_s2))
        {
            return bad(
                "max_descent_accel_m_s2",
                self.max_descent_accel_m_s2,
                "finite, >= 0 and < g",
            );
        }
        Ok(())
    }

    /// Hover thrust, N: `m g`, the weight (the one copy of it).
    pub fn hover_thrust_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }

    /// Lowest collective thrust, N: `m (g - max_descent_accel_m_s2)`; by default `m g` (hover: the
    /// vehicle descends only by tilting).
    pub fn min_thrust_n(&self) -> f64 {
        self.mass_kg * (self.gravity_m_s2 - self.max_descent_accel_m_s2)
    }

    /// Highest collective thrust, N: `m (g + max_extra_accel_m_s2)`.
    pub fn max_thrust_n(&self) -> f64 {
        self.mass_kg * (self.gravity_m_s2 + self.max_extra_accel_m_s2)
    }
}

/// The low-level command every controller produces: roll and pitch (rad, FLU, RotorS convention:
/// positive pitch = nose down, accelerates along body +x; positive roll accelerates along body -y)
/// and collective thrust along body +z (N). The yaw rate command is not part of it (held at 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LowLevel {
    /// Desired roll about body x (FLU), rad.
    pub roll_rad: f64,
    /// Desired pitch about body y (FLU), rad.
    pub pitch_rad: f64,
    /// Collective thrust, N.
    pub thrust_n: f64,
}

impl LowLevel {
    /// Level at hover thrust ([`ControlLimits::hover_thrust_n`]): the hold command.
    pub fn hover(limits: &ControlLimits) -> Self {
        Self {
            roll_rad: 0.0,
            pitch_rad: 0.0,
            thrust_n: limits.hover_thrust_n(),
        }
    }

    /// `[roll (rad), pitch (rad), thrust (N)]`: the MF action order and the LB "PID outputs" order.
    pub fn as_array(&self) -> [f64; 3] {
        [self.roll_rad, self.pitch_rad, self.thrust_n]
    }

    /// Clamps roll and pitch each to `+-max_tilt_rad` and the thrust to `[m g, m (g + max_extra)]`.
    /// A NaN angle becomes 0 and a NaN thrust becomes `m g` (level hover), so a diverged policy or
    /// controller never reaches the vehicle as NaN.
    pub fn clamp(&self, l: &ControlLimits) -> Self {
        let tilt = |a: f64| {
            if a.is_nan() {
                0.0
            } else {
                a.clamp(-l.max_tilt_rad, l.max_tilt_rad)
            }
        };
        let (lo, hi) = (l.min_thrust_n(), l.max_thrust_n());
        let thrust_n = if self.thrust_n.is_nan() {
            lo
        } else {
            self.thrust_n.clamp(lo, hi)
        };
        Self {
            roll_rad: tilt(self.roll_rad),
            pitch_rad: tilt(self.pitch_rad),
            thrust_n,
        }
    }
}

/// PID gains of one axis (SI: `kp` in 1/s^2, `ki` in 1/s^3, `kd` in 1/s, acting on metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Proportional gain on the position error.
    pub kp: f64,
    /// Integral gain on the integrated error.
    pub ki: f64,
    /// Derivative gain on the velocity.
    pub kd: f64,
}

/// Pole placement: the gains whose closed loop `l^3 + kd l^2 + kp l + ki` has the poles `-1/tau_i`.
///
/// `ki = 1/(t1 t2 t3)`; `kp = (t1 + t2 + t3)/(t1 t2 t3)`; `kd = (t1 t2 + t1 t3 + t2 t3)/(t1 t2 t3)`.
/// Symmetric in the taus (s). The taus must be > 0 ([`PolePlacementPid`] keeps them >= [`TAU_MIN`]).
pub fn gains_from_taus(taus: [f64; 3]) -> Gains {
    let [t1, t2, t3] = taus;
    let prod = t1 * t2 * t3;
    Gains {
        kp: (t1 + t2 + t3) / prod,
        ki: 1.0 / prod,
        kd: (t1 * t2 + t1 * t3 + t2 * t3) / prod,
    }
}

/// The paper's inversion of the guidance model: the command that gives the world acceleration `u`.
///
/// `u`: commanded acceleration, world ENU, m/s^2 (`uz` on top of gravity compensation; `u = 0` is
/// hover). `yaw_rad`: the vehicle's ENU yaw. `T = m (uz + g)`, clamped to `[m g, m (g + max_extra)]`;
/// then `theta = m/T (cos psi ux + sin psi uy)`, `phi = m/T (sin psi ux - cos psi uy)` with the
/// *clamped* `T` (project choice, see the module doc), then roll and pitch clamped to `+-max_tilt`.
/// Non-finite inputs end as the NaN-safe values of [`LowLevel::clamp`].
pub fn accel_to_low_level(u: [f64; 3], yaw_rad: f64, limits: &ControlLimits) -> LowLevel {
    let m = limits.mass_kg;
    let t_raw = m * (u[2] + limits.gravity_m_s2);
    let thrust_n = if t_raw.is_nan() {
        limits.min_thrust_n()
    } else {
        t_raw.clamp(limits.min_thrust_n(), limits.max_thrust_n())
    };
    let (s, c) = yaw_rad.sin_cos();
    let k = m / thrust_n;
    LowLevel {
        roll_rad: k * (s * u[0] - c * u[1]),
        pitch_rad: k * (c * u[0] + s * u[1]),
        thrust_n,
    }
    .clamp(limits)
}

/// Nominal taus of each axis, s: the paper's `(1, 2.5, 0.875)` sorted descending (identical gains).
///
/// Axis order of the 9 taus and 9 increments everywhere: `[roll tau1..3, pitch tau1..3, thrust
/// tau1..3]`; the roll axis is world y, pitch is world x, thrust is world z.
pub const NOMINAL_TAUS: [f64; 3] = [2.5, 1.0, 0.875];
/// Smallest tau, s (the paper's constraint `tau3 >= 5e-3`).
pub const TAU_MIN: f64 = 5e-3;
/// Largest tau, s (the paper's constraint `3 >= tau1`).
pub const TAU_MAX: f64 = 3.0;
/// Largest |increment| of one tau per LB action, s.
pub const MAX_INCREMENT: f64 = 0.01;

/// Index of the roll (world y) axis in the `[roll, pitch, thrust]` axis order.
const ROLL: usize = 0;
/// Index of the pitch (world x) axis.
const PITCH: usize = 1;
/// Index of the thrust (world z) axis.
const THRUST: usize = 2;

/// The paper's pole-placement PID on the three world axes, with adjustable taus (the LB action).
///
/// Invariant: each axis's taus are finite, sorted descending and within `[TAU_MIN, TAU_MAX]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PolePlacementPid {
    /// Taus, s, per axis `[roll, pitch, thrust]`, each sorted descending.
    taus: [[f64; 3]; 3],
    /// Integral of the position error, world ENU `[x, y, z]`, m s.
    integral: [f64; 3],
}

impl Default for PolePlacementPid {
    fn default() -> Self {
        Self::nominal()
    }
}

impl PolePlacementPid {
    /// The fixed-poles controller: [`NOMINAL_TAUS`] on every axis, integral 0.
    pub fn nominal() -> Self {
        Self {
            taus: [NOMINAL_TAUS; 3],
            integral: [0.0; 3],
        }
    }

    /// A controller with the given 9 taus (s, `[roll.., pitch.., thrust..]`, any order within an
    /// axis: each axis is sorted descending). Refuses a tau that is not finite or outside
    /// `[TAU_MIN, TAU_MAX]`.
    ///
    /// # Errors
    /// [`ControlError::InvalidTau`] with the index of the first bad tau.
    pub fn with_taus(taus: &[f64; 9]) -> Result<Self, ControlError> {
        let mut out = Self::nominal();
        for (index, &value) in taus.iter().enumerate() {
            if !(TAU_MIN..=TAU_MAX).contains(&value) {
                return Err(ControlError::InvalidTau { index, value });
            }
            out.taus[index / 3][index % 3] = value;
        }
        out.sort_taus();
        Ok(out)
    }

    /// The 9 taus, s, `[roll tau1..3, pitch tau1..3, thrust tau1..3]`, each axis descending.
    pub fn taus(&self) -> [f64; 9] {
        let mut out = [0.0; 9];
        for (a, axis) in self.taus.iter().enumerate() {
            out[3 * a..3 * a + 3].copy_from_slice(axis);
        }
        out
    }

    /// The gains of each axis, `[kp, ki, kd]` for roll, then pitch, then thrust (see [`Gains`]).
    pub fn gains(&self) -> [f64; 9] {
        let mut out = [0.0; 9];
        for (a, axis) in self.taus.iter().enumerate() {
            let g = gains_from_taus(*axis);
            out[3 * a..3 * a + 3].copy_from_slice(&[g.kp, g.ki, g.kd]);
        }
        out
    }

    /// The gains of one axis in the `[roll, pitch, thrust]` order.
    fn axis_gains(&self, axis: usize) -> Gains {
        gains_from_taus(self.taus[axis])
    }

    /// The integral of the position error, world ENU `[x, y, z]`, m s.
    pub fn integral(&self) -> [f64; 3] {
        self.integral
    }

    /// Applies one LB action: 9 increments, s, in the taus' order. Each is clamped to
    /// `+-MAX_INCREMENT` (NaN -> 0) and added; then each axis's three taus are sorted descending and
    /// clamped to `[TAU_MIN, TAU_MAX]` (clamping keeps the order).
    pub fn apply_increments(&mut self, inc: &[f64; 9]) {
        for (i, &d) in inc.iter().enumerate() {
            let d = if d.is_nan() {
                0.0
            } else {
                d.clamp(-MAX_INCREMENT, MAX_INCREMENT)
            };
            self.taus[i / 3][i % 3] += d;
        }
        self.sort_taus();
    }

    /// Restores the invariant: each axis sorted descending and clamped to `[TAU_MIN, TAU_MAX]`.
    fn sort_taus(&mut self) {
        for axis in &mut self.taus {
            for t in axis.iter_mut() {
                *t = t.clamp(TAU_MIN, TAU_MAX);
            }
            axis.sort_by(|a, b| b.total_cmp(a));
        }
    }

    /// One control step.
    ///
    /// `e = position - target` (world ENU, m), `v` = velocity (world ENU, m/s), `yaw_rad` the ENU yaw,
    /// `dt_s` the step (s). First the integral: `z += e dt` (rectangle rule, no anti-windup; a
    /// component whose `e dt` is not finite, or a `dt_s` that is not finite and > 0, leaves the
    /// integral as it is). Then per axis `u = -ki z - kp e - kd v`: x with the pitch gains, y with
    /// the roll gains, z with the thrust gains. Returns the command of [`accel_to_low_level`]
    /// (clamped) and the unclamped acceleration `u` (world ENU, m/s^2).
    pub fn step(
        &mut self,
        e: [f64; 3],
        v: [f64; 3],
        yaw_rad: f64,
        dt_s: f64,
        limits: &ControlLimits,
    ) -> (LowLevel, [f64; 3]) {
        self.step_with_feedforward(e, v, yaw_rad, dt_s, limits, None)
    }

    /// [`PolePlacementPid::step`] with `feedforward` (world ENU, m/s^2) added to the PID's
    /// acceleration before the limits (a known disturbance cancelled within them, `gustpilot
    /// headroom`); `None` is [`PolePlacementPid::step`].
    pub fn step_with_feedforward(
        &mut self,
        e: [f64; 3],
        v: [f64; 3],
        yaw_rad: f64,
        dt_s: f64,
        limits: &ControlLimits,
        feedforward: Option<[f64; 3]>,
    ) -> (LowLevel, [f64; 3]) {
        let dt_ok = dt_s.is_finite() && dt_s > 0.0;
        let axis_of_world = [PITCH, ROLL, THRUST];
        let mut u = [0.0; 3];
        let mut added = [0.0; 3];
        for w in 0..3 {
            let dz = e[w] * dt_s;
            if dt_ok && dz.is_finite() {
                self.integral[w] += dz;
                added[w] = dz;
            }
            let g = self.axis_gains(axis_of_world[w]);
            u[w] = -g.ki * self.integral[w] - g.kp * e[w] - g.kd * v[w];
        }
        if let Some(ff) = feedforward {
            for (u, f) in u.iter_mut().zip(ff) {
                *u += f;
            }
        }
        let cmd = accel_to_low_level(u, yaw_rad, limits);
        if limits.anti_windup {
            // Conditional integration: an axis whose command is saturated does not integrate in the
            // direction that drives it further into saturation.
            let t_over_m = cmd.thrust_n / limits.mass_kg;
            let h_max = t_over_m * limits.max_tilt_rad.tan();
            let saturated = [
                u[0].abs() > h_max,
                u[1].abs() > h_max,
                u[2] > limits.max_extra_accel_m_s2 || u[2] < -limits.max_descent_accel_m_s2,
            ];
            for w in 0..3 {
                let g = self.axis_gains(axis_of_world[w]);
                // The increment moved u by -ki * added; undo it if that was further out.
                if saturated[w] && (-g.ki * added[w]) * u[w] > 0.0 {
                    self.integral[w] -= added[w];
                }
            }
        }
        (cmd, u)
    }

    /// Back to the start of an episode: integral 0 and taus nominal.
    pub fn reset(&mut self) {
        *self = Self::nominal();
    }

    /// Integral 0, the taus kept (an LB episode that carries its poles over, [`crate::policy::TauStart`]).
    pub fn reset_integral(&mut self) {
        self.integral = [0.0; 3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6};

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// The closed-loop polynomial l^3 + kd l^2 + kp l + ki at l.
    fn char_poly(g: Gains, l: f64) -> f64 {
        ((l + g.kd) * l + g.kp) * l + g.ki
    }

    #[test]
    fn nominal_gains_by_hand() {
        // t = (1, 2.5, 0.875): t1 t2 t3 = 2.1875; t1 + t2 + t3 = 4.375;
        // t1 t2 + t1 t3 + t2 t3 = 2.5 + 0.875 + 2.1875 = 5.5625.
        // ki = 1/2.1875 = 0.457143; kp = 4.375/2.1875 = 2.0; kd = 5.5625/2.1875 = 2.542857.
        // Cross-check with sums of pole products: kd = 1 + 0.4 + 1.142857 = 2.542857,
        // kp = 0.4 + 1.142857 + 0.457143 = 2.0.
        let g = gains_from_taus([1.0, 2.5, 0.875]);
        assert!(close(g.ki, 0.457_142_857, 1e-8), "{g:?}");
        assert!(close(g.kp, 2.0, 1e-12), "{g:?}");
        assert!(close(g.kd, 2.542_857_143, 1e-8), "{g:?}");
        // The sorted nominal gives the same gains, on every axis of the nominal controller.
        assert_eq!(gains_from_taus(NOMINAL_TAUS), g);
        let all = PolePlacementPid::nominal().gains();
        for a in 0..3 {
            assert_eq!(all[3 * a..3 * a + 3], [g.kp, g.ki, g.kd]);
        }
    }

    #[test]
    fn closed_loop_poles_are_minus_inverse_taus() {
        for taus in [
            [1.0, 2.5, 0.875],
            [3.0, 0.2, 0.005],
            [0.7, 0.7, 0.7],
            [2.0, 1.5, 0.1],
        ] {
            let g = gains_from_taus(taus);
            for t in taus {
                let p = char_poly(g, -1.0 / t);
                // Scale: the largest term of the polynomial at that point.
                let scale = (1.0 / t).powi(3) + g.kd / t.powi(2) + g.kp / t + g.ki;
                assert!(p.abs() <= 1e-12 * scale, "taus {taus:?}, t {t}: p = {p}");
            }
            // And a point that is not a pole is not a root.
            assert!(char_poly(g, 1.0).abs() > 1.0);
        }
    }

    #[test]
    fn accel_signs_at_yaw_zero() {
        let l = ControlLimits::default();
        let c = accel_to_low_level([1.0, 0.0, 0.0], 0.0, &l);
        assert!(c.pitch_rad > 0.0 && c.roll_rad.abs() < 1e-15, "{c:?}");
        assert!(close(c.pitch_rad, 1.0 / 9.81, 1e-12));
        assert!(close(c.thrust_n, 1.544 * 9.81, 1e-12));
        let c = accel_to_low_level([0.0, 1.0, 0.0], 0.0, &l);
        assert!(c.roll_rad < 0.0 && c.pitch_rad.abs() < 1e-15, "{c:?}");
        assert!(close(c.roll_rad, -1.0 / 9.81, 1e-12));
        // Climbing: T = m (uz + g), angles scaled by m/T.
        let c = accel_to_low_level([1.0, 0.0, 2.0], 0.0, &l);
        assert!(close(c.thrust_n, 1.544 * 11.81, 1e-12));
        assert!(close(c.pitch_rad, 1.0 / 11.81, 1e-12));
    }

    #[test]
    fn accel_yaw_rotates_the_command() {
        let l = ControlLimits::default();
        // Heading north (yaw pi/2): east is to the body's right, so +x needs a positive roll
        // (roll accelerates along body -y = right); north is ahead, so +y needs a positive pitch.
        let c = accel_to_low_level([1.0, 0.0, 0.0], FRAC_PI_2, &l);
        assert!(
            close(c.roll_rad, 1.0 / 9.81, 1e-12) && c.pitch_rad.abs() < 1e-12,
            "{c:?}"
        );
        let c = accel_to_low_level([0.0, 1.0, 0.0], FRAC_PI_2, &l);
        assert!(
            close(c.pitch_rad, 1.0 / 9.81, 1e-12) && c.roll_rad.abs() < 1e-12,
            "{c:?}"
        );
        // Heading west (yaw pi): +x is behind, nose up (negative pitch).
        let c = accel_to_low_level([1.0, 0.0, 0.0], std::f64::consts::PI, &l);
        assert!(close(c.pitch_rad, -1.0 / 9.81, 1e-12), "{c:?}");
    }

    #[test]
    fn accel_clamps_tilt_and_thrust() {
        let l = ControlLimits::default();
        let c = accel_to_low_level([100.0, -100.0, 0.0], 0.0, &l);
        assert_eq!(c.pitch_rad, FRAC_PI_6);
        assert_eq!(c.roll_rad, FRAC_PI_6);
        let c = accel_to_low_level([-100.0, 100.0, 0.0], 0.0, &l);
        assert_eq!(c.pitch_rad, -FRAC_PI_6);
        assert_eq!(c.roll_rad, -FRAC_PI_6);
        // uz large: thrust at m (g + 3); the tilt uses that thrust.
        let c = accel_to_low_level([1.0, 0.0, 50.0], 0.0, &l);
        assert!(close(c.thrust_n, 1.544 * 12.81, 1e-12), "{c:?}");
        assert!(close(c.pitch_rad, 1.0 / 12.81, 1e-12), "{c:?}");
        // uz very negative (even below -g): thrust at m g, no sign flip of the tilt.
        for uz in [-5.0, -9.81, -30.0] {
            let c = accel_to_low_level([1.0, 0.0, uz], 0.0, &l);
            assert!(close(c.thrust_n, 1.544 * 9.81, 1e-12), "{c:?}");
            assert!(close(c.pitch_rad, 1.0 / 9.81, 1e-12), "{c:?}");
        }
        // NaN never reaches the vehicle.
        let c = accel_to_low_level([f64::NAN, 0.0, f64::NAN], 0.0, &l);
        assert_eq!(
            c,
            LowLevel {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                thrust_n: l.min_thrust_n()
            }
        );
    }

    #[test]
    fn low_level_clamp_and_array() {
        let l = ControlLimits::default();
        let c = LowLevel {
            roll_rad: -2.0,
            pitch_rad: 0.1,
            thrust_n: 1e3,
        };
        assert_eq!(c.as_array(), [-2.0, 0.1, 1e3]);
        let k = c.clamp(&l);
        assert_eq!(k.as_array(), [-FRAC_PI_6, 0.1, l.max_thrust_n()]);
        let k = LowLevel { thrust_n: 0.0, ..c }.clamp(&l);
        assert_eq!(k.thrust_n, l.min_thrust_n());
    }

    #[test]
    fn limits_validate_and_toml_shape() {
        assert_eq!(ControlLimits::default().validate(), Ok(()));
        let bad = ControlLimits {
            mass_kg: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ControlError::InvalidLimit {
                field: "mass_kg",
                ..
            })
        ));
        let bad = ControlLimits {
            max_tilt_rad: 2.0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        let bad = ControlLimits {
            max_extra_accel_m_s2: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        // serde: missing fields take the defaults, unknown fields are refused.
        let l: ControlLimits = serde_json::from_str(r#"{"mass_kg": 2.0}"#).expect("parses");
        assert_eq!(
            l,
            ControlLimits {
                mass_kg: 2.0,
                ..Default::default()
            }
        );
        assert!(serde_json::from_str::<ControlLimits>(r#"{"mass": 2.0}"#).is_err());
    }

    #[test]
    fn increments_clamp_sort_and_bound() {
        let mut pid = PolePlacementPid::nominal();
        // A huge increment counts as +-0.01; NaN as 0.
        let mut inc = [0.0; 9];
        inc[0] = 5.0;
        inc[4] = -5.0;
        inc[8] = f64::NAN;
        pid.apply_increments(&inc);
        let t = pid.taus();
        assert!(
            close(t[0], 2.51, 1e-12) && close(t[4], 0.99, 1e-12) && t[8] == 0.875,
            "{t:?}"
        );

        // 400 increments of +0.01 on tau3 of the roll axis: the smallest tau keeps rising and is
        // re-sorted; total rise 4.0, none above 3, sorted, the other axes untouched.
        let mut pid = PolePlacementPid::nominal();
        let mut inc = [0.0; 9];
        inc[2] = 0.01;
        for _ in 0..400 {
            pid.apply_increments(&inc);
        }
        let t = pid.taus();
        assert!(t[0] >= t[1] && t[1] >= t[2], "{t:?}");
        assert!(t[0] <= TAU_MAX, "{t:?}");
        assert!(close(t[0] + t[1] + t[2], 4.375 + 4.0, 1e-9), "{t:?}");
        assert!(
            t[0] - t[2] <= 0.01 + 1e-9,
            "the smallest is always the one raised: {t:?}"
        );
        assert_eq!(t[3..], [2.5, 1.0, 0.875, 2.5, 1.0, 0.875]);

        // All up: every tau ends at TAU_MAX exactly; all down: at TAU_MIN.
        for _ in 0..400 {
            pid.apply_increments(&[0.01; 9]);
        }
        assert_eq!(pid.taus(), [TAU_MAX; 9]);
        for _ in 0..400 {
            pid.apply_increments(&[-0.01; 9]);
        }
        assert_eq!(pid.taus(), [TAU_MIN; 9]);

        // A mixed walk keeps the invariant at every step.
        let mut pid = PolePlacementPid::nominal();
        for k in 0..2000 {
            let inc: [f64; 9] =
                std::array::from_fn(|i| 0.01 * (((k * 7 + i * 13) % 11) as f64 - 5.0) / 5.0);
            pid.apply_increments(&inc);
            let t = pid.taus();
            for a in 0..3 {
                let axis = &t[3 * a..3 * a + 3];
                assert!(axis[0] >= axis[1] && axis[1] >= axis[2], "{t:?}");
                assert!(
                    axis.iter().all(|x| (TAU_MIN..=TAU_MAX).contains(x)),
                    "{t:?}"
                );
            }
        }
    }

    #[test]
    fn with_taus_validates_and_sorts() {
        let pid = PolePlacementPid::with_taus(&[1.0, 2.5, 0.875, 0.1, 0.2, 0.3, 3.0, 3.0, TAU_MIN])
            .expect("valid");
        assert_eq!(
            pid.taus(),
            [2.5, 1.0, 0.875, 0.3, 0.2, 0.1, 3.0, 3.0, TAU_MIN]
        );
        assert_eq!(
            PolePlacementPid::with_taus(&[1.0, 1.0, 1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0]),
            Err(ControlError::InvalidTau {
                index: 4,
                value: 4.0
            })
        );
        assert!(PolePlacementPid::with_taus(&[f64::NAN; 9]).is_err());
    }

    #[test]
    fn step_uses_each_axis_gains() {
        // Distinct taus per axis: roll (y) fast, pitch (x) slow, thrust (z) in between.
        let taus = [0.5, 0.4, 0.3, 2.0, 1.5, 1.0, 1.0, 0.8, 0.6];
        let mut pid = PolePlacementPid::with_taus(&taus).expect("valid");
        let gy = gains_from_taus([0.5, 0.4, 0.3]);
        let gx = gains_from_taus([2.0, 1.5, 1.0]);
        let gz = gains_from_taus([1.0, 0.8, 0.6]);
        let (e, v, dt) = ([0.3, -0.2, 0.1], [0.05, 0.1, -0.02], 0.05);
        let l = ControlLimits::default();
        let (cmd, u) = pid.step(e, v, 0.0, dt, &l);
        // The integral is updated before u: z = e dt.
        assert_eq!(pid.integral(), [e[0] * dt, e[1] * dt, e[2] * dt]);
        let want = [
            -gx.ki * e[0] * dt - gx.kp * e[0] - gx.kd * v[0],
            -gy.ki * e[1] * dt - gy.kp * e[1] - gy.kd * v[1],
            -gz.ki * e[2] * dt - gz.kp * e[2] - gz.kd * v[2],
        ];
        for w in 0..3 {
            assert!(close(u[w], want[w], 1e-12), "{u:?} vs {want:?}");
        }
        assert_eq!(cmd, accel_to_low_level(u, 0.0, &l));
        // East of the target (e_x > 0): accelerate west, nose up. South of it (e_y < 0):
        // accelerate north, negative roll.
        assert!(cmd.pitch_rad < 0.0 && cmd.roll_rad < 0.0, "{cmd:?}");
        // A bad dt leaves the integral alone; reset clears it and the taus.
        let before = pid.integral();
        pid.step(e, v, 0.0, f64::NAN, &l);
        pid.step(e, v, 0.0, -1.0, &l);
        assert_eq!(pid.integral(), before);
        pid.reset();
        assert_eq!(pid, PolePlacementPid::nominal());
    }

    #[test]
    fn double_integrator_rejects_a_constant_disturbance() {
        // 1-D plant on the x axis: x'' = u + d, d a constant disturbance acceleration, dt 0.05
        // (semi-implicit Euler). The PID starts 5 m east of the target.
        let l = ControlLimits::default();
        let d = -0.7;
        let dt = 0.05;
        let mut pid = PolePlacementPid::nominal();
        let (mut x, mut v) = (5.0, 0.0);
        let mut peak_after = 0.0_f64;
        for k in 0..2400 {
            let (_, u) = pid.step([x, 0.0, 0.0], [v, 0.0, 0.0], 0.0, dt, &l);
            v += (u[0] + d) * dt;
            x += v * dt;
            if k >= 1200 {
                peak_after = peak_after.max(x.abs());
            }
        }
        // After 60 s the error is gone (the slowest pole has tau 2.5 s), it stays gone, and the
        // integral carries the disturbance: -ki z = -d.
        assert!(x.abs() < 1e-4 && v.abs() < 1e-4, "x {x}, v {v}");
        assert!(peak_after < 0.05, "{peak_after}");
        let g = gains_from_taus(NOMINAL_TAUS);
        assert!(
            close(-g.ki * pid.integral()[0], -d, 1e-3),
            "{:?}",
            pid.integral()
        );
        // Without the integral (a PD with the same kp, kd) the same plant keeps an offset d/kp.
        let (mut x, mut v) = (5.0, 0.0);
        for _ in 0..2400 {
            let u = -g.kp * x - g.kd * v;
            v += (u + d) * dt;
            x += v * dt;
        }
        assert!(close(x, d / g.kp, 1e-3), "{x}");
    }
}
