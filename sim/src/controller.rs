//! The RotorS roll / pitch / yaw-rate / thrust controller and its rotor allocation
//! (`rotors_control/src/library/roll_pitch_yawrate_thrust_controller.cpp`, `common.h`).
//!
//! Input: roll and pitch (rad), yaw rate (rad/s), total thrust (N). Output: rotor speed commands (rad/s).
//! It is stateless; the simulator runs it at the controller rate (100 Hz by default) and holds its output
//! between ticks.

use nalgebra::{Matrix3, Matrix4, SMatrix, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::airframe::{Airframe, MAX_ROTORS, positive};
use crate::error::ConfigError;

/// Gains and the controller's own model of the vehicle (RotorS reads these from YAML files, separately
/// from the simulated airframe).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Attitude gain k_R per body axis (FLU), N m/rad. RotorS Firefly: (3, 3, 0.035).
    pub attitude_gain: [f64; 3],
    /// Angular-rate gain k_w per body axis, N m s/rad. RotorS Firefly: (0.52, 0.52, 0.025).
    pub angular_rate_gain: [f64; 3],
    /// The inertia the controller assumes (`firefly.yaml`: the body without rotors), kg m^2.
    pub inertia_kg_m2: [f64; 3],
    /// Controller (and odometry) rate, Hz. RotorS hemicyl: 100.
    pub rate_hz: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            attitude_gain: [3.0, 3.0, 0.035],
            angular_rate_gain: [0.52, 0.52, 0.025],
            inertia_kg_m2: [0.034_756_3, 0.045_892_9, 0.0977],
            rate_hz: 100.0,
        }
    }
}

impl ControllerConfig {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            positive(
                &format!("controller.attitude_gain.{axis}"),
                self.attitude_gain[i],
            )?;
            positive(
                &format!("controller.angular_rate_gain.{axis}"),
                self.angular_rate_gain[i],
            )?;
            positive(
                &format!("controller.inertia_kg_m2.{axis}"),
                self.inertia_kg_m2[i],
            )?;
        }
        positive("controller.rate_hz", self.rate_hz)
    }
}

/// The low-level command: what the paper's agents (and PX4-style offboard attitude control) send.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AttitudeCommand {
    /// Desired roll about body x (FLU), rad.
    pub roll_rad: f64,
    /// Desired pitch about body y (FLU: positive puts the nose down and accelerates along +x), rad.
    pub pitch_rad: f64,
    /// Desired yaw rate about world z (ENU: positive turns counter-clockwise seen from above), rad/s.
    pub yaw_rate_rad_s: f64,
    /// Total thrust along body +z, N.
    pub thrust_n: f64,
}

/// Rotor allocation: the 4 x n matrix A mapping squared rotor speeds to body torque (FLU) and thrust,
/// and RotorS's pseudo-inverse scaled by the controller inertia.
#[derive(Debug, Clone)]
pub struct Allocation {
    n: usize,
    /// Rows: torque x, torque y, torque z, thrust. Column i: rotor i. Unused columns are zero.
    a: SMatrix<f64, 4, MAX_ROTORS>,
    /// `A^T (A A^T)^-1 diag(J, 1)`: maps [angular acceleration; thrust] to squared rotor speeds.
    inv: SMatrix<f64, MAX_ROTORS, 4>,
}

impl Allocation {
    /// Builds RotorS's allocation for `airframe`, with the controller inertia `inertia`.
    pub fn new(airframe: &Airframe, inertia: [f64; 3]) -> Result<Self, ConfigError> {
        let n = airframe.rotors.len();
        let k = airframe.motor_constant;
        let l = airframe.arm_length_m;
        let mut a = SMatrix::<f64, 4, MAX_ROTORS>::zeros();
        for (i, r) in airframe.rotors.iter().enumerate() {
            let angle = r.angle_deg.to_radians();
            a[(0, i)] = angle.sin() * l * k;
            a[(1, i)] = -angle.cos() * l * k;
            a[(2, i)] = -r.spin.sign() * k * airframe.moment_constant_m;
            a[(3, i)] = k;
        }
        // A must have full row rank; the tolerance is relative, since the entries are about 1e-6.
        let sv = a.singular_values();
        let full_rank = sv.min() > 1e-9 * sv.max();
        let aat: Matrix4<f64> = a * a.transpose();
        let aat_inv = aat.try_inverse().filter(|_| full_rank).ok_or_else(|| {
            ConfigError::invalid(
                "airframe.rotors",
                format!(
                    "the {n}-rotor allocation matrix is singular: roll, pitch, yaw and thrust cannot be \
                     controlled independently (needs at least 4 suitably placed rotors and a non-zero moment constant)"
                ),
            )
        })?;
        let j = Matrix4::from_diagonal(&Vector4::new(inertia[0], inertia[1], inertia[2], 1.0));
        let inv = a.transpose() * aat_inv * j;
        Ok(Self { n, a, inv })
    }

    /// Number of rotors.
    pub fn rotors(&self) -> usize {
        self.n
    }

    /// Body torque (FLU, N m) and total thrust (N) produced by squared rotor speeds `w2`.
    pub fn wrench(&self, w2: &[f64]) -> [f64; 4] {
        let mut out = [0.0; 4];
        for (row, o) in out.iter_mut().enumerate() {
            *o = (0..self.n).map(|i| self.a[(row, i)] * w2[i]).sum();
        }
        out
    }

    /// Squared rotor speeds for [angular acceleration (rad/s^2); thrust (N)], before clamping.
    pub fn squared_speeds(&self, ang_acc_thrust: &Vector4<f64>) -> [f64; MAX_ROTORS] {
        let mut out = [0.0; MAX_ROTORS];
        let v = self.inv * ang_acc_thrust;
        out[..self.n].copy_from_slice(&v.as_slice()[..self.n]);
        out
    }
}

