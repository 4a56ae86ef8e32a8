"""PX4-Autopilot test/mavsdk_tests/test_mavlink_param_validation.py, ported to `gustpilot sim`.

PX4's script: a mission item or a COMMAND_LONG that sets a parameter slot its MAV_CMD does not use
is refused (MAV_MISSION_INVALID_PARAMn, MAV_RESULT_DENIED); the same with those slots 0 or NaN is
accepted. Same items, same commands, same 5 s receive timeout, with pymavlink on the offboard/API
link (PX4's udp://:14540). PX4 addresses system 1; here the vehicle's own id (instance + 1).
"""

import math
import time
from typing import Any, Dict, List, Optional

import pytest
from pymavlink import mavutil

TIMEOUT_S = 5.0

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_PARAM2 = 7
MAV_MISSION_INVALID_PARAM3 = 8
MAV_MISSION_INVALID_PARAM5 = 10
MAV_RESULT_DENIED = 2

MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_MISSION = 2

CMD_NAV_WAYPOINT = 16
CMD_NAV_RTL = 20
CMD_NAV_TAKEOFF = 22
CMD_NAV_DELAY = 93
CMD_COMPONENT_ARM_DISARM = 400

NAN = math.nan
INT32_MAX = 2_147_483_647
LAT, LON, ALT = 473_977_420, 85_456_060, 50.0


@pytest.fixture
def mav(vehicle):
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % vehicle.offboard_port, source_system=255)
    assert conn.wait_heartbeat(timeout=15) is not None, "no heartbeat"
    yield conn
    conn.close()


def _item(seq: int, cmd: int, frame: int, p1: float = NAN, p2: float = NAN, p3: float = NAN,
          p4: float = NAN, x: int = INT32_MAX, y: int = INT32_MAX, z: float = 0.0,
          current: int = 0) -> Dict[str, Any]:
    return dict(seq=seq, cmd=cmd, frame=frame, current=current, p1=p1, p2=p2, p3=p3, p4=p4, x=x, y=y, z=z)


def _upload_mission(mav: Any, items: List[Dict[str, Any]]) -> Optional[int]:
    """The MISSION_ITEM_INT upload; the MAV_MISSION_RESULT of the MISSION_ACK, None on a timeout."""
    mav.mav.mission_count_send(mav.target_system, mav.target_component, len(items), 0)
    deadline = time.monotonic() + TIMEOUT_S * (len(items) + 2)
    while time.monotonic() < deadline:
        msg = mav.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                             timeout=TIMEOUT_S)
        if msg is None:
            return None
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        it = items[msg.seq]
        mav.mav.mission_item_int_send(mav.target_system, mav.target_component, it["seq"], it["frame"], it["cmd"],
                                      it["current"], 1, it["p1"], it["p2"], it["p3"], it["p4"], it["x"], it["y"],
                                      it["z"], 0)
    return None


def _send_command(mav: Any, cmd: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0, p4: float = 0.0,
                  p5: float = 0.0, p6: float = 0.0, p7: float = 0.0) -> Optional[int]:
    mav.mav.command_long_send(mav.target_system, mav.target_component, cmd, 0, p1, p2, p3, p4, p5, p6, p7)
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        msg = mav.recv_match(type="COMMAND_ACK", blocking=True, timeout=TIMEOUT_S)
        if msg is not None and msg.command == cmd:
            return int(msg.result)
    return None


def test_mission_upload_param_validation(mav) -> None:
    """PX4 cases 1-7 (run_mission_tests): NAV_WAYPOINT, NAV_RTL, NAV_DELAY, NAV_TAKEOFF items."""
    assert _upload_mission(mav, [_item(0, CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT, p1=0.0, p2=2.0, x=LAT, y=LON,
                                       z=ALT, current=1)]) == MAV_MISSION_ACCEPTED, "1. valid NAV_WAYPOINT"
    assert _upload_mission(mav, [_item(0, CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT, p1=0.0, p2=2.0, p3=1.0, x=LAT,
                                       y=LON, z=ALT, current=1)]) == MAV_MISSION_INVALID_PARAM3, \
        "2. NAV_WAYPOINT param3"
    assert _upload_mission(mav, [_item(0, CMD_NAV_RTL, MAV_FRAME_GLOBAL_INT, p1=1.0, x=LAT, y=LON, z=ALT,
                                       current=1)]) == MAV_MISSION_INVALID_PARAM1, "3. NAV_RTL param1"
    assert _upload_mission(mav, [_item(0, CMD_NAV_RTL, MAV_FRAME_GLOBAL_INT, x=LAT, y=LON, z=ALT,
                                       current=1)]) == MAV_MISSION_ACCEPTED, "4. NAV_RTL all NaN"
    assert _upload_mission(mav, [_item(0, CMD_NAV_DELAY, MAV_FRAME_MISSION, p1=10.0, x=42, y=0,
                                       z=0.0)]) == MAV_MISSION_INVALID_PARAM5, "5. NAV_DELAY x = 42"
    assert _upload_mission(mav, [_item(0, CMD_NAV_DELAY, MAV_FRAME_MISSION, p1=10.0, x=0, y=0,
                                       z=0.0)]) == MAV_MISSION_ACCEPTED, "6. valid NAV_DELAY"
    assert _upload_mission(mav, [_item(0, CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_INT, p2=5.0, x=LAT, y=LON, z=ALT,
                                       current=1)]) == MAV_MISSION_INVALID_PARAM2, "7. NAV_TAKEOFF param2"


def test_command_param_validation(mav) -> None:
    """PX4 cases 8-12 (run_command_tests): COMPONENT_ARM_DISARM, NAV_RTL, NAV_WAYPOINT commands."""
    result = _send_command(mav, CMD_COMPONENT_ARM_DISARM, p1=0.0, p2=0.0)
    assert result is not None and result != MAV_RESULT_DENIED, "8. valid ARM_DISARM: %s" % result
    assert _send_command(mav, CMD_COMPONENT_ARM_DISARM, p1=0.0, p2=0.0, p3=1.0) == MAV_RESULT_DENIED, \
        "9. ARM_DISARM param3"
    assert _send_command(mav, CMD_NAV_RTL, p1=1.0) == MAV_RESULT_DENIED, "10. NAV_RTL param1"
    result = _send_command(mav, CMD_NAV_RTL)
    assert result is not None and result != MAV_RESULT_DENIED, "11. NAV_RTL all zero: %s" % result
    assert _send_command(mav, CMD_NAV_WAYPOINT, p1=0.0, p2=2.0, p3=1.0, p4=0.0) == MAV_RESULT_DENIED, \
        "12. NAV_WAYPOINT param3"
