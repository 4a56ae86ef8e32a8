"""--lockstep (docs/vehicle.md): one agent period of sim time per SET_ATTITUDE_TARGET, the link's due
streams once each, then ODOMETRY (time_usec = sim time) as the end-of-step marker. Also the episode
reset command MAV_CMD_USER_1 (31010)."""

import math
import time

import pytest

import mav
from mav import mavlink

AGENT_PERIOD_US = 50_000  # --agent-period default 0.05 s
MAV_CMD_USER_1 = 31010
NAN = float("nan")


def send_setpoint(conn, thrust, q=mav.LEVEL_Q):
    with conn.send_lock:
        conn.mav.set_attitude_target_send(
            0, conn.target_system, conn.target_component, mav.ATTITUDE_THRUST_MASK, list(q), 0, 0, 0, thrust
        )


def step(conn, thrust, timeout=2.0):
    """One lockstep step: returns (ODOMETRY, [the messages of the step before it, heartbeats excluded])."""
    send_setpoint(conn, thrust)
    before = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None or m.get_type() == "BAD_DATA" or not mav.from_vehicle(m, conn):
            continue
        if m.get_type() == "ODOMETRY":
            return m, before
        if m.get_type() != "HEARTBEAT":
            before.append(m)
    pytest.fail("lockstep: no ODOMETRY within %.0f s of a SET_ATTITUDE_TARGET" % timeout)


def drain(conn, duration):
    return [m for m in mav.messages(conn, None, duration) if m.get_type() != "BAD_DATA"]


@pytest.mark.vehicle_args("--lockstep")
def test_lockstep_steps(vehicle):
    conn = vehicle.connect_offboard()
    # without setpoints sim time stands still: the clocked telemetry never moves on
    idle = drain(conn, 1.5)
    for kind, stamp in (("ODOMETRY", "time_usec"), ("LOCAL_POSITION_NED", "time_boot_ms"), ("ATTITUDE", "time_boot_ms")):
        stamps = sorted({getattr(m, stamp) for m in idle if m.get_type() == kind})
        assert len(stamps) <= 1, "sim time moved without setpoints: %s.%s %r" % (kind, stamp, stamps[:10])
    assert any(m.get_type() == "HEARTBEAT" for m in idle), "no HEARTBEAT in 1.5 s of lockstep idle (1 Hz wall)"

    prev = None
    for i in range(10):
        odo, before = step(conn, 0.0)
        if prev is not None:
            assert abs(odo.time_usec - prev - AGENT_PERIOD_US) <= 1, "step %d: ODOMETRY time_usec %d after %d" % (
                i,
                odo.time_usec,
                prev,
            )
        prev = odo.time_usec
        types = [m.get_type() for m in before]
        # ATTITUDE is 100 Hz on the offboard link: due in every 50 ms step, sent once per step
        assert types.count("ATTITUDE") == 1, "step %d: %d ATTITUDE before ODOMETRY (%r)" % (
            i,
            types.count("ATTITUDE"),
            types,
        )
        after = [m for m in drain(conn, 0.15) if m.get_type() not in ("HEARTBEAT", "STATUSTEXT")]
        assert not after, (
            "step %d: after the first ODOMETRY (the end-of-step marker) the vehicle still sent %r: "
            "ODOMETRY must come last, once" % (i, [m.get_type() for m in after])
        )


