//! The onboard position controller the autopilot flies HOLD, TAKEOFF, LAND, RTL and MISSION with: a
//! PX4-style cascade (position P -> velocity PI -> acceleration -> tilt and collective thrust), in ENU,
//! ending in the same roll / pitch / yaw-rate / thrust command an offboard controller sends.

use gustpilot_sim::{AttitudeCommand, VehicleState};
use nalgebra::Vector3;

/// Vertical behaviour of a target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vertical {
    /// Hold this altitude (ENU z, m).
    Altitude(f64),
    /// Climb (positive) or descend (negative) at this speed, m/s.
    Speed(f64),
}

/// The largest yaw-rate command, rad/s (PX4's MC_YAWRATE_MAX default, 200 deg/s).
pub const YAW_RATE_MAX: f64 = 3.49;

/// The heading part of a [`Target`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Yaw {
    /// No yaw rate: the heading stays as it drifts.
    Keep,
    /// Fly to this heading, rad (ENU), by a gentle P on the heading error.
    Heading(f64),
    /// Turn at this rate, rad/s (ENU, counter-clockwise positive; a deflected yaw stick, as PX4
    /// flies it in POSCTL / ALTCTL).
    Rate(f64),
}

/// What the controller flies to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Horizontal position, ENU, m.
    pub xy: [f64; 2],
    /// Vertical behaviour.
    pub vertical: Vertical,
    /// What the heading does.
    pub yaw: Yaw,
    /// Horizontal speed limit, m/s.
    pub max_speed_xy: f64,
    /// Fly this horizontal velocity (ENU, m/s, limited to `max_speed_xy`) instead of holding `xy`.
    pub xy_velocity: Option<[f64; 2]>,
}

/// Gains (PX4 defaults: MPC_XY_P, MPC_Z_P, MPC_XY_VEL_*_ACC, MPC_Z_VEL_*_ACC).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Position P, horizontal and vertical, 1/s.
    pub pos_p: [f64; 2],
    /// Velocity P, horizontal and vertical, 1/s.
    pub vel_p: [f64; 2],
    /// Velocity I, horizontal and vertical, 1/s^2.
    pub vel_i: [f64; 2],
    /// Maximum tilt, rad.
    pub max_tilt_rad: f64,
    /// Climb and descent speed limits, m/s.
    pub max_up: f64,
    /// Descent speed limit, m/s.
    pub max_down: f64,
    /// Heading P, 1/s (RotorS's yaw-rate loop has a 4 s time constant: keep this gentle).
    pub yaw_p: f64,
    /// Yaw-rate lead of [`Yaw::Rate`]: the command is `r + yaw_rate_p (r - omega_z)`.
    pub yaw_rate_p: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            pos_p: [0.95, 1.0],
            vel_p: [1.8, 4.0],
            vel_i: [0.4, 2.0],
            max_tilt_rad: 35f64.to_radians(),
            max_up: 3.0,
            max_down: 1.5,
            yaw_p: 0.15,
            yaw_rate_p: 3.0,
        }
    }
}

/// The controller state (the velocity integrator).
#[derive(Debug, Clone)]
pub struct PositionController {
    gains: Gains,
    mass_kg: f64,
    gravity: f64,
    max_thrust_n: f64,
    integral: Vector3<f64>,
}

impl PositionController {
    /// A controller for a vehicle of `mass_kg` with `max_thrust_n` of collective thrust.
    pub fn new(gains: Gains, mass_kg: f64, gravity: f64, max_thrust_n: f64) -> Self {
        Self {
            gains,
            mass_kg,
            gravity,
            max_thrust_n,
            integral: Vector3::zeros(),
        }
    }

