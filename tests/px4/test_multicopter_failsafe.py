"""The RC-loss and data-link-loss failsafes, in the style of PX4-Autopilot's
test/mavsdk_tests/test_multicopter_failsafe.py.

PX4's failsafe module injects sensor failures (GPS, magnetometer, barometer), which do not apply
here (ideal sensors, no estimator: docs/vehicle.md). The failsafes issue 35 names have no case in
PX4's mavsdk_tests; these use PX4's helper, parameters and defaults: NAV_RCL_ACT (2, Return) after
COM_RC_LOSS_T, and NAV_DLL_ACT after COM_DL_LOSS_T without a ground-station HEARTBEAT."""

import struct
import time

from pymavlink import mavutil

from autopilot_tester import AutopilotTester, FlightMode

PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_RTL = 5


def test_rc_loss_in_position_control_returns(tester: AutopilotTester) -> None:
    """MANUAL_CONTROL stops in POSCTL at 10 m: RC loss, NAV_RCL_ACT 2 (PX4's default) flies Return
    (within COM_RC_LOSS_T, 0.5 s, plus two 1 Hz HEARTBEAT periods, which carry the mode), lands and
    disarms (120 s) within 5 m of home."""
    tester.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
    tester._manual_control.start_position_control()
    tester.store_home()
    tester.wait_until_ready()
    tester.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
    tester.arm()
    tester.send_manual_control(5, 0.0, 0.0, 1.0, 0.0)
    tester.send_manual_control(4, 0.5, 0.0, 0.5, 0.0)
    tester.check_home_not_within(5.0)
    # The sticks go silent.
    tester.wait_for_flight_mode(FlightMode.RETURN_TO_LAUNCH, 2.5)
    tester.wait_until_disarmed(120)
    tester.check_home_within(5.0)


def test_datalink_loss_returns(vehicle) -> None:
    """A ground station (pymavlink on the GCS link, MAV_TYPE_GCS heartbeats at 1 Hz) takes off and
    goes silent: NAV_DLL_ACT 2 switches to Return within COM_DL_LOSS_T (5 s here) and 2 s more
    (heartbeats still read), and the vehicle lands and disarms within 120 s."""
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % vehicle.gcs_port, source_system=255,
                                     source_component=190)
    try:
        assert gcs.wait_heartbeat(timeout=10) is not None

        def heartbeat():
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        def command(cmd, *p):
            p = list(p) + [0.0] * (7 - len(p))
            gcs.mav.command_long_send(gcs.target_system, 1, cmd, 0, *p)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.command == cmd and ack.result == 0, "command %d: %s" % (cmd, ack)

        def set_param(name, value, ptype):
            # PX4's bytewise encoding: an INT32 travels as its bits in the float.
            wire = struct.unpack("<f", struct.pack("<i", value))[0] \
                if ptype == mavutil.mavlink.MAV_PARAM_TYPE_INT32 else value
            gcs.mav.param_set_send(gcs.target_system, 1, name.encode(), wire, ptype)
            msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
            assert msg is not None and msg.param_id == name, "PARAM_SET %s: %s" % (name, msg)
            assert struct.pack("<f", msg.param_value) == struct.pack("<f", wire), "%s refused: %s" % (name, msg)

        heartbeat()
        set_param("NAV_DLL_ACT", 2, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
        set_param("COM_DL_LOSS_T", 5.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        heartbeat()
        command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, *([float("nan")] * 6))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            heartbeat()
            msg = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            if msg is not None and msg.relative_alt > 2000:
                break
        else:
            raise AssertionError("no takeoff to 2 m within 20 s")

        def mode_of(hb):
            return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF

        lost_at = time.monotonic()
        while True:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and hb.get_srcComponent() == 1 and mode_of(hb) == (PX4_MAIN_MODE_AUTO,
                                                                               PX4_SUB_MODE_AUTO_RTL):
                break
            assert time.monotonic() - lost_at < 7.0, "no Return within COM_DL_LOSS_T + 2 s"
        assert time.monotonic() - lost_at > 4.0, "Return before COM_DL_LOSS_T"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and hb.get_srcComponent() == 1 and not hb.base_mode & 128:
                return
        raise AssertionError("not disarmed within 120 s of the Return")
    finally:
        gcs.close()
