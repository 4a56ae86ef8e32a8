"""pymavlink as a ground station on the GCS link: identity, parameters, commands, PING."""

import math
import time

import mav
from mav import mavlink

REQUIRED_PARAMS = ("MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT")


def test_heartbeat_identity(vehicle):
    conn = vehicle.connect_gcs()
    hb = conn.first_heartbeat
    assert hb.get_msgbuf()[:1] == b"\xfd", "HEARTBEAT is not MAVLink 2"
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (vehicle.instance + 1, 1), "PX4 SITL: system id = instance + 1"
    assert hb.type == mavlink.MAV_TYPE_HEXAROTOR, "type %d, expected HEXAROTOR (13)" % hb.type
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4, "autopilot %d, expected PX4 (12)" % hb.autopilot
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, "base_mode 0x%x lacks CUSTOM_MODE_ENABLED" % (
        hb.base_mode
    )
    assert not mav.is_armed(hb), "armed at start: base_mode 0x%x" % hb.base_mode
    assert hb.custom_mode == mav.MODE_AUTO_LOITER, "start mode %s, expected AUTO.LOITER (0x3040000)" % mav.mode_name(
        hb.custom_mode
    )
    assert hb.system_status == mavlink.MAV_STATE_STANDBY, "system_status %d, expected STANDBY (3)" % hb.system_status
    # 1 Hz: count the heartbeats of 3.5 s
    t0 = time.monotonic()
    n = sum(1 for _ in mav.messages(conn, "HEARTBEAT", 3.5))
    assert 2 <= n <= 5, "%d heartbeats in %.1f s, expected about 1 Hz" % (n, time.monotonic() - t0)


def test_param_list_complete(vehicle):
    conn = vehicle.connect_gcs()
    count, by_index = mav.read_all_params(conn)
    assert sorted(by_index) == list(range(count))
    names = {mav.param_id(m): m for m in by_index.values()}
    assert len(names) == count, "%d distinct names for %d parameters" % (len(names), count)
    for name in REQUIRED_PARAMS:
        assert name in names, "%s missing from the parameter list" % name

    hover = names["MPC_THR_HOVER"]
    assert hover.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert 0.05 < hover.param_value < 0.95, "MPC_THR_HOVER = %r" % hover.param_value
    loss_t = names["COM_OF_LOSS_T"]
    assert loss_t.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert 0 < loss_t.param_value <= 60, "COM_OF_LOSS_T = %r" % loss_t.param_value
    takeoff_alt = names["MIS_TAKEOFF_ALT"]
    assert takeoff_alt.param_type == mavlink.MAV_PARAM_TYPE_REAL32

    act = names["COM_OBL_RC_ACT"]
    assert act.param_type == mavlink.MAV_PARAM_TYPE_INT32, "COM_OBL_RC_ACT type %d, expected INT32 (6)" % (
        act.param_type
    )
    value = mav.decode_param(act)
    assert 0 <= value <= 7, "COM_OBL_RC_ACT decodes (bytewise) to %r (raw float %r)" % (value, act.param_value)
    # every integer parameter must be encoded bytewise: a plain float cast (1.0 for 1) is an
    # integral float >= 1, which bytewise would be an integer above 1e9
    for m in by_index.values():
        if m.param_type in mav.INT_PARAM_TYPES:
            raw = float(m.param_value)
            assert not (abs(raw) >= 1.0 and raw.is_integer()), (
                "%s (type %d) is sent as the float %r: a float cast, not PX4 bytewise encoding (decodes to %d)"
                % (mav.param_id(m), m.param_type, raw, mav.decode_param(m))
            )
        else:
            assert not math.isnan(m.param_value), "%s is NaN" % mav.param_id(m)


def test_param_set_roundtrip_float(vehicle):
    conn = vehicle.connect_gcs()
    before = mav.read_param(conn, "MIS_TAKEOFF_ALT")
    assert before.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    new = float(before.param_value) + 1.5
    echo = mav.set_param(conn, "MIS_TAKEOFF_ALT", new, mavlink.MAV_PARAM_TYPE_REAL32)
    assert echo.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert math.isclose(echo.param_value, new, rel_tol=1e-6), "PARAM_SET echo %r, sent %r" % (echo.param_value, new)
    assert echo.param_index == before.param_index
    assert echo.param_count == before.param_count
    again = mav.read_param(conn, "MIS_TAKEOFF_ALT")
    assert math.isclose(again.param_value, new, rel_tol=1e-6), "read back %r after setting %r" % (
        again.param_value,
        new,
    )
    by_index = mav.read_param_by_index(conn, before.param_index)
    assert mav.param_id(by_index) == "MIS_TAKEOFF_ALT"
    assert math.isclose(by_index.param_value, new, rel_tol=1e-6)


def test_param_set_roundtrip_int32_bytewise(vehicle):
    conn = vehicle.connect_gcs()
    before = mav.read_param(conn, "COM_OBL_RC_ACT")
    assert before.param_type == mavlink.MAV_PARAM_TYPE_INT32
    old = mav.decode_param(before)
    new = 4 if old != 4 else 3
    echo = mav.set_param(conn, "COM_OBL_RC_ACT", new, mavlink.MAV_PARAM_TYPE_INT32)
    assert echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert mav.decode_param(echo) == new, "PARAM_SET %d (bytewise) echoed as %r (raw float %r)" % (
        new,
        mav.decode_param(echo),
        echo.param_value,
    )
    assert mav.decode_param(mav.read_param(conn, "COM_OBL_RC_ACT")) == new


def test_unknown_command_unsupported(vehicle):
    conn = vehicle.connect_gcs()
    ack = mav.command_long(conn, 31999, 1, 2, 3)
    assert ack is not None, "no COMMAND_ACK for unknown command 31999"
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED, "unknown command 31999: %s, expected UNSUPPORTED(3)" % (
        mav.result_name(ack.result)
    )
    # pymavlink's own helpers address commands to component 0: that must reach the autopilot too
    ack0 = mav.command_long(conn, 31999, target_component=0)
    assert ack0 is not None, "no COMMAND_ACK for command 31999 sent to target_component 0"
    assert ack0.result == mavlink.MAV_RESULT_UNSUPPORTED, mav.result_name(ack0.result)


def test_ping_echo(vehicle):
    conn = vehicle.connect_gcs()
    stamp = int(time.time() * 1e6)
    with conn.send_lock:
        conn.mav.ping_send(stamp, 4242, 0, 0)
    reply = mav.recv(conn, "PING", 3.0, lambda m: m.seq == 4242)
    assert reply is not None, "PING (seq 4242) not answered within 3 s"
    assert reply.time_usec == stamp, "PING reply time_usec %d, sent %d" % (reply.time_usec, stamp)
    assert reply.target_system == 255, "PING reply target_system %d, expected the requester 255" % reply.target_system
