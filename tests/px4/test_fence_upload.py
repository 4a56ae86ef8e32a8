"""PX4-Autopilot test/mavsdk_tests/test_fence_upload.py, ported to `gustpilot sim`, and a geofence
breach in Position mode in the way of PX4's test_multicopter_contingency_geofence.py.

The fence is the mission protocol with mission_type FENCE (MAVSDK's mission_raw upload_geofence)."""

import math
from dataclasses import dataclass, replace
from typing import List

from mavsdk.plugins.mission_raw import MissionRawResult

from autopilot_tester import (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT, MAV_MISSION_TYPE_FENCE, AutopilotTester,
                              FlightMode, raw_mission_item)

MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
# PX4's fence store (STORED_ITEMS in PX4's test).
STORED_ITEMS = 64
# MAVSDK reports MAV_MISSION_INVALID_PARAM1 to 7 as one result.
INVALID = MissionRawResult.INVALID_ARGUMENT


@dataclass(frozen=True)
class FenceItem:
    command: int
    param1: float
    latitude: int
    longitude: int


def _fence(tester: AutopilotTester, items: List[FenceItem]):
    return tester.upload_fence_items([
        raw_mission_item(seq, it.command, MAV_FRAME_GLOBAL_INT, x=it.latitude, y=it.longitude, param1=it.param1,
                         current=1 if seq == 0 else 0, autocontinue=0, mission_type=MAV_MISSION_TYPE_FENCE)
        for seq, it in enumerate(items)])


def test_fence_upload_rejects_malformed_polygons(tester: AutopilotTester) -> None:
    """PX4 case test_fence_upload_rejects_malformed_polygons: an inclusion triangle (3 km around
    home) is stored as uploaded; a vertex replaced by an exclusion vertex, by a vertex with another
    count, or by a circle is refused (INVALID) and the stored triangle stays, and the next upload of
    the triangle succeeds; vertex counts 4, NaN, +-inf, -1, 2, 64.5 and 65536 on every vertex are
    refused (INVALID), the triangle kept; 2.5 and 3.4 round to 3 and the triangle is stored with
    count 3; a waypoint in a fence is UNSUPPORTED."""
    tester.wait_until_ready()
    ct = tester.get_coordinate_transformation()

    def item(command: int, param1: float, north_m: float, east_m: float) -> FenceItem:
        lat, lon = ct.global_from_local(north_m, east_m)
        return FenceItem(command, param1, round(lat * 1e7), round(lon * 1e7))

    def stored() -> List[FenceItem]:
        return [FenceItem(i.command, i.param1, i.x, i.y) for i in tester.download_fence_items()]

    triangle = [item(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 3.0, 3000.0 * math.cos(a), 3000.0 * math.sin(a))
                for a in (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)]
    assert _fence(tester, triangle) == MissionRawResult.SUCCESS
    assert stored() == triangle

    circle = item(MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 50.0, 500.0, -500.0)
    for changed in (replace(triangle[1], command=MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION),
                    replace(triangle[1], param1=4.0), circle):
        label = "vertex replaced by %s" % (changed,)
        assert _fence(tester, [triangle[0], changed, triangle[2]]) == INVALID, label
        assert stored() == triangle, label + ": the active plan changed"
        assert _fence(tester, triangle) == MissionRawResult.SUCCESS, label + ", next upload"

    # The vertex count is checked before it is used, and still rounded to the nearest integer.
    for count in (4.0, math.nan, math.inf, -math.inf, -1.0, 2.0, STORED_ITEMS + 0.5, 65536.0):
        label = "vertex count %s" % count
        assert _fence(tester, [replace(vertex, param1=count) for vertex in triangle]) == INVALID, label
        assert stored() == triangle, label + ": the active plan changed"
    for count in (2.5, 3.4):
        assert _fence(tester, [replace(vertex, param1=count) for vertex in triangle]) \
            == MissionRawResult.SUCCESS, "vertex count %s" % count
        assert stored() == triangle, "vertex count %s" % count

    assert _fence(tester, [replace(triangle[0], command=MAV_CMD_NAV_WAYPOINT, param1=0.0)]) \
        == MissionRawResult.UNSUPPORTED, "item that is not a fence item"
    assert stored() == triangle


def test_geofence_breach_in_position_control_holds(tester: AutopilotTester) -> None:
    """As PX4's test_pilot_is_held_at_contingency_geofence_margin with the fence itself as the limit
    (GF_ACTION 2, PX4's default, Hold; no GF_CONT_H_MARGIN here): an inclusion square 80 m around
    home, take off to 10 m, full forward stick in POSCTL (the vehicle faces east) until the
    failsafe's Hold (60 s); the
    sticks centred for 8 s it is still in Hold, and it went no more than PX4's overshoot (20 m)
    past the fence."""
    tester.wait_until_ready()
    tester.store_home()
    ct = tester.get_coordinate_transformation()
    corners = [(-80.0, -80.0), (80.0, -80.0), (80.0, 80.0), (-80.0, 80.0)]
    square = []
    for n, e in corners:
        lat, lon = ct.global_from_local(n, e)
        square.append(FenceItem(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0, round(lat * 1e7), round(lon * 1e7)))
    assert _fence(tester, square) == MissionRawResult.SUCCESS
    assert tester.get_param_int("GF_ACTION") == 2

    tester.set_takeoff_altitude(10.0)
    tester.arm()
    tester.takeoff()
    tester.wait_until_altitude(10.0, 30)

    furthest = [0.0]  # the largest of |north|, |east|: how far out towards the square's edges

    def track(sample, _user_data=None):
        p = sample.position
        furthest[0] = max(furthest[0], abs(p.north_m), abs(p.east_m))

    handle = tester._telemetry.subscribe_position_velocity_ned(track)
    try:
        tester.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        tester._manual_control.start_position_control()
        # The takeoff ended in Hold: Position mode first (HEARTBEAT is 1 Hz), then the failsafe's Hold.
        assert tester.poll_condition_with_timeout(
            lambda: (tester.send_manual_control(0.1, 0.0, 0.0, 0.5, 0.0) or
                     tester._telemetry.flight_mode() == FlightMode.POSCTL), 3), "not in Position mode"
        deadline_ok = tester.poll_condition_with_timeout(
            lambda: (tester.send_manual_control(0.1, 1.0, 0.0, 0.5, 0.0) or
                     tester._telemetry.flight_mode() == FlightMode.HOLD), 60)
        assert deadline_ok, "no geofence Hold within 60 s (north %.1f m)" % furthest[0]
        tester.send_manual_control(8, 0.0, 0.0, 0.5, 0.0)
        tester.wait_for_flight_mode(FlightMode.HOLD, 1)
    finally:
        tester._telemetry.unsubscribe_position_velocity_ned(handle)
    assert 80.0 <= furthest[0] < 80.0 + 20.0, "went %.1f m out, the fence is at 80 m" % furthest[0]
