"""Stable-Baselines3 trains on the native vector env end to end and learns something measurable."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

import gustpilot  # noqa: E402
from gustpilot.sb3 import Curriculum, Sb3VecEnv  # noqa: E402


def mean_return(model, episodes: int = 10) -> float:
    """Mean return of the deterministic policy on fixed training-area episodes (100 steps each)."""
    env = gustpilot.WaypointEnv(task="mf", max_steps=100)
    total = 0.0
    for k in range(episodes):
        obs, _ = env.reset(seed=1000 + k)
        done = False
        while not done:
            action, _ = model.predict(obs.astype(np.float32), deterministic=True)
            obs, r, terminated, truncated, _ = env.step(action)
            total += r
            done = terminated or truncated
    return total / episodes


def test_ppo_on_the_vector_env_raises_the_return_clearly():
    torch.set_num_threads(1)
    venv = Sb3VecEnv(num_envs=4, task="mf", max_steps=100, seed=0)
    model = sb3.PPO(
        "MlpPolicy", venv, n_steps=256, batch_size=256, seed=0, policy_kwargs=dict(net_arch=[64, 64])
    )
    before = mean_return(model)
    model.learn(8192)
    after = mean_return(model)
    # Untrained, the policy's mean action climbs at mid thrust and loses altitude band or time
    # (about -800 per episode); trained, it makes progress towards the target (above 0).
    assert after > before + 300, (before, after)


def test_the_adapter_speaks_sb3s_vecenv_protocol():
    venv = Sb3VecEnv(num_envs=3, task="lb", max_steps=2, seed=4)
    obs = venv.reset()
    assert obs.shape == (3, 276) and obs.dtype == np.float32
    zero = np.zeros((3, 9), dtype=np.float32)
    venv.step(zero)
    obs, rew, dones, infos = venv.step(zero)
    assert dones.all() and rew.dtype == np.float32
    for info in infos:
        assert info["TimeLimit.truncated"] and not info["is_success"]
        assert info["terminal_observation"].shape == (276,)
        assert not np.array_equal(info["terminal_observation"], obs[0])
    assert venv.env_is_wrapped(object) == [False] * 3
    assert [e["steps"] for e in venv.env_method("episode")] == [0, 0, 0]
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 9)))


def test_the_curriculum_follows_gustpilot_trains():
    venv = Sb3VecEnv(num_envs=1, max_steps=5, seed=0)
    assert [gustpilot._core.curriculum_d_reached(s, 100) for s in (0, 24, 25, 50, 99)] == [
        3.0, 3.0, 2.0, 1.0, 1.0
    ]
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0)
    cb = Curriculum(venv, 100)
    model.learn(128, callback=cb)
    assert cb.d_reached == 1.0
    with pytest.raises(ValueError, match="d_reached"):
        venv.set_d_reached(float("nan"))
