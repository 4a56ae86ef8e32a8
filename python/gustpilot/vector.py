"""The native vector env of ``gustpilot/Waypoint-v0``: ``num_envs`` vehicles stepped as one batch in
Rust (a thread pool, the GIL released), the arrays written in Rust; no per-env Python loop.

``gymnasium.make_vec("gustpilot/Waypoint-v0", num_envs=N, task=..., ...)`` builds it (the id's
``vector_entry_point``). Each sub-env is a :class:`gustpilot.envs.WaypointEnv` of the same arguments
with its own episode stream: ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (a list seeds each),
so sub-env ``i`` flies the episodes a single env reset with ``seed=s + i`` flies.

Autoreset (``metadata["autoreset_mode"]``, Gymnasium 1.x): ``NEXT_STEP`` (the default): the step
after an episode's last resets that sub-env (its action ignored, reward 0, neither terminated nor
truncated); ``SAME_STEP``: the step that ends an episode returns the next episode's first observation
and puts the last one in ``info["final_obs"]`` (mask ``info["_final_obs"]``).

``info``: ``distance`` (m), ``outcome`` (codes: 0 running, 1 success, 2 failure, 3 truncated, see
:data:`OUTCOMES`) and ``is_success``, each with its ``_``-mask, as Gymnasium's vector infos are; on
the step that ends an episode they are that episode's (in ``SAME_STEP`` too).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gustpilot import _core
from gustpilot._actions import as_actions

#: The outcome codes of ``info["outcome"]``.
OUTCOMES = ("running", "success", "failure", "truncated")

_MODES = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
}


def _mode(mode: AutoresetMode | str) -> AutoresetMode:
    if isinstance(mode, str):
        by_name = {m.value.lower(): m for m in AutoresetMode} | {v: k for k, v in _MODES.items()}
        key = mode.lower()
        if key not in by_name:
            raise ValueError(f"autoreset_mode {mode!r}: expected NEXT_STEP or SAME_STEP")
        mode = by_name[key]
    if mode not in _MODES:
        raise ValueError(f"autoreset_mode {mode}: this env offers NEXT_STEP and SAME_STEP")
    return mode


class WaypointVectorEnv(VectorEnv):
    """``num_envs`` vehicles on the waypoint task (see the module docs).

    Args:
        num_envs: how many vehicles.
        task, scenario, area, d_reached, max_steps: as :class:`gustpilot.envs.WaypointEnv`.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (or their names).
        threads: Rust worker threads (0: one per core).
        render_mode: none yet (``None``).
    """

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "mf",
        scenario: str = "lee-gust",
        area: str = "train",
        d_reached: float | None = None,
        max_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        threads: int = 0,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this env renders nothing yet")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs {num_envs!r}: expected an int >= 1")
        mode = _mode(autoreset_mode)
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        self.task = task
        self.scenario = scenario
        self._core = _core.VecEnv(
            scenario, task, area, int(num_envs), d_reached, max_steps, _MODES[mode], threads
        )
        self.num_envs = self._core.num_envs
        low, high = self._core.action_bounds
        self.single_action_space = spaces.Box(
            np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32
        )
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self._core.obs_dim,), dtype=np.float64
        )
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.d_reached, self.max_steps = self._core.rules
        self._needs_reset = True

    @property
    def threads(self) -> int:
        """The Rust worker threads."""
        return self._core.threads

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] | None = None
            if self._needs_reset and self._np_random is None:
                self._np_random, self._np_random_seed = seeding.np_random(None)
                seeds = [int(s) for s in self._np_random.integers(0, 2**63, size=n)]
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"{len(seeds)} seeds for {n} envs")
        if seeds is not None:
            for s in seeds:
                if s is not None and (isinstance(s, bool) or not 0 <= s < 2**64):
                    raise ValueError(f"seed {s!r}: expected an int in [0, 2**64) or None")
        mask = None
        if options:
            unknown = set(options) - {"reset_mask"}
            if unknown:
                raise ValueError(f"unknown reset options {sorted(unknown)}; expected reset_mask")
            m = np.asarray(options["reset_mask"])
            if m.dtype != np.bool_ or m.shape != (n,):
                raise ValueError(f"reset_mask must be a bool array of shape ({n},)")
            mask = [bool(x) for x in m]
        obs, _r, _te, _tr, codes, dist, _final, _reset = self._core.reset(seeds, mask)
        self._needs_reset = False
        return obs, self._info(codes, dist)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._needs_reset:
            raise _core.ResetNeeded("call reset() before step()")
        a = as_actions(actions, self.action_space.shape)
        obs, rewards, terminated, truncated, codes, dist, final_obs, _reset = self._core.step(a)
        info = self._info(codes, dist)
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            ended = terminated | truncated
            if ended.any():
                info["final_obs"] = final_obs
                info["_final_obs"] = ended
        return obs, rewards, terminated, truncated, info

    def _info(self, codes: np.ndarray, dist: np.ndarray) -> dict[str, Any]:
        every = np.ones(self.num_envs, dtype=bool)
        return {
            "outcome": codes,
            "_outcome": every,
            "distance": dist,
            "_distance": every,
            "is_success": codes == 1,
            "_is_success": every,
        }

    def episode(self, i: int) -> dict[str, Any]:
        """Sub-env ``i``'s episode so far (as :meth:`gustpilot.envs.WaypointEnv.episode`)."""
        return self._core.episode(int(i))

    def close_extras(self, **kwargs: Any) -> None:
        self._core = None
