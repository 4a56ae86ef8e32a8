"""Several vehicles and several ground stations: system ids as PX4 SITL (instance + 1), MAV_SYS_ID
applied, and COMMAND_ACK to the sender only."""

import time

from pymavlink import mavutil

import mav
from mav import mavlink


def test_each_instance_is_system_instance_plus_one(start_vehicle):
    a = start_vehicle()
    b = start_vehicle()
    ca, cb = a.connect_gcs(), b.connect_gcs()
    assert ca.target_system == a.instance + 1, "instance %d: system %d" % (a.instance, ca.target_system)
    assert cb.target_system == b.instance + 1, "instance %d: system %d" % (b.instance, cb.target_system)
    assert ca.target_system != cb.target_system
    assert mav.param_value(ca, "MAV_SYS_ID") == a.instance + 1
    # A command for the other system is not for this vehicle: no ACK.
    mav.send_command_long(ca, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert mav.recv(ca, "COMMAND_ACK", 3.0) is not None
    with ca.send_lock:
        ca.mav.command_long_send(cb.target_system, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert mav.recv(ca, "COMMAND_ACK", 2.0) is None, "answered a command addressed to another system"


def test_mav_sys_id_is_applied(vehicle):
    conn = vehicle.connect_gcs()
    old = conn.target_system
    new = 42 if old != 42 else 43
    with conn.send_lock:
        conn.mav.param_set_send(
            old, 1, b"MAV_SYS_ID", mav.encode_param(new, mavlink.MAV_PARAM_TYPE_INT32), mavlink.MAV_PARAM_TYPE_INT32
        )
    conn.vehicle_sysid = new  # the answer already comes from the new id
    pv = mav.recv(conn, "PARAM_VALUE", 3.0, lambda m: mav.param_id(m) == "MAV_SYS_ID")
    assert pv is not None and mav.decode_param(pv) == new
    hb = mav.wait_heartbeat(conn, 3.0)
    assert hb is not None, "no HEARTBEAT from system %d after MAV_SYS_ID = %d" % (new, new)
    conn.target_system = new
    mav.expect_ack(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    # The old id no longer addresses it.
    with conn.send_lock:
        conn.mav.command_long_send(old, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    assert mav.recv(conn, "COMMAND_ACK", 2.0) is None


def test_command_ack_goes_to_the_sender_only(vehicle):
    a = vehicle.connect_gcs()
    # A second ground station on the same link, from a port of its own.
    b = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % vehicle.vehicle_gcs_port, source_system=254, source_component=190)
    vehicle._conns.append(b)
    b.vehicle_sysid = a.target_system
    b.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert mav.wait_heartbeat(b, 3.0) is not None, "the second ground station gets no traffic"
    mav.send_command_long(a, mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    ack = mav.recv(a, "COMMAND_ACK", 3.0)
    assert ack is not None and ack.target_system == 255
    leaked = mav.recv(b, ["COMMAND_ACK", "AUTOPILOT_VERSION"], 2.0)
    assert leaked is None, "the other ground station received %s" % leaked
    # b's own command is answered to b.
    b.mav.command_long_send(a.target_system, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    ack = mav.recv(b, "COMMAND_ACK", 3.0)
    assert ack is not None and ack.target_system == 254
    assert mav.recv(a, "COMMAND_ACK", 1.0) is None
    time.sleep(0.1)
