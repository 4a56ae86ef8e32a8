"""Fixtures that run a real `gustpilot sim` for each test.

The vehicle binary is $GUSTPILOT_BIN, default <repo>/target/release/gustpilot (tools/pytest.sh builds
it). Each vehicle gets its own `--instance N`, so its ports never collide with another vehicle's:
GCS link: vehicle local 18570+N -> clients listen on 127.0.0.1:14550+N;
offboard link: vehicle local 14580+N -> clients listen on 127.0.0.1:14540+N.

Extra vehicle arguments: `@pytest.mark.vehicle_args("--speedup", "5")` on a test using `vehicle`,
or call the `start_vehicle(*args)` factory fixture.
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BIN = REPO / "target" / "release" / "gustpilot"
START_TIMEOUT_S = 15.0
STOP_GRACE_S = 5.0
STDERR_TAIL_LINES = 60

# Instances 0..9 only: with N >= 10 one vehicle's offboard remote port (14540+N) is another's GCS
# remote port (14550+N-10). Tests run one vehicle at a time; a port still held by something else
# (another run, a lingering process) is skipped over.
_INSTANCE_BASE = int(os.environ.get("GUSTPILOT_INSTANCE_BASE", "0"))
_instances = itertools.cycle(range(10))


def pytest_configure(config):
    config.addinivalue_line("markers", "vehicle_args(*args): extra command-line arguments for `gustpilot sim`")


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


def _udp_port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _next_instance() -> int:
    for _ in range(20):
        n = _INSTANCE_BASE + next(_instances)
        if all(_udp_port_free(p) for p in (18570 + n, 14550 + n, 14580 + n, 14540 + n)):
            return n
    raise RuntimeError("no free gustpilot instance: UDP ports 14540-14559/14580-14589/18570-18579 busy")


def _wait_first_datagram(port: int, proc: subprocess.Popen, timeout: float) -> Optional[bytes]:
    """Listen on 127.0.0.1:port until the vehicle sends something (it sends first) or it dies."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.2)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                return None
            try:
                data, _ = s.recvfrom(65535)
                return data
            except socket.timeout:
                continue
        return None
    finally:
        s.close()


@dataclass
class Vehicle:
    """A running `gustpilot sim`. Client ports are where the tests listen (udpin)."""

    instance: int
    args: List[str]
    proc: subprocess.Popen
    stderr_path: Path
    stdout_path: Path
    gcs_port: int  # clients listen here: 14550 + N
    offboard_port: int  # clients listen here: 14540 + N
    vehicle_gcs_port: int  # the vehicle's local GCS port: 18570 + N
    vehicle_offboard_port: int  # the vehicle's local offboard port: 14580 + N
    _conns: list = field(default_factory=list)

    @property
    def gcs_url(self) -> str:
        return "udpin:127.0.0.1:%d" % self.gcs_port

    @property
    def offboard_url(self) -> str:
        return "udpin:127.0.0.1:%d" % self.offboard_port

    def connect_gcs(self, timeout: float = 10.0):
        """pymavlink connection on the GCS link, after the vehicle's first heartbeat."""
        import mav

        conn = mav.connect(self.gcs_port, timeout=timeout)
        self._conns.append(conn)
        return conn

    def connect_offboard(self, timeout: float = 10.0):
        """pymavlink connection on the offboard link, after the vehicle's first heartbeat."""
        import mav

        conn = mav.connect(self.offboard_port, timeout=timeout)
        self._conns.append(conn)
        return conn

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stderr_tail(self, lines: int = STDERR_TAIL_LINES) -> str:
        try:
            text = self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def close_connections(self):
        for c in self._conns:
            try:
                c.close()
            except Exception:
                pass
        self._conns.clear()

    def stop(self) -> Optional[int]:
        """SIGINT, then SIGKILL after STOP_GRACE_S. Returns the exit code."""
        self.close_connections()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        return self.proc.returncode


def _binary() -> Path:
    return Path(os.environ.get("GUSTPILOT_BIN", str(DEFAULT_BIN)))


def _start(tmp_path: Path, extra_args) -> Vehicle:
    binary = _binary()
    if not binary.exists():
        pytest.fail("vehicle binary %s not found: build it with `cargo build --release --bin gustpilot`" % binary)
    n = _next_instance()
    args = [str(binary), "sim", "--instance", str(n)] + [str(a) for a in extra_args]
    stderr_path = tmp_path / ("gustpilot-%d.stderr" % n)
    stdout_path = tmp_path / ("gustpilot-%d.stdout" % n)
    env = dict(os.environ)
    env.setdefault("RUST_BACKTRACE", "1")
    with open(stderr_path, "wb") as err, open(stdout_path, "wb") as out:
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=str(tmp_path), env=env)
    v = Vehicle(
        instance=n,
        args=args,
        proc=proc,
        stderr_path=stderr_path,
        stdout_path=stdout_path,
        gcs_port=14550 + n,
        offboard_port=14540 + n,
        vehicle_gcs_port=18570 + n,
        vehicle_offboard_port=14580 + n,
    )
    first = _wait_first_datagram(v.gcs_port, proc, START_TIMEOUT_S)
    if first is None:
        code = v.stop()
        pytest.fail(
            "`%s` sent nothing to 127.0.0.1:%d within %.0f s (exit code %s); stderr tail:\n%s"
            % (" ".join(args), v.gcs_port, START_TIMEOUT_S, code, v.stderr_tail())
        )
    if first[:1] != b"\xfd":
        v.stop()
        pytest.fail("first datagram on the GCS link is not MAVLink 2 (starts with 0x%02x, not 0xfd)" % first[0])
    return v


def _report(request, vehicles):
    rep = getattr(request.node, "rep_call", None)
    failed = rep is None or rep.failed
    for v in vehicles:
        died = v.proc.poll() is not None
        code = v.stop()
        if failed or died:
            print(
                "\n----- `%s` (exit code %s%s), stderr tail -----\n%s\n-----"
                % (" ".join(v.args), code, ", died during the test" if died else "", v.stderr_tail())
            )


@pytest.fixture
def start_vehicle(request, tmp_path):
    """Factory: start_vehicle(*extra_args) -> Vehicle. All are stopped at teardown."""
    vehicles: List[Vehicle] = []

    def start(*extra_args):
        v = _start(tmp_path, extra_args)
        vehicles.append(v)
        return v

    yield start
    _report(request, vehicles)


@pytest.fixture
def vehicle(request, start_vehicle):
    """A running vehicle with the arguments of the test's `vehicle_args` marker (if any)."""
    marker = request.node.get_closest_marker("vehicle_args")
    args = marker.args if marker is not None else ()
    v = start_vehicle(*args)
    yield v
    assert v.alive(), "the vehicle exited during the test with code %s" % v.proc.returncode
