"""The mission protocol by hand on the GCS link: upload, download, fly AUTO.MISSION, land, disarm."""

import math
import time

import pytest

import mav
from mav import mavlink

FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
TAKEOFF_ALT = 5.0
MISSION_TIMEOUT_S = 60.0


def home_latlon(conn, timeout=5.0):
    """(lat, lon) in degrees of home: HOME_POSITION (0.5 Hz), else GLOBAL_POSITION_INT (on the ground at home)."""
    home = mav.recv(conn, "HOME_POSITION", timeout)
    if home is not None:
        return home.latitude / 1e7, home.longitude / 1e7
    pos = mav.recv(conn, "GLOBAL_POSITION_INT", 2.0)
    assert pos is not None, "neither HOME_POSITION nor GLOBAL_POSITION_INT on the GCS link"
    return pos.lat / 1e7, pos.lon / 1e7


def mission_items(lat, lon):
    wp1 = mav.offset_latlon(lat, lon, 15.0, 0.0)
    wp2 = mav.offset_latlon(lat, lon, 15.0, 10.0)
    # (command, lat, lon, alt)
    return [
        (mavlink.MAV_CMD_NAV_TAKEOFF, lat, lon, TAKEOFF_ALT),
        (mavlink.MAV_CMD_NAV_WAYPOINT, wp1[0], wp1[1], TAKEOFF_ALT),
        (mavlink.MAV_CMD_NAV_WAYPOINT, wp2[0], wp2[1], TAKEOFF_ALT),
        (mavlink.MAV_CMD_NAV_LAND, wp2[0], wp2[1], 0.0),
    ]


def send_item(conn, seq, item):
    command, lat, lon, alt = item
    with conn.send_lock:
        conn.mav.mission_item_int_send(
            conn.target_system,
            conn.target_component,
            seq,
            FRAME,
            command,
            0,  # current
            1,  # autocontinue
            0.0,
            0.0,
            0.0,
            0.0,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            alt,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )


def upload(conn, items, timeout=10.0):
    with conn.send_lock:
        conn.mav.mission_count_send(
            conn.target_system, conn.target_component, len(items), mavlink.MAV_MISSION_TYPE_MISSION
        )
    requested = []
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        assert left > 0, "mission upload: no MISSION_ACK within %.0f s; requests seen %r" % (timeout, requested)
        m = mav.recv(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], left)
        if m is None:
            continue
        t = m.get_type()
        if t == "MISSION_REQUEST":
            pytest.fail("vehicle sent the deprecated MISSION_REQUEST (seq %d) instead of MISSION_REQUEST_INT" % m.seq)
        if t == "MISSION_ACK":
            assert m.type == mavlink.MAV_MISSION_ACCEPTED, "mission upload: MISSION_ACK type %d, expected ACCEPTED (0)" % (
                m.type
            )
            assert m.mission_type == mavlink.MAV_MISSION_TYPE_MISSION
            break
        assert m.mission_type == mavlink.MAV_MISSION_TYPE_MISSION
        assert 0 <= m.seq < len(items), "MISSION_REQUEST_INT for seq %d of %d" % (m.seq, len(items))
        requested.append(m.seq)
        send_item(conn, m.seq, items[m.seq])
    assert sorted(set(requested)) == list(range(len(items))), "items requested: %r" % requested


def download(conn, timeout=5.0):
    with conn.send_lock:
        conn.mav.mission_request_list_send(conn.target_system, conn.target_component, mavlink.MAV_MISSION_TYPE_MISSION)
    count = mav.recv(conn, "MISSION_COUNT", timeout)
    assert count is not None, "no MISSION_COUNT within %.0f s of MISSION_REQUEST_LIST" % timeout
    got = []
    for seq in range(count.count):
        with conn.send_lock:
            conn.mav.mission_request_int_send(
                conn.target_system, conn.target_component, seq, mavlink.MAV_MISSION_TYPE_MISSION
            )
        item = mav.recv(conn, "MISSION_ITEM_INT", timeout, lambda m: m.seq == seq)
        assert item is not None, "no MISSION_ITEM_INT for seq %d within %.0f s" % (seq, timeout)
        got.append(item)
    with conn.send_lock:
        conn.mav.mission_ack_send(
            conn.target_system, conn.target_component, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION
        )
    return got


