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


def _tlog_records(data: bytes):
    """Walks a .tlog strictly: (timestamp_us, frame bytes) records, each frame complete."""
    import struct

    i = 0
    while i < len(data):
        assert len(data) - i >= 8 + 8, "a record cut short at byte %d" % i
        (us,) = struct.unpack(">Q", data[i : i + 8])
        stx = data[i + 8]
        assert stx in (0xFD, 0xFE), "record at byte %d: frame starts with 0x%02x" % (i, stx)
        n = data[i + 9]
        if stx == 0xFD:
            signed = data[i + 10] & 1
            length = 10 + n + 2 + (13 if signed else 0)
        else:
            length = 6 + n + 2
        frame = data[i + 8 : i + 8 + length]
        assert len(frame) == length, "a frame cut short at byte %d" % i
        yield us, frame
        i += 8 + length


def test_tlog_holds_only_complete_timestamped_frames(start_vehicle, tmp_path):
    import socket
    import time

    from pymavlink.dialects.v20 import common as m2

    log = tmp_path / "fuzzed.tlog"
    v = start_vehicle("--tlog", str(log))
    conn = v.connect_gcs()
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = m2.MAVLink(None, srcSystem=42, srcComponent=1).ping_encode(1, 2, 0, 0).pack(m2.MAVLink(None, 42, 1))
    datagrams = [
        b"\x00" * 20,
        b"\xfd\x10junk",
        good[:-1] + bytes([good[-1] ^ 0xFF]),  # bad checksum
        b"garbage" + good + b"\xfd\x09\x00",  # one good frame between junk
    ]
    for _ in range(50):
        for d in datagrams:
            junk.sendto(d, ("127.0.0.1", v.vehicle_gcs_port))
    time.sleep(0.5)
    mav.expect_ack(conn, 400, 1)
    assert v.stop() == 0, v.stderr_tail()
    data = log.read_bytes()
    now_us = time.time() * 1e6
    parser = m2.MAVLink(None)
    parser.robust_parsing = False
    pings_in = 0
    for us, frame in _tlog_records(data):
        assert abs(us - now_us) < 3600e6, "timestamp %d is not a wall-clock time of today" % us
        msgs = parser.parse_buffer(frame)
        assert msgs and len(msgs) == 1, "record %r is not one frame" % frame[:16]
        if msgs[0].get_type() == "PING" and msgs[0].get_srcSystem() == 42:
            pings_in += 1
    assert pings_in == 50, "the 50 good PINGs among the junk are logged, once each: %d" % pings_in