    /// Forgets the integrator (on mode changes and resets).
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
    }

    /// One update, `dt_s` after the previous one.
    pub fn update(&mut self, s: &VehicleState, t: &Target, dt_s: f64) -> AttitudeCommand {
        let g = &self.gains;
        let p = s.position_enu;
        let v = s.velocity_enu;
        let mut vel_sp = match t.xy_velocity {
            Some(v) => Vector3::new(v[0], v[1], 0.0),
            None => Vector3::new(
                g.pos_p[0] * (t.xy[0] - p.x),
                g.pos_p[0] * (t.xy[1] - p.y),
                0.0,
            ),
        };
        let h = vel_sp.xy().norm();
        if h > t.max_speed_xy {
            vel_sp.x *= t.max_speed_xy / h;
            vel_sp.y *= t.max_speed_xy / h;
        }
        vel_sp.z = match t.vertical {
            Vertical::Altitude(z) => g.pos_p[1] * (z - p.z),
            Vertical::Speed(vz) => vz,
        }
        .clamp(-g.max_down, g.max_up);
        let err = vel_sp - v;
        let kp = Vector3::new(g.vel_p[0], g.vel_p[0], g.vel_p[1]);
        let ki = Vector3::new(g.vel_i[0], g.vel_i[0], g.vel_i[1]);
        if !s.on_ground {
            self.integral += err * dt_s;
            // Anti-windup: the integral alone may ask for at most 3 m/s^2.
            for (i, k) in ki.iter().enumerate() {
                let lim = 3.0 / k;
                self.integral[i] = self.integral[i].clamp(-lim, lim);
            }
        }
        let acc = err.component_mul(&kp) + self.integral.component_mul(&ki);
        let mut f = (acc + Vector3::new(0.0, 0.0, self.gravity)) * self.mass_kg;
        f.z = f.z.max(0.1 * self.mass_kg * self.gravity);
        // Limit the tilt, keeping the vertical component.
        let max_h = f.z * g.max_tilt_rad.tan();
        let fh = f.xy().norm();
        if fh > max_h {
            f.x *= max_h / fh;
            f.y *= max_h / fh;
        }
        let thrust = f.norm().min(0.9 * self.max_thrust_n);
        // Roll and pitch in RotorS's R_des = Rz(yaw) Rx(roll) Ry(pitch), about the current heading.
        let yaw = s.euler_rpy()[2];
        let (sy, cy) = yaw.sin_cos();
        let z = f / f.norm();
        let a = cy * z.x + sy * z.y; // along the heading
        let b = -sy * z.x + cy * z.y; // to the left
        let pitch = a.clamp(-1.0, 1.0).asin();
        let roll = (-b).atan2(z.z);
        let yaw_rate = match t.yaw {
            Yaw::Heading(y) => (g.yaw_p * wrap_pi(y - yaw)).clamp(-1.0, 1.0),
            // RotorS's yaw-rate loop lags and settles short of its command: lead it by the rate
            // error (the body z rate of the level vehicle), so the vehicle turns at the rate asked.
            Yaw::Rate(r) => {
                (r + g.yaw_rate_p * (r - s.omega_flu.z)).clamp(-YAW_RATE_MAX, YAW_RATE_MAX)
            }
            Yaw::Keep => 0.0,
        };
        AttitudeCommand {
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rate_rad_s: yaw_rate,
            thrust_n: thrust,
        }
    }
}

