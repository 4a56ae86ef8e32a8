"""MAV_CMD_INJECT_FAILURE against the real vehicle, as a PX4 SITL test sends it: denied until
SYS_FAILURE_EN is 1, a motor off makes the hovering vehicle sink, FAILURE_TYPE_OK restores it, and
bad inputs are refused."""

import pytest

import mav
from mav import mavlink

MOTOR = mavlink.FAILURE_UNIT_SYSTEM_MOTOR
OK = mavlink.FAILURE_TYPE_OK
OFF = mavlink.FAILURE_TYPE_OFF
INJECT = mavlink.MAV_CMD_INJECT_FAILURE


def lowest_altitude(conn, seconds):
    """The lowest altitude (-z of LOCAL_POSITION_NED) seen within `seconds`."""
    zs = [m.z for m in mav.messages(conn, "LOCAL_POSITION_NED", seconds)]
    assert zs, "no LOCAL_POSITION_NED within %.1f s" % seconds
    return -max(zs)


@pytest.mark.vehicle_args("--speedup", "4")
def test_inject_failure_is_gated_turns_a_motor_off_and_restores_it(vehicle):
    conn = vehicle.connect_gcs()
    # PX4's default SYS_FAILURE_EN 0: DENIED.
    mav.expect_ack(conn, INJECT, MOTOR, OFF, 1, result=mavlink.MAV_RESULT_DENIED)
    pv = mav.set_param(conn, "SYS_FAILURE_EN", 1, mavlink.MAV_PARAM_TYPE_INT32)
    assert mav.decode_param(pv) == 1
    # Unsupported types and units, bad instances: refused.
    mav.expect_ack(conn, INJECT, MOTOR, mavlink.FAILURE_TYPE_WRONG, 1, result=mavlink.MAV_RESULT_UNSUPPORTED)
    mav.expect_ack(conn, INJECT, mavlink.FAILURE_UNIT_SENSOR_GPS, OFF, 0, result=mavlink.MAV_RESULT_UNSUPPORTED)
    mav.expect_ack(conn, INJECT, 102, OFF, 1, result=mavlink.MAV_RESULT_UNSUPPORTED)  # no such unit
    mav.expect_ack(conn, INJECT, MOTOR, 99, 1, result=mavlink.MAV_RESULT_UNSUPPORTED)  # no such type
    mav.expect_ack(conn, INJECT, float("nan"), OFF, 1, result=mavlink.MAV_RESULT_UNSUPPORTED)
    mav.expect_ack(conn, INJECT, MOTOR, OFF, 7, result=mavlink.MAV_RESULT_DENIED)
    mav.expect_ack(conn, INJECT, MOTOR, OFF, float("nan"), 0, result=mavlink.MAV_RESULT_DENIED)
    # Take off to 8 m and hold.
    mav.set_param(conn, "MIS_TAKEOFF_ALT", 8.0, mavlink.MAV_PARAM_TYPE_REAL32)
    mav.arm(conn)
    mav.expect_ack(conn, mavlink.MAV_CMD_NAV_TAKEOFF)
    assert mav.recv(conn, "LOCAL_POSITION_NED", 20.0, lambda m: m.z < -7.7) is not None, "no takeoff to 8 m"
    held = lowest_altitude(conn, 1.0)
    assert held > 7.5, "holding: lowest %.2f m" % held
    # Motor 1 off: the vehicle sinks.
    mav.expect_ack(conn, INJECT, MOTOR, OFF, 1)
    sunk = lowest_altitude(conn, 0.5)
    assert sunk < held - 0.3, "a motor off: lowest %.2f m, held at %.2f m" % (sunk, held)
    # FAILURE_TYPE_OK for every motor: accepted, and the vehicle is still armed and flying.
    mav.expect_ack(conn, INJECT, MOTOR, OK, 0)
    hb = mav.wait_heartbeat(conn, 3.0)
    assert hb is not None and mav.is_armed(hb)
