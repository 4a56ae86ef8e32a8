"""The evaluation protocol for any policy: the scenario's evaluation episodes (by default Table 1's,
those ``gustpilot eval`` flies: the scenario's ``eval_seed`` and ``eval_episodes`` on the evaluation
area, 1000 steps, 1 m), each flown from its reset by the Rust ``Env``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gustpilot import _core
from gustpilot.envs import WaypointEnv
from gustpilot.policy import PolicyFile

Policy = Callable[[np.ndarray], Any]


@dataclasses.dataclass(frozen=True)
class EpisodeOutcome:
    """One episode: as a row of ``gustpilot eval``'s ``episodes_<controller>.csv``."""

    index: int
    target: tuple[float, float, float]
    gust_seed: int
    steps: int
    total_reward: float
    positive_steps: int
    outcome: str
    final_distance: float
    closest: float

    @property
    def success(self) -> bool:
        return self.outcome == "success"


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """An evaluation's episodes and its success rate."""

    scenario: str
    task: str
    seed: int
    episodes: list[EpisodeOutcome]

    @property
    def success_rate(self) -> float:
        """Successes, % of the episodes."""
        return 100.0 * sum(e.success for e in self.episodes) / max(len(self.episodes), 1)

    @property
    def ci95(self) -> float:
        """Half-width of the 95 % normal interval of the success rate, points."""
        n = max(len(self.episodes), 1)
        p = self.success_rate / 100.0
        return 100.0 * 1.96 * math.sqrt(p * (1.0 - p) / n)

    def summary(self) -> str:
        return (
            f"{self.task} in `{self.scenario}`: {self.success_rate:.1f} % +- {self.ci95:.1f} "
            f"of {len(self.episodes)} episodes (seed {self.seed})"
        )


def _as_policy(policy: Any) -> tuple[Policy, str | None, int]:
    """(act, task, decision_steps) for a PolicyFile, a path, an SB3 model or a callable."""
    if isinstance(policy, (str, bytes)) or hasattr(policy, "__fspath__"):
        policy = PolicyFile(policy)
    if isinstance(policy, PolicyFile):
        return policy, policy.task, policy.decision_steps
    predict = getattr(policy, "predict", None)
    if callable(predict):
        return (lambda obs: predict(obs, deterministic=True)[0]), None, 1
    if callable(policy):
        return policy, None, 1
    raise TypeError(f"policy {policy!r}: expected a callable obs -> action, a policy file or an SB3 model")


def evaluate(
    policy: Any,
    *,
    task: str | None = None,
    scenario: str = "lee-gust",
    episodes: int | None = None,
    seed: int | None = None,
    decision_steps: int | None = None,
    backend: str = "inprocess",
    sim_bin: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """Flies ``policy`` on the scenario's evaluation episodes.

    Args:
        policy: a callable ``obs -> action``, a :class:`PolicyFile` (or its path), or a model with
            SB3's ``predict(obs, deterministic=True)``.
        task: ``mf``, ``lb`` or ``direct`` (default: the policy file's; ``mf`` for other policies).
        scenario: a preset name or a scenario TOML path.
        episodes, seed: how many, and the seed of the episode set (default: the scenario's
            ``eval_episodes`` and ``eval_seed``: Table 1's). Choose settings on another seed.
        decision_steps: hold each action this many steps (default: the policy file's, else 1).
        backend, sim_bin: as :class:`gustpilot.envs.WaypointEnv` (``"mavlink"`` flies the same
            episodes through a lockstep vehicle over UDP).
        progress: called with (episodes done, episodes) after each episode.
    """
    act, file_task, file_hold = _as_policy(policy)
    task = task or file_task or "mf"
    if file_task is not None and task != file_task:
        raise ValueError(f"the policy file is for the {file_task} task, not {task}")
    hold = decision_steps or file_hold
    if hold < 1:
        raise ValueError(f"decision_steps {hold}: expected >= 1")
    info = _core.scenario_info(scenario)
    seed = info["eval_seed"] if seed is None else seed
    specs = _core.episode_set(scenario, seed, episodes, "eval")
    env = WaypointEnv(task=task, scenario=scenario, area="eval", backend=backend, sim_bin=sim_bin)
    out: list[EpisodeOutcome] = []
    for index, target, gust_seed in specs:
        obs, _ = env.reset(options={"target": target, "gust_seed": gust_seed})
        action = None
        k = 0
        while True:
            if k % hold == 0:
                action = act(obs)
            obs, _r, terminated, truncated, _i = env.step(action)
            k += 1
            if terminated or truncated:
                break
        ep = env.episode()
        out.append(
            EpisodeOutcome(
                index=index,
                target=tuple(target),
                gust_seed=gust_seed,
                steps=ep["steps"],
                total_reward=ep["total_reward"],
                positive_steps=ep["positive_steps"],
                outcome=ep["outcome"],
                final_distance=ep["distance"],
                closest=ep["closest"],
            )
        )
        if progress is not None:
            progress(len(out), len(specs))
    env.close()
    return Evaluation(scenario=scenario, task=task, seed=seed, episodes=out)
