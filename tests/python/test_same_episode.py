"""The same episode everywhere: a seed gives the same episode through the Python env as through
`gustpilot eval` in process, and through the over-MAVLink backend (a lockstep vehicle it starts)."""

from __future__ import annotations

import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest

import gustpilot
from gustpilot import WaypointEnv

ROOT = pathlib.Path(__file__).resolve().parents[2]
MF = ROOT / "policies" / "mf.safetensors"
LB = ROOT / "policies" / "lb.safetensors"
DIRECT = ROOT / "policies" / "direct.safetensors"


def gustpilot_bin() -> str:
    exe = os.environ.get("GUSTPILOT_BIN")
    if not exe:
        pytest.fail("GUSTPILOT_BIN is not set: tools/pytest.sh sets it to the built gustpilot binary")
    return exe


@pytest.mark.parametrize("controller, policy", [("mf", MF), ("lb", LB), ("direct", DIRECT)])
def test_evaluate_flies_the_episodes_gustpilot_eval_flies(tmp_path, controller, policy):
    n = 4
    out = tmp_path / "eval"
    subprocess.run(
        [gustpilot_bin(), "eval", "--controllers", controller, "--policy", f"{controller}={policy}",
         "--episodes", str(n), "--threads", "1", "--out", str(out), "--log", "warn"],
        check=True,
        cwd=ROOT,
    )  # fmt: skip
    with open(out / f"episodes_{controller}.csv") as f:
        want = list(csv.DictReader(f))
    got = gustpilot.evaluate(gustpilot.load_policy(policy), episodes=n)
    assert got.task == controller and len(got.episodes) == n
    for w, g in zip(want, got.episodes):
        assert int(w["episode"]) == g.index
        assert (int(w["steps"]), int(w["positive_steps"]), w["outcome"]) == (
            g.steps,
            g.positive_steps,
            g.outcome,
        )
        assert float(w["total_reward"]) == pytest.approx(round(g.total_reward, 4), abs=1e-9)
        assert [float(w[f"target_{c}_m"]) for c in "xyz"] == pytest.approx(g.target, abs=5e-5)


def test_the_mavlink_backend_steps_as_in_process():
    local = WaypointEnv(task="mf", max_steps=80)
    remote = WaypointEnv(task="mf", max_steps=80, backend="mavlink", sim_bin=gustpilot_bin())
    policy = gustpilot.load_policy(MF)
    for seed in (21, 22):
        ol, il = local.reset(seed=seed)
        orr, ir = remote.reset(seed=seed)
        np.testing.assert_array_equal(ol, orr)
        assert il["target"].tolist() == ir["target"].tolist()
        done = False
        while not done:
            a = policy(ol)
            ol, rl, tel, trl, infol = local.step(a)
            orr, rr, ter, trr, infor = remote.step(a)
            np.testing.assert_array_equal(ol, orr)
            assert (rl, tel, trl, infol["outcome"]) == (rr, ter, trr, infor["outcome"])
            done = tel or trl
    remote.close()


def test_the_mavlink_backend_without_a_binary_says_how_to_get_one(monkeypatch):
    monkeypatch.delenv("GUSTPILOT_BIN", raising=False)
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(FileNotFoundError, match="GUSTPILOT_BIN"):
        WaypointEnv(backend="mavlink")
    with pytest.raises(ValueError, match="address"):
        WaypointEnv(backend="mavlink", address="not-an-address")
    with pytest.raises(ValueError, match="unknown backend"):
        WaypointEnv(backend="gazebo")


def test_a_policy_file_refuses_the_wrong_observation_and_a_broken_file(tmp_path):
    policy = gustpilot.load_policy(MF)
    assert (policy.task, policy.obs_dim, policy.act_dim) == ("mf", 114, 3)
    with pytest.raises(ValueError, match="114"):
        policy(np.zeros(276))
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(ValueError):
        gustpilot.load_policy(broken)
    with pytest.raises(ValueError, match="lb task"):
        gustpilot.evaluate(gustpilot.load_policy(LB), task="mf", episodes=1)


def free_udp_ports(n: int) -> list[int]:
    import socket

    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def test_the_mavlink_backend_connects_to_a_running_vehicle():
    gcs_local, gcs_remote, off_local, off_remote = free_udp_ports(4)
    vehicle = subprocess.Popen(
        [gustpilot_bin(), "sim", "--lockstep", "--log", "warn", "--bind", "127.0.0.1",
         "--gcs-local", str(gcs_local), "--gcs-remote", f"127.0.0.1:{gcs_remote}",
         "--offboard-local", str(off_local), "--offboard-remote", f"127.0.0.1:{off_remote}"],
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        env = WaypointEnv(task="lb", max_steps=40, backend="mavlink", address=f"127.0.0.1:{off_remote}")
        local = WaypointEnv(task="lb", max_steps=40)
        obs, _ = env.reset(seed=1)
        # The start is the same everywhere: (0, 0, 3) m, level, still, facing east.
        np.testing.assert_array_equal(obs, local.reset(seed=1)[0])
        done, steps = False, 0
        while not done:
            obs, _r, terminated, truncated, _ = env.step(np.zeros(9))
            steps += 1
            done = terminated or truncated
        assert steps == env.episode()["steps"] <= 40
        assert env.episode()["wind"] is None  # the backend does not see the vehicle's wind
    finally:
        vehicle.kill()
        vehicle.wait()
