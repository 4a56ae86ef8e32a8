//! The attitude side of the vehicle (PX4's mc_att_control, as far as this vehicle needs it): an
//! attitude setpoint (OFFBOARD's SET_ATTITUDE_TARGET, or the sticks in MANUAL and STABILIZED) as the
//! simulator's roll / pitch / yaw-rate / thrust command. It stores the offboard attitude setpoint,
//! the one it flies.

use gustpilot_sim::{AttitudeCommand, VehicleState};

use crate::link::setpoint::{
    AttitudeSetpoint, MAN_YAW_RATE_MAX, ManualInput, STICK_DEADBAND, manual_attitude_setpoint,
};
use crate::mc_pos_control::wrap_pi;

/// Heading P gain, 1/s, on top of RotorS's slow yaw-rate loop (critically damped near 0.13).
pub const YAW_P: f64 = 0.15;
/// The largest tilt the sticks command in MANUAL and STABILIZED, rad (PX4's MPC_MAN_TILT_MAX, 35 deg).
pub const MAN_TILT_MAX: f64 = 0.61;

/// The attitude controller: the last offboard attitude setpoint, and the rule that turns a setpoint
/// into a command.
#[derive(Debug, Clone, Default)]
pub struct AttitudeControl {
    offboard: Option<AttitudeSetpoint>,
}

impl AttitudeControl {
    /// A SET_ATTITUDE_TARGET arrived: the attitude setpoint OFFBOARD flies.
    pub fn set_offboard(&mut self, sp: AttitudeSetpoint) {
        self.offboard = Some(sp);
    }

    /// The last offboard attitude setpoint.
    pub fn offboard(&self) -> Option<AttitudeSetpoint> {
        self.offboard
    }

    /// OFFBOARD's command from the last attitude setpoint (none yet: the last command held).
    pub fn offboard_command(
        &self,
        s: &VehicleState,
        last: &AttitudeCommand,
        max_thrust_n: f64,
    ) -> AttitudeCommand {
        let sp = self.offboard.unwrap_or(AttitudeSetpoint {
            attitude_enu_flu: None,
            thrust: None,
            yaw_rate_flu: None,
        });
        attitude_command(&sp, s, last, max_thrust_n)
    }
}

/// MANUAL / STABILIZED: the sticks as an attitude command about the current NED heading `yaw_ned`.
pub fn manual_command(
    m: &ManualInput,
    yaw_ned: f64,
    s: &VehicleState,
    last: &AttitudeCommand,
    max_thrust_n: f64,
) -> AttitudeCommand {
    let sp = manual_attitude_setpoint(m, yaw_ned, MAN_TILT_MAX, MAN_YAW_RATE_MAX, STICK_DEADBAND);
    attitude_command(&sp, s, last, max_thrust_n)
}

/// An attitude setpoint as a command: what the setpoint leaves out (thrust, attitude) is `last`'s;
/// the heading error becomes a gentle yaw rate on top of the feed-forward one.
pub fn attitude_command(
    sp: &AttitudeSetpoint,
    s: &VehicleState,
    last: &AttitudeCommand,
    max_thrust_n: f64,
) -> AttitudeCommand {
    let thrust_n = sp.thrust.map_or(last.thrust_n, |t| t * max_thrust_n);
    let (roll, pitch, yaw_err) = match sp.attitude_enu_flu {
        Some(q) => {
            // Decompose q = Rz(psi) Rx(phi) Ry(theta), RotorS's convention for R_des.
            let r = q.to_rotation_matrix();
            let phi = r[(2, 1)].clamp(-1.0, 1.0).asin();
            let theta = (-r[(2, 0)]).atan2(r[(2, 2)]);
            let psi = (-r[(0, 1)]).atan2(r[(1, 1)]);
            let current = s.euler_rpy()[2];
            (phi, theta, Some(wrap_pi(psi - current)))
        }
        None => (last.roll_rad, last.pitch_rad, None),
    };
    // The RotorS yaw-rate loop is slow (J_z / k_w,z = 4 s): a gentle heading P keeps it from ringing.
    let yaw_rate = sp.yaw_rate_flu.unwrap_or(0.0) + yaw_err.map_or(0.0, |e| YAW_P * e);
    AttitudeCommand {
        roll_rad: roll,
        pitch_rad: pitch,
        yaw_rate_rad_s: yaw_rate.clamp(-2.0, 2.0),
        thrust_n,
    }
}
