//! Mission items: which commands and frames the vehicle stores, the checks an uploaded item meets,
//! the legacy MISSION_ITEM conversion, and where a stored item flies to in the local frame.

// Deprecated frames (GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT) that clients still send.
#![allow(deprecated)]

use mavlink::dialects::common::{
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult,
};
use nalgebra::Vector3;

use crate::link::codec::LocalFrame;

fn is_supported_command(cmd: MavCmd) -> bool {
    matches!(
        cmd,
        MavCmd::MAV_CMD_NAV_WAYPOINT
            | MavCmd::MAV_CMD_NAV_TAKEOFF
            | MavCmd::MAV_CMD_NAV_LAND
            | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MavCmd::MAV_CMD_NAV_LOITER_UNLIM
            | MavCmd::MAV_CMD_DO_CHANGE_SPEED
            | MavCmd::MAV_CMD_DO_LAND_START
            | MavCmd::MAV_CMD_NAV_DELAY
            | MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
    )
}

/// Commands whose x, y, z are a position (the fence's included: a legacy MISSION_ITEM's
/// coordinates must convert for them too).
fn has_position(cmd: MavCmd) -> bool {
    matches!(
        cmd,
        MavCmd::MAV_CMD_NAV_WAYPOINT
            | MavCmd::MAV_CMD_NAV_TAKEOFF
            | MavCmd::MAV_CMD_NAV_LAND
            | MavCmd::MAV_CMD_NAV_LOITER_UNLIM
            | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    )
}

fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

fn is_supported_frame(frame: MavFrame) -> bool {
    is_global(frame) || frame == MavFrame::MAV_FRAME_MISSION
}

/// Why an item cannot be stored, as the MISSION_ACK result; `None` when it can.
pub(super) fn check_item(item: &MISSION_ITEM_INT_DATA) -> Option<MavMissionResult> {
    if !is_supported_command(item.command) {
        return Some(MavMissionResult::MAV_MISSION_UNSUPPORTED);
    }
    if !is_supported_frame(item.frame) {
        return Some(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME);
    }
    let slots = super::slots::item_slots(
        [item.param1, item.param2, item.param3, item.param4],
        item.x,
        item.y,
        item.z,
    );
    if let Some(i) = super::slots::unused_slot_set(item.command, &slots) {
        return Some(super::slots::invalid_param(i));
    }
    if has_position(item.command) && is_global(item.frame) {
        if item.x.unsigned_abs() > 900_000_000 {
            return Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
        }
        if item.y.unsigned_abs() > 1_800_000_000 {
            return Some(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
        }
        if !item.z.is_finite() {
            return Some(MavMissionResult::MAV_MISSION_INVALID_PARAM7);
        }
    }
    None
}

/// A legacy MISSION_ITEM as MISSION_ITEM_INT: latitude and longitude (global frames) to degrees *
/// 1e7, other x and y rounded. The second value is the MISSION_ACK result for coordinates that
/// do not convert (non-finite or out of range) in an item that needs them.
pub(super) fn from_legacy(
    d: &MISSION_ITEM_DATA,
) -> (MISSION_ITEM_INT_DATA, Option<MavMissionResult>) {
    let scale = if is_global(d.frame) { 1e7 } else { 1.0 };
    let convert = |v: f32, limit: f64| -> Option<i32> {
        let s = (f64::from(v) * scale).round();
        (s.is_finite() && s.abs() <= limit).then_some(s as i32)
    };
    let lim = |deg: f64| {
        if is_global(d.frame) {
            deg * 1e7
        } else {
            f64::from(i32::MAX)
        }
    };
    let x = convert(d.x, lim(90.0));
    let y = convert(d.y, lim(180.0));
    let needs = has_position(d.command);
    let err = match (x, y) {
        (None, _) if needs => Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X),
        (_, None) if needs => Some(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y),
        _ => None,
    };
    let item = MISSION_ITEM_INT_DATA {
        param1: d.param1,
        param2: d.param2,
        param3: d.param3,
        param4: d.param4,
        x: x.unwrap_or(0),
        y: y.unwrap_or(0),
        z: d.z,
        seq: d.seq,
        command: d.command,
        target_system: d.target_system,
        target_component: d.target_component,
        frame: d.frame,
        current: d.current,
        autocontinue: d.autocontinue,
        mission_type: d.mission_type,
    };
    (item, err)
}

