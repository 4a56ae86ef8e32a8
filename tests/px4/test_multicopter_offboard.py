"""PX4-Autopilot test/mavsdk_tests/test_multicopter_offboard.py, ported to `gustpilot sim`."""

from autopilot_tester import AutopilotTester, PositionNedYaw, RcLossException

ACCEPTANCE_RADIUS_M = 0.3
TAKEOFF_POSITION = PositionNedYaw(north_m=0.0, east_m=0.0, down_m=-2.0, yaw_deg=0.0)


def test_offboard_takeoff_and_land(tester: AutopilotTester) -> None:
    """PX4 case test_offboard_takeoff_and_land: COM_RCL_EXCEPT offboard, arm, offboard position
    setpoint 2 m up reached within 0.3 m in 90 s, then a velocity setpoint of 1 m/s down (offboard
    velocity control) until disarmed within 120 s, within 2 m of home."""
    tester.wait_until_ready()
    tester.store_home()
    tester.set_rc_loss_exception(RcLossException.OFFBOARD)
    tester.arm()
    tester.offboard_goto(TAKEOFF_POSITION, ACCEPTANCE_RADIUS_M, 90)
    tester.offboard_land()
    tester.wait_until_disarmed(120)
    tester.check_home_within(2.0)


def test_offboard_position_control(tester: AutopilotTester) -> None:
    """PX4 case test_offboard_position_control: five position setpoints (with yaw 0, 180, 180, 90, 0
    deg), each reached within 0.3 m in 10 s, then the velocity landing, disarmed within 120 s,
    within 2 m of home."""
    setpoints = [
        TAKEOFF_POSITION,
        PositionNedYaw(north_m=0.0, east_m=5.0, down_m=-2.0, yaw_deg=180.0),
        PositionNedYaw(north_m=5.0, east_m=5.0, down_m=-4.0, yaw_deg=180.0),
        PositionNedYaw(north_m=5.0, east_m=0.0, down_m=-4.0, yaw_deg=90.0),
        TAKEOFF_POSITION,
    ]
    tester.wait_until_ready()
    tester.store_home()
    tester.set_rc_loss_exception(RcLossException.OFFBOARD)
    tester.arm()
    for setpoint in setpoints:
        tester.offboard_goto(setpoint, ACCEPTANCE_RADIUS_M, 10)
    tester.offboard_land()
    tester.wait_until_disarmed(120)
    tester.check_home_within(2.0)


def test_offboard_attitude_control(tester: AutopilotTester) -> None:
    """PX4 case test_offboard_attitude_control: offboard attitude setpoints only (no position
    estimate needed): thrust 0.8 until 10 m above the start (raw GPS altitude), 20 deg pitch forward
    for 3 s with roll and pitch within 5 deg of the setpoint, thrust 0.4 for 6 s, then level at zero
    thrust; disarmed within 120 s."""
    tester.set_rc_loss_exception(RcLossException.OFFBOARD)
    tester.fly_forward_in_offboard_attitude()
    tester.wait_until_disarmed(120)
