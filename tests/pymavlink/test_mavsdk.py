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
from mavsdk.plugins.offboard import Attitude, Offboard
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
