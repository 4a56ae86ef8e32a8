"""Lockstep round trips per second with a pymavlink client, for comparison with the Rust client
(bridge/examples/bench_link.rs): send SET_ATTITUDE_TARGET, wait for the end-of-step ODOMETRY.

    .venv/bin/python -m gustpilot_tools.bench.lockstep_pymavlink [path/to/gustpilot]
    .venv/bin/gustpilot-lockstep-pymavlink [path/to/gustpilot]          # the same
"""
from __future__ import annotations

import math
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink import mavutil

INSTANCE = 8
DEFAULT_BIN = "target/release/gustpilot"
STEPS = 5000


def wait(conn: Any, mtype: str, cond: Callable[[Any], bool] = lambda m: True, timeout: float = 5.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=mtype, blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == 1 and cond(m):
            return m
    raise TimeoutError(mtype)


def run_once(binary: str = DEFAULT_BIN) -> float:
    """One lockstep vehicle, 200 warm-up steps, then STEPS timed round trips: round trips per second."""
    proc = subprocess.Popen([binary, "sim", "--lockstep", "--instance", str(INSTANCE), "--log", "warn"],
                            stdout=subprocess.DEVNULL)
    try:
        conn = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % (14540 + INSTANCE), source_system=1,
                                          source_component=191)
        wait(conn, "HEARTBEAT")
        conn.target_system, conn.target_component = 1, 1
        q_north = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # NED yaw 90: the start heading
        last = [0]

        def step(thrust):
            conn.mav.set_attitude_target_send(0, 1, 1, 0x07, q_north, 0, 0, 0, thrust)
            m = wait(conn, "ODOMETRY", lambda m: m.time_usec > last[0])
            last[0] = m.time_usec

        step(0.42)
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        wait(conn, "COMMAND_ACK", lambda m: m.command == 400)
        conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        wait(conn, "COMMAND_ACK", lambda m: m.command == 176)
        for _ in range(200):
            step(0.42)
        t0 = time.perf_counter()
        for _ in range(STEPS):
            step(0.42)
        return STEPS / (time.perf_counter() - t0)
    finally:
        proc.kill()
        proc.wait()


def main(argv: Sequence[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    binary = argv[0] if len(argv) > 0 else DEFAULT_BIN
    rates = sorted(run_once(binary) for _ in range(3))
    print("lockstep round trips (pymavlink client, %d steps x 3 runs): median %.0f/s (min %.0f, max %.0f)"
          % (STEPS, statistics.median(rates), rates[0], rates[-1]))


if __name__ == "__main__":
    main()
