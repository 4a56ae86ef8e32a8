"""Checking what a user hands the envs: one place for the dtype and shape rules."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_actions(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a C-contiguous float64 array of ``shape``.

    Raises ``TypeError`` for an array that is not of real numbers (bool, complex, object, strings) and
    ``ValueError`` for a wrong shape. Non-finite values pass here: the Rust env refuses them with its
    own error, before anything is applied.
    """
    a = np.asarray(action)
    if a.dtype.kind not in "fiu":
        raise TypeError(f"action has dtype {a.dtype}; expected an array of real numbers (float or int)")
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}; expected {shape}")
    return np.ascontiguousarray(a, dtype=np.float64)