@pytest.mark.vehicle_args("--lockstep")
def test_lockstep_offboard_climb_no_wallclock_failsafe(vehicle):
    conn = vehicle.connect_offboard()
    hover = mav.param_value(conn, "MPC_THR_HOVER")
    for _ in range(5):
        step(conn, hover)
    mav.arm(conn)
    mav.set_mode(conn, mav.MAIN_OFFBOARD)
    odo, _ = step(conn, hover)
    z0 = odo.z
    for _ in range(40):  # 2 s of sim time at hover + 0.1
        odo, _ = step(conn, hover + 0.1)
    assert odo.z < z0 - 1.0, "lockstep: 2 s sim at thrust hover+0.1: z %.2f -> %.2f (down)" % (z0, odo.z)
    # a slow client: 2 s of wall time without a setpoint is no sim time at all, so no failsafe
    time.sleep(2.0)
    odo, before = step(conn, hover)
    texts = [m.text for m in before if m.get_type() == "STATUSTEXT"]
    hb = mav.wait_heartbeat(conn, 2.0)
    assert hb is not None
    assert mav.main_mode(hb.custom_mode) == mav.MAIN_OFFBOARD, (
        "lockstep: left OFFBOARD (%s) after a 2 s wall-clock pause that advanced no sim time; STATUSTEXT %r"
        % (mav.mode_name(hb.custom_mode), texts)
    )
    assert mav.is_armed(hb)


@pytest.mark.vehicle_args("--lockstep", "--lockstep-timeout", "100ms")
def test_lockstep_timeout_lets_the_offboard_loss_failsafe_run(vehicle):
    """--lockstep-timeout (PX4's lockstep, where the simulator drives time): each step awaits the
    client's setpoint for 100 ms of wall time at most, then the vehicle steps by itself; a client
    that stops sending in OFFBOARD meets the offboard-loss failsafe (COM_OBL_RC_ACT 0: Hold) after
    COM_OF_LOSS_T (1 s) of sim time: 20 steps, about 2 s of wall time."""
    conn = vehicle.connect_offboard()
    hover = mav.param_value(conn, "MPC_THR_HOVER")
    for _ in range(5):
        step(conn, hover)
    mav.arm(conn)
    mav.set_mode(conn, mav.MAIN_OFFBOARD)
    for _ in range(40):
        odo, _ = step(conn, hover + 0.1)
    t_stop = odo.time_usec
    # Setpoints stop: sim time moves on by itself, an agent period per timeout.
    hb = mav.wait_heartbeat(conn, 6.0, lambda h: mav.main_mode(h.custom_mode) != mav.MAIN_OFFBOARD)
    assert hb is not None, "still in OFFBOARD 6 s after the setpoints stopped (--lockstep-timeout 100ms)"
    assert hb.custom_mode == mav.MODE_AUTO_LOITER, mav.mode_name(hb.custom_mode)
    odo = mav.recv(conn, "ODOMETRY", 2.0)
    assert odo is not None, "no ODOMETRY: the vehicle's own steps stopped"
    assert odo.time_usec - t_stop >= 1_000_000, "the failsafe came after only %d us of sim time" % (
        odo.time_usec - t_stop)
    # Setpoints still step the clock (and are proof of life again).
    step(conn, hover)


@pytest.mark.vehicle_args("--lockstep")
def test_reset_user_1(vehicle):
    conn = vehicle.connect_offboard()
    step(conn, 0.0)
    mav.expect_ack(conn, MAV_CMD_USER_1, 2.0, -3.0, -10.0, 0.0, 7)
    odo, _ = step(conn, 0.0)
    pos = (odo.x, odo.y, odo.z)
    assert math.dist(pos, (2.0, -3.0, -10.0)) < 0.2, "after reset to (2, -3, -10): ODOMETRY position %r" % (pos,)
    # NaN: the start point at 3 m altitude, yaw 0, seed + 1
    mav.expect_ack(conn, MAV_CMD_USER_1, NAN, NAN, NAN, NAN, NAN)
    odo, _ = step(conn, 0.0)
    pos = (odo.x, odo.y, odo.z)
    assert math.dist(pos, (0.0, 0.0, -3.0)) < 0.2, "after reset with NaNs: ODOMETRY position %r, expected (0, 0, -3)" % (
        pos,
    )
    hb = mav.wait_heartbeat(conn, 2.0)
    assert hb is not None and not mav.is_armed(hb), "arming state not kept over the reset"
    assert hb.custom_mode == mav.MODE_AUTO_LOITER, "mode not kept over the reset: %s" % mav.mode_name(hb.custom_mode)
