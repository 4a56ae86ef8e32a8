"""MAVSDK 4.x (the native binding over the bundled C library, no mavsdk_server) on the offboard link.

API as read from the mavsdk 4.1.0 wheel: mavsdk.Mavsdk(Configuration.create_with_component_type(
ComponentType.GROUND_STATION)), add_any_connection(url) -> ConnectionResult, first_autopilot(timeout_s)
-> System or None; plugins mavsdk.plugins.{action.Action, offboard.Offboard, telemetry.Telemetry}
taking the System; blocking calls raise ActionError/OffboardError on failure; telemetry getters
return the latest value.
"""

import time

import pytest

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Attitude, Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry


def until(pred, timeout, what, poll=0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(poll)
    pytest.fail("MAVSDK: %s not within %.0f s" % (what, timeout))


def test_mavsdk_offboard_attitude_then_land(vehicle):
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        result = sdk.add_any_connection("udpin://0.0.0.0:%d" % vehicle.offboard_port)
        assert result == ConnectionResult.SUCCESS, "add_any_connection: %s" % result.name
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot on udp port %d within 10 s" % vehicle.offboard_port
        assert system.is_connected()
        assert system.get_system_id() == vehicle.instance + 1, "PX4 SITL: system id = instance + 1"

        telemetry = Telemetry(system)
        action = Action(system)
        offboard = Offboard(system)
        hover = Param(system).get_param_float("MPC_THR_HOVER")
        assert 0.05 < hover < 0.5, "MPC_THR_HOVER %r: thrust 0.5 must be above hover" % hover

        def health_ok():
            h = telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok and h

        health = until(health_ok, 20, "health: global position and home position OK")
        assert health.is_armable, "health: not armable (%s)" % health
        assert not telemetry.armed()

        action.arm()
        until(telemetry.armed, 5, "armed after Action.arm()")
        z0 = telemetry.position().relative_altitude_m

        offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        offboard.start()
        started = time.monotonic()
        assert offboard.is_active(), "Offboard.is_active() false after start()"
        until(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5, "flight mode OFFBOARD")
        # thrust 0.5 is above hover: it climbs
        until(lambda: telemetry.position().relative_altitude_m > z0 + 1.0, 10, "a 1 m climb at thrust 0.5")
        offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
        # MAVSDK gives offboard up unless the heartbeat shows main mode 6 within 3 s of start()
        time.sleep(max(0.0, 3.5 - (time.monotonic() - started)))
        assert offboard.is_active(), "offboard no longer active 3.5 s after start(): %s" % telemetry.flight_mode().name
        assert telemetry.flight_mode() == FlightMode.OFFBOARD
        assert telemetry.armed()

        offboard.stop()
        assert not offboard.is_active(), "Offboard.is_active() true after stop()"
        until(lambda: telemetry.flight_mode() != FlightMode.OFFBOARD, 5, "leaving OFFBOARD after Offboard.stop()")

        action.land()
        until(lambda: telemetry.flight_mode() == FlightMode.LAND or telemetry.landed_state() in (
            LandedState.LANDING, LandedState.ON_GROUND), 5, "LAND mode after Action.land()")
        until(lambda: telemetry.landed_state() == LandedState.ON_GROUND, 60, "landed_state ON_GROUND after land")
        until(lambda: not telemetry.armed(), 30, "disarmed after landing")
        assert telemetry.position().relative_altitude_m < 1.0
    finally:
        sdk.destroy()


def test_mavsdk_position_and_velocity_offboard_then_goto(vehicle):
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection("udpin://0.0.0.0:%d" % vehicle.offboard_port) == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        until(lambda: telemetry.health().is_global_position_ok and telemetry.health().is_home_position_ok, 20, "health")

        def ned():
            return telemetry.position_velocity_ned()

        def near(n, e, d, tol=0.5):
            p = ned().position
            return abs(p.north_m - n) < tol and abs(p.east_m - e) < tol and abs(p.down_m - d) < tol

        action.arm()
        until(telemetry.armed, 5, "armed")
        # PX4 wants a setpoint before start(): a position setpoint stream is an offboard stream.
        offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        offboard.start()
        until(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD with position setpoints")
        until(lambda: near(0.0, 0.0, -3.0), 20, "climb to 3 m by set_position_ned")
        offboard.set_position_ned(PositionNedYaw(4.0, 2.0, -3.0, 0.0))
        until(lambda: near(4.0, 2.0, -3.0), 20, "position (4, 2, -3) by set_position_ned")
        offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        until(lambda: abs(ned().velocity.north_m_s - 1.0) < 0.2 and abs(ned().velocity.east_m_s) < 0.2, 10,
              "1 m/s north by set_velocity_ned")
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        until(lambda: abs(ned().velocity.north_m_s) < 0.2, 10, "stop by set_velocity_ned")
        offboard.stop()
        until(lambda: telemetry.flight_mode() != FlightMode.OFFBOARD, 5, "leaving OFFBOARD")

        # goto_location: DO_REPOSITION, flown in Hold.
        pos = telemetry.position()
        home = telemetry.home()
        target_lat = home.latitude_deg + 6.0 / 111_320.0  # about 6 m north of home
        action.goto_location(target_lat, home.longitude_deg, pos.absolute_altitude_m + 1.0, 0.0)
        until(lambda: abs(ned().position.north_m - 6.0) < 0.7 and abs(ned().position.east_m) < 0.7, 30,
              "goto_location 6 m north of home")
        assert telemetry.flight_mode() == FlightMode.HOLD
        action.land()
        until(lambda: not telemetry.armed(), 60, "disarmed after landing")
    finally:
        sdk.destroy()


def test_mavsdk_mission_runs_to_is_mission_finished(vehicle):
    """PX4's mission loop as MAVSDK users write it: upload, arm, start, poll is_mission_finished()
    (which needs MISSION_CURRENT's mission_state to reach COMPLETE, as PX4 reports it)."""
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection("udpin://0.0.0.0:%d" % vehicle.offboard_port) == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry, action, mission = Telemetry(system), Action(system), Mission(system)
        until(lambda: telemetry.health().is_global_position_ok and telemetry.health().is_home_position_ok, 20, "health")
        home = telemetry.home()
        north = 1.0 / 111_320.0  # degrees of latitude per metre
        items = [
            MissionItem(latitude_deg=home.latitude_deg + 4.0 * north, longitude_deg=home.longitude_deg,
                        relative_altitude_m=4.0, is_fly_through=True, acceptance_radius_m=1.0),
            MissionItem(latitude_deg=home.latitude_deg, longitude_deg=home.longitude_deg,
                        relative_altitude_m=4.0, is_fly_through=True, acceptance_radius_m=1.0),
        ]
        mission.upload_mission(MissionPlan(items))
        assert not mission.is_mission_finished(), "finished before it started"
        action.arm()
        until(telemetry.armed, 5, "armed")
        mission.start_mission()
        until(lambda: telemetry.flight_mode() == FlightMode.MISSION, 5, "flight mode MISSION")
        until(mission.is_mission_finished, 90, "is_mission_finished() after the last item")
        action.land()
        until(lambda: not telemetry.armed(), 60, "disarmed after landing")
    finally:
        sdk.destroy()
