"""MAVProxy 1.8.75, headless, on the GCS link.

MAVProxy reads commands from stdin only in its interactive mode (with --daemon or --non-interactive
the main thread just sleeps), so it runs interactive with stdin and stdout on pipes. The strings
matched here are MAVProxy's own:
  "Received %u parameters" / "Received %u parameters (ftp)"   modules/mavproxy_param.py
  say("Mode " + flightmode), say("ARMED"), say("DISARMED")    modules/mavproxy_link.py
  "Got COMMAND_ACK: %s: %s"                                   modules/mavproxy_link.py
  param show: "%-16.16s %s" % (name, value)                   modules/mavproxy_param.py
  status HEARTBEAT: "%u: %s" % (count, msg)                   mavproxy.py
pymavlink names PX4's AUTO.LOITER "LOITER" (mavutil.interpret_px4_mode).
"""

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# the default list less terrain (needs numpy) and adsb (needs PIL), which this lean install lacks
MODULES = "log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,cmdlong,battery,output,layout"


def mavproxy_script() -> str:
    exe = Path(sys.executable).parent / "mavproxy.py"
    if not exe.exists():
        pytest.fail("%s not found: run tools/setup-python.sh" % exe)
    return str(exe)


class MAVProxy:
    def __init__(self, url, cwd):
        env = dict(os.environ, HOME=str(cwd), PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            [sys.executable, mavproxy_script(), "--master=" + url, "--default-modules=" + MODULES],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=str(cwd),
            env=env,
            text=True,
            bufsize=1,
        )
        self.lines = []
        self._q = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def send(self, cmd):
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern, timeout):
        """The first regex match in a line printed from now on (or already queued), else fail."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                pytest.fail("MAVProxy exited (code %s) before printing /%s/; output:\n%s" % (
                    self.proc.poll(), pattern, self.tail()))
            m = rx.search(line)
            if m:
                return m
        pytest.fail("MAVProxy printed no line matching /%s/ within %.0f s; output tail:\n%s" % (
            pattern, timeout, self.tail()))

    def expect_all(self, patterns, timeout):
        """Every regex matched by some line printed from now on, in any order, else fail."""
        rxs = {p: re.compile(p) for p in patterns}
        deadline = time.monotonic() + timeout
        while rxs:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                pytest.fail("MAVProxy exited (code %s) waiting for %s; output:\n%s" % (
                    self.proc.poll(), list(rxs), self.tail()))
            for p in [p for p, rx in rxs.items() if rx.search(line)]:
                del rxs[p]
        if rxs:
            pytest.fail("MAVProxy printed no line matching %s within %.0f s; output tail:\n%s" % (
                list(rxs), timeout, self.tail()))

    def tail(self, n=60):
        return "\n".join(self.lines[-n:])

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # EOF ends the interactive input loop
            except OSError:
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def test_mavproxy_headless(vehicle, tmp_path):
    mp = MAVProxy(vehicle.gcs_url, tmp_path)
    try:
        mp.expect(r"online system %d\b" % (vehicle.instance + 1), 15)
        m = mp.expect(r"Received (\d+) parameters", 40)
        count = int(m.group(1))
        assert count >= 4, "MAVProxy received only %d parameters" % count
        assert not any("Failed to load module" in line for line in mp.lines), mp.tail()

        mp.send("param show MPC_THR_HOVER")
        m = mp.expect(r"MPC_THR_HOVER\s+(\S+)\s*$", 10)
        hover = float(m.group(1))
        assert 0.05 < hover < 0.95, "MAVProxy shows MPC_THR_HOVER %r" % hover
        # an INT32 parameter, which MAVProxy decodes bytewise for autopilot PX4: a small integer
        mp.send("param show COM_OBL_RC_ACT")
        m = mp.expect(r"COM_OBL_RC_ACT\s+(\S+)\s*$", 10)
        assert re.fullmatch(r"-?\d+", m.group(1)) and 0 <= int(m.group(1)) <= 7, (
            "MAVProxy shows COM_OBL_RC_ACT as %r, expected a small integer" % m.group(1)
        )

        mp.send("status HEARTBEAT")
        m = mp.expect(r"HEARTBEAT \{.*\}", 10)
        hb = m.group(0)
        assert "type : 13" in hb and "autopilot : 12" in hb, hb
        assert "custom_mode : %d" % 0x3040000 in hb, "not in AUTO.LOITER: %s" % hb

        # the mode announcement comes from heartbeats; it may already have been printed
        assert any(re.search(r"\bMode LOITER\b", line) for line in mp.lines) or mp.expect(r"\bMode LOITER\b", 5)
        assert not any(re.search(r"\bARMED\b", line) for line in mp.lines), "MAVProxy saw an armed vehicle at start"

        mp.send("arm throttle")
        mp.expect_all([r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", r"\bARMED\b"], 10)
        mp.send("disarm")
        mp.expect_all([r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", r"\bDISARMED\b"], 10)

        # MAVProxy's fence module starts out "healthy" and says "fence breach" as soon as a SYS_STATUS
        # lacks the MAV_SYS_STATUS_GEOFENCE health bit (modules/mavproxy_fence.py handle_sys_status)
        breach = [line for line in mp.lines if "fence breach" in line]
        assert not breach, (
            "MAVProxy announced %r on a vehicle without a fence: SYS_STATUS onboard_control_sensors_health "
            "lacks MAV_SYS_STATUS_GEOFENCE (0x100000)" % breach[0]
        )
    finally:
        mp.stop()
        print("----- MAVProxy output tail -----\n" + mp.tail())
