"""Where an LS estimator starts: a named, data-driven strategy, or an explicit oracle."""

from __future__ import annotations

import numpy as np

from bayesik.oracle import OracleStart


def resolve_start(init, obs, strategies: dict) -> np.ndarray:
    """Starting poses (n, p) from a named strategy in ``strategies`` or an :class:`OracleStart`."""
    if isinstance(init, OracleStart):
        if init.q_true.shape != (obs.n_poses, obs.model.n_params):
            raise ValueError(
                f"OracleStart has shape {init.q_true.shape}, "
                f"expected {(obs.n_poses, obs.model.n_params)}"
            )
        return np.array(init.q_true, dtype=float)
    if init in strategies:
        return strategies[init](obs)
    raise ValueError(
        f"unknown start {init!r}; choose one of {', '.join(strategies)} or pass an OracleStart"
    )
