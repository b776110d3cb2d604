"""Run the estimators of a study configuration on one batch.

This module holds both the observation and the truth; it hands the truth on
only as the named oracles a configuration asks for.
"""

from __future__ import annotations

from bayesik import ls
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.oracle import OracleStart, from_truth
from bayesik.study.configs import StudyConfig
from bayesik.truth import Truth


def ls_start_for(config: StudyConfig, truth: Truth):
    """The ``init`` a configuration gives the LS estimators that accept one."""
    if config.ls_start == "truth":
        return from_truth(truth, OracleStart)
    if config.ls_start == "data":
        return None
    raise ValueError(f"unknown ls_start {config.ls_start!r}")


def run_ls(
    obs: ChainObservation | RotationObservation,
    truth: Truth,
    config: StudyConfig,
    methods: tuple[str, ...] | None = None,
) -> dict[str, ls.LSResult]:
    """Every LS method of the model (or ``methods``) on ``obs`` under ``config``."""
    start = ls_start_for(config, truth)
    results = {}
    for method in methods or tuple(ls.METHODS[obs.model.kind]):
        options = {"init": start} if start is not None and method in ("ls", "ls-bfgs") else {}
        results[method] = ls.estimate(method, obs, **options)
    return results
