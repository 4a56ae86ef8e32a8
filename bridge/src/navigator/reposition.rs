//! DO_REPOSITION: the point to hold, checked against the flight envelope.

use gustpilot_sim::VehicleState;
use mavlink::dialects::common::{MavResult, MavSeverity};
use nalgebra::Vector3;

use super::Navigator;
use crate::commander::ENVELOPE_RADIUS_M;
use crate::link::Out;
use crate::link::codec::LocalFrame;
use crate::link::setpoint::{Reposition, RepositionAltitude};
use crate::telemetry::StatusTexts;

impl Navigator {
    /// DO_REPOSITION (decoded by the codec; None: its coordinates were refused): the point (ENU)
    /// and yaw to hold; a coordinate left out is the current one; its ground speed is taken here.
    /// Refused (DENIED) while not flying (checked first), for refused coordinates, outside the
    /// flight envelope or below the ground. The caller switches to Hold and then calls
    /// [`Navigator::hold_at`].
    pub(crate) fn reposition(
        &mut self,
        cmd: Option<Reposition>,
        flying: bool,
        s: &VehicleState,
        frame: &LocalFrame,
        texts: &mut StatusTexts,
        out: &mut Vec<Out>,
    ) -> Result<(Vector3<f64>, Option<f64>), MavResult> {
        if !flying {
            texts.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: not flying",
                out,
            );
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        let Some(cmd) = cmd else {
            return Err(MavResult::MAV_RESULT_DENIED);
        };
        let target = self.reposition_point(&cmd, s.position_enu);
        if (target - frame.origin_enu).norm() >= ENVELOPE_RADIUS_M || target.z < frame.origin_enu.z
        {
            texts.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Reposition refused: outside the flight envelope",
                out,
            );
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        if let Some(v) = cmd.speed {
            self.cruise_speed = Some(v);
        }
        Ok((target, cmd.yaw))
    }

    /// Where a reposition from `here` goes (ENU): its coordinates, `here`'s where it has none.
    pub(super) fn reposition_point(&self, cmd: &Reposition, here: Vector3<f64>) -> Vector3<f64> {
        let mut target = here;
        if let Some([x, y]) = cmd.xy {
            target.x = x;
            target.y = y;
        }
        match cmd.altitude {
            Some(RepositionAltitude::AboveHome(h)) => target.z = self.home_enu.z + h,
            Some(RepositionAltitude::Enu(z)) => target.z = z,
            None => {}
        }
        target
    }
}
