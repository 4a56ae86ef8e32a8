"""PX4-Autopilot test/mavsdk_tests/test_mission_raw_items.py, ported to `gustpilot sim`.

Raw missions (MAVSDK's mission_raw plugin: MISSION_ITEM_INT as given) that end in a NAV_LAND."""

import math

from autopilot_tester import (INT32_MAX, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF,
                              MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, AutopilotTester,
                              raw_mission_item)


def _global_item(tester: AutopilotTester, seq: int, command: int, north_m: float, east_m: float,
                 altitude_m: float, current: int = 0):
    latitude_deg, longitude_deg = tester.get_coordinate_transformation().global_from_local(north_m, east_m)
    return raw_mission_item(seq, command, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=round(latitude_deg * 1e7),
                            y=round(longitude_deg * 1e7), z=altitude_m, current=current)


def test_mission_ending_in_land(tester: AutopilotTester) -> None:
    """PX4 case test_mission_set_actuator_scaling without its DO_SET_ACTUATOR item (the vehicle has no
    auxiliary outputs, see docs/vehicle.md): NAV_TAKEOFF to 5 m, a waypoint 5 m north, back over
    home, NAV_LAND; item 3 reached within 180 s, then landed and disarmed within 120 s."""
    tester.wait_until_ready()
    altitude_m = 5.0
    tester.upload_mission_raw([
        _global_item(tester, 0, MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, altitude_m, current=1),
        _global_item(tester, 1, MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, altitude_m),
        _global_item(tester, 2, MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, altitude_m),
        _global_item(tester, 3, MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0),
    ])
    tester.arm()
    tester.start_mission_raw_and_wait_for_sequence(3)
    tester.wait_until_disarmed(120)


def test_mission_global_frame_arm_disarm(tester: AutopilotTester) -> None:
    """PX4 case test_mission_global_frame_arm_disarm: COMPONENT_ARM_DISARM in a global frame (x/y
    unset, INT32_MAX; z NaN; param1 1) between a takeoff and a land is accepted, and downloads with
    param1 and x/y unchanged. (upload_mission_raw raises if the vehicle refuses the mission.)"""
    tester.wait_until_ready()
    arm = raw_mission_item(1, MAV_CMD_COMPONENT_ARM_DISARM, MAV_FRAME_GLOBAL_RELATIVE_ALT, x=INT32_MAX,
                           y=INT32_MAX, z=math.nan, param1=1.0)
    tester.upload_mission_raw([
        _global_item(tester, 0, MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0, current=1),
        arm,
        _global_item(tester, 2, MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0),
    ])
    downloaded = tester.download_mission_raw()[1]
    assert downloaded.command == MAV_CMD_COMPONENT_ARM_DISARM
    assert downloaded.param1 == 1.0, "param1 downloaded as %s" % downloaded.param1
    assert (downloaded.x, downloaded.y) == (INT32_MAX, INT32_MAX), \
        "x/y downloaded as %s/%s" % (downloaded.x, downloaded.y)
