"""gustpilot for Python: the Rust hexacopter simulator and the paper's waypoint task as Gymnasium 1.x
environments, without a second copy of the episode rules (every step runs the Rust ``Env``).

- ``gymnasium.make("gustpilot/Waypoint-v0", task="mf", scenario="lee-gust")``: one vehicle
  (:class:`gustpilot.envs.WaypointEnv`);
- ``gymnasium.make_vec("gustpilot/Waypoint-v0", num_envs=64)``: a native vector env, all vehicles
  stepped in Rust on a thread pool with the GIL released (:class:`gustpilot.vector.WaypointVectorEnv`);
- :func:`gustpilot.evaluate`: the evaluation protocol on Table 1's episodes (those ``gustpilot eval``
  flies) for any policy: a callable, a policy file (:func:`gustpilot.load_policy`) or an SB3 model;
- :mod:`gustpilot.sb3`: a Stable-Baselines3 ``VecEnv`` on the native vector env.

Import ``gustpilot`` before ``gymnasium.make`` (importing registers the id).
"""

from __future__ import annotations

import gymnasium

from gustpilot._core import ResetNeeded, __version__, episode_set, presets, scenario_info, tasks
from gustpilot.envs import WaypointEnv
from gustpilot.evaluate import EpisodeOutcome, Evaluation, evaluate
from gustpilot.policy import PolicyFile, load_policy
from gustpilot.vector import WaypointVectorEnv

ENV_ID = "gustpilot/Waypoint-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="gustpilot.envs:WaypointEnv",
        vector_entry_point="gustpilot.vector:WaypointVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "EpisodeOutcome",
    "Evaluation",
    "PolicyFile",
    "ResetNeeded",
    "WaypointEnv",
    "WaypointVectorEnv",
    "__version__",
    "episode_set",
    "evaluate",
    "load_policy",
    "presets",
    "scenario_info",
    "tasks",
]
