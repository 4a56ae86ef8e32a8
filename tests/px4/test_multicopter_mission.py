"""PX4-Autopilot test/mavsdk_tests/test_multicopter_mission.py, ported to `gustpilot sim`.

The square mission: three waypoints 20 m legs at 10 m above home (north, north-east, east), uploaded
with MAVSDK's mission plugin (which prepends nothing: PX4 takes off to the first waypoint)."""

from autopilot_tester import AutopilotTester, MissionOptions


def test_takeoff_and_land(tester: AutopilotTester) -> None:
    """PX4 case test_takeoff_and_land: arm, takeoff, IN_AIR within 45 s, land, disarmed within 180 s."""
    tester.wait_until_ready()
    tester.arm()
    tester.takeoff()
    tester.wait_until_hovering()
    tester.land()
    tester.wait_until_disarmed(180)


def test_square_mission_with_return(tester: AutopilotTester) -> None:
    """PX4 case test_square_mission_with_return: the square with RTL at the end; finished within
    500 s, disarmed (after RTL's landing) within 180 s."""
    tester.wait_until_ready()
    tester.prepare_square_mission(MissionOptions(rtl_at_end=True))
    tester.arm()
    tester.execute_mission()
    tester.wait_until_disarmed(180)


def test_square_mission_with_manual_return(tester: AutopilotTester) -> None:
    """PX4 case test_square_mission_with_manual_return: the square without RTL, staying within 5 m
    of the track between items; after it, IN_AIR, RTL commanded, disarmed within 180 s."""
    tester.wait_until_ready()
    tester.prepare_square_mission(MissionOptions(rtl_at_end=False))
    tester.check_tracks_mission(5.0)
    tester.arm()
    tester.execute_mission()
    tester.wait_until_hovering()
    tester.execute_rtl()
    tester.wait_until_disarmed(180)
