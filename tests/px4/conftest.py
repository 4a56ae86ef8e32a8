"""Fixtures of the PX4 test port: a real `gustpilot sim` per test, and PX4's AutopilotTester on it.

The vehicle binary is $GUSTPILOT_BIN (default <repo>/target/release/gustpilot). Each test starts its
own vehicle with `--instance N` (N in 0..9, the first whose ports are free) in calm air
(calm_air.toml), at `--speedup` $GUSTPILOT_PX4_SPEEDUP (default 1; PX4's runner has --speed-factor,
and the cases' timeouts are in autopilot time, so they hold at any speed-up). `tester` connects
MAVSDK to the offboard/API link, as PX4's runner connects to udp://:14540; `vehicle` is the process
(its ports) for the cases that talk pymavlink to it, as PX4's parameter-validation script does.
Extra vehicle arguments: `@pytest.mark.vehicle_args(...)`.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import pytest

from autopilot_tester import AutopilotTester

REPO = Path(__file__).resolve().parents[2]
CALM_AIR = Path(__file__).resolve().parent / "calm_air.toml"
START_TIMEOUT_S = 15.0


def pytest_configure(config):
    config.addinivalue_line("markers", "vehicle_args(*args): extra command-line arguments for `gustpilot sim`")


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


@dataclass
class Vehicle:
    instance: int
    args: List[str]
    proc: subprocess.Popen
    stderr_path: Path

    @property
    def gcs_port(self) -> int:
        return 14550 + self.instance

    @property
    def offboard_port(self) -> int:
        return 14540 + self.instance

    @property
    def system_id(self) -> int:
        return self.instance + 1

    def stderr_tail(self, lines: int = 60) -> str:
        try:
            return "\n".join(self.stderr_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self) -> Optional[int]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        return self.proc.returncode


def _port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _free_instance() -> int:
    for n in range(10):
        if all(_port_free(p) for p in (18570 + n, 14550 + n, 14580 + n, 14540 + n)):
            return n
    raise RuntimeError("no free gustpilot instance among 0..9")


def _wait_first_datagram(port: int, proc: subprocess.Popen, timeout: float) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.2)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                s.recvfrom(65535)
                return True
            except socket.timeout:
                continue
        return False
    finally:
        s.close()


@pytest.fixture
def vehicle(request, tmp_path):
    binary = Path(os.environ.get("GUSTPILOT_BIN", str(REPO / "target" / "release" / "gustpilot")))
    if not binary.exists():
        pytest.fail("vehicle binary %s not found: build it with `cargo build --release --bin gustpilot`" % binary)
    marker = request.node.get_closest_marker("vehicle_args")
    extra = [str(a) for a in marker.args] if marker is not None else []
    n = _free_instance()
    args = [str(binary), "sim", "--instance", str(n), "--config", str(CALM_AIR),
            "--speedup", os.environ.get("GUSTPILOT_PX4_SPEEDUP", "1")] + extra
    stderr_path = tmp_path / "gustpilot.stderr"
    with open(stderr_path, "wb") as err:
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                cwd=str(tmp_path))
    v = Vehicle(n, args, proc, stderr_path)
    if not _wait_first_datagram(v.gcs_port, proc, START_TIMEOUT_S):
        code = v.stop()
        pytest.fail("`%s` sent nothing within %.0f s (exit %s):\n%s" % (" ".join(args), START_TIMEOUT_S, code,
                                                                       v.stderr_tail()))
    yield v
    died = proc.poll() is not None
    code = v.stop()
    rep = getattr(request.node, "rep_call", None)
    if rep is None or rep.failed or died:
        print("\n----- `%s` (exit %s), stderr tail -----\n%s" % (" ".join(args), code, v.stderr_tail()))
    assert not died, "the vehicle exited during the test with code %s" % code


@pytest.fixture
def tester(vehicle):
    """PX4's AutopilotTester connected to the vehicle's offboard/API link (PX4's udp://:14540)."""
    t = AutopilotTester()
    t.connect("udpin://0.0.0.0:%d" % vehicle.offboard_port)
    try:
        yield t
    finally:
        failures = t.close()
    assert not failures, "%d checks failed in callbacks, first: %s" % (len(failures), failures[0])
