//! AUTO.RTL: climb to RTL_RETURN_ALT above home (or stay higher), return over home, land there.

use super::{NavContext, Navigator};
use crate::mc_pos_control::{Target, Vertical, Yaw};

/// RTL phases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum RtlPhase {
    Climb,
    Return,
    Land,
}

impl Navigator {
    /// The RTL target of this tick; moves on through the phases.
    pub(super) fn rtl_target(
        &mut self,
        ctx: &NavContext<'_>,
        vmax: f64,
        land_speed: f64,
    ) -> Target {
        let s = ctx.state;
        let alt = self.home_enu.z + ctx.params.f64_or("RTL_RETURN_ALT", 10.0);
        let climb_to = alt.max(s.position_enu.z);
        let home_xy = [self.home_enu.x, self.home_enu.y];
        let d = (s.position_enu.xy() - self.home_enu.xy()).norm();
        match self.rtl {
            RtlPhase::Climb => {
                if s.position_enu.z >= alt - 0.3 || d < 1.0 {
                    self.rtl = RtlPhase::Return;
                    self.hold_enu.z = climb_to;
                }
                Target {
                    vertical: Vertical::Altitude(alt.max(self.hold_enu.z)),
                    ..self.hold_target(ctx.params)
                }
            }
            RtlPhase::Return => {
                if d < 0.5 {
                    self.rtl = RtlPhase::Land;
                }
                Target {
                    xy: home_xy,
                    vertical: Vertical::Altitude(self.hold_enu.z),
                    yaw: Yaw::Heading(self.hold_yaw),
                    max_speed_xy: vmax,
                    xy_velocity: None,
                }
            }
            RtlPhase::Land => Target {
                xy: home_xy,
                vertical: Vertical::Speed(-land_speed),
                yaw: Yaw::Heading(self.hold_yaw),
                max_speed_xy: vmax,
                xy_velocity: None,
            },
        }
    }
}
