//! The land detector: whether an armed vehicle on the ground disarms (PX4's COM_DISARM_LAND and
//! COM_DISARM_PRFLT).

use super::{Commander, Limits, PREFLIGHT_DISARM_S};
use crate::mode::FlightMode;

impl Commander {
    /// The land detector, once per controller tick after the simulator stepped: whether the armed
    /// vehicle disarms now. After a flight (in OFFBOARD only while position or velocity setpoints
    /// fly it: with attitude setpoints the client's controller decides), when it has
    /// been on the ground for COM_DISARM_LAND; armed on the ground and never airborne, after
    /// [`PREFLIGHT_DISARM_S`] in Hold, Position, Altitude or Land. (The caller disarms.)
    pub fn land_detector(&mut self, now_s: f64, on_ground: bool, limits: &Limits) -> bool {
        if !on_ground {
            self.was_airborne = true;
            self.landed_since_s = None;
            return false;
        }
        if !self.armed {
            return false;
        }
        let since = *self.landed_since_s.get_or_insert(now_s);
        let landed_for = now_s - since;
        let after_flight =
            self.was_airborne && (self.mode != FlightMode::Offboard || self.offboard_position);
        let preflight_idle = !self.was_airborne
            && matches!(
                self.mode,
                FlightMode::Hold | FlightMode::Position | FlightMode::Altitude | FlightMode::Land
            )
            && now_s - self.armed_since_s > PREFLIGHT_DISARM_S;
        (after_flight && landed_for >= limits.disarm_land_s) || preflight_idle
    }
}
