"""Mode paths PX4 accepts: the SET_MODE message (MAVROS), base-mode-only DO_SET_MODE, and flying
POSCTL from MANUAL_CONTROL (a joystick, MAVSDK's manual_control)."""

import time

import mav
from mav import mavlink


def takeoff(conn):
    mav.arm(conn)
    mav.expect_ack(conn, mavlink.MAV_CMD_NAV_TAKEOFF)
    m = mav.recv(conn, "LOCAL_POSITION_NED", 20.0, lambda m: m.z < -2.2)
    assert m is not None, "no takeoff to MIS_TAKEOFF_ALT"


def latest(conn, name, window=1.5):
    """The newest `name` within `window` s (what queued up before is read through)."""
    msgs = list(mav.messages(conn, name, window))
    assert msgs, "no %s within %.1f s" % (name, window)
    return msgs[-1]


def test_set_mode_message_is_acknowledged_and_applied(vehicle):
    conn = vehicle.connect_gcs()
    with conn.send_lock:
        conn.mav.set_mode_send(conn.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mav.MODE_POSCTL)
    ack = mav.recv(conn, "COMMAND_ACK", 3.0, lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert ack is not None, "no COMMAND_ACK (DO_SET_MODE) for SET_MODE"
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, mav.result_name(ack.result)
    assert mav.wait_mode(conn, lambda cm: cm == mav.MODE_POSCTL, 3.0) is not None
    # Base mode only: AUTO -> AUTO.MISSION.
    mav.expect_ack(conn, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_AUTO_ENABLED)
    assert mav.wait_mode(conn, lambda cm: mav.main_mode(cm) == mav.MAIN_AUTO and mav.sub_mode(cm) == mav.SUB_MISSION, 3.0)


def test_manual_control_flies_posctl(vehicle):
    conn = vehicle.connect_gcs()
    # NAV_RCL_ACT 1: when the sticks stop the RC-loss failsafe holds (PX4's default, 2, returns, and
    # the climb to RTL_RETURN_ALT would show in the altitude read after them).
    mav.set_param(conn, "NAV_RCL_ACT", 1, mavlink.MAV_PARAM_TYPE_INT32)
    takeoff(conn)
    mav.set_mode(conn, mav.MAIN_POSCTL)
    start = latest(conn, "LOCAL_POSITION_NED")
    deadline = time.monotonic() + 4.0
    while time.monotonic() < deadline:  # full forward stick at 20 Hz
        with conn.send_lock:
            conn.mav.manual_control_send(conn.target_system, 1000, 0, 500, 0, 0)
        time.sleep(0.05)
    end = latest(conn, "LOCAL_POSITION_NED")
    moved = ((end.x - start.x) ** 2 + (end.y - start.y) ** 2) ** 0.5
    assert moved > 3.0, "moved %.1f m in 4 s of full forward stick" % moved
    assert abs(end.z - start.z) < 0.7, "altitude kept: z %.2f -> %.2f" % (start.z, end.z)
