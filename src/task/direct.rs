//! What the `direct` controller sees (its actor's observation) and what only its critic sees (the
//! privileged state), both scaled by hand to O(1) so that no running statistics are needed: the
//! policy file's standardisation is the identity.
//!
//! The observation does not depend on where the mission is: no absolute position, the target error
//! in the heading frame clipped to [`ERROR_CLIP_M`], the altitude only as its margins to the band's
//! edges (the task's failure rule), clipped to [`MARGIN_CLIP_M`].
//!
//! The heading frame: world ENU turned by the yaw `psi` about z (x forward along the heading, y to
//! its left, z up), [`to_heading`].

use super::{RewardConfig, VehicleObs};

/// Length of the `direct` observation.
pub const DIRECT_OBS: usize = 16;
/// Length of the privileged state (critic only).
pub const DIRECT_PRIVILEGED: usize = 10;
/// The target error is clipped to +-this per axis, m.
pub const ERROR_CLIP_M: f64 = 5.0;
/// The altitude margins are clipped to [0, this], m.
pub const MARGIN_CLIP_M: f64 = 5.0;
/// Velocities are divided by this, m/s.
const VEL_SCALE: f64 = 3.0;

/// A world ENU vector in the heading frame of yaw `psi` (rad, ENU).
pub fn to_heading(v: [f64; 3], psi: f64) -> [f64; 3] {
    let (s, c) = psi.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

/// The `direct` observation (16 values), in this order:
///
/// | index | field | unit, frame |
/// |---|---|---|
/// | 0..3 | last action: roll, pitch, thrust | the unit box `[-1, 1]` of the action's limits |
/// | 3..5 | roll, pitch | rad |
/// | 5..8 | velocity / 3 | m/s, heading frame |
/// | 8..11 | angular velocity | rad/s, body FLU |
/// | 11..14 | `e = pos - target`, each axis clipped to +-5, / 5 | m, heading frame |
/// | 14 | altitude above the band's floor, clipped to [0, 5], / 5 | m |
/// | 15 | altitude below the band's ceiling, clipped to [0, 5], / 5 | m |
///
/// `target`: mission frame, m; `band`: the reward's altitude band.
pub fn direct_observation(
    last_unit_action: [f64; 3],
    s: &VehicleObs,
    target: [f64; 3],
    band: &RewardConfig,
) -> [f64; DIRECT_OBS] {
    let psi = s.euler[2];
    let v = to_heading(s.vel, psi);
    let e = to_heading(
        [
            s.pos[0] - target[0],
            s.pos[1] - target[1],
            s.pos[2] - target[2],
        ],
        psi,
    );
    let z = s.pos[2];
    let mut o = [0.0; DIRECT_OBS];
    o[0..3].copy_from_slice(&last_unit_action);
    o[3] = s.euler[0];
    o[4] = s.euler[1];
    for i in 0..3 {
        o[5 + i] = v[i] / VEL_SCALE;
        o[8 + i] = s.omega[i];
        o[11 + i] = e[i].clamp(-ERROR_CLIP_M, ERROR_CLIP_M) / ERROR_CLIP_M;
    }
    o[14] = (z - band.min_altitude_m).clamp(0.0, MARGIN_CLIP_M) / MARGIN_CLIP_M;
    o[15] = (band.max_altitude_m - z).clamp(0.0, MARGIN_CLIP_M) / MARGIN_CLIP_M;
    o
}

/// Names of the `direct` observation's fields, in order.
pub fn direct_field_names() -> [&'static str; DIRECT_OBS] {
    [
        "last_roll",
        "last_pitch",
        "last_thrust",
        "roll",
        "pitch",
        "vel_fwd",
        "vel_left",
        "vel_up",
        "omega_x",
        "omega_y",
        "omega_z",
        "e_fwd",
        "e_left",
        "e_up",
        "floor_margin",
        "ceiling_margin",
    ]
}

/// The privileged state the `direct` critic sees besides the actor's observation (10 values):
/// the wind velocity at the vehicle / 10 (m/s, heading frame), the wind force on it / 5 (N,
/// heading frame), the unclipped target error / 20 (m, heading frame) and the altitude / 10 (m).
/// The actor never sees it.
pub fn privileged_state(
    s: &VehicleObs,
    target: [f64; 3],
    wind_velocity: [f64; 3],
    wind_force: [f64; 3],
) -> [f64; DIRECT_PRIVILEGED] {
    let psi = s.euler[2];
    let w = to_heading(wind_velocity, psi);
    let f = to_heading(wind_force, psi);
    let e = to_heading(
        [
            s.pos[0] - target[0],
            s.pos[1] - target[1],
            s.pos[2] - target[2],
        ],
        psi,
    );
    let mut p = [0.0; DIRECT_PRIVILEGED];
    for i in 0..3 {
        p[i] = w[i] / 10.0;
        p[3 + i] = f[i] / 5.0;
        p[6 + i] = e[i] / 20.0;
    }
    p[9] = s.pos[2] / 10.0;
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_heading_frame_turns_with_the_yaw() {
        let v = to_heading([1.0, 0.0, 2.0], std::f64::consts::FRAC_PI_2);
        assert!(v[0].abs() < 1e-12 && (v[1] + 1.0).abs() < 1e-12 && v[2] == 2.0);
    }

    #[test]
    fn the_observation_does_not_depend_on_where_the_mission_is() {
        let band = RewardConfig::default();
        let s = VehicleObs {
            pos: [3.0, -4.0, 6.0],
            vel: [1.0, 2.0, -0.5],
            euler: [0.1, -0.2, 0.7],
            omega: [0.3, 0.0, -0.1],
        };
        let target = [30.0, 10.0, 9.0];
        let a = direct_observation([0.1, 0.2, -0.3], &s, target, &band);
        let shift = [100.0, -250.0, 0.0];
        let moved = VehicleObs {
            pos: [s.pos[0] + shift[0], s.pos[1] + shift[1], s.pos[2]],
            ..s
        };
        let b = direct_observation(
            [0.1, 0.2, -0.3],
            &moved,
            [target[0] + shift[0], target[1] + shift[1], target[2]],
            &band,
        );
        assert_eq!(a, b);
        // A far target looks like one at the clip distance.
        let far = direct_observation([0.0; 3], &s, [300.0, 10.0, 9.0], &band);
        let e = to_heading([3.0 - 300.0, -14.0, -3.0], 0.7);
        assert!((far[11] - (e[0] / 5.0).clamp(-1.0, 1.0)).abs() < 1e-12);
        assert!(far[11..14].iter().all(|v| v.abs() <= 1.0));
        // The margins: 5.75 m above the floor (clipped to 5), 14 m below the ceiling (clipped).
        assert_eq!((a[14], a[15]), (1.0, 1.0));
        let low = VehicleObs {
            pos: [0.0, 0.0, 1.25],
            ..s
        };
        let o = direct_observation([0.0; 3], &low, target, &band);
        assert!((o[14] - 0.2).abs() < 1e-12, "{}", o[14]);
    }

    #[test]
    fn the_privileged_state_carries_the_wind() {
        let s = VehicleObs {
            pos: [0.0, 0.0, 5.0],
            ..Default::default()
        };
        let p = privileged_state(&s, [20.0, 0.0, 5.0], [5.0, 0.0, 0.0], [0.0, 2.5, 0.0]);
        assert_eq!(&p[0..6], &[0.5, 0.0, 0.0, 0.0, 0.5, 0.0]);
        assert_eq!(p[6], -1.0);
        assert_eq!(p[9], 0.5);
    }
}