/// An angle wrapped into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let mut x = a.rem_euclid(std::f64::consts::TAU);
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use gustpilot_sim::{Command, InitialState, Sim, SimConfig, SimModel};
    use std::sync::Arc;

    const MASS: f64 = 1.5;
    const G: f64 = 9.81;
    const MAX_THRUST: f64 = 40.0;

    fn controller() -> PositionController {
        PositionController::new(Gains::default(), MASS, G, MAX_THRUST)
    }

    /// A vehicle at `p` (ENU) moving at `v`, level, heading `yaw` (ENU).
    fn at(p: [f64; 3], v: [f64; 3], yaw: f64) -> VehicleState {
        VehicleState {
            time_s: 0.0,
            position_enu: Vector3::from(p),
            velocity_enu: Vector3::from(v),
            attitude: nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            omega_flu: Vector3::zeros(),
            rotor_speed_rad_s: [0.0; 8],
            rotor_command_rad_s: [0.0; 8],
            n_rotors: 6,
            wind_velocity_enu: Vector3::zeros(),
            wind_force_enu: Vector3::zeros(),
            on_ground: false,
            crashed: false,
        }
    }

    fn hold(xy: [f64; 2], z: f64) -> Target {
        Target {
            xy,
            vertical: Vertical::Altitude(z),
            yaw: Yaw::Keep,
            max_speed_xy: 5.0,
            xy_velocity: None,
        }
    }

    #[test]
    fn at_the_target_at_rest_it_hovers_level() {
        let mut pc = controller();
        let c = pc.update(
            &at([1.0, 2.0, 3.0], [0.0; 3], 0.3),
            &hold([1.0, 2.0], 3.0),
            0.01,
        );
        assert!((c.thrust_n - MASS * G).abs() < 1e-9, "{c:?}");
        assert!(
            c.roll_rad.abs() < 1e-12 && c.pitch_rad.abs() < 1e-12,
            "{c:?}"
        );
        assert_eq!(c.yaw_rate_rad_s, 0.0);
    }

    #[test]
    fn a_target_ahead_pitches_forward_and_one_to_the_left_rolls_towards_it() {
        let mut pc = controller();
        // Heading east (ENU yaw 0): east is ahead, north is to the left.
        let ahead = pc.update(&at([0.0; 3], [0.0; 3], 0.0), &hold([3.0, 0.0], 0.0), 0.01);
        assert!(
            ahead.pitch_rad > 0.05 && ahead.roll_rad.abs() < 1e-9,
            "{ahead:?}"
        );
        pc.reset();
        let left = pc.update(&at([0.0; 3], [0.0; 3], 0.0), &hold([0.0, 3.0], 0.0), 0.01);
        assert!(
            left.roll_rad < -0.05 && left.pitch_rad.abs() < 1e-9,
            "{left:?}"
        );
    }

    #[test]
    fn the_speed_and_tilt_limits_hold_far_from_the_target() {
        let s = at([0.0; 3], [0.0; 3], 0.0);
        let near = controller().update(&s, &hold([1000.0, 0.0], 0.0), 0.01);
        let far = controller().update(&s, &hold([2000.0, 0.0], 0.0), 0.01);
        // Both ask for the speed limit: the same command.
        assert!(
            (near.pitch_rad - far.pitch_rad).abs() < 1e-9,
            "{near:?} {far:?}"
        );
        assert!(
            (near.thrust_n - far.thrust_n).abs() < 1e-9,
            "{near:?} {far:?}"
        );
        assert!(
            far.pitch_rad <= Gains::default().max_tilt_rad + 1e-9,
            "{far:?}"
        );
    }

    #[test]
    fn a_climb_speed_asks_for_more_than_hover_thrust_and_the_thrust_is_capped() {
        let s = at([0.0; 3], [0.0; 3], 0.0);
        let climb = Target {
            vertical: Vertical::Speed(3.0),
            ..hold([0.0, 0.0], 0.0)
        };
        let c = controller().update(&s, &climb, 0.01);
        assert!(c.thrust_n > MASS * G, "{c:?}");
        let mut heavy = PositionController::new(Gains::default(), 10.0, G, MAX_THRUST);
        let c = heavy.update(&s, &climb, 0.01);
        assert!((c.thrust_n - 0.9 * MAX_THRUST).abs() < 1e-9, "{c:?}");
    }

    #[test]
    fn the_integrator_runs_in_the_air_only_and_reset_forgets_it() {
        let t = hold([0.0, 0.0], 1.0);
        let mut ground = at([0.0; 3], [0.0; 3], 0.0);
        ground.on_ground = true;
        let mut pc = controller();
        let first = pc.update(&ground, &t, 0.01);
        for _ in 0..100 {
            pc.update(&ground, &t, 0.01);
        }
        assert_eq!(
            pc.update(&ground, &t, 0.01),
            first,
            "no windup on the ground"
        );
        let air = at([0.0; 3], [0.0; 3], 0.0);
        let fresh = controller().update(&air, &t, 0.01);
        for _ in 0..100 {
            pc.update(&air, &t, 0.01);
        }
        assert!(pc.update(&air, &t, 0.01).thrust_n > fresh.thrust_n);
        pc.reset();
        assert_eq!(pc.update(&air, &t, 0.01), fresh);
    }

    #[test]
    fn the_heading_is_flown_by_a_limited_yaw_rate() {
        let s = at([0.0; 3], [0.0; 3], 0.0);
        let t = Target {
            yaw: Yaw::Heading(1.0),
            ..hold([0.0, 0.0], 0.0)
        };
        let c = controller().update(&s, &t, 0.01);
        assert!((c.yaw_rate_rad_s - 0.15).abs() < 1e-12, "{c:?}");
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn flies_to_a_point_and_holds_it() {
        let cfg = SimConfig::default();
        let model = Arc::new(SimModel::new(&cfg).unwrap());
        let mut sim = Sim::new(model, &InitialState::default(), 0).unwrap();
        let af = &cfg.airframe;
        let mut pc = PositionController::new(
            Gains::default(),
            af.mass_kg,
            cfg.gravity_m_s2,
            af.max_thrust_n(),
        );
        let target = Target {
            xy: [10.0, -5.0],
            vertical: Vertical::Altitude(8.0),
            yaw: Yaw::Heading(1.0),
            max_speed_xy: 5.0,
            xy_velocity: None,
        };
        // 40 s: the RotorS yaw-rate loop needs about 30 s to settle a 1 rad heading change.
        for _ in 0..4000 {
            let cmd = pc.update(sim.state(), &target, 0.01);
            sim.step_tick(&Command::Attitude(cmd)).unwrap();
        }
        let s = sim.state();
        let err = (s.position_enu - Vector3::new(10.0, -5.0, 8.0)).norm();
        assert!(err < 0.1, "position error {err} at {:?}", s.position_enu);
        assert!(wrap_pi(s.euler_rpy()[2] - 1.0).abs() < 0.05);
    }
}
