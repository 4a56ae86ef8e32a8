"""PX4-Autopilot test/mavsdk_tests/test_command_int.py, ported to `gustpilot sim`.

PX4's case (test_command_int_set_actuator_single_unset_param) sends DO_SET_ACTUATOR as COMMAND_INT
with y = INT32_MAX ("unset") and checks that the unset actuator is left as it was. The vehicle has
no auxiliary actuator outputs (docs/vehicle.md), so the same rule is checked on the COMMAND_INT it
has: DO_REPOSITION with x and y INT32_MAX keeps the horizontal position and flies the altitude."""

import math

from autopilot_tester import INT32_MAX, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_RESULT_DENIED, AutopilotTester

MAV_CMD_DO_REPOSITION = 192


def test_command_int_reposition_unset_x_y(tester: AutopilotTester) -> None:
    """A COMMAND_INT DO_REPOSITION with x, y unset (INT32_MAX) changes the altitude only, where it
    used to be refused (latitude 214 deg); one of x, y unset is half a coordinate: DENIED."""
    tester.wait_until_ready()
    tester.set_takeoff_altitude(5.0)
    tester.arm()
    tester.takeoff()
    tester.wait_until_altitude(5.0, 30)
    north0, east0, _ = tester.get_current_position_ned()

    tester.send_command_int(MAV_CMD_DO_REPOSITION, param1=math.nan, param2=0.0, param3=math.nan,
                            param4=math.nan, x=INT32_MAX, y=INT32_MAX, z=12.0,
                            frame=MAV_FRAME_GLOBAL_RELATIVE_ALT)
    tester.wait_until_altitude(12.0, 30)
    north, east, _ = tester.get_current_position_ned()
    assert math.hypot(north - north0, east - east0) < 1.0, "moved horizontally: %s" % ((north, east),)

    tester.send_command_int(MAV_CMD_DO_REPOSITION, param1=math.nan, param2=0.0, param3=math.nan,
                            param4=math.nan, x=473_977_420, y=INT32_MAX, z=math.nan,
                            frame=MAV_FRAME_GLOBAL_RELATIVE_ALT, expected_result=MAV_RESULT_DENIED)
