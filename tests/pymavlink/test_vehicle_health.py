"""What PX4's mavsdk_tests read of a vehicle's health, with pymavlink against the real vehicle:
SYS_STATUS's bits as MAVSDK's `telemetry.health()` derives them (armable, local and global
position), HOME_POSITION on request and on a change, EXTENDED_SYS_STATE, and the geofence: the
FENCE mission list (upload, download, bad input refused with the old fence kept) and a breach in
flight, which holds by default (GF_ACTION 2)."""

import math
import time

import pytest

import mav
from mav import mavlink

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
S = mavlink  # the MAV_SYS_STATUS_* bits


def mavsdk_health(s):
    """(is_armable, is_local_position_ok, is_global_position_ok), as MAVSDK's process_sys_status."""
    ok = lambda bit: bool(s.onboard_control_sensors_present & bit) and bool(s.onboard_control_sensors_health & bit)
    glob = ok(S.MAV_SYS_STATUS_SENSOR_GPS)
    local = glob or ok(S.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW) or ok(S.MAV_SYS_STATUS_SENSOR_VISION_POSITION)
    return bool(s.onboard_control_sensors_health & S.MAV_SYS_STATUS_PREARM_CHECK), local, glob


def sys_status(conn, cond=None, timeout=3.0):
    m = mav.recv(conn, "SYS_STATUS", timeout, cond)
    assert m is not None, "no SYS_STATUS within %.0f s" % timeout
    return m


def home(conn):
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    h = mav.recv(conn, "HOME_POSITION", 2.0)
    assert h is not None, "no HOME_POSITION after REQUEST_MESSAGE 242"
    return h


def fence_items(lat, lon, half_m=50.0):
    """A square inclusion polygon of half-width half_m about (lat, lon) and an exclusion circle."""
    corners = [(half_m, half_m), (half_m, -half_m), (-half_m, -half_m), (-half_m, half_m)]
    items = [
        (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0) + mav.offset_latlon(lat, lon, n, e) for n, e in corners
    ]
    items.append((mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0) + mav.offset_latlon(lat, lon, half_m / 2, 0.0))
    return items


def upload_fence(conn, items, timeout=10.0):
    """Upload (command, param1, lat, lon) items as the fence; the MISSION_ACK's result."""
    with conn.send_lock:
        conn.mav.mission_count_send(conn.target_system, conn.target_component, len(items), FENCE)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = mav.recv(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], deadline - time.monotonic())
        if m is None:
            break
        if m.get_type() == "MISSION_ACK":
            assert m.mission_type == FENCE
            return m.type
        assert m.mission_type == FENCE, "a fence upload asks for fence items"
        command, p1, lat, lon = items[m.seq]
        lat_i = int(round(lat * 1e7)) if math.isfinite(lat) else 0
        with conn.send_lock:
            conn.mav.mission_item_int_send(
                conn.target_system, conn.target_component, m.seq, mavlink.MAV_FRAME_GLOBAL_INT, command, 0, 1,
                p1, 0.0, 0.0, 0.0, lat_i, int(round(lon * 1e7)), 0.0, FENCE,
            )
    pytest.fail("fence upload: no MISSION_ACK within %.0f s" % timeout)


def download_fence(conn, timeout=5.0):
    with conn.send_lock:
        conn.mav.mission_request_list_send(conn.target_system, conn.target_component, FENCE)
    c = mav.recv(conn, "MISSION_COUNT", timeout, lambda m: m.mission_type == FENCE)
    assert c is not None, "no MISSION_COUNT for the fence"
    items = []
    for seq in range(c.count):
        with conn.send_lock:
            conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq, FENCE)
        it = mav.recv(conn, "MISSION_ITEM_INT", timeout, lambda m, s=seq: m.seq == s)
        assert it is not None, "no fence item %d" % seq
        items.append((it.command, it.param1, it.x, it.y))
    return items


def as_stored(items):
    return [(c, p1, int(round(lat * 1e7)), int(round(lon * 1e7))) for c, p1, lat, lon in items]


@pytest.mark.vehicle_args("--speedup", "4")
def test_health_home_and_landed_state_as_mavsdk_reads_them(vehicle):
    conn = vehicle.connect_gcs()
    assert mavsdk_health(sys_status(conn)) == (True, True, True), "a healthy vehicle on the ground"
    e = mav.recv(conn, "EXTENDED_SYS_STATE", 3.0)
    assert e is not None and e.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert e.vtol_state == mavlink.MAV_VTOL_STATE_UNDEFINED, "PX4 on a multicopter"
    h = home(conn)
    # DO_SET_HOME 10 m north: a HOME_POSITION with it comes without being asked.
    lat, lon = mav.offset_latlon(h.latitude / 1e7, h.longitude / 1e7, 10.0, 0.0)
    mav.expect_ack(conn, mavlink.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, h.altitude / 1e3)
    moved = mav.recv(conn, "HOME_POSITION", 1.0, lambda m: m.latitude > h.latitude + 500)
    assert moved is not None, "no HOME_POSITION within 1 s of DO_SET_HOME (the 0.5 Hz stream alone is slower)"
    # Takeoff: TAKEOFF then IN_AIR.
    mav.arm(conn)
    mav.expect_ack(conn, mavlink.MAV_CMD_NAV_TAKEOFF)
    states = set()
    for m in mav.messages(conn, "EXTENDED_SYS_STATE", 6.0):
        states.add(m.landed_state)
    assert mavlink.MAV_LANDED_STATE_TAKEOFF in states and mavlink.MAV_LANDED_STATE_IN_AIR in states, states