@pytest.mark.vehicle_args("--speedup", "5")
def test_mission_upload_download_fly(vehicle):
    conn = vehicle.connect_gcs()
    lat, lon = home_latlon(conn)
    items = mission_items(lat, lon)
    for _, ilat, ilon, _ in items[1:3]:
        assert 14.0 <= mav.distance_m(lat, lon, ilat, ilon) <= 20.0

    upload(conn, items)
    got = download(conn)
    assert len(got) == len(items), "downloaded %d items, uploaded %d" % (len(got), len(items))
    for seq, (m, (command, ilat, ilon, alt)) in enumerate(zip(got, items)):
        where = "item %d" % seq
        assert m.command == command, "%s: command %d, uploaded %d" % (where, m.command, command)
        assert m.frame == FRAME, "%s: frame %d, uploaded %d" % (where, m.frame, FRAME)
        assert m.x == int(round(ilat * 1e7)), "%s: x %d, uploaded %d" % (where, m.x, int(round(ilat * 1e7)))
        assert m.y == int(round(ilon * 1e7)), "%s: y %d, uploaded %d" % (where, m.y, int(round(ilon * 1e7)))
        assert math.isclose(m.z, alt, abs_tol=1e-3), "%s: z %r, uploaded %r" % (where, m.z, alt)
        assert m.autocontinue == 1, "%s: autocontinue %d" % (where, m.autocontinue)
        for i in range(1, 5):
            p = getattr(m, "param%d" % i)
            assert p == 0.0, "%s: param%d %r, uploaded 0" % (where, i, p)

    mav.arm(conn)
    mav.set_mode(conn, mav.MAIN_AUTO, mav.SUB_MISSION)

    reached = []
    max_alt = 0.0
    max_dist = 0.0
    landed = None
    disarmed = None
    seen_mission_mode = False
    deadline = time.monotonic() + MISSION_TIMEOUT_S
    types = ["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE", "HEARTBEAT"]
    for m in mav.messages(conn, types, MISSION_TIMEOUT_S):
        t = m.get_type()
        if t == "MISSION_ITEM_REACHED":
            if not reached or reached[-1] != m.seq:
                reached.append(m.seq)
        elif t == "GLOBAL_POSITION_INT":
            max_alt = max(max_alt, m.relative_alt / 1000.0)
            max_dist = max(max_dist, mav.distance_m(lat, lon, m.lat / 1e7, m.lon / 1e7))
        elif t == "HEARTBEAT":
            if m.custom_mode == mav.MODE_AUTO_MISSION:
                seen_mission_mode = True
            if len(reached) == len(items) and not mav.is_armed(m):
                disarmed = m
        elif t == "EXTENDED_SYS_STATE":
            if len(reached) == len(items) and m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                landed = m
        if landed is not None and disarmed is not None:
            break
    elapsed = MISSION_TIMEOUT_S - (deadline - time.monotonic())

    assert seen_mission_mode, "never saw custom_mode AUTO.MISSION (0x4040000) in a HEARTBEAT"
    assert reached == list(range(len(items))), "MISSION_ITEM_REACHED seqs %r, expected %r (after %.0f s)" % (
        reached,
        list(range(len(items))),
        elapsed,
    )
    assert max_alt >= TAKEOFF_ALT - 1.0, "highest relative_alt %.1f m, takeoff to %.0f m" % (max_alt, TAKEOFF_ALT)
    assert max_dist >= 14.0, "farthest from home %.1f m, waypoints 15-18 m away" % max_dist
    assert landed is not None, "no EXTENDED_SYS_STATE landed_state ON_GROUND (1) after the mission (%.0f s)" % elapsed
    assert disarmed is not None, "still armed %.0f s after the mission started" % elapsed
