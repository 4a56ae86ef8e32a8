"""Telemetry streams at PX4's rates (docs/vehicle.md table), SET_MESSAGE_INTERVAL, REQUEST_MESSAGE."""

import collections

import pytest

import mav
from mav import mavlink

GCS_RATES = {
    "ATTITUDE": 15,
    "ATTITUDE_QUATERNION": 10,
    "GLOBAL_POSITION_INT": 5,
    "GPS_RAW_INT": 5,
    "VFR_HUD": 4,
    "SYS_STATUS": 1,
    "EXTENDED_SYS_STATE": 1,
    "HEARTBEAT": 1,
}
OFFBOARD_RATES = {
    "ATTITUDE": 100,
    "ATTITUDE_QUATERNION": 50,
    "GLOBAL_POSITION_INT": 50,
    "HIGHRES_IMU": 50,
    "LOCAL_POSITION_NED": 30,
    "ODOMETRY": 30,
    "TIMESYNC": 10,
    "SYS_STATUS": 5,
    "EXTENDED_SYS_STATE": 5,
    "HEARTBEAT": 1,
}
WINDOW_S = 4.0


def measure(conn, duration=WINDOW_S):
    for _ in mav.messages(conn, None, 0.5):  # drop what queued up before
        pass
    counts = collections.Counter(m.get_type() for m in mav.messages(conn, None, duration))
    return {k: v / duration for k, v in counts.items()}


def check_rates(rates, expected):
    bad = {}
    for name, hz in expected.items():
        got = rates.get(name, 0.0)
        tol = max(0.25 * hz, 1.0 / WINDOW_S + 0.01)
        if abs(got - hz) > tol:
            bad[name] = (round(got, 2), hz)
    assert not bad, "stream rates off by more than 25%% (measured, expected Hz): %r" % bad


@pytest.mark.parametrize("link", ["gcs", "offboard"])
def test_stream_rates(vehicle, link):
    conn = vehicle.connect_gcs() if link == "gcs" else vehicle.connect_offboard()
    check_rates(measure(conn), GCS_RATES if link == "gcs" else OFFBOARD_RATES)


def test_set_message_interval(vehicle):
    conn = vehicle.connect_gcs()
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 200_000)  # 5 Hz
    rate = measure(conn, 3.0).get("ATTITUDE", 0.0)
    assert 3.5 <= rate <= 6.5, "ATTITUDE at %.1f Hz after SET_MESSAGE_INTERVAL 200000 us (5 Hz)" % rate
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1)  # stop
    rate = measure(conn, 2.0).get("ATTITUDE", 0.0)
    assert rate == 0.0, "ATTITUDE still at %.1f Hz after SET_MESSAGE_INTERVAL -1" % rate
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)  # default
    rate = measure(conn, 3.0).get("ATTITUDE", 0.0)
    assert 11 <= rate <= 19, "ATTITUDE at %.1f Hz after SET_MESSAGE_INTERVAL 0 (default 15 Hz)" % rate


def test_request_autopilot_version(vehicle):
    conn = vehicle.connect_gcs()
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = mav.recv(conn, "AUTOPILOT_VERSION", 3.0)
    assert av is not None, "no AUTOPILOT_VERSION within 3 s of REQUEST_MESSAGE 148"
    need = {
        "MAVLINK2": mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        "MISSION_INT": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        "COMMAND_INT": mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        "SET_ATTITUDE_TARGET": mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        "PARAM_ENCODE_BYTEWISE": mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    }
    missing = [name for name, bit in need.items() if not av.capabilities & bit]
    assert not missing, "AUTOPILOT_VERSION capabilities 0x%x lack %s" % (av.capabilities, missing)
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = mav.recv(conn, "HOME_POSITION", 1.5)
    assert home is not None, "no HOME_POSITION within 1.5 s of REQUEST_MESSAGE 242"
    assert (home.latitude, home.longitude) == (473977420, 85455940), "HOME_POSITION %r, default --home" % (
        (home.latitude, home.longitude),
    )
