"""Stable-Baselines3 on the native vector env: :class:`Sb3VecEnv` is an SB3 ``VecEnv`` whose
``num_envs`` vehicles are stepped as one batch in Rust (autoreset on the same step, SB3's way).

    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecMonitor
    from gustpilot.sb3 import Sb3VecEnv

    venv = VecMonitor(Sb3VecEnv(num_envs=8, task="mf", scenario="lee-gust"))
    model = SAC("MlpPolicy", venv).learn(100_000)
    print(gustpilot.evaluate(model, task="mf").summary())

As SB3 expects: observations float32; ``dones`` = terminated or truncated; each ended episode's
info carries ``terminal_observation``, ``TimeLimit.truncated`` (the step limit, not a terminal
state, so SAC bootstraps through it) and ``is_success``. Needs ``pip install "gustpilot[sb3]"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from gustpilot import _core
from gustpilot._actions import as_actions
from gustpilot.vector import OUTCOMES


class Curriculum(BaseCallback):
    """``gustpilot train``'s curriculum for an SB3 model on :class:`Sb3VecEnv`: the reach radius
    3 m, then 2 m from 25 % of ``total_steps``, 1 m from 50 % (:func:`gustpilot._core.curriculum_d_reached`)."""

    def __init__(self, venv: Sb3VecEnv, total_steps: int) -> None:
        super().__init__()
        self.venv, self.total_steps, self.d_reached = venv, int(total_steps), None

    def _on_step(self) -> bool:
        d = _core.curriculum_d_reached(self.num_timesteps, self.total_steps)
        if d != self.d_reached:
            self.venv.set_d_reached(d)
            self.d_reached = d
        return True


class Sb3VecEnv(VecEnv):
    """``num_envs`` vehicles on the waypoint task as an SB3 ``VecEnv``.

    Args:
        num_envs: how many vehicles.
        task, scenario, area, d_reached, max_steps: as :class:`gustpilot.envs.WaypointEnv`.
        threads: Rust worker threads (0: one per core).
        seed: the episode streams' seed (env ``i`` gets ``seed + i``; default: random).
    """

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "mf",
        scenario: str = "lee-gust",
        area: str = "train",
        d_reached: float | None = None,
        max_steps: int | None = None,
        threads: int = 0,
        seed: int | None = None,
    ) -> None:
        self._core = _core.VecEnv(
            scenario, task, area, int(num_envs), d_reached, max_steps, "same_step", threads
        )
        low, high = self._core.action_bounds
        action_space = spaces.Box(
            np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32
        )
        observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self._core.obs_dim,), dtype=np.float32
        )
        super().__init__(self._core.num_envs, observation_space, action_space)
        self.task, self.scenario = task, scenario
        self.render_mode = None
        self._actions: np.ndarray | None = None
        if seed is not None:
            self.seed(seed)
        elif all(s is None for s in self._seeds):
            rng = np.random.default_rng()
            self._seeds = [int(s) for s in rng.integers(0, 2**63, size=self.num_envs)]

    def set_d_reached(self, d_reached: float) -> None:
        """Sets every vehicle's reach radius from the next step on (a curriculum's stage), m."""
        self._core.set_d_reached(float(d_reached))

    def reset(self) -> np.ndarray:
        seeds = list(self._seeds)
        obs = self._core.reset(None if all(s is None for s in seeds) else seeds, None)[0]
        self._reset_seeds()
        self._reset_options()
        return obs.astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = as_actions(actions, (self.num_envs, *self.action_space.shape))

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rew, term, trunc, codes, _dist, final_obs, _ = self._core.step(self._actions)
        self._actions = None
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i] = {
                "terminal_observation": final_obs[i].astype(np.float32),
                "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                "is_success": bool(codes[i] == 1),
                "outcome": OUTCOMES[codes[i]],
            }
        return obs.astype(np.float32), rew.astype(np.float32), dones, infos

    def close(self) -> None:
        self._core = None

    def _indices(self, indices: VecEnvIndices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"the sub-envs of a native vector env have no settable {attr_name!r}")

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        if method_name == "episode":
            return [self._core.episode(i) for i in self._indices(indices)]
        raise AttributeError(f"the sub-envs of a native vector env have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
