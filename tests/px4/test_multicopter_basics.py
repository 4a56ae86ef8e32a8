"""PX4-Autopilot test/mavsdk_tests/test_multicopter_basics.py, ported to `gustpilot sim`."""

import math

from autopilot_tester import AutopilotTester, TakeoffRecording

# PX4's takeoff_checks.py: limits on how the vehicle leaves the ground.
GROUND_HEIGHT_M = 0.1
GROUND_MAX_TILT_DEG = 3.0
LEVEL_HEIGHT_M = 0.5
LEVEL_MAX_TILT_DEG = 5.0
LEVEL_MAX_VELOCITY_CHANGE_M_S = 0.5


def check_takeoff(recording: TakeoffRecording) -> list:
    """PX4's check_takeoff on a level ground (platform at rest): the failed checks."""
    failures = []
    samples = recording.samples
    assert samples, "no position samples recorded during the takeoff"

    def max_tilt(below_m: float) -> float:
        return max((s.tilt_deg for s in samples if s.height_m < below_m), default=0.0)

    if max_tilt(GROUND_HEIGHT_M) > GROUND_MAX_TILT_DEG:
        failures.append("Tilted %.1f deg on the ground (below %s m)" % (max_tilt(GROUND_HEIGHT_M), GROUND_HEIGHT_M))
    if max_tilt(LEVEL_HEIGHT_M) > LEVEL_MAX_TILT_DEG:
        failures.append("Tilted %.1f deg below %s m" % (max_tilt(LEVEL_HEIGHT_M), LEVEL_HEIGHT_M))
    change = max((math.hypot(*s.velocity_ne_m_s) for s in samples if s.height_m < LEVEL_HEIGHT_M), default=0.0)
    if change > LEVEL_MAX_VELOCITY_CHANGE_M_S:
        failures.append("Horizontal velocity %.2f m/s below %s m" % (change, LEVEL_HEIGHT_M))
    return failures


def test_takeoff_and_hold_position(tester: AutopilotTester) -> None:
    """PX4 case test_takeoff_and_hold_position (calm air): take off to 10 m (MIS_TAKEOFF_ALT set with
    MAVSDK's set_takeoff_altitude), reach it within 15 s (+-0.1 m), a level liftoff (PX4's
    takeoff_checks: tilt <= 3 deg below 0.1 m, <= 5 deg below 0.5 m, horizontal speed <= 0.5 m/s
    below 0.5 m), settle 5 s, then hold within 0.2 m of that altitude for 15 s. Unscaled (autopilot
    time). PX4's horizontal-acceleration check (differentiated over 0.1 s) is folded into the
    velocity check: the vehicle starts at rest, so a speed below 0.5 m/s bounds the change."""
    takeoff_altitude_m = 10.0
    altitude_hold_tolerance_m = 0.2

    tester.wait_until_ready()
    tester.set_takeoff_altitude(takeoff_altitude_m)
    tester.store_home()
    tester.sleep_for(1)
    ground_altitude_m = -tester.get_current_position_ned()[2]

    tester.arm()
    tester.start_recording_takeoff()
    tester.takeoff()
    tester.wait_until_hovering()
    tester.wait_until_altitude(ground_altitude_m + takeoff_altitude_m, 15, delta=0.1)
    failures = check_takeoff(tester.stop_recording_takeoff())
    assert not failures, "; ".join(failures)

    tester.sleep_for(5)
    tester.start_checking_altitude(altitude_hold_tolerance_m)
    tester.sleep_for(15)
