"""Shared pymavlink helpers for the gustpilot SITL tests.

Everything here talks to a real `gustpilot sim` over UDP; nothing is mocked. The helpers wait with
bounded timeouts and return None (or raise AssertionError with a clear message) instead of hanging.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from typing import Callable, Iterable, Optional

from pymavlink import mavutil

mavlink = mavutil.mavlink

VEHICLE_SYSID = 1  # instance 0; `--instance N` is system N + 1 (PX4 SITL), read from the HEARTBEAT
VEHICLE_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
GCS_SYSID = 255

# PX4 custom_mode = (main << 16) | (sub << 24)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6
MODE_OFFBOARD = 0x60000
MODE_POSCTL = 0x30000
MODE_AUTO_LOITER = 0x3040000
MODE_AUTO_MISSION = 0x4040000
MODE_AUTO_TAKEOFF = 0x2040000
MODE_AUTO_LAND = 0x6040000
MODE_AUTO_RTL = 0x5040000

MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}

# level attitude, NED -> FRD: identity quaternion (w, x, y, z)
LEVEL_Q = (1.0, 0.0, 0.0, 0.0)
# ignore body roll, pitch and yaw rate: attitude + thrust, as MAVSDK sends it
ATTITUDE_THRUST_MASK = 0x07


def main_mode(custom_mode: int) -> int:
    return (custom_mode >> 16) & 0xFF


def sub_mode(custom_mode: int) -> int:
    return (custom_mode >> 24) & 0xFF


def mode_name(custom_mode: int) -> str:
    return mavutil.interpret_px4_mode(0, custom_mode) + " (0x%x)" % custom_mode


def is_armed(hb) -> bool:
    return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def result_name(result: int) -> str:
    return "%s(%d)" % (MAV_RESULT_NAMES.get(result, "?"), result)


# --------------------------------------------------------------------------------------------
# Connections


def connect(port: int, timeout: float = 10.0, source_system: int = GCS_SYSID, source_component: int = 0):
    """Listen on 127.0.0.1:port (the vehicle sends first) and wait for the vehicle's heartbeat.

    Returns a pymavlink connection whose target is the vehicle (system id from its HEARTBEAT:
    instance + 1; component 1), with a send lock attached (`conn.send_lock`) so that a setpoint
    thread and the test can both send.
    """
    conn = mavutil.mavlink_connection(
        "udpin:127.0.0.1:%d" % port, source_system=source_system, source_component=source_component
    )
    conn.send_lock = threading.RLock()
    conn.vehicle_sysid = None
    hb = wait_heartbeat(conn, timeout=timeout)
    if hb is None:
        conn.close()
        raise AssertionError("no HEARTBEAT from the vehicle on udp port %d within %.0f s" % (port, timeout))
    conn.target_system = hb.get_srcSystem()
    conn.target_component = hb.get_srcComponent()
    conn.vehicle_sysid = conn.target_system
    conn.first_heartbeat = hb
    return conn


def from_vehicle(msg, conn=None) -> bool:
    """From the autopilot: component 1 of the connection's vehicle (before its first HEARTBEAT: any
    system whose HEARTBEAT names an autopilot)."""
    if msg.get_srcComponent() != VEHICLE_COMPID:
        return False
    sysid = getattr(conn, "vehicle_sysid", None)
    if sysid is not None:
        return msg.get_srcSystem() == sysid
    if msg.get_type() == "HEARTBEAT":
        return msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type != mavlink.MAV_TYPE_GCS
    return conn is None and msg.get_srcSystem() == VEHICLE_SYSID


def recv(conn, types, timeout: float, cond: Optional[Callable] = None):
    """The next message from the vehicle of one of `types` (None: any) that satisfies `cond`, or None."""
    if isinstance(types, str):
        types = [types]
    types = list(types) if types else None
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        msg = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.5))
        if msg is None:
            continue
        if msg.get_type() == "BAD_DATA" or not from_vehicle(msg, conn):
            continue
        if cond is None or cond(msg):
            return msg


def messages(conn, types, duration: float):
    """Yield every message from the vehicle of one of `types` (None: any) for `duration` seconds."""
    if isinstance(types, str):
        types = [types]
    types = list(types) if types else None
    deadline = time.monotonic() + duration
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        msg = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
        if msg is not None and msg.get_type() != "BAD_DATA" and from_vehicle(msg, conn):
            yield msg


def wait_heartbeat(conn, timeout: float = 5.0, cond: Optional[Callable] = None):
    """The next HEARTBEAT from the autopilot (1, 1) satisfying cond, or None."""
    return recv(conn, "HEARTBEAT", timeout, cond)


def wait_mode(conn, custom_mode_pred: Callable[[int], bool], timeout: float):
    return wait_heartbeat(conn, timeout, lambda hb: custom_mode_pred(hb.custom_mode))


def wait_armed(conn, armed: bool, timeout: float):
    return wait_heartbeat(conn, timeout, lambda hb: is_armed(hb) == armed)


# --------------------------------------------------------------------------------------------
# Commands


def send_command_long(conn, command: int, *params: float, target_component: Optional[int] = None, confirmation=0):
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    tc = conn.target_component if target_component is None else target_component
    with conn.send_lock:
        conn.mav.command_long_send(conn.target_system, tc, command, confirmation, *p)


def command_long(conn, command: int, *params: float, timeout: float = 5.0, target_component: Optional[int] = None):
    """Send COMMAND_LONG and return its final COMMAND_ACK (IN_PROGRESS acks are skipped), or None."""
    send_command_long(conn, command, *params, target_component=target_component)
    return recv(
        conn,
        "COMMAND_ACK",
        timeout,
        lambda m: m.command == command and m.result != mavlink.MAV_RESULT_IN_PROGRESS,
    )


def expect_ack(conn, command: int, *params: float, result: int = 0, timeout: float = 5.0, **kw):
    ack = command_long(conn, command, *params, timeout=timeout, **kw)
    assert ack is not None, "no COMMAND_ACK for command %d within %.0f s" % (command, timeout)
    assert ack.result == result, "COMMAND_ACK for command %d: result %s, expected %s" % (
        command,
        result_name(ack.result),
        result_name(result),
    )
    return ack


def arm(conn, timeout: float = 5.0):
    """Arm (400, param1 1): expect ACCEPTED and a heartbeat with SAFETY_ARMED."""
    expect_ack(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    hb = wait_armed(conn, True, timeout)
    assert hb is not None, "arm was ACCEPTED but no HEARTBEAT with SAFETY_ARMED (128) within %.0f s" % timeout
    return hb


def set_mode(conn, main: int, sub: int = 0, result: int = 0, timeout: float = 5.0):
    """DO_SET_MODE (176) with base mode 1 (custom), PX4 main and sub mode; checks the ACK result."""
    return expect_ack(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub, result=result, timeout=timeout)


# --------------------------------------------------------------------------------------------
# Parameters

INT_PARAM_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8,
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_UINT16,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_UINT32,
    mavlink.MAV_PARAM_TYPE_INT32,
}


def param_id(msg) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


def decode_param(msg):
    """PX4 encodes integer parameters bytewise in the float field (PARAM_ENCODE_BYTEWISE)."""
    if msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        return msg.param_value
    raw = struct.pack("<f", msg.param_value)
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", raw)[0]
    if msg.param_type == mavlink.MAV_PARAM_TYPE_UINT32:
        return struct.unpack("<I", raw)[0]
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT16:
        return struct.unpack("<h", raw[:2])[0]
    if msg.param_type == mavlink.MAV_PARAM_TYPE_UINT16:
        return struct.unpack("<H", raw[:2])[0]
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT8:
        return struct.unpack("<b", raw[:1])[0]
    if msg.param_type == mavlink.MAV_PARAM_TYPE_UINT8:
        return struct.unpack("<B", raw[:1])[0]
    return msg.param_value


def encode_param(value, param_type: int) -> float:
    """The float to put in PARAM_SET.param_value, PX4 style (bytewise for integers)."""
    if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        return float(value)
    fmt = {
        mavlink.MAV_PARAM_TYPE_INT32: "<i",
        mavlink.MAV_PARAM_TYPE_UINT32: "<I",
        mavlink.MAV_PARAM_TYPE_INT16: "<hxx",
        mavlink.MAV_PARAM_TYPE_UINT16: "<Hxx",
        mavlink.MAV_PARAM_TYPE_INT8: "<bxxx",
        mavlink.MAV_PARAM_TYPE_UINT8: "<Bxxx",
    }[param_type]
    return struct.unpack("<f", struct.pack(fmt, int(value)))[0]


def _name_bytes(name: str) -> bytes:
    return name.encode("ascii")


def read_all_params(conn, timeout: float = 15.0):
    """PARAM_REQUEST_LIST once; collect PARAM_VALUEs until every index 0..count-1 was seen.

    Returns (count, by_index) where by_index maps index -> PARAM_VALUE message. No re-requests:
    on loopback the vehicle is expected to deliver the whole list. Raises AssertionError on an
    inconsistent param_count, an out-of-range index, or a timeout (listing the missing indices).
    """
    with conn.send_lock:
        conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    by_index = {}
    count = None
    deadline = time.monotonic() + timeout
    while count is None or len(by_index) < count:
        left = deadline - time.monotonic()
        if left <= 0:
            missing = "?" if count is None else sorted(set(range(count)) - set(by_index))[:20]
            raise AssertionError(
                "PARAM_REQUEST_LIST: got %d distinct PARAM_VALUEs of param_count %s within %.0f s; missing indices %s"
                % (len(by_index), count, timeout, missing)
            )
        msg = recv(conn, "PARAM_VALUE", left)
        if msg is None:
            continue
        if count is None:
            count = msg.param_count
            assert count > 0, "PARAM_VALUE with param_count 0"
        assert msg.param_count == count, "PARAM_VALUE %s: param_count %d, earlier %d" % (
            param_id(msg),
            msg.param_count,
            count,
        )
        assert 0 <= msg.param_index < count, "PARAM_VALUE %s: param_index %d outside 0..%d" % (
            param_id(msg),
            msg.param_index,
            count - 1,
        )
        prev = by_index.get(msg.param_index)
        assert prev is None or param_id(prev) == param_id(msg), "param_index %d is both %s and %s" % (
            msg.param_index,
            param_id(prev),
            param_id(msg),
        )
        by_index[msg.param_index] = msg
    return count, by_index


def read_param(conn, name: str, timeout: float = 3.0):
    """PARAM_REQUEST_READ by name; returns the PARAM_VALUE message (decode with decode_param)."""
    with conn.send_lock:
        conn.mav.param_request_read_send(conn.target_system, conn.target_component, _name_bytes(name), -1)
    msg = recv(conn, "PARAM_VALUE", timeout, lambda m: param_id(m) == name)
    assert msg is not None, "no PARAM_VALUE for %s within %.0f s of PARAM_REQUEST_READ" % (name, timeout)
    return msg


def read_param_by_index(conn, index: int, timeout: float = 3.0):
    with conn.send_lock:
        conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"", index)
    msg = recv(conn, "PARAM_VALUE", timeout, lambda m: m.param_index == index)
    assert msg is not None, "no PARAM_VALUE for index %d within %.0f s of PARAM_REQUEST_READ" % (index, timeout)
    return msg


def set_param(conn, name: str, value, param_type: int, timeout: float = 3.0):
    """PARAM_SET; returns the PARAM_VALUE the vehicle answers with."""
    with conn.send_lock:
        conn.mav.param_set_send(
            conn.target_system, conn.target_component, _name_bytes(name), encode_param(value, param_type), param_type
        )
    msg = recv(conn, "PARAM_VALUE", timeout, lambda m: param_id(m) == name)
    assert msg is not None, "no PARAM_VALUE for %s within %.0f s of PARAM_SET" % (name, timeout)
    return msg


def param_value(conn, name: str):
    return decode_param(read_param(conn, name))


# --------------------------------------------------------------------------------------------
# Offboard setpoint stream


class SetpointStream:
    """Sends SET_ATTITUDE_TARGET at `rate_hz` from a thread until stopped.

    `thrust` and `q` may be changed while it runs. `last_sent` is the monotonic time of the last
    setpoint sent; `sent` counts them.
    """

    def __init__(self, conn, thrust: float, q=LEVEL_Q, rate_hz: float = 20.0, type_mask: int = ATTITUDE_THRUST_MASK):
        self.conn = conn
        self.thrust = thrust
        self.q = q
        self.period = 1.0 / rate_hz
        self.type_mask = type_mask
        self.sent = 0
        self.last_sent = None
        self.error = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoint-stream", daemon=True)
        self._t0 = time.monotonic()

    def start(self):
        self._thread.start()
        return self

    def _run(self):
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                time_boot_ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
                with self.conn.send_lock:
                    self.conn.mav.set_attitude_target_send(
                        time_boot_ms,
                        self.conn.target_system,
                        self.conn.target_component,
                        self.type_mask,
                        list(self.q),
                        0.0,
                        0.0,
                        0.0,
                        float(self.thrust),
                    )
                self.sent += 1
                self.last_sent = time.monotonic()
                next_t += self.period
                delay = next_t - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    next_t = time.monotonic()
        except Exception as e:  # surfaced by stop()
            self.error = e

    def stop(self):
        """Stop the stream; returns the monotonic time of the last setpoint sent."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self.error is not None:
            raise self.error
        return self.last_sent

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


# --------------------------------------------------------------------------------------------
# Geometry


EARTH_RADIUS = 6378137.0


def offset_latlon(lat_deg: float, lon_deg: float, north_m: float, east_m: float):
    """lat/lon (deg) moved by north/east metres (flat earth, fine for tens of metres)."""
    dlat = math.degrees(north_m / EARTH_RADIUS)
    dlon = math.degrees(east_m / (EARTH_RADIUS * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    n = math.radians(lat2 - lat1) * EARTH_RADIUS
    e = math.radians(lon2 - lon1) * EARTH_RADIUS * math.cos(math.radians((lat1 + lat2) / 2))
    return math.hypot(n, e)


def statustexts(msgs: Iterable) -> list:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
