//! Frames: the simulator lives in ENU (world: x east, y north, z up) and FLU (body: x forward, y left,
//! z up), like RotorS and ROS. MAVLink uses NED (world) and FRD (body).
//!
//! These are the only functions that cross between the two conventions; the MAVLink codec is their one
//! caller, so every other part of the project stays in ENU/FLU.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A world vector from ENU to NED coordinates (swap x/y, negate z). Its own inverse.
#[inline]
pub fn enu_to_ned(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A world vector from NED to ENU coordinates. The same map as [`enu_to_ned`].
#[inline]
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    enu_to_ned(v)
}

/// A body vector from FLU to FRD coordinates (negate y and z). Its own inverse.
#[inline]
pub fn flu_to_frd(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A body vector from FRD to FLU coordinates. The same map as [`flu_to_frd`].
#[inline]
pub fn frd_to_flu(v: &Vector3<f64>) -> Vector3<f64> {
    flu_to_frd(v)
}

/// Rotation taking ENU coordinates to NED coordinates: 180 degrees about (1, 1, 0)/sqrt(2).
fn q_enu_to_ned() -> UnitQuaternion<f64> {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, h, h, 0.0))
}

/// Rotation taking FRD coordinates to FLU coordinates: 180 degrees about x.
fn q_frd_to_flu() -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0))
}

/// Attitude "body FLU -> world ENU" to the MAVLink attitude "body FRD -> world NED"
/// (the rotation that MAVLink's ATTITUDE_QUATERNION and SET_ATTITUDE_TARGET carry).
pub fn attitude_enu_flu_to_ned_frd(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    q_enu_to_ned() * q_enu_flu * q_frd_to_flu()
}

/// The MAVLink attitude "body FRD -> world NED" to "body FLU -> world ENU".
pub fn attitude_ned_frd_to_enu_flu(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    // Both fixed rotations are 180-degree turns, hence their own inverses.
    q_enu_to_ned() * q_ned_frd * q_frd_to_flu()
}

/// Roll, pitch, yaw (radians, the Z-Y-X Tait-Bryan angles) of an attitude in its own frames.
/// In ENU/FLU a positive pitch puts the nose down; in NED/FRD a positive pitch puts it up.
pub fn euler_rpy(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [r, p, y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn vectors_swap_and_flip() {
        let up_east = Vector3::new(1.0, 2.0, 3.0); // 1 east, 2 north, 3 up
        let ned = enu_to_ned(&up_east);
        assert_eq!(ned, Vector3::new(2.0, 1.0, -3.0)); // climbing makes NED z more negative
        assert_eq!(ned_to_enu(&ned), up_east);
        let flu = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(flu_to_frd(&flu), Vector3::new(1.0, -2.0, -3.0));
        assert_eq!(frd_to_flu(&flu_to_frd(&flu)), flu);
    }

    #[test]
    fn level_east_facing_is_ned_yaw_90() {
        let q = UnitQuaternion::identity(); // nose east in ENU
        let [r, p, y] = euler_rpy(&attitude_enu_flu_to_ned_frd(&q));
        assert!(
            close(r, 0.0) && close(p, 0.0) && close(y, FRAC_PI_2),
            "{r} {p} {y}"
        );
    }

    #[test]
    fn pitch_and_yaw_signs_flip_roll_keeps() {
        // ENU yaw psi -> NED yaw pi/2 - psi; FLU pitch -> -FRD pitch; roll unchanged.
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let [r, p, y] = euler_rpy(&attitude_enu_flu_to_ned_frd(&q));
        assert!(close(r, 0.1), "roll {r}");
        assert!(close(p, -0.2), "pitch {p}");
        assert!(close(y, FRAC_PI_2 - 0.3), "yaw {y}");
    }

    #[test]
    fn attitude_maps_vectors_consistently() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.4, 1.1);
        let v_flu = Vector3::new(0.5, -1.0, 2.0);
        let v_enu = q * v_flu;
        let q_ned = attitude_enu_flu_to_ned_frd(&q);
        let v_ned = q_ned * flu_to_frd(&v_flu);
        assert!((v_ned - enu_to_ned(&v_enu)).norm() < 1e-12);
        let back = attitude_ned_frd_to_enu_flu(&q_ned);
        assert!(back.angle_to(&q) < 1e-12);
    }

    #[test]
    fn nose_down_flu_is_nose_down_frd() {
        // Positive FLU pitch tilts thrust towards +x (forward): nose down. In FRD that is negative pitch.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.2, 0.0);
        let thrust_dir_enu = q * Vector3::z();
        assert!(thrust_dir_enu.x > 0.0);
        let [_, p, _] = euler_rpy(&attitude_enu_flu_to_ned_frd(&q));
        assert!(p < 0.0);
    }
}
