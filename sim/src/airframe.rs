//! The airframe: mass, inertia, rotor geometry and the RotorS motor constants.
//!
//! Defaults are the AscTec Firefly as RotorS builds it (`rotors_description/urdf/firefly.xacro`,
//! `multirotor_base.xacro`, `rotors_gazebo/resource/firefly.yaml`).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;

/// The most rotors an airframe may have (keeps the per-rotor state in fixed arrays, so stepping never allocates).
pub const MAX_ROTORS: usize = 8;

/// Spin direction of a rotor, seen from above. RotorS encodes it as +1 (ccw) and -1 (cw).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Counter-clockwise seen from above (RotorS `turning_direction = ccw`, +1).
    Ccw,
    /// Clockwise seen from above (RotorS `turning_direction = cw`, -1).
    Cw,
}

impl Spin {
    /// RotorS's sign convention: +1 for ccw, -1 for cw.
    pub fn sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// One rotor: where it sits on the arm circle and which way it spins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotor {
    /// Angle of the arm from body +x (forward), counter-clockwise seen from above (towards +y, left), degrees.
    pub angle_deg: f64,
    /// Spin direction.
    pub spin: Spin,
}

/// A multirotor airframe. All rotor axes are parallel to body +z (FLU), as on the Firefly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Airframe {
    /// Total mass of the rigid body, kg. Firefly: body 1.5 + 6 rotors x 0.005 + IMU 0.015 = 1.545.
    pub mass_kg: f64,
    /// Diagonal inertia of the simulated body about its centre of mass, FLU axes, kg m^2.
    /// Default: the Firefly body (0.0347563, 0.0458929, 0.0977) plus the six 5 g rotors as point masses at
    /// (0.215 cos a, 0.215 sin a, 0.037): +0.000734, +0.000734, +0.001387 (the "about 2%" RotorS's rotors add).
    pub inertia_kg_m2: [f64; 3],
    /// Distance from the body origin to each rotor axis in the body x-y plane, m.
    pub arm_length_m: f64,
    /// Height of the rotor planes above the body origin, m (drag acts there, making a pitching/rolling torque).
    pub rotor_height_m: f64,
    /// The rotors, in motor-index order (RotorS's order for the Firefly by default).
    pub rotors: Vec<Rotor>,
    /// Thrust constant k_T: thrust = k_T w^2, N/(rad/s)^2 (RotorS `motorConstant`, "kg m").
    pub motor_constant: f64,
    /// Yaw-torque constant c_M: yaw torque = c_M * thrust, m (RotorS `momentConstant`).
    pub moment_constant_m: f64,
    /// Maximum rotor speed, rad/s; commands above it are clamped (RotorS `maxRotVelocity`).
    pub max_rot_velocity_rad_s: f64,
    /// Motor time constant while speeding up, s.
    pub time_constant_up_s: f64,
    /// Motor time constant while slowing down, s.
    pub time_constant_down_s: f64,
    /// Rotor drag coefficient: F = -|w| c * v_perp, N s/(m rad) (RotorS `rotorDragCoefficient`).
    pub rotor_drag_coefficient: f64,
    /// Rolling-moment coefficient: M = -|w| c * v_perp, N s/rad (RotorS `rollingMomentCoefficient`).
    pub rolling_moment_coefficient: f64,
    /// Optional linear body drag, N per m/s of air-relative velocity. RotorS has none: default 0.
    pub body_drag_coefficient: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Self::firefly()
    }
}