/// Where a stored mission item flies to (sim ENU, m): the one rule the navigator flies by.
///
/// - Horizontal: in a global frame (GLOBAL, GLOBAL_INT, GLOBAL_RELATIVE_ALT(_INT)) with x or y
///   non-zero, the latitude and longitude (degrees * 1e7) on the local origin's tangent plane
///   ([`LocalFrame::enu_xy_of_global`]); otherwise (x = y = 0, or the MISSION frame) `from_enu`'s.
/// - Vertical: a GLOBAL_RELATIVE_ALT(_INT) item's z is metres above `home_enu`; a GLOBAL(_INT)
///   item's z is metres AMSL ([`LocalFrame::enu_z_of_amsl`]); a NAV_LAND, a non-finite z or the
///   MISSION frame keep `from_enu`'s altitude.
///
/// `from_enu` is where the item starts from: the vehicle's position when the navigator starts the
/// item (a planner reading the mission ahead of time passes the previous item's target, or home
/// for the first). Every command is converted the same way (a NAV_TAKEOFF with a position flies to
/// it); which commands have a position at all is the caller's business.
pub fn item_local_position(
    item: &MISSION_ITEM_INT_DATA,
    frame: &LocalFrame,
    home_enu: Vector3<f64>,
    from_enu: Vector3<f64>,
) -> Vector3<f64> {
    let global = is_global(item.frame);
    let relative = matches!(
        item.frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    );
    let has_xy = global && (item.x != 0 || item.y != 0);
    let xy = if has_xy {
        frame.enu_xy_of_global(f64::from(item.x) * 1e-7, f64::from(item.y) * 1e-7)
    } else {
        [from_enu.x, from_enu.y]
    };
    let z = if !item.z.is_finite() || (item.command == MavCmd::MAV_CMD_NAV_LAND) {
        from_enu.z
    } else if relative {
        home_enu.z + f64::from(item.z)
    } else if global {
        frame.enu_z_of_amsl(f64::from(item.z))
    } else {
        from_enu.z
    };
    Vector3::new(xy[0], xy[1], z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::GeoOrigin;
    use mavlink::dialects::common::MavMissionType;

    fn frame() -> LocalFrame {
        LocalFrame {
            origin_enu: Vector3::new(260.0, 0.0, 0.0),
            geo: GeoOrigin::default(),
        }
    }

    fn item(command: MavCmd, frame: MavFrame, x: i32, y: i32, z: f32) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: f32::NAN,
            x,
            y,
            z,
            seq: 0,
            command,
            target_system: 1,
            target_component: 1,
            frame,
            current: 1,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }
    }

    fn lat_lon_1e7(north_m: f64, east_m: f64) -> (i32, i32) {
        let (lat, lon, _) = GeoOrigin::default().to_global([north_m, east_m, 0.0]);
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }

    const HOME: Vector3<f64> = Vector3::new(265.0, 5.0, 1.0);
    const FROM: Vector3<f64> = Vector3::new(270.0, -3.0, 7.0);

    #[test]
    fn a_global_item_flies_to_its_latitude_longitude_and_altitude() {
        let (x, y) = lat_lon_1e7(30.0, -10.0);
        let wp = MavCmd::MAV_CMD_NAV_WAYPOINT;
        let amsl = GeoOrigin::default().alt_m as f32 + 12.0;
        let p = item_local_position(
            &item(wp, MavFrame::MAV_FRAME_GLOBAL_INT, x, y, amsl),
            &frame(),
            HOME,
            FROM,
        );
        // North 30 m is ENU +y; east -10 m is ENU -x from the origin at x = 260.
        assert!(
            (p.x - 250.0).abs() < 0.02 && (p.y - 30.0).abs() < 0.02,
            "{p:?}"
        );
        assert!((p.z - 12.0).abs() < 1e-4, "AMSL: {p:?}");
        let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT;
        let p = item_local_position(&item(wp, rel, x, y, 12.0), &frame(), HOME, FROM);
        assert_eq!(p.z, HOME.z + 12.0, "relative: above home");
    }

    #[test]
    fn what_an_item_leaves_out_is_where_it_starts_from() {
        let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
        // x = y = 0: no position, fly up (or down) over `from`.
        let takeoff = item(MavCmd::MAV_CMD_NAV_TAKEOFF, rel, 0, 0, 4.0);
        assert_eq!(
            item_local_position(&takeoff, &frame(), HOME, FROM),
            Vector3::new(FROM.x, FROM.y, HOME.z + 4.0)
        );
        // A land item keeps the altitude (the navigator descends at the land speed).
        let (x, y) = lat_lon_1e7(0.0, 0.0);
        let land = item(MavCmd::MAV_CMD_NAV_LAND, rel, x, y, 0.0);
        let p = item_local_position(&land, &frame(), HOME, FROM);
        assert_eq!(p.z, FROM.z);
        // The MISSION frame and a NaN altitude have no position of their own.
        let m = item(
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavFrame::MAV_FRAME_MISSION,
            5,
            5,
            9.0,
        );
        assert_eq!(item_local_position(&m, &frame(), HOME, FROM), FROM);
        let nan = item(MavCmd::MAV_CMD_NAV_WAYPOINT, rel, 0, 0, f32::NAN);
        assert_eq!(item_local_position(&nan, &frame(), HOME, FROM), FROM);
    }
}
