"""PX4-Autopilot test/mavsdk_tests/test_mavlink_battery_status.py, ported to `gustpilot sim`.

PX4's case (test_mavlink_batteries_keep_ids_and_instances) reads the autopilot's own battery
(component 1, id 0), stops BATTERY_STATUS with SET_MESSAGE_INTERVAL -1, feeds external batteries
in as a battery component (MAVSDK with system id = the vehicle's, component 180) on the payload
link, restores the stream with interval 0 and checks each battery's id and temperature. The
vehicle has no payload link: the battery component talks to the GCS link (its local port), the
tester stays on the offboard link as in PX4. test_mavlink_battery_status_and_message_interval is
the onboard battery and the interval on their own."""

import json
import threading
import time
from typing import Any, Dict, Tuple

from mavsdk import Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage

from autopilot_tester import MAV_COMP_ID_AUTOPILOT1, AutopilotTester

MAV_COMP_ID_BATTERY = 180
MAVLINK_MSG_ID_BATTERY_STATUS = 147
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_BATTERY_FUNCTION_ALL = 1
MAV_BATTERY_FUNCTION_PAYLOAD = 4
TEMPERATURE_UNKNOWN = 32767
GCS_LOCAL_BASE = 18570  # the vehicle's GCS link, local port (+ instance)


def test_mavlink_batteries_keep_ids_and_instances(tester: AutopilotTester, vehicle) -> None:
    """PX4's case: external batteries 120 and 121 come back from the autopilot under the same ids
    with the temperature they were sent with; 122, a payload battery, does not."""
    system_id = tester.target_system_id()
    observer = tester._mavlink_direct
    temperatures: Dict[Tuple[int, int], int] = {}

    def on_message(message: Any, _user_data: Any = None) -> None:
        if message.system_id == system_id:
            fields = json.loads(message.fields_json)
            temperatures[message.component_id, fields["id"]] = fields["temperature"]

    handle = observer.subscribe_message("BATTERY_STATUS", on_message)
    try:
        assert tester.poll_condition_with_timeout(
            lambda: (MAV_COMP_ID_AUTOPILOT1, 0) in temperatures, 20), "No onboard battery"

        # Stop the stream while sending, then restart it to read each battery.
        tester.send_command_long(MAV_CMD_SET_MESSAGE_INTERVAL, param1=MAVLINK_MSG_ID_BATTERY_STATUS, param2=-1)

        configuration = Configuration.create_manual(system_id, MAV_COMP_ID_BATTERY, False)
        with Mavsdk(configuration) as battery_sdk:
            url = "udpout://127.0.0.1:%d" % (GCS_LOCAL_BASE + vehicle.instance)
            assert battery_sdk.add_any_connection(url) == ConnectionResult.SUCCESS
            sender = MavlinkDirectServer(battery_sdk.server_component_by_id(MAV_COMP_ID_BATTERY))

            # The payload first, so that it cannot be ignored just because all slots are full.
            for battery_id, function, temperature in (
                (122, MAV_BATTERY_FUNCTION_PAYLOAD, 2600),
                (120, MAV_BATTERY_FUNCTION_ALL, 2600),
                (121, MAV_BATTERY_FUNCTION_ALL, TEMPERATURE_UNKNOWN),
            ):
                sender.send_message(MavlinkMessage(
                    message_name="BATTERY_STATUS", fields_json=json.dumps({
                        "id": battery_id,
                        "battery_function": function,
                        "temperature": temperature,
                        "voltages": [4000] * 4 + [65535] * 6,
                        "battery_remaining": 0 if battery_id == 122 else 80,
                    })))

            # PX4 waits for the battery component's own messages on its link (MAVLink forwarding
            # between links); this vehicle does not forward, so the check is the autopilot's report.
            temperatures.pop((MAV_COMP_ID_AUTOPILOT1, 0))
            tester.send_command_long(MAV_CMD_SET_MESSAGE_INTERVAL, param1=MAVLINK_MSG_ID_BATTERY_STATUS, param2=0)
            assert tester.poll_condition_with_timeout(
                lambda: all((MAV_COMP_ID_AUTOPILOT1, i) in temperatures for i in (0, 120, 121)), 20), \
                "Autopilot did not report all three battery IDs: %s" % sorted(temperatures)

            assert temperatures[MAV_COMP_ID_AUTOPILOT1, 120] == 2600
            assert temperatures[MAV_COMP_ID_AUTOPILOT1, 121] == TEMPERATURE_UNKNOWN
            assert (MAV_COMP_ID_AUTOPILOT1, 122) not in temperatures
    finally:
        observer.unsubscribe_message(handle)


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
