"""`gustpilot sim --tlog FILE` writes the standard .tlog format: pymavlink's mavlogdump reads it."""

import subprocess
import sys
from pathlib import Path

import mav


def test_mavlogdump_reads_the_telemetry_log(start_vehicle, tmp_path):
    log = tmp_path / "flight.tlog"
    v = start_vehicle("--tlog", str(log), "--speedup", "2")
    conn = v.connect_gcs()
    mav.expect_ack(conn, 400, 1, 0, 0, 0, 0, 0, 0)  # arm: logged in and out
    seen = list(mav.messages(conn, ["HEARTBEAT"], 2.5))
    assert len(seen) >= 2
    assert v.stop() == 0, v.stderr_tail()
    assert log.stat().st_size > 1000

    dump = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run(
        [sys.executable, str(dump), "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK,ATTITUDE", str(log)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    heartbeats = [l for l in lines if "HEARTBEAT" in l and "autopilot : 12" in l]
    assert len(heartbeats) >= 2, out.stdout[-2000:]
    # What the client sent is logged too, and what the vehicle answered.
    assert any("COMMAND_LONG" in l and "command : 400" in l for l in lines), out.stdout[-2000:]
    assert any("COMMAND_ACK" in l and "command : 400" in l and "result : 0" in l for l in lines)
    assert sum("ATTITUDE" in l for l in lines) > 20
    # Timestamps are wall-clock dates of today, not raw sim time.
    assert any(l.startswith("20") for l in lines), lines[:3]
