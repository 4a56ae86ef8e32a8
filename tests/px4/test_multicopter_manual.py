"""PX4-Autopilot test/mavsdk_tests/test_multicopter_manual.py, ported to `gustpilot sim`.

MAVSDK's manual_control plugin sends MANUAL_CONTROL at 50 Hz (x, y, r -1..1, z 0..1)."""

from autopilot_tester import AutopilotTester


def test_fly_forward_in_position_control(tester: AutopilotTester) -> None:
    """PX4 case test_fly_forward_in_position_control: centred sticks, POSCTL, arm, full throttle 5 s,
    half forward stick 10 s, zero throttle until landed (60 s at most); disarmed within 180 s and
    more than 5 m from home."""
    tester.fly_forward_in_posctl()
    tester.wait_until_disarmed(180)
    tester.check_home_not_within(5.0)


def test_fly_forward_in_altitude_control(tester: AutopilotTester) -> None:
    """PX4 case test_fly_forward_in_altitude_control: as in position control, in ALTCTL."""
    tester.fly_forward_in_altctl()
    tester.wait_until_disarmed(180)
    tester.check_home_not_within(5.0)