@pytest.mark.vehicle_args("--speedup", "4")
def test_fence_upload_download_and_bad_input(vehicle):
    conn = vehicle.connect_gcs()
    h = home(conn)
    lat, lon = h.latitude / 1e7, h.longitude / 1e7
    good = fence_items(lat, lon)
    assert upload_fence(conn, good) == mavlink.MAV_MISSION_ACCEPTED
    assert download_fence(conn) == as_stored(good)
    incl = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    two = [(incl, 2.0, lat, lon), (incl, 2.0) + mav.offset_latlon(lat, lon, 10.0, 0.0)]
    mismatched = list(good)
    mismatched[2] = (incl, 3.0) + mismatched[2][2:]
    waypoint = list(good)
    waypoint[4] = (mavlink.MAV_CMD_NAV_WAYPOINT, 0.0) + waypoint[4][2:]
    nan_radius = list(good)
    nan_radius[4] = (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, float("nan")) + nan_radius[4][2:]
    nan_count = [(incl, float("nan")) + item[2:] if item[0] == incl else item for item in good]
    for name, items, result in [
        ("2 vertices", two, mavlink.MAV_MISSION_INVALID_PARAM1),
        ("a NaN vertex count", nan_count, mavlink.MAV_MISSION_INVALID_PARAM1),
        ("vertex counts 4 and 3", mismatched, mavlink.MAV_MISSION_INVALID_PARAM1),
        ("a waypoint in a fence", waypoint, mavlink.MAV_MISSION_UNSUPPORTED),
        ("a NaN radius", nan_radius, mavlink.MAV_MISSION_INVALID_PARAM1),
    ]:
        assert upload_fence(conn, items) == result, name
        assert download_fence(conn) == as_stored(good), "%s: the old fence is kept" % name
    # A fence: SYS_STATUS reports GEOFENCE present, and healthy inside it.
    s = sys_status(conn, lambda m: m.onboard_control_sensors_present & S.MAV_SYS_STATUS_GEOFENCE)
    assert s.onboard_control_sensors_health & S.MAV_SYS_STATUS_GEOFENCE
    with conn.send_lock:
        conn.mav.mission_clear_all_send(conn.target_system, conn.target_component, FENCE)
    ack = mav.recv(conn, "MISSION_ACK", 3.0, lambda m: m.mission_type == FENCE)
    assert ack is not None and ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert download_fence(conn) == []


@pytest.mark.vehicle_args("--speedup", "4")
def test_a_breach_holds_and_outside_the_fence_arming_is_refused(vehicle):
    conn = vehicle.connect_gcs()
    h = home(conn)
    lat, lon = h.latitude / 1e7, h.longitude / 1e7
    circle = [(mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 20.0, lat, lon)]
    assert upload_fence(conn, circle) == mavlink.MAV_MISSION_ACCEPTED
    mav.set_param(conn, "MIS_TAKEOFF_ALT", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    mav.arm(conn)
    mav.expect_ack(conn, mavlink.MAV_CMD_NAV_TAKEOFF)
    assert mav.recv(conn, "LOCAL_POSITION_NED", 20.0, lambda m: m.z < -4.7) is not None, "no takeoff"
    time.sleep(1.0)
    # Fly 40 m north, out of the 20 m circle: the vehicle holds just past it.
    tlat, tlon = mav.offset_latlon(lat, lon, 40.0, 0.0)
    mav.expect_ack(conn, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, float("nan"), tlat, tlon, float("nan"))
    texts = []
    at_breach = None
    for m in mav.messages(conn, ["STATUSTEXT", "SYS_STATUS"], 8.0):
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif texts and at_breach is None:
            at_breach = m
    assert "Geofence breached, holding position" in texts, texts
    # Just after the breach SYS_STATUS says so: GEOFENCE unhealthy, not armable.
    assert at_breach is not None, "no SYS_STATUS after the breach"
    assert not at_breach.onboard_control_sensors_health & S.MAV_SYS_STATUS_GEOFENCE, "breached: GEOFENCE unhealthy"
    assert not mavsdk_health(at_breach)[0], "outside the fence: not armable"
    hb = mav.wait_heartbeat(conn, 3.0)
    assert hb.custom_mode == 0x3040000, "not AUTO.LOITER: %s" % mav.mode_name(hb.custom_mode)
    pos = mav.recv(conn, "GLOBAL_POSITION_INT", 2.0)
    d = mav.distance_m(lat, lon, pos.lat / 1e7, pos.lon / 1e7)
    assert 17.0 < d < 30.0, "held %.1f m from home, where the breach was found (the target was 40 m)" % d
