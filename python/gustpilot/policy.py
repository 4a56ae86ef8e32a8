"""Policy files (``gustpilot train``'s ``policy.safetensors``, the shipped ``policies/*.safetensors``):
the network's deterministic action on raw observations, computed by the same Rust forward pass that
``gustpilot eval`` and ``fly`` use (the file standardises the observation itself)."""

from __future__ import annotations

import os

import numpy as np

from gustpilot import _core


class PolicyFile:
    """A loaded policy file: call it on an observation of its task's env for the action."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self._core = _core.Policy(self.path)
        #: ``mf``, ``lb`` or ``direct``: the task whose observations it takes.
        self.task: str = self._core.controller
        #: The file's metadata (seed, steps, scenario, ...).
        self.metadata: dict[str, str] = dict(self._core.metadata)
        #: How often it decides: the action is held for this many steps (``decision_steps``).
        self.decision_steps: int = int(self.metadata.get("decision_steps", "1"))
        self.obs_dim: int = self._core.obs_dim
        self.act_dim: int = self._core.act_dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action for one observation (shape ``(obs_dim,)``) or a batch (``(n, obs_dim)``)."""
        x = np.ascontiguousarray(obs, dtype=np.float64)
        if x.ndim == 2:
            return self._core.act_batch(x)
        return self._core.act(x)

    def __repr__(self) -> str:
        return f"PolicyFile({self.path!r}, task={self.task!r}, decision_steps={self.decision_steps})"


def load_policy(path: str | os.PathLike[str]) -> PolicyFile:
    """Loads a policy file (a clear ``ValueError`` for a missing, broken or foreign file)."""
    return PolicyFile(path)
