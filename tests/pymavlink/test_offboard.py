"""Offboard attitude control on the offboard link with pymavlink: arm, OFFBOARD, climb, failsafe."""

import time

import mav
from mav import mavlink

# COM_OBL_RC_ACT -> the mode (or disarm) the offboard-loss failsafe leads to (docs/vehicle.md)
FAILSAFE_MODE = {
    0: mav.MODE_AUTO_LOITER,
    1: mav.MODE_AUTO_LOITER,
    2: mav.MODE_AUTO_LOITER,
    5: mav.MODE_AUTO_LOITER,
    3: mav.MODE_AUTO_RTL,
    4: mav.MODE_AUTO_LAND,
}


def local_z(conn, timeout=3.0):
    m = mav.recv(conn, "LOCAL_POSITION_NED", timeout)
    assert m is not None, "no LOCAL_POSITION_NED within %.0f s" % timeout
    return m.z


def arm_and_offboard(conn, stream):
    """With `stream` running: arm, then OFFBOARD; both confirmed by heartbeat."""
    time.sleep(0.3)  # a few setpoints first (PX4 wants the stream before OFFBOARD)
    assert stream.sent >= 3
    mav.arm(conn)
    mav.set_mode(conn, mav.MAIN_OFFBOARD)
    hb = mav.wait_mode(conn, lambda cm: mav.main_mode(cm) == mav.MAIN_OFFBOARD, 5.0)
    assert hb is not None, "DO_SET_MODE OFFBOARD ACCEPTED but no HEARTBEAT with main mode 6 within 5 s"
    assert mav.is_armed(hb), "disarmed after entering OFFBOARD: base_mode 0x%x" % hb.base_mode


def climb(conn, stream, hover, metres=1.0, timeout=10.0):
    """Thrust above hover; returns (z0, z) once z (down) fell by `metres`."""
    z0 = local_z(conn)
    stream.thrust = hover + 0.1
    m = mav.recv(conn, "LOCAL_POSITION_NED", timeout, lambda m: m.z <= z0 - metres)
    assert m is not None, "thrust %.2f (hover %.2f): LOCAL_POSITION_NED z did not fall from %.2f by %.1f m within %.0f s" % (
        hover + 0.1,
        hover,
        z0,
        metres,
        timeout,
    )
    return z0, m.z


def test_offboard_arm_climb(vehicle):
    conn = vehicle.connect_offboard()
    hover = mav.param_value(conn, "MPC_THR_HOVER")
    assert 0.05 < hover < 0.95, "MPC_THR_HOVER = %r" % hover
    with mav.SetpointStream(conn, thrust=hover) as stream:
        arm_and_offboard(conn, stream)
        # still in OFFBOARD while the stream goes on (no spurious failsafe)
        hb = mav.wait_heartbeat(conn, 3.0)
        assert hb is not None and mav.main_mode(hb.custom_mode) == mav.MAIN_OFFBOARD, (
            "left OFFBOARD with the stream running: %s" % (mav.mode_name(hb.custom_mode) if hb else "no heartbeat")
        )
        z0, z = climb(conn, stream, hover)
        assert z < z0 - 1.0
        stream.thrust = hover


def test_offboard_refused_without_setpoints(vehicle):
    conn = vehicle.connect_offboard()
    ack = mav.command_long(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, mav.MAIN_OFFBOARD, 0)
    assert ack is not None, "no COMMAND_ACK for DO_SET_MODE OFFBOARD"
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED, (
        "OFFBOARD without any setpoint: %s, expected TEMPORARILY_REJECTED(1)" % mav.result_name(ack.result)
    )
    text = mav.recv(conn, "STATUSTEXT", 3.0)
    assert text is not None, "no STATUSTEXT explaining the refused OFFBOARD"
    hb = mav.wait_heartbeat(conn, 3.0)
    assert hb is not None
    assert mav.main_mode(hb.custom_mode) != mav.MAIN_OFFBOARD, "in OFFBOARD after a refusal"
    # with the stream on, the same request is accepted
    with mav.SetpointStream(conn, thrust=0.0) as stream:
        time.sleep(0.3)
        assert stream.sent >= 3
        mav.set_mode(conn, mav.MAIN_OFFBOARD)
        hb = mav.wait_mode(conn, lambda cm: mav.main_mode(cm) == mav.MAIN_OFFBOARD, 5.0)
        assert hb is not None, "OFFBOARD ACCEPTED with a stream, but no HEARTBEAT in main mode 6 within 5 s"


