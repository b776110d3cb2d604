"""Run the estimators of a study configuration on one batch.

This module holds both the observation and the truth; it hands the truth on
only as the named oracles a configuration asks for.
"""

from __future__ import annotations

import numpy as np

from bayesik import ls
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.study.configs import StudyConfig
from bayesik.truth import Truth, from_truth


def built_oracles(config: StudyConfig, truth: Truth) -> dict:
    """The oracles ``config`` builds from ``truth``, by keyword (:meth:`StudyConfig.oracles`).

    Empty for a truth-blind configuration: then nothing built from ``truth``
    reaches an estimator.
    """
    return {keyword: from_truth(truth, kind) for keyword, kind in config.oracles().items()}


def run_ls(
    obs: ChainObservation | RotationObservation,
    truth: Truth,
    config: StudyConfig,
    methods: tuple[str, ...] | None = None,
) -> dict[str, ls.LSResult]:
    """Every LS method of the model (or ``methods``) on ``obs`` under ``config``."""
    start = built_oracles(config, truth).get("init")
    results = {}
    for method in methods or tuple(ls.METHODS[obs.model.kind]):
        options = {"init": start} if start is not None and method in ("ls", "ls-bfgs") else {}
        results[method] = ls.estimate(method, obs, **options)
        if _as_translation(config, obs) and method != "halvorsen":
            results[method] = ls.as_translation(results[method])
    return results


def _as_translation(config: StudyConfig, obs) -> bool:
    """Whether ``config`` reports this rotation's ``rx, ry`` as the translation d."""
    return obs.model.kind == "rotation" and config.rotation_parameters == "translation"


def run_bayes(
    obs: ChainObservation | RotationObservation,
    truth: Truth,
    config: StudyConfig,
    ls_results: dict[str, ls.LSResult],
    seed: int,
    progress: bool = False,
):
    """B-IK on ``obs`` under ``config``: its prior, its LS centre and its oracles.

    Parameters
    ----------
    ls_results : dict of str to LSResult
        From :func:`run_ls` on the same ``obs``; must hold the configuration's
        centre method (:meth:`StudyConfig.centre_method`).
    seed : int
        Sampler seed; each pose's key is fixed by its simulation index
        (``truth.sim``), so a pose's draws do not depend on its batch.

    Returns
    -------
    Posterior
    """
    from bayesik.bayes import fit_posterior

    centre = ls_results[config.centre_method(obs.model.kind)]
    return fit_posterior(
        obs,
        prior=config.prior,
        seed=seed,
        pose_ids=np.asarray(truth.sim),
        centre=centre,
        progress=progress,
        rotation_parameters=config.rotation_parameters,
        **{k: v for k, v in built_oracles(config, truth).items() if k != "init"},
    )