/// RotorS's `RollPitchYawrateThrustController`.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    allocation: Allocation,
    normalized_attitude_gain: Vector3<f64>,
    normalized_rate_gain: Vector3<f64>,
}

impl AttitudeController {
    /// Builds the controller for `airframe` with `config`.
    pub fn new(airframe: &Airframe, config: &ControllerConfig) -> Result<Self, ConfigError> {
        let j = Vector3::from(config.inertia_kg_m2);
        Ok(Self {
            allocation: Allocation::new(airframe, config.inertia_kg_m2)?,
            normalized_attitude_gain: Vector3::from(config.attitude_gain).component_div(&j),
            normalized_rate_gain: Vector3::from(config.angular_rate_gain).component_div(&j),
        })
    }

    /// The allocation it uses.
    pub fn allocation(&self) -> &Allocation {
        &self.allocation
    }

    /// Desired angular acceleration (body FLU, rad/s^2) for the attitude `q` (FLU -> ENU) and body rates
    /// `omega_flu`.
    pub fn angular_acceleration(
        &self,
        q: &UnitQuaternion<f64>,
        omega_flu: &Vector3<f64>,
        cmd: &AttitudeCommand,
    ) -> Vector3<f64> {
        let r: Matrix3<f64> = *q.to_rotation_matrix().matrix();
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        // R_des = Rz(yaw) * Rx(roll) * Ry(pitch), as RotorS builds it.
        let r_des: Matrix3<f64> = *(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), cmd.roll_rad)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), cmd.pitch_rad))
        .to_rotation_matrix()
        .matrix();
        let rt_r = r_des.transpose() * r;
        let e_r_mat = 0.5 * (rt_r - rt_r.transpose());
        let e_r = Vector3::new(e_r_mat[(2, 1)], e_r_mat[(0, 2)], e_r_mat[(1, 0)]);
        let rate_des = Vector3::new(0.0, 0.0, cmd.yaw_rate_rad_s);
        let e_w = omega_flu - rt_r.transpose() * rate_des;
        // RotorS adds omega x omega here, which is identically zero.
        -e_r.component_mul(&self.normalized_attitude_gain)
            - e_w.component_mul(&self.normalized_rate_gain)
    }

    /// Rotor speed commands (rad/s) for one controller tick. Only the first `allocation().rotors()`
    /// entries are meaningful.
    pub fn rotor_speeds(
        &self,
        q: &UnitQuaternion<f64>,
        omega_flu: &Vector3<f64>,
        cmd: &AttitudeCommand,
    ) -> [f64; MAX_ROTORS] {
        let alpha = self.angular_acceleration(q, omega_flu, cmd);
        let mut w2 =
            self.allocation
                .squared_speeds(&Vector4::new(alpha.x, alpha.y, alpha.z, cmd.thrust_n));
        for w in w2.iter_mut() {
            *w = w.max(0.0).sqrt();
        }
        w2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allocation_maps_speeds_back_to_the_wrench() {
        let af = Airframe::firefly();
        let cfg = ControllerConfig::default();
        let alloc = Allocation::new(&af, cfg.inertia_kg_m2).unwrap();
        let alpha_thrust = Vector4::new(2.0, -1.5, 0.3, 16.0);
        let w2 = alloc.squared_speeds(&alpha_thrust);
        assert!(w2[..6].iter().all(|&w| w > 0.0), "no clamping in this case");
        let wrench = alloc.wrench(&w2[..6]);
        let j = cfg.inertia_kg_m2;
        let expected = [
            j[0] * alpha_thrust[0],
            j[1] * alpha_thrust[1],
            j[2] * alpha_thrust[2],
            alpha_thrust[3],
        ];
        for i in 0..4 {
            assert!(
                (wrench[i] - expected[i]).abs() < 1e-9 * (1.0 + expected[i].abs()),
                "row {i}: {} vs {}",
                wrench[i],
                expected[i]
            );
        }
    }

    #[test]
    fn level_hover_command_gives_equal_rotor_speeds() {
        let af = Airframe::firefly();
        let ctl = AttitudeController::new(&af, &ControllerConfig::default()).unwrap();
        let thrust = af.mass_kg * 9.8;
        let cmd = AttitudeCommand {
            thrust_n: thrust,
            ..Default::default()
        };
        let w = ctl.rotor_speeds(&UnitQuaternion::identity(), &Vector3::zeros(), &cmd);
        let hover = af.hover_rotor_speed(9.8);
        for wi in &w[..6] {
            assert!((wi - hover).abs() < 1e-9, "{wi} vs {hover}");
        }
    }

    #[test]
    fn roll_error_commands_a_restoring_torque() {
        let af = Airframe::firefly();
        let ctl = AttitudeController::new(&af, &ControllerConfig::default()).unwrap();
        let cmd = AttitudeCommand {
            roll_rad: 0.2,
            pitch_rad: -0.1,
            thrust_n: 15.0,
            ..Default::default()
        };
        let alpha = ctl.angular_acceleration(&UnitQuaternion::identity(), &Vector3::zeros(), &cmd);
        assert!(alpha.x > 0.0, "towards positive roll");
        assert!(alpha.y < 0.0, "towards negative pitch");
    }

    #[test]
    fn three_rotors_cannot_be_allocated() {
        let mut af = Airframe::firefly();
        af.rotors.truncate(3);
        let e = Allocation::new(&af, [1.0; 3]).unwrap_err().to_string();
        assert!(e.contains("singular"), "{e}");
    }
}
