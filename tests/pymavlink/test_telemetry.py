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


def test_get_message_interval_and_nan_intervals(vehicle):
    conn = vehicle.connect_gcs()
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE

    def interval_of(msg_id):
        mav.expect_ack(conn, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id)
        m = mav.recv(conn, "MESSAGE_INTERVAL", 3.0, lambda m: m.message_id == msg_id)
        assert m is not None, "no MESSAGE_INTERVAL for %d after GET_MESSAGE_INTERVAL" % msg_id
        return m.interval_us

    assert abs(interval_of(att) - 1e6 / 15) <= 1, "ATTITUDE: PX4's GCS default of 15 Hz"
    assert interval_of(mavlink.MAVLINK_MSG_ID_HEARTBEAT) == 1_000_000
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 250_000)
    assert interval_of(att) == 250_000
    # NaN is refused and changes nothing (the stream keeps going).
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, float("nan"), result=mavlink.MAV_RESULT_DENIED)
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float("nan"), 1000, result=mavlink.MAV_RESULT_DENIED)
    assert interval_of(att) == 250_000
    rate = measure(conn, 2.0).get("ATTITUDE", 0.0)
    assert 2.5 <= rate <= 5.5, "ATTITUDE at %.1f Hz after a refused NaN interval (4 Hz set before)" % rate
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1)
    assert interval_of(att) == -1


def test_system_time_carries_unix_time(vehicle):
    import time

    conn = vehicle.connect_offboard()
    m = mav.recv(conn, "SYSTEM_TIME", 3.0)
    assert m is not None, "no SYSTEM_TIME on the offboard link within 3 s"
    assert abs(m.time_unix_usec / 1e6 - time.time()) < 60, "SYSTEM_TIME.time_unix_usec %d" % m.time_unix_usec


def test_long_statustext_is_chunked(vehicle):
    conn = vehicle.connect_gcs()
    # A refused reset explains itself in more than 50 characters.
    mav.expect_ack(conn, 31010, 1e9, 0, -3, 0, 1, result=mavlink.MAV_RESULT_DENIED)
    chunks = []
    for m in mav.messages(conn, "STATUSTEXT", 2.0):
        if m.id != 0:
            chunks.append(m)
            if "\x00" in m.text or len(m.text) < 50:
                break
    assert len(chunks) >= 2, "no chunked STATUSTEXT (id != 0) for a long text"
    assert len({c.id for c in chunks}) == 1
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    text = "".join(c.text for c in chunks)
    assert text.startswith("Simulation reset refused") and "from home" in text, text
