"""The PX4 test helper (PX4-Autopilot's test/mavsdk_tests/autopilot_tester.py) for `gustpilot sim`.

Same steps, pass criteria and timeouts as PX4's helper. As there, every timeout and sleep is in
autopilot time once a vehicle is connected (the timestamp of ATTITUDE_QUATERNION, i.e. sim time),
so the cases mean the same at any `--speedup`. MAVSDK-Python 4.x's native binding (blocking calls
that raise on failure; telemetry getters that return the latest value).

Checks made in MAVSDK callbacks are collected (a failed assert there would be swallowed) and
reported by the `tester` fixture when the test ends.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable, Dict, List, Optional, Tuple

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.ftp import Ftp, FtpResult
from mavsdk.plugins.manual_control import ManualControl
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.mission import Mission, MissionError, MissionItem, MissionPlan
from mavsdk.plugins.mission_raw import MissionItem as RawMissionItem
from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError, MissionRawResult
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from geometry import CoordinateTransformation, Vec3, point_to_line_distance

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_IN_PROGRESS = 5
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_MISSION = 2
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
INT32_MAX = 2**31 - 1

COMMAND_ACK_TIMEOUT_S = 1.0
COMMAND_ATTEMPTS = 3
MANUAL_CONTROL_RATE_HZ = 50
OFFBOARD_RATE_HZ = 50
MAX_PRINTED_CALLBACK_FAILURES = 10


def raw_mission_item(seq: int, command: int, frame: int, x: int = 0, y: int = 0, z: float = 0.0,
                     param1: float = 0.0, param2: float = 0.0, current: int = 0, autocontinue: int = 1,
                     mission_type: int = MAV_MISSION_TYPE_MISSION) -> Any:
    return RawMissionItem(seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                          param1=param1, param2=param2, param3=0.0, param4=0.0, x=x, y=y, z=z,
                          mission_type=mission_type)


def log(message: str) -> None:
    print("[%s|Info ] %s" % (time.strftime("%H:%M:%S"), message), flush=True)


@dataclass
class MissionOptions:
    leg_length_m: float = 20.0
    relative_altitude_m: float = 10.0
    rtl_at_end: bool = False
    fly_through: bool = False


class RcLossException(Enum):
    MISSION = 0
    HOLD = 1
    OFFBOARD = 2


@dataclass
class TakeoffSample:
    height_m: float
    tilt_deg: float
    velocity_ne_m_s: Tuple[float, float]


@dataclass
class TakeoffRecording:
    samples: List[TakeoffSample] = field(default_factory=list)


class AutopilotTester:
    def __init__(self) -> None:
        self._mavsdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._ftp: Any = None
        self._manual_control: Any = None
        self._mavlink_direct: Any = None
        self._mission: Any = None
        self._mission_raw: Any = None
        self._offboard: Any = None
        self._param: Any = None
        self._telemetry: Any = None
        self._home: Optional[Tuple[float, float]] = None
        self._check_altitude_handle: Any = None
        self._handles: List[Any] = []
        self._failures_lock = threading.Lock()
        self._callback_failures: List[str] = []
        self._takeoff: Optional[TakeoffRecording] = None
        self._takeoff_handle: Any = None

    # -- lifecycle ---------------------------------------------------------------------------

    def connect(self, url: str) -> None:
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = self._mavsdk.add_any_connection(url)
        assert result == ConnectionResult.SUCCESS, "Connecting to %s failed: %s" % (url, result)
        log("Waiting for system connect")
        system = self._mavsdk.first_autopilot(25.0)
        assert system is not None, "No autopilot found within 25 s"
        self._system = system
        self._action = Action(system)
        self._ftp = Ftp(system)
        self._manual_control = ManualControl(system)
        self._mavlink_direct = MavlinkDirect(system)
        self._mission = Mission(system)
        self._mission_raw = MissionRaw(system)
        self._offboard = Offboard(system)
        self._param = Param(system)
        self._telemetry = Telemetry(system)

    def close(self) -> List[str]:
        """Shut MAVSDK down and return the checks that failed in callbacks."""
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        with self._failures_lock:
            return list(self._callback_failures)

    # -- checks and waiting ------------------------------------------------------------------

    def check_in_callback(self, ok: bool, message: str) -> None:
        if ok:
            return
        with self._failures_lock:
            self._callback_failures.append(message)
            count = len(self._callback_failures)
        if count <= MAX_PRINTED_CALLBACK_FAILURES:
            log("Check failed: %s" % message)

    def _autopilot_time_us(self) -> int:
        if self._telemetry is None:
            return 0
        return int(self._telemetry.attitude_quaternion().timestamp_us)

    def poll_condition_with_timeout(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Poll condition() until true; False after timeout_s of autopilot time."""
        interval_s = min(timeout_s / 100.0, 0.02)
        start_us = self._autopilot_time_us()
        if start_us != 0:
            while not condition():
                time.sleep(interval_s)
                if (self._autopilot_time_us() - start_us) / 1e6 > timeout_s:
                    return condition()
        else:
            start = time.monotonic()
            while not condition():
                time.sleep(interval_s)
                if time.monotonic() - start > timeout_s:
                    return condition()
        return True

    def sleep_for(self, duration_s: float) -> None:
        """Sleep in autopilot time."""
        start_us = self._autopilot_time_us()
        if start_us == 0:
            time.sleep(duration_s)
            return
        while (self._autopilot_time_us() - start_us) / 1e6 < duration_s:
            time.sleep(0.001)

    def wait_until_ready(self) -> None:
        log("Waiting for system to be ready (system health ok & able to arm)")
        assert self.poll_condition_with_timeout(lambda: bool(self._telemetry.health_all_ok()), 30), \
            "System health not ok"
        assert self.poll_condition_with_timeout(lambda: bool(self._telemetry.health().is_armable), 45), \
            "System not armable"

    def wait_until_disarmed(self, timeout_s: float = 60) -> None:
        assert self.poll_condition_with_timeout(lambda: not self._telemetry.armed(), timeout_s), \
            "Not disarmed within %s s" % timeout_s

    def wait_until_hovering(self) -> None:
        self.wait_for_landed_state(LandedState.IN_AIR, 45)

    def wait_until_altitude(self, rel_altitude_m: float, timeout_s: float, delta: float = 0.5) -> None:
        def reached() -> bool:
            down_m = float(self._telemetry.position_velocity_ned().position.down_m)
            return abs(rel_altitude_m + down_m) <= delta

        assert self.poll_condition_with_timeout(reached, timeout_s), \
            "Altitude %s m (+-%s m) not reached within %s s" % (rel_altitude_m, delta, timeout_s)

    def wait_for_flight_mode(self, flight_mode: Any, timeout_s: float) -> None:
        assert self.poll_condition_with_timeout(lambda: self._telemetry.flight_mode() == flight_mode, timeout_s), \
            "Flight mode %s not reached within %s s (now %s)" % (flight_mode, timeout_s, self._telemetry.flight_mode())

    def wait_for_landed_state(self, landed_state: Any, timeout_s: float) -> None:
        assert self.poll_condition_with_timeout(lambda: self._telemetry.landed_state() == landed_state, timeout_s), \
            "Landed state %s not reached within %s s" % (landed_state, timeout_s)

    def assert_no_callback_failures(self) -> None:
        with self._failures_lock:
            failures = list(self._callback_failures)
        assert not failures, "%d checks failed, first: %s" % (len(failures), failures[0])

    # -- parameters --------------------------------------------------------------------------

    def set_param_int(self, name: str, value: int) -> None:
        self._param.set_param_int(name, value)

    def set_param_float(self, name: str, value: float) -> None:
        self._param.set_param_float(name, value)

    def get_param_int(self, name: str) -> int:
        return int(self._param.get_param_int(name))

    def get_param_float(self, name: str) -> float:
        return float(self._param.get_param_float(name))

    def get_all_params(self) -> Any:
        return self._param.get_all_params()

    # -- MAVLink FTP -------------------------------------------------------------------------

    def _ftp_wait(self, start: Callable[[Callable[..., None]], None], what: str, timeout_s: float) -> None:
        done = threading.Event()
        results: List[Any] = []

        def on_progress(result: Any, _progress: Any, _user_data: Any = None) -> None:
            if result != FtpResult.NEXT and not done.is_set():
                results.append(result)
                done.set()

        start(on_progress)
        assert done.wait(timeout_s), "%s: no result within %.0f s" % (what, timeout_s)
        assert results[0] == FtpResult.SUCCESS, "%s: %s" % (what, results[0])

    def ftp_download(self, remote_path: str, local_dir: str, timeout_s: float = 60) -> None:
        """MAVSDK's Ftp.download (burst reads) of `remote_path` into `local_dir`, as PX4's tester."""
        self._ftp_wait(lambda cb: self._ftp.download_async(remote_path, local_dir, True, cb),
                       "FTP download of %s" % remote_path, timeout_s)

    def ftp_upload(self, local_path: str, remote_dir: str, timeout_s: float = 60) -> None:
        """MAVSDK's Ftp.upload of `local_path` into `remote_dir`, as PX4's tester."""
        self._ftp_wait(lambda cb: self._ftp.upload_async(local_path, remote_dir, cb),
                       "FTP upload of %s" % local_path, timeout_s)

    def set_takeoff_altitude(self, altitude_m: float) -> None:
        self._action.set_takeoff_altitude(altitude_m)
        actual = float(self._action.get_takeoff_altitude())
        assert math.isclose(actual, altitude_m, rel_tol=1e-5), \
            "Takeoff altitude is %s, expected %s" % (actual, altitude_m)

    def set_rc_loss_exception(self, exception: RcLossException) -> None:
        self.set_param_int("COM_RCL_EXCEPT", 1 << exception.value)

    # -- actions -----------------------------------------------------------------------------

    def arm(self) -> None:
        def try_arm() -> bool:
            try:
                self._action.arm()
                return True
            except ActionError as e:
                log("Arming failed: %s" % e)
                return False

        assert self.poll_condition_with_timeout(try_arm, 30), "Could not arm within 30 s"

    def takeoff(self) -> None:
        self._action.takeoff()

    def land(self) -> None:
        self._action.land()

    def execute_rtl(self) -> None:
        self._action.return_to_launch()

    # -- position and home -------------------------------------------------------------------

    def store_home(self) -> None:
        self._telemetry.set_rate_ground_truth(15)
        log("Waiting to get home position")

        def got_home() -> bool:
            gt = self._telemetry.ground_truth()
            if math.isfinite(gt.latitude_deg) and math.isfinite(gt.longitude_deg) and gt.latitude_deg != 0.0:
                self._home = (float(gt.latitude_deg), float(gt.longitude_deg))
                return True
            return False

        assert self.poll_condition_with_timeout(got_home, 10), "No ground truth position received"

    def _ground_truth_horizontal_distance_to(self, latitude_deg: float, longitude_deg: float) -> float:
        current = self._telemetry.ground_truth()
        assert math.isfinite(current.latitude_deg) and math.isfinite(current.longitude_deg), "No ground truth"
        north_m, east_m = CoordinateTransformation(latitude_deg, longitude_deg).local_from_global(
            current.latitude_deg, current.longitude_deg)
        distance_m = math.hypot(north_m, east_m)
        log("Target: %.7f, %.7f, current: %.7f, %.7f, distance: %.2f m" % (
            latitude_deg, longitude_deg, current.latitude_deg, current.longitude_deg, distance_m))
        return distance_m

    def check_home_within(self, acceptance_radius_m: float) -> None:
        assert self._home is not None, "store_home() was not called"
        distance_m = self._ground_truth_horizontal_distance_to(*self._home)
        assert distance_m < acceptance_radius_m, \
            "Distance to home %.2f m, expected < %s m" % (distance_m, acceptance_radius_m)

    def check_home_not_within(self, min_distance_m: float) -> None:
        assert self._home is not None, "store_home() was not called"
        distance_m = self._ground_truth_horizontal_distance_to(*self._home)
        assert distance_m > min_distance_m, \
            "Distance to home %.2f m, expected > %s m" % (distance_m, min_distance_m)

    def get_current_position_ned(self) -> Vec3:
        p = self._telemetry.position_velocity_ned().position
        return float(p.north_m), float(p.east_m), float(p.down_m)

    def get_coordinate_transformation(self) -> CoordinateTransformation:
        home = self._telemetry.home()
        assert math.isfinite(home.latitude_deg) and math.isfinite(home.longitude_deg), "No home position"
        return CoordinateTransformation(home.latitude_deg, home.longitude_deg)

    def start_checking_altitude(self, max_deviation_m: float) -> None:
        """Fail the test if the altitude leaves the current one by more than max_deviation_m."""
        target_down_m = self.get_current_position_ned()[2]

        def check(sample: Any, _user_data: Any = None) -> None:
            deviation_m = abs(target_down_m - sample.position.down_m)
            self.check_in_callback(deviation_m <= max_deviation_m,
                                   "Altitude deviation %.3f m exceeds %s m" % (deviation_m, max_deviation_m))

        self._check_altitude_handle = self._telemetry.subscribe_position_velocity_ned(check)

    def start_recording_takeoff(self) -> None:
        """Record height above the liftoff point, tilt and horizontal velocity (takeoff_checks)."""
        recording = TakeoffRecording()
        ground_down_m = self.get_current_position_ned()[2]

        def on_sample(sample: Any, _user_data: Any = None) -> None:
            attitude = self._telemetry.attitude_euler()
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(math.radians(attitude.roll_deg))
                                                         * math.cos(math.radians(attitude.pitch_deg))))))
            recording.samples.append(TakeoffSample(
                height_m=ground_down_m - sample.position.down_m, tilt_deg=tilt,
                velocity_ne_m_s=(sample.velocity.north_m_s, sample.velocity.east_m_s)))

        self._takeoff = recording
        self._takeoff_handle = self._telemetry.subscribe_position_velocity_ned(on_sample)

    def stop_recording_takeoff(self) -> TakeoffRecording:
        assert self._takeoff is not None, "start_recording_takeoff() was not called"
        self._telemetry.unsubscribe_position_velocity_ned(self._takeoff_handle)
        recording, self._takeoff = self._takeoff, None
        return recording

    # -- missions ----------------------------------------------------------------------------

    @staticmethod
    def _mission_item(north_m: float, east_m: float, options: MissionOptions,
                      ct: CoordinateTransformation) -> Any:
        latitude_deg, longitude_deg = ct.global_from_local(north_m, east_m)
        nan = float("nan")
        return MissionItem(
            latitude_deg=latitude_deg, longitude_deg=longitude_deg,
            relative_altitude_m=options.relative_altitude_m, speed_m_s=nan,
            is_fly_through=options.fly_through, gimbal_pitch_deg=nan, gimbal_yaw_deg=nan,
            camera_action=MissionItem.CameraAction.NONE, loiter_time_s=nan,
            camera_photo_interval_s=1.0, acceptance_radius_m=nan, yaw_deg=nan,
            camera_photo_distance_m=nan, vehicle_action=MissionItem.VehicleAction.NONE)

    def _upload_mission(self, local_positions: List[Tuple[float, float]], options: MissionOptions) -> None:
        ct = self.get_coordinate_transformation()
        items = [self._mission_item(n, e, options, ct) for n, e in local_positions]
        self._mission.set_return_to_launch_after_mission(options.rtl_at_end)
        self._mission.upload_mission(MissionPlan(mission_items=items))
        self.sleep_for(1)

    def prepare_square_mission(self, options: MissionOptions) -> None:
        leg = options.leg_length_m
        self._upload_mission([(leg, 0.0), (leg, leg), (0.0, leg)], options)

    def _try_start_mission(self) -> bool:
        try:
            self._mission.start_mission()
            return True
        except MissionError as e:
            log("Starting mission failed: %s" % e)
            return False

    def _is_mission_finished(self) -> bool:
        try:
            return bool(self._mission.is_mission_finished())
        except MissionError:
            return False

    def execute_mission(self) -> None:
        assert self.poll_condition_with_timeout(self._try_start_mission, 3), "Could not start mission"
        self.wait_for_mission_finished(500)

    def wait_for_mission_finished(self, timeout_s: float) -> None:
        assert self.poll_condition_with_timeout(self._is_mission_finished, timeout_s), \
            "Mission not finished within %s s" % timeout_s

    def check_tracks_mission(self, corridor_radius_m: float = 1.5) -> None:
        """Fail the test if the vehicle leaves the corridor between the previous and current item."""
        items = self._mission.download_mission().mission_items
        ct = self.get_coordinate_transformation()

        def local(item: Any) -> Vec3:
            n, e = ct.local_from_global(item.latitude_deg, item.longitude_deg)
            return n, e, -item.relative_altitude_m

        waypoints = [local(item) for item in items]

        def check(sample: Any, _user_data: Any = None) -> None:
            progress = self._mission.mission_progress()
            if not 0 < progress.current < progress.total:
                return
            p = sample.position
            d = point_to_line_distance((p.north_m, p.east_m, p.down_m),
                                       waypoints[progress.current - 1], waypoints[progress.current])
            self.check_in_callback(d < corridor_radius_m,
                                   "Distance to mission track %.2f m exceeds %s m" % (d, corridor_radius_m))

        self._telemetry.set_rate_position_velocity_ned(5)
        self._handles.append(self._telemetry.subscribe_position_velocity_ned(check))

    def start_and_wait_for_mission_sequence(self, sequence_number: int) -> None:
        self._mission.start_mission()
        assert self.poll_condition_with_timeout(
            lambda: self._mission.mission_progress().current >= sequence_number, 60), \
            "Mission item %d not reached within 60 s" % sequence_number

    # -- raw missions and the fence ------------------------------------------------------------

    def upload_mission_raw(self, items: List[Any]) -> None:
        self._mission_raw.upload_mission(items)
        self.sleep_for(1)

    def download_mission_raw(self) -> List[Any]:
        return list(self._mission_raw.download_mission())

    def start_mission_raw_and_wait_for_sequence(self, sequence_number: int, timeout_s: float = 180) -> None:
        self._mission_raw.start_mission()
        assert self.poll_condition_with_timeout(
            lambda: self._mission_raw.mission_progress().current >= sequence_number, timeout_s), \
            "Mission item %d not reached within %s s" % (sequence_number, timeout_s)

    def upload_fence_items(self, items: List[Any]) -> Any:
        """Upload a fence (mission_type FENCE); the MissionRawResult (SUCCESS, or why not)."""
        try:
            self._mission_raw.upload_geofence(items)
        except MissionRawError as e:
            return e.result
        return MissionRawResult.SUCCESS

    def download_fence_items(self) -> List[Any]:
        return list(self._mission_raw.download_geofence())

    # -- raw MAVLink ---------------------------------------------------------------------------

    def target_system_id(self) -> int:
        return int(self._system.get_system_id())

    def send_mavlink_message(self, name: str, fields: Dict[str, Any]) -> None:
        def nan_to_null(value: Any) -> Any:
            if isinstance(value, float) and math.isnan(value):
                return None
            return value

        fields_json = json.dumps({k: nan_to_null(v) for k, v in fields.items()}, allow_nan=False)
        self._mavlink_direct.send_message(MavlinkMessage(
            message_name=name, system_id=0, component_id=0, target_system_id=0,
            target_component_id=0, fields_json=fields_json))

    def subscribe_message(self, name: str, callback: Callable[[Dict[str, Any]], None]) -> Any:
        def on_message(message: Any, _user_data: Any = None) -> None:
            callback(json.loads(message.fields_json))

        return self._mavlink_direct.subscribe_message(name, on_message)

    def unsubscribe_message(self, handle: Any) -> None:
        self._mavlink_direct.unsubscribe_message(handle)

    def send_command_long(self, command: int, param1: float = 0.0, param2: float = 0.0,
                          param3: float = 0.0, param4: float = 0.0, param5: float = 0.0,
                          param6: float = 0.0, param7: float = 0.0,
                          expected_result: int = MAV_RESULT_ACCEPTED) -> None:
        self._send_command("COMMAND_LONG", {
            "target_system": self.target_system_id(), "target_component": MAV_COMP_ID_AUTOPILOT1,
            "command": command, "confirmation": 0,
            "param1": param1, "param2": param2, "param3": param3, "param4": param4,
            "param5": param5, "param6": param6, "param7": param7,
        }, expected_result)

    def send_command_int(self, command: int, param1: float = 0.0, param2: float = 0.0,
                         param3: float = 0.0, param4: float = 0.0, x: int = 0, y: int = 0,
                         z: float = 0.0, frame: int = MAV_FRAME_GLOBAL_INT,
                         expected_result: int = MAV_RESULT_ACCEPTED) -> None:
        self._send_command("COMMAND_INT", {
            "target_system": self.target_system_id(), "target_component": MAV_COMP_ID_AUTOPILOT1,
            "frame": frame, "command": command, "current": 0, "autocontinue": 0,
            "param1": param1, "param2": param2, "param3": param3, "param4": param4,
            "x": x, "y": y, "z": z,
        }, expected_result)

    def _send_command(self, message_name: str, fields: Dict[str, Any], expected_result: int) -> None:
        """Send a command until it is acked (3 tries, 1 s each, host time), then check the result."""
        command = fields["command"]
        results: List[int] = []
        acked = threading.Event()

        def on_ack(ack: Dict[str, Any]) -> None:
            if ack["command"] == command and ack["result"] != MAV_RESULT_IN_PROGRESS:
                results.append(int(ack["result"]))
                acked.set()

        handle = self.subscribe_message("COMMAND_ACK", on_ack)
        try:
            for attempt in range(COMMAND_ATTEMPTS):
                if message_name == "COMMAND_LONG":
                    fields["confirmation"] = attempt
                self.send_mavlink_message(message_name, fields)
                if acked.wait(COMMAND_ACK_TIMEOUT_S):
                    break
        finally:
            self.unsubscribe_message(handle)
        assert results, "No COMMAND_ACK for command %d after %d attempts" % (command, COMMAND_ATTEMPTS)
        assert results[0] == expected_result, \
            "Command %d result %d, expected %d" % (command, results[0], expected_result)

    # -- manual control ----------------------------------------------------------------------

    def send_manual_control(self, duration_s: float, x: float, y: float, z: float, r: float,
                            stop_when_landed: bool = False) -> None:
        for _ in range(int(duration_s * MANUAL_CONTROL_RATE_HZ)):
            self._manual_control.set_manual_control_input(x, y, z, r)
            self.sleep_for(1.0 / MANUAL_CONTROL_RATE_HZ)
            if stop_when_landed and not self._telemetry.in_air():
                return

    def _fly_forward_manually(self, start_mode: Callable[[], None]) -> None:
        # Centred sticks in between, so that the manual input stays available.
        self.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        start_mode()
        self.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        self.store_home()
        self.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        self.wait_until_ready()
        self.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        self.arm()
        self.send_manual_control(1, 0.0, 0.0, 0.5, 0.0)
        log("Climbing")
        self.send_manual_control(5, 0.0, 0.0, 1.0, 0.0)
        log("Flying forward")
        self.send_manual_control(10, 0.5, 0.0, 0.5, 0.0)
        log("Descending until landed")
        self.send_manual_control(60, 0.0, 0.0, 0.0, 0.0, stop_when_landed=True)

    def fly_forward_in_posctl(self) -> None:
        self._fly_forward_manually(self._manual_control.start_position_control)

    def fly_forward_in_altctl(self) -> None:
        self._fly_forward_manually(self._manual_control.start_altitude_control)

    # -- offboard ----------------------------------------------------------------------------

    def _start_offboard_with_retry(self, resend_setpoint: Callable[[], None]) -> None:
        error: Optional[Exception] = None
        for _ in range(10):
            try:
                self._offboard.start()
                return
            except OffboardError as e:
                error = e
            resend_setpoint()
            time.sleep(0.02)
        assert error is not None
        raise error

    def offboard_goto(self, target: Any, acceptance_radius_m: float = 0.3, timeout_s: float = 60) -> None:
        self._offboard.set_position_ned(target)
        self._start_offboard_with_retry(lambda: self._offboard.set_position_ned(target))

        def close_enough() -> bool:
            p = self._telemetry.position_velocity_ned().position
            d = math.sqrt((p.north_m - target.north_m) ** 2 + (p.east_m - target.east_m) ** 2
                          + (p.down_m - target.down_m) ** 2)
            return bool(d < acceptance_radius_m)

        assert self.poll_condition_with_timeout(close_enough, timeout_s), \
            "Offboard target %s not reached within %s s (at %s)" % (target, timeout_s, self.get_current_position_ned())
        log("Target position reached")

    def offboard_land(self) -> None:
        self._offboard.set_velocity_ned(VelocityNedYaw(north_m_s=0.0, east_m_s=0.0, down_m_s=1.0, yaw_deg=0.0))

    def _send_attitude(self, duration_s: float, attitude: Any) -> None:
        for _ in range(int(duration_s * OFFBOARD_RATE_HZ)):
            self._offboard.set_attitude(attitude)
            self.sleep_for(1.0 / OFFBOARD_RATE_HZ)

    def fly_forward_in_offboard_attitude(self) -> None:
        def ready() -> bool:
            attitude = self._telemetry.attitude_euler()
            return bool(self._telemetry.raw_gps().altitude_ellipsoid_m > 0.0
                        and abs(attitude.roll_deg) < 5.0 and abs(attitude.pitch_deg) < 5.0)

        assert self.poll_condition_with_timeout(ready, 20), "No raw GPS or attitude not stable"
        start_altitude_m = float(self._telemetry.raw_gps().altitude_ellipsoid_m)
        level = Attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust_value=0.0)
        self._offboard.set_attitude(level)
        self._start_offboard_with_retry(lambda: self._offboard.set_attitude(level))
        assert self.poll_condition_with_timeout(lambda: bool(self._telemetry.health().is_armable), 20), \
            "System not armable"
        self.arm()
        log("Climbing")
        climb = Attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust_value=0.8)
        while self._telemetry.raw_gps().altitude_ellipsoid_m - start_altitude_m < 10.0:
            self._offboard.set_attitude(climb)
            self.sleep_for(1.0 / OFFBOARD_RATE_HZ)
        log("Flying forward")
        forward = Attitude(roll_deg=0.0, pitch_deg=-20.0, yaw_deg=0.0, thrust_value=0.8)
        self._send_attitude(3, forward)
        estimate = self._telemetry.attitude_euler()
        assert abs(forward.roll_deg - estimate.roll_deg) < 5.0, \
            "Roll %.1f deg, expected %s" % (estimate.roll_deg, forward.roll_deg)
        assert abs(forward.pitch_deg - estimate.pitch_deg) < 5.0, \
            "Pitch %.1f deg, expected %s" % (estimate.pitch_deg, forward.pitch_deg)
        log("Descending")
        self._send_attitude(6, Attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust_value=0.4))
        self._offboard.set_attitude(level)


__all__ = [
    "AutopilotTester", "MissionOptions", "RcLossException", "FlightMode", "LandedState",
    "PositionNedYaw", "VelocityNedYaw", "Attitude", "TakeoffRecording",
]
