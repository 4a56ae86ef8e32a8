//! Which parameter slots a command uses, as PX4 checks them (its MAVLink parameter validation): a
//! mission item or a command that sets a slot its command does not use is refused, with
//! `MAV_MISSION_INVALID_PARAMn` for a mission item and `MAV_RESULT_DENIED` for a command. A slot is
//! set when it holds a number other than 0 (NaN is "unset", as is INT32_MAX in x / y of an INT item).

use mavlink::dialects::common::{MavCmd, MavMissionResult};

/// The slots `cmd` uses: bits 0-3 params 1-4, bits 4-6 params 5-7 (x, y, z). `None`: a command
/// whose slots are not checked.
pub fn used_slots(cmd: MavCmd) -> Option<u8> {
    const POSITION: u8 = 0x70;
    Some(match cmd {
        // hold time, acceptance radius, yaw (the pass radius, param3, is a fixed-wing slot)
        MavCmd::MAV_CMD_NAV_WAYPOINT => 0x0B | POSITION,
        // yaw (param1, the pitch, is a fixed-wing slot)
        MavCmd::MAV_CMD_NAV_TAKEOFF => 0x08 | POSITION,
        // abort altitude, precision-land mode, yaw
        MavCmd::MAV_CMD_NAV_LAND => 0x0B | POSITION,
        // none of params 1-4 (PX4 leaves x, y, z of its items alone)
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => POSITION,
        // radius, yaw
        MavCmd::MAV_CMD_NAV_LOITER_UNLIM => 0x0C | POSITION,
        // delay (s), hour, minute, second
        MavCmd::MAV_CMD_NAV_DELAY => 0x0F,
        // speed type, speed, throttle, relative
        MavCmd::MAV_CMD_DO_CHANGE_SPEED => 0x0F,
        MavCmd::MAV_CMD_DO_LAND_START => POSITION,
        // arm, force (21196)
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => 0x03,
        _ => return None,
    })
}

fn is_set(value: f32) -> bool {
    !value.is_nan() && value != 0.0
}

/// The first slot (0-based, 0..7) that `cmd` does not use but `params` sets.
pub fn unused_slot_set(cmd: MavCmd, params: &[f32; 7]) -> Option<usize> {
    let used = used_slots(cmd)?;
    (0..7).find(|&i| used & (1 << i) == 0 && is_set(params[i]))
}

/// A mission item's slots as the seven values [`unused_slot_set`] reads: x and y of 0 or INT32_MAX
/// are unset.
pub fn item_slots(p: [f32; 4], x: i32, y: i32, z: f32) -> [f32; 7] {
    let xy = |v: i32| if v == i32::MAX { 0.0 } else { v as f32 };
    [p[0], p[1], p[2], p[3], xy(x), xy(y), z]
}

/// The MISSION_ACK result naming slot `i` (0-based).
pub fn invalid_param(i: usize) -> MavMissionResult {
    match i {
        0 => MavMissionResult::MAV_MISSION_INVALID_PARAM1,
        1 => MavMissionResult::MAV_MISSION_INVALID_PARAM2,
        2 => MavMissionResult::MAV_MISSION_INVALID_PARAM3,
        3 => MavMissionResult::MAV_MISSION_INVALID_PARAM4,
        4 => MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
        5 => MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y,
        _ => MavMissionResult::MAV_MISSION_INVALID_PARAM7,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAN: f32 = f32::NAN;

    #[test]
    fn px4s_validation_cases() {
        // NAV_WAYPOINT: hold 0, radius 2, pass radius NaN: fine; pass radius 1: param3.
        let wp = item_slots([0.0, 2.0, NAN, NAN], 473_977_420, 85_456_060, 50.0);
        assert_eq!(unused_slot_set(MavCmd::MAV_CMD_NAV_WAYPOINT, &wp), None);
        let wp = item_slots([0.0, 2.0, 1.0, NAN], 473_977_420, 85_456_060, 50.0);
        assert_eq!(unused_slot_set(MavCmd::MAV_CMD_NAV_WAYPOINT, &wp), Some(2));
        // NAV_RETURN_TO_LAUNCH uses nothing: param1 1 is refused, all NaN accepted.
        let rtl = item_slots([1.0, NAN, NAN, NAN], 0, 0, 0.0);
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, &rtl),
            Some(0)
        );
        let rtl = item_slots([NAN; 4], 473_977_420, 85_456_060, 50.0);
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, &rtl),
            None
        );
        // NAV_DELAY: x = 42 is param5; zero x, y, z are unset.
        let delay = item_slots([10.0, NAN, NAN, NAN], 42, 0, 0.0);
        assert_eq!(unused_slot_set(MavCmd::MAV_CMD_NAV_DELAY, &delay), Some(4));
        assert_eq!(
            invalid_param(4),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
        let delay = item_slots([10.0, NAN, NAN, NAN], 0, 0, 0.0);
        assert_eq!(unused_slot_set(MavCmd::MAV_CMD_NAV_DELAY, &delay), None);
        // NAV_TAKEOFF: param2 is not a multicopter slot.
        let to = item_slots([NAN, 5.0, NAN, NAN], 473_977_420, 85_456_060, 50.0);
        assert_eq!(unused_slot_set(MavCmd::MAV_CMD_NAV_TAKEOFF, &to), Some(1));
        // INT32_MAX in x / y is unset.
        let rtl = item_slots([NAN; 4], i32::MAX, i32::MAX, 0.0);
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, &rtl),
            None
        );
    }

    #[test]
    fn commands_are_checked_on_all_seven_slots() {
        let arm = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, &arm),
            Some(2)
        );
        let arm = [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, &arm),
            None
        );
        let rtl = [0.0; 7];
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, &rtl),
            None
        );
        // A command whose slots are not checked.
        assert_eq!(
            unused_slot_set(MavCmd::MAV_CMD_DO_REPOSITION, &[1.0; 7]),
            None
        );
    }
}
