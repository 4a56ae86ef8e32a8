"""PX4-Autopilot test/mavsdk_tests/test_mavlink_battery_status.py, ported to `gustpilot sim`.

PX4's case (test_mavlink_batteries_keep_ids_and_instances) reads the autopilot's own battery
(component 1, id 0), stops BATTERY_STATUS with SET_MESSAGE_INTERVAL -1, feeds external batteries
in on the payload link, restores the stream with interval 0 and checks each battery's id. The
onboard part is ported; external battery instances are another branch's (docs/vehicle.md)."""

import threading
import time

from autopilot_tester import MAV_COMP_ID_AUTOPILOT1, AutopilotTester

MAVLINK_MSG_ID_BATTERY_STATUS = 147
MAV_CMD_SET_MESSAGE_INTERVAL = 511


def test_mavlink_battery_status_and_message_interval(tester: AutopilotTester) -> None:
    """The onboard battery (component 1, id 0) within 20 s; interval -1 stops it (nothing for 3 s
    of host time, one and a half default intervals); interval 0 brings it back within 20 s."""
    system_id = tester.target_system_id()
    seen = []
    lock = threading.Lock()

    def on_message(message, _user_data=None):
        if message.system_id == system_id:
            with lock:
                seen.append((message.component_id, time.monotonic()))

    handle = tester._mavlink_direct.subscribe_message("BATTERY_STATUS", on_message)
    try:
        def onboard_since(t0: float) -> bool:
            with lock:
                return any(c == MAV_COMP_ID_AUTOPILOT1 and t >= t0 for c, t in seen)

        assert tester.poll_condition_with_timeout(lambda: onboard_since(0.0), 20), "No onboard battery"
        tester.send_command_long(MAV_CMD_SET_MESSAGE_INTERVAL, param1=MAVLINK_MSG_ID_BATTERY_STATUS, param2=-1)
        stopped = time.monotonic() + 0.2  # what was already on its way
        time.sleep(3.2)
        assert not onboard_since(stopped), "BATTERY_STATUS still streams after interval -1"
        restored = time.monotonic()
        tester.send_command_long(MAV_CMD_SET_MESSAGE_INTERVAL, param1=MAVLINK_MSG_ID_BATTERY_STATUS, param2=0)
        assert tester.poll_condition_with_timeout(lambda: onboard_since(restored), 20), \
            "BATTERY_STATUS not back after interval 0"
    finally:
        tester._mavlink_direct.unsubscribe_message(handle)
