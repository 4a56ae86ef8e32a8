"""PX4's speed factor: `sim --speed-factor N` (an alias of --speedup) and PX4_SIM_SPEED_FACTOR run the
vehicle's clock N times faster than wall time; its timeouts and failsafe delays run on that clock."""

import time

import pytest

import mav


def sim_over_wall(conn, wall_s=2.0):
    """Sim time elapsed (ATTITUDE's time_boot_ms) over wall time elapsed, on one link."""
    for _ in mav.messages(conn, None, 0.5):  # what queued up before
        pass
    first = mav.recv(conn, "ATTITUDE", 2.0)
    assert first is not None, "no ATTITUDE"
    t0 = time.monotonic()
    last = first
    for msg in mav.messages(conn, "ATTITUDE", wall_s):
        last = msg
    return (last.time_boot_ms - first.time_boot_ms) / 1000.0 / (time.monotonic() - t0)


@pytest.mark.vehicle_args("--speed-factor", "4")
def test_speed_factor_runs_the_clock_n_times_faster(vehicle):
    ratio = sim_over_wall(vehicle.connect_gcs())
    assert 2.5 < ratio < 5.0, "sim time / wall time %.2f with --speed-factor 4" % ratio


def test_px4_sim_speed_factor_in_the_environment(start_vehicle, monkeypatch):
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "3")
    v = start_vehicle()
    ratio = sim_over_wall(v.connect_gcs())
    assert 2.0 < ratio < 3.8, "sim time / wall time %.2f with PX4_SIM_SPEED_FACTOR=3" % ratio
    monkeypatch.delenv("PX4_SIM_SPEED_FACTOR")
    ratio = sim_over_wall(start_vehicle().connect_gcs())
    assert 0.7 < ratio < 1.3, "sim time / wall time %.2f by default" % ratio


def test_lockstep_ignores_the_speed_factor_in_the_environment(start_vehicle, monkeypatch):
    # A shell that exports PX4_SIM_SPEED_FACTOR still runs lockstep vehicles (eval --over-mavlink and
    # demo start them): the setpoints are the clock.
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "5")
    v = start_vehicle("--lockstep")
    conn = v.connect_gcs()
    assert mav.wait_heartbeat(conn, 5.0) is not None
    assert v.alive()
