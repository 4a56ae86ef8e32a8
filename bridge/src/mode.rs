//! PX4 flight modes, used by both sides: the vehicle's commander flies them and reports them in
//! HEARTBEAT, the client ([`crate::client::Client::set_px4_mode`]) asks for them. PX4's main / sub
//! mode numbers live in one function pair, [`FlightMode::encode`] and [`FlightMode::decode`].

/// PX4 flight modes the vehicle flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// MANUAL: the sticks (MANUAL_CONTROL or RC override) fly attitude and thrust, as STABILIZED.
    Manual,
    /// STABILIZED: the sticks fly attitude and thrust.
    Stabilized,
    /// ALTCTL: the sticks fly velocities as in POSCTL (centred: hold).
    Altitude,
    /// POSCTL: the sticks fly velocities; centred sticks, or no manual input, hold position.
    Position,
    /// AUTO.LOITER (Hold).
    Hold,
    /// AUTO.TAKEOFF.
    Takeoff,
    /// AUTO.MISSION.
    Mission,
    /// AUTO.RTL.
    Rtl,
    /// AUTO.LAND.
    Land,
    /// OFFBOARD.
    Offboard,
}

/// PX4's custom_mode, (main << 16) | (sub << 24), split into (main, sub).
pub fn split_custom_mode(custom_mode: u32) -> (u8, u8) {
    (
        ((custom_mode >> 16) & 0xff) as u8,
        ((custom_mode >> 24) & 0xff) as u8,
    )
}

impl FlightMode {
    /// Every mode.
    pub const ALL: [FlightMode; 10] = [
        FlightMode::Manual,
        FlightMode::Stabilized,
        FlightMode::Altitude,
        FlightMode::Position,
        FlightMode::Hold,
        FlightMode::Takeoff,
        FlightMode::Mission,
        FlightMode::Rtl,
        FlightMode::Land,
        FlightMode::Offboard,
    ];

    /// PX4's (main, sub) mode numbers (DO_SET_MODE's param2 and param3).
    pub fn encode(self) -> (u8, u8) {
        match self {
            FlightMode::Manual => (1, 0),
            FlightMode::Stabilized => (7, 0),
            FlightMode::Altitude => (2, 0),
            FlightMode::Position => (3, 0),
            FlightMode::Hold => (4, 3),
            FlightMode::Takeoff => (4, 2),
            FlightMode::Mission => (4, 4),
            FlightMode::Rtl => (4, 5),
            FlightMode::Land => (4, 6),
            FlightMode::Offboard => (6, 0),
        }
    }

    /// The mode for PX4's main and sub mode numbers, if the vehicle can fly it (AUTO with sub mode
    /// 0 is Hold, as PX4).
    pub fn decode(main: u8, sub: u8) -> Option<Self> {
        match (main, sub) {
            (1, _) => Some(FlightMode::Manual),
            (7, _) => Some(FlightMode::Stabilized),
            (2, _) => Some(FlightMode::Altitude),
            (3, _) => Some(FlightMode::Position),
            (4, 2) => Some(FlightMode::Takeoff),
            (4, 3) | (4, 0) => Some(FlightMode::Hold),
            (4, 4) => Some(FlightMode::Mission),
            (4, 5) => Some(FlightMode::Rtl),
            (4, 6) => Some(FlightMode::Land),
            (6, _) => Some(FlightMode::Offboard),
            _ => None,
        }
    }

    /// PX4's custom_mode (HEARTBEAT, SET_MODE): (main << 16) | (sub << 24).
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.encode();
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }

    /// The mode a HEARTBEAT's custom_mode reports, if the vehicle flies it.
    pub fn from_custom_mode(custom_mode: u32) -> Option<Self> {
        let (main, sub) = split_custom_mode(custom_mode);
        Self::decode(main, sub)
    }

    /// PX4's name for it.
    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Manual => "Manual",
            FlightMode::Stabilized => "Stabilized",
            FlightMode::Altitude => "Altitude",
            FlightMode::Position => "Position",
            FlightMode::Hold => "Hold",
            FlightMode::Takeoff => "Takeoff",
            FlightMode::Mission => "Mission",
            FlightMode::Rtl => "Return",
            FlightMode::Land => "Land",
            FlightMode::Offboard => "Offboard",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_and_decode_are_inverse() {
        for m in FlightMode::ALL {
            let (main, sub) = m.encode();
            assert_eq!(FlightMode::decode(main, sub), Some(m), "{m:?}");
            assert_eq!(FlightMode::from_custom_mode(m.custom_mode()), Some(m));
        }
    }

    #[test]
    fn px4_custom_modes() {
        assert_eq!(FlightMode::Offboard.custom_mode(), 0x60000);
        assert_eq!(FlightMode::Position.custom_mode(), 0x30000);
        assert_eq!(FlightMode::Hold.custom_mode(), 0x304_0000);
        assert_eq!(FlightMode::Mission.custom_mode(), 0x404_0000);
        assert_eq!(FlightMode::Takeoff.custom_mode(), 0x204_0000);
        assert_eq!(FlightMode::Land.custom_mode(), 0x604_0000);
        assert_eq!(FlightMode::Rtl.custom_mode(), 0x504_0000);
        assert_eq!(FlightMode::decode(4, 0), Some(FlightMode::Hold));
        assert_eq!(FlightMode::decode(5, 0), None); // ACRO
        assert_eq!(FlightMode::decode(4, 1), None); // AUTO.READY
    }
}