impl Airframe {
    /// The AscTec Firefly with RotorS's values.
    pub fn firefly() -> Self {
        let rotor = |angle_deg, spin| Rotor { angle_deg, spin };
        Self {
            mass_kg: 1.545,
            inertia_kg_m2: [0.035_490_7, 0.046_627_3, 0.099_086_7],
            arm_length_m: 0.215,
            rotor_height_m: 0.037,
            rotors: vec![
                rotor(30.0, Spin::Ccw),
                rotor(90.0, Spin::Cw),
                rotor(150.0, Spin::Ccw),
                rotor(-150.0, Spin::Cw),
                rotor(-90.0, Spin::Ccw),
                rotor(-30.0, Spin::Cw),
            ],
            motor_constant: 8.548_58e-6,
            moment_constant_m: 0.016,
            max_rot_velocity_rad_s: 838.0,
            time_constant_up_s: 0.0125,
            time_constant_down_s: 0.025,
            rotor_drag_coefficient: 8.064_28e-5,
            rolling_moment_coefficient: 1e-6,
            body_drag_coefficient: 0.0,
        }
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("airframe.mass_kg", self.mass_kg)?;
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            positive(
                &format!("airframe.inertia_kg_m2.{axis}"),
                self.inertia_kg_m2[i],
            )?;
        }
        positive("airframe.arm_length_m", self.arm_length_m)?;
        finite("airframe.rotor_height_m", self.rotor_height_m)?;
        if self.rotors.is_empty() || self.rotors.len() > MAX_ROTORS {
            return Err(ConfigError::invalid(
                "airframe.rotors",
                format!("needs 1 to {MAX_ROTORS} rotors, has {}", self.rotors.len()),
            ));
        }
        for (i, r) in self.rotors.iter().enumerate() {
            finite(&format!("airframe.rotors[{i}].angle_deg"), r.angle_deg)?;
        }
        positive("airframe.motor_constant", self.motor_constant)?;
        non_negative("airframe.moment_constant_m", self.moment_constant_m)?;
        positive(
            "airframe.max_rot_velocity_rad_s",
            self.max_rot_velocity_rad_s,
        )?;
        positive("airframe.time_constant_up_s", self.time_constant_up_s)?;
        positive("airframe.time_constant_down_s", self.time_constant_down_s)?;
        non_negative(
            "airframe.rotor_drag_coefficient",
            self.rotor_drag_coefficient,
        )?;
        non_negative(
            "airframe.rolling_moment_coefficient",
            self.rolling_moment_coefficient,
        )?;
        non_negative("airframe.body_drag_coefficient", self.body_drag_coefficient)?;
        Ok(())
    }

    /// Position of rotor `i` in the body frame (FLU), m.
    pub fn rotor_position_flu(&self, i: usize) -> [f64; 3] {
        let a = self.rotors[i].angle_deg.to_radians();
        [
            self.arm_length_m * a.cos(),
            self.arm_length_m * a.sin(),
            self.rotor_height_m,
        ]
    }

    /// Maximum total thrust, N (all rotors at max speed).
    pub fn max_thrust_n(&self) -> f64 {
        self.rotors.len() as f64 * self.motor_constant * self.max_rot_velocity_rad_s.powi(2)
    }

    /// Rotor speed at which the rotors together carry the weight `mass * g`, rad/s.
    pub fn hover_rotor_speed(&self, gravity_m_s2: f64) -> f64 {
        (self.mass_kg * gravity_m_s2 / (self.rotors.len() as f64 * self.motor_constant)).sqrt()
    }
}

pub(crate) fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be finite, is {v}"),
        ))
    }
}

pub(crate) fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(field, format!("must be > 0, is {v}")))
    }
}

pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(field, format!("must be >= 0, is {v}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firefly_numbers_match_rotors() {
        let a = Airframe::firefly();
        a.validate().unwrap();
        // 6.003 N per rotor at 838 rad/s, 36.02 N in total.
        assert!((a.max_thrust_n() - 36.02).abs() < 0.01);
        // Hover needs about 543 rad/s per rotor at g = 9.8.
        assert!((a.hover_rotor_speed(9.8) - 543.3).abs() < 0.5);
        // Rotor point masses add ~2% to the body inertia.
        let base = [0.0347563, 0.0458929, 0.0977];
        for (i, (sim, body)) in a.inertia_kg_m2.iter().zip(base).enumerate() {
            let ratio = sim / body;
            assert!(ratio > 1.0 && ratio < 1.03, "axis {i}: {ratio}");
        }
    }

    #[test]
    fn invalid_fields_are_named() {
        let mut a = Airframe::firefly();
        a.mass_kg = 0.0;
        let e = a.validate().unwrap_err().to_string();
        assert!(e.contains("airframe.mass_kg"), "{e}");

        let mut a = Airframe::firefly();
        a.inertia_kg_m2[1] = -1.0;
        let e = a.validate().unwrap_err().to_string();
        assert!(e.contains("airframe.inertia_kg_m2.y"), "{e}");

        let mut a = Airframe::firefly();
        a.rotors.clear();
        let e = a.validate().unwrap_err().to_string();
        assert!(e.contains("airframe.rotors"), "{e}");

        let mut a = Airframe::firefly();
        a.motor_constant = f64::NAN;
        let e = a.validate().unwrap_err().to_string();
        assert!(
            e.contains("airframe.motor_constant") && e.contains("finite"),
            "{e}"
        );
    }
}