def test_offboard_loss_failsafe(vehicle):
    conn = vehicle.connect_offboard()
    hover = mav.param_value(conn, "MPC_THR_HOVER")
    loss_t = mav.param_value(conn, "COM_OF_LOSS_T")
    action = mav.param_value(conn, "COM_OBL_RC_ACT")
    assert 0 < loss_t <= 2.0, "COM_OF_LOSS_T = %r: this test expects PX4's default-ish 1 s" % loss_t
    stream = mav.SetpointStream(conn, thrust=hover).start()
    try:
        arm_and_offboard(conn, stream)
        climb(conn, stream, hover)
        stream.thrust = hover
    finally:
        last = stream.stop()

    # the failsafe: a STATUSTEXT about it and the mode leaving OFFBOARD, within about 3 s
    window = loss_t + 2.0
    texts = []
    left_offboard = None
    hb_after = None
    for m in mav.messages(conn, ["STATUSTEXT", "HEARTBEAT"], window + 1.5):
        now = time.monotonic()
        if m.get_type() == "STATUSTEXT":
            texts.append((now - last, m.text))
        elif mav.main_mode(m.custom_mode) != mav.MAIN_OFFBOARD and left_offboard is None:
            left_offboard = now - last
            hb_after = m
        if left_offboard is not None and any(
            "failsafe" in t.lower() or "offboard" in t.lower() for _, t in texts
        ):
            break
    relevant = [(dt, t) for dt, t in texts if "failsafe" in t.lower() or "offboard" in t.lower()]
    assert relevant, "no STATUSTEXT mentioning failsafe/offboard within %.1f s of the last setpoint; got %r" % (
        window + 1.5,
        texts,
    )
    assert relevant[0][0] <= window, "failsafe STATUSTEXT %.2f s after the last setpoint (COM_OF_LOSS_T %.1f)" % (
        relevant[0][0],
        loss_t,
    )
    assert relevant[0][0] >= 0.5 * loss_t, "failsafe STATUSTEXT only %.2f s after the last setpoint (COM_OF_LOSS_T %.1f)" % (
        relevant[0][0],
        loss_t,
    )
    assert left_offboard is not None, "still in OFFBOARD %.1f s after the last setpoint" % (window + 1.5)
    assert left_offboard <= window + 1.0, "left OFFBOARD only %.2f s after the last setpoint" % left_offboard
    if action in (6, 7):
        assert not mav.is_armed(hb_after), "COM_OBL_RC_ACT %d (disarm) but still armed" % action
    else:
        expected = FAILSAFE_MODE[action]
        assert hb_after.custom_mode == expected, "COM_OBL_RC_ACT %d: failsafe mode %s, expected %s" % (
            action,
            mav.mode_name(hb_after.custom_mode),
            mav.mode_name(expected),
        )


def test_commands_are_acked_while_setpoints_stream(vehicle):
    """A PX4 offboard program: stream setpoints for a while (without reading), then arm and wait for the
    ACK. The vehicle's telemetry must not crowd the ACK out of the client's socket buffer."""
    conn = mav.connect(vehicle.offboard_port, source_system=245, source_component=190)
    vehicle._conns.append(conn)
    with mav.SetpointStream(conn, thrust=0.0) as stream:
        time.sleep(1.0)  # streaming, not reading: telemetry piles up in the socket buffer
        assert stream.sent >= 10
        mav.send_command_long(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        seen = []
        ack = None
        armed_text = None
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and (ack is None or armed_text is None):
            m = mav.recv(conn, ["COMMAND_ACK", "STATUSTEXT"], deadline - time.monotonic())
            if m is None:
                break
            seen.append(str(m))
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                ack = m
            elif m.get_type() == "STATUSTEXT" and "Armed" in m.text:
                armed_text = m
        assert ack is not None, "no COMMAND_ACK for ARM within 3 s while setpoints stream; got %r" % seen
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, mav.result_name(ack.result)
        assert (ack.target_system, ack.target_component) == (245, 190), str(ack)
        assert armed_text is not None, "no 'Armed' STATUSTEXT on the offboard link; got %r" % seen
        mav.expect_ack(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)


def _acks_after_not_reading(conn, pause_s: float, trials: int):
    """`trials` times: read nothing for `pause_s` (the vehicle's telemetry piles up in the socket
    buffer, the default Linux one), send GET_MESSAGE_INTERVAL, and look for its COMMAND_ACK."""
    got = 0
    for i in range(trials):
        time.sleep(pause_s)
        mav.send_command_long(conn, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 33)
        ack = mav.recv(conn, "COMMAND_ACK", 3.0, lambda m: m.command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL)
        got += ack is not None
        # Read for a second: the backlog is gone and each trial starts with an empty buffer.
        drained = time.monotonic() + 1.0
        while time.monotonic() < drained:
            mav.recv(conn, None, 0.05)
    return got


def test_command_acks_survive_a_client_that_stops_reading(vehicle):
    """A client that stops reading the offboard link for 2 s (10 times) or 4 s (3 times) still gets
    every COMMAND_ACK: the link's telemetry (PX4's onboard rates) is packed into full datagrams, so
    the default 208 KiB receive buffer holds about 4.5 s of it (docs/vehicle.md)."""
    conn = mav.connect(vehicle.offboard_port, source_system=245, source_component=190)
    vehicle._conns.append(conn)
    assert _acks_after_not_reading(conn, 2.0, 10) == 10
    assert _acks_after_not_reading(conn, 4.0, 3) == 3
