"""Battery instances as PX4 has them: BAT1_* / BAT2_* parameters, one BATTERY_STATUS per enabled
battery (`id` 0 for BAT1, 1 for BAT2) in the stream, at the interval SET_MESSAGE_INTERVAL sets and on
REQUEST_MESSAGE; SYS_STATUS's battery fields from the first enabled battery."""

import mav
from mav import mavlink

BATTERY_STATUS = mavlink.MAVLINK_MSG_ID_BATTERY_STATUS
INT32 = mavlink.MAV_PARAM_TYPE_INT32


def ids_within(conn, seconds):
    return [m.id for m in mav.messages(conn, "BATTERY_STATUS", seconds)]


def cells(m):
    return sum(1 for v in m.voltages if v != 0xFFFF)


def test_one_battery_by_default_two_with_bat2_and_sys_status_from_the_first(vehicle):
    conn = vehicle.connect_gcs()
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, BATTERY_STATUS, 100_000)  # 10 Hz
    got = ids_within(conn, 2.0)
    assert set(got) == {0}, "default: BAT1 only, got ids %s" % got
    assert len(got) >= 12, "BATTERY_STATUS at 10 Hz after SET_MESSAGE_INTERVAL: %d in 2 s" % len(got)

    mav.set_param(conn, "BAT2_SOURCE", 0, INT32)
    mav.set_param(conn, "BAT2_N_CELLS", 6, INT32)
    got = ids_within(conn, 2.0)
    assert set(got) == {0, 1}, "BAT2_SOURCE 0: ids %s" % got
    assert min(got.count(0), got.count(1)) >= 12, "each battery at the stream's rate: %s" % got

    # REQUEST_MESSAGE answers with every battery.
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, BATTERY_STATUS, -1)  # stream off
    list(mav.messages(conn, "BATTERY_STATUS", 0.5))
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, BATTERY_STATUS)
    answered = {m.id: m for m in mav.messages(conn, "BATTERY_STATUS", 1.0)}
    assert set(answered) == {0, 1}, answered
    assert cells(answered[0]) == 4 and cells(answered[1]) == 6

    s = mav.recv(conn, "SYS_STATUS", 3.0)
    b0 = answered[0]
    assert abs(s.voltage_battery - sum(v for v in b0.voltages if v != 0xFFFF)) <= 8, (s, b0)
    assert s.battery_remaining == b0.battery_remaining

    # BAT1 off: BAT2 alone, and SYS_STATUS from it.
    mav.set_param(conn, "BAT1_SOURCE", -1, INT32)
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, BATTERY_STATUS)
    answered = {m.id: m for m in mav.messages(conn, "BATTERY_STATUS", 1.0)}
    assert set(answered) == {1}, answered
    s = mav.recv(conn, "SYS_STATUS", 3.0)
    assert abs(s.voltage_battery - 6 * answered[1].voltages[0]) <= 12, (s, answered[1])


def send_battery(conn, sysid, compid, battery_id, function, temperature):
    """BATTERY_STATUS as (sysid, compid): 4 cells of 4.0 V, 80 % left."""
    with conn.send_lock:
        saved = conn.mav.srcSystem, conn.mav.srcComponent
        conn.mav.srcSystem, conn.mav.srcComponent = sysid, compid
        try:
            conn.mav.battery_status_send(
                battery_id, function, mavlink.MAV_BATTERY_TYPE_LIPO, temperature,
                [4000] * 4 + [0xFFFF] * 6, -1, -1, -1, 80,
            )
        finally:
            conn.mav.srcSystem, conn.mav.srcComponent = saved


def test_external_batteries_keep_their_ids_as_px4s_test_reads_them(vehicle):
    """PX4's test_mavlink_battery_status: a battery component's BATTERY_STATUS (ids 120, 121; 122 a
    payload battery) comes back from the autopilot under the same ids with the same temperature;
    the payload one does not, nor one from another system or sent as the autopilot itself."""
    conn = vehicle.connect_gcs()
    me = conn.target_system
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, BATTERY_STATUS, -1)  # stream off
    for battery_id, function, temperature in [
        (122, mavlink.MAV_BATTERY_FUNCTION_PAYLOAD, 2600),
        (120, mavlink.MAV_BATTERY_FUNCTION_ALL, 2600),
        (121, mavlink.MAV_BATTERY_FUNCTION_ALL, 32767),
    ]:
        send_battery(conn, me, 180, battery_id, function, temperature)
    send_battery(conn, me + 1, 180, 130, mavlink.MAV_BATTERY_FUNCTION_ALL, 0)  # another system
    send_battery(conn, me, 1, 131, mavlink.MAV_BATTERY_FUNCTION_ALL, 0)  # "the autopilot itself"
    mav.expect_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, BATTERY_STATUS, 0)  # default rate
    temps = {}
    for m in mav.messages(conn, "BATTERY_STATUS", 3.0):
        temps[m.id] = m.temperature
    assert set(temps) == {0, 120, 121}, "autopilot's battery ids: %s" % sorted(temps)
    assert temps[120] == 2600 and temps[121] == 32767
