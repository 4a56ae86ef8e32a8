//! POSCTL / ALTCTL: the sticks as velocity targets.

use super::{NavContext, Navigator};
use crate::link::setpoint::{MAN_YAW_RATE_MAX, ManualInput, STICK_DEADBAND};
use crate::mc_pos_control::{Target, Vertical, Yaw};

impl Navigator {
    /// POSCTL / ALTCTL: sticks fly velocities (forward/right up to MPC_VEL_MANUAL, climb and
    /// descent up to 3 / 1.5 m/s, a yaw rate up to [`MAN_YAW_RATE_MAX`] at full deflection, flown as
    /// a rate as PX4 does); centred sticks (or no input) hold position, and a released yaw stick holds
    /// the heading, captured where they were released.
    pub(super) fn manual_position_target(
        &mut self,
        ctx: &NavContext<'_>,
        manual: Option<ManualInput>,
    ) -> Target {
        let Some(m) = manual else {
            self.sticks_centred = true;
            return self.hold_target(ctx.params);
        };
        let s = ctx.state;
        let dz = |v: f64| if v.abs() < STICK_DEADBAND { 0.0 } else { v };
        let (fwd, right, up, yaw) = (
            dz(m.pitch),
            dz(m.roll),
            dz(2.0 * m.throttle - 1.0),
            dz(m.yaw),
        );
        let centred = fwd == 0.0 && right == 0.0 && up == 0.0 && yaw == 0.0;
        if centred {
            if !self.sticks_centred {
                self.capture_hold(s);
            }
            self.sticks_centred = true;
            return self.hold_target(ctx.params);
        }
        self.sticks_centred = false;
        let heading = s.euler_rpy()[2];
        let v = self.manual_speed(ctx.params);
        // Body forward / right in ENU about the heading (ENU yaw from east, counter-clockwise).
        let (sh, ch) = heading.sin_cos();
        let vel = [v * (fwd * ch + right * sh), v * (fwd * sh - right * ch)];
        let yaw_target = if yaw == 0.0 {
            Yaw::Heading(self.hold_yaw)
        } else {
            self.hold_yaw = heading;
            Yaw::Rate(-yaw * MAN_YAW_RATE_MAX)
        };
        self.hold_enu.x = s.position_enu.x;
        self.hold_enu.y = s.position_enu.y;
        if up != 0.0 {
            self.hold_enu.z = s.position_enu.z;
        }
        let vertical = if up == 0.0 {
            Vertical::Altitude(self.hold_enu.z)
        } else if up > 0.0 {
            Vertical::Speed(up * 3.0)
        } else {
            Vertical::Speed(up * 1.5)
        };
        Target {
            xy: [s.position_enu.x, s.position_enu.y],
            vertical,
            yaw: yaw_target,
            max_speed_xy: v,
            xy_velocity: (fwd != 0.0 || right != 0.0).then_some(vel),
        }
    }
}
