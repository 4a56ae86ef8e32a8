"""``gustpilot/Waypoint-v0``: one vehicle on the paper's waypoint task, stepped by the Rust ``Env``.

The observation is the controller's six-block state, raw (not standardised): ``[o_t; o_{t-1};
o_{t-2}; o_t - o_{t-1}; o_{t-1} - o_{t-2}; (o_t - o_{t-1}) - (o_{t-1} - o_{t-2})]`` of the MF
observation (19 fields, 114 values), the LB observation (46 fields, 276 values) or the ``direct``
observation (16 hand-scaled fields without absolute position, 96 values); the field names are
:attr:`WaypointEnv.field_names`. The action is the controller's: MF roll and pitch (rad) and
collective thrust (N) inside the scenario's ``[mf_limits]`` box; ``direct`` the same inside the
model-based ``[limits]`` (the PID's authority); LB the nine tau increments (s) of the pole-placement
PID, which flies. Actions outside the box are clipped as the controller clips
them. Rewards, terminations (success within ``d_reached``, failure outside the altitude band) and
truncations (``max_steps``) are the Rust ``Env``'s.

Episodes: each reset draws a target from the area and a gust seed from the env's stream; a reset
with ``seed=s`` restarts the stream from ``s``, so ``reset(seed=scenario_info(sc)["eval_seed"])`` on
``area="eval"`` flies Table 1's episodes in order. ``options={"target": [x, y, z], "gust_seed": g}``
flies a named episode (the stream stays where it is).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gustpilot import _core
from gustpilot._actions import as_actions

#: The six blocks of the state, in order.
BLOCKS = ("t", "t-1", "t-2", "d1", "d1_prev", "d2")


def _seed_value(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed {seed!r}: expected an int in [0, 2**64)")
    return int(seed)


def _info(outcome: str, distance: float, episode: dict[str, Any] | None = None) -> dict[str, Any]:
    info: dict[str, Any] = {
        "outcome": outcome,
        "distance": distance,
        "is_success": outcome == "success",
    }
    if episode is not None:
        info["target"] = np.asarray(episode["target"])
    return info


class WaypointEnv(gym.Env[np.ndarray, np.ndarray]):
    """One vehicle on the waypoint task (see the module docs).

    Args:
        task: ``"mf"`` (roll, pitch, thrust), ``"lb"`` (tau increments) or ``"direct"`` (roll,
            pitch, thrust within the PID's limits).
        scenario: a preset name (``lee-gust``, ``paper-literal``) or a scenario TOML path.
        area: ``"train"`` (targets 5-20 m away, 300 steps) or ``"eval"`` (20-50 m, 1000 steps).
        d_reached: reach radius, m (default: the scenario's, 1 m).
        max_steps: step limit (default: the area's).
        backend: ``"inprocess"`` or ``"mavlink"``: a ``gustpilot sim --lockstep`` over UDP, started
            from ``sim_bin`` (default: ``$GUSTPILOT_BIN``, else ``gustpilot`` on ``PATH``) or, with
            ``address`` (``"127.0.0.1:14540"``), one already running that sends there.
        record: keep the episode's trajectory (positions, wind at the vehicle) in
            :attr:`trajectory`.
        render_mode: none yet (``None``).
    """

    metadata = {"render_modes": [], "render_fps": 20}

    def __init__(
        self,
        task: str = "mf",
        scenario: str = "lee-gust",
        area: str = "train",
        d_reached: float | None = None,
        max_steps: int | None = None,
        backend: str = "inprocess",
        sim_bin: str | None = None,
        address: str | None = None,
        record: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this env renders nothing yet (use record=True)")
        if backend == "mavlink" and address is None and sim_bin is None:
            sim_bin = _find_sim_bin()
        self.task = task
        self.scenario = scenario
        self._core = _core.Env(scenario, task, area, d_reached, max_steps, backend, sim_bin, address)
        low, high = self._core.action_bounds
        self.action_space = spaces.Box(
            np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32
        )
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self._core.obs_dim,), dtype=np.float64
        )
        self.d_reached, self.max_steps = self._core.rules
        self.record = record
        self.trajectory: list[dict[str, Any]] = []
        self._seeded = False
        self._running = False

    @property
    def field_names(self) -> list[str]:
        """The observation's names, ``<field>@<block>`` for the six blocks (``roll@t``, ``d@d2``)."""
        return [f"{f}@{b}" for b in BLOCKS for f in _core.observation_fields(self.task)]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            seed = _seed_value(seed)
        super().reset(seed=seed)
        if seed is not None:
            self._core.seed(seed)
            self._seeded = True
        elif not self._seeded:
            self._core.seed(int(self.np_random.integers(0, 2**63)))
            self._seeded = True
        target, gust_seed = None, None
        if options:
            unknown = set(options) - {"target", "gust_seed"}
            if unknown:
                raise ValueError(f"unknown reset options {sorted(unknown)}; expected target, gust_seed")
            if ("target" in options) != ("gust_seed" in options):
                raise ValueError("an episode is named by both options: target and gust_seed")
            if "target" in options:
                target = [float(v) for v in np.asarray(options["target"], dtype=np.float64).reshape(3)]
                gust_seed = _seed_value(options["gust_seed"])
        obs = self._core.reset(target, gust_seed)
        self._running = True
        ep = self._core.episode()
        self.trajectory = [self._point(ep)] if self.record else []
        return obs, _info("running", ep["distance"], ep)

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._running:
            raise gym.error.ResetNeeded("call reset() before step(): the episode is over or has not started")
        a = as_actions(action, self.action_space.shape)
        try:
            obs, reward, terminated, truncated, outcome, distance = self._core.step(a)
        except _core.ResetNeeded as e:
            raise gym.error.ResetNeeded(str(e)) from e
        if terminated or truncated:
            self._running = False
        if self.record:
            self.trajectory.append(self._point(self._core.episode()))
        return obs, reward, terminated, truncated, _info(outcome, distance)

    def episode(self) -> dict[str, Any]:
        """The episode so far: target, steps, total_reward, positive_steps, distance, closest,
        outcome, and the vehicle's position, velocity and the wind at it (None over MAVLink)."""
        return self._core.episode()

    @staticmethod
    def _point(ep: dict[str, Any]) -> dict[str, Any]:
        return {"position": ep["position"], "wind": ep["wind"], "target": ep["target"]}

    def plot_trajectory(self, path: str, caption: str | None = None) -> None:
        """Draws the recorded episode (``record=True``) as ``gustpilot eval`` draws its trajectories:
        side view over the scenario's wind field, SVG at ``path``."""
        if not self.trajectory:
            raise ValueError("no trajectory recorded: make the env with record=True and fly an episode")
        ep = self._core.episode()
        positions = [p["position"] for p in self.trajectory]
        plot_trajectories(
            path,
            self.scenario,
            [(positions, ep["target"], ep["outcome"] == "success")],
            caption or f"gustpilot/Waypoint-v0: {self.task} in `{self.scenario}`, one episode",
        )


def plot_trajectories(
    path: str,
    scenario: str,
    trajectories: list[tuple[list[list[float]], list[float], bool]],
    caption: str,
) -> None:
    """Trajectories ``(positions, target, reached)`` in the side view over ``scenario``'s wind, SVG."""
    _core.plot_trajectories(path, scenario, trajectories, caption)


def _find_sim_bin() -> str:
    """The ``gustpilot`` binary: ``$GUSTPILOT_BIN``, else ``gustpilot`` on ``PATH``."""
    import os
    import shutil

    exe = os.environ.get("GUSTPILOT_BIN") or shutil.which("gustpilot")
    if not exe:
        raise FileNotFoundError(
            'backend="mavlink" starts `gustpilot sim --lockstep`: pass sim_bin=, set GUSTPILOT_BIN, '
            "or put the gustpilot binary on PATH (cargo install --path . in the repository)"
        )
    return exe
