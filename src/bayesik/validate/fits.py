"""Simulated studies fitted once and shared by the checks that score them.

The calibration check (:mod:`bayesik.validate.calibration`) and the priors
check (:mod:`bayesik.validate.priors_tell`) read the same simulations and fits:
a study drawn under the code-2021 design, its LS estimates and its B-IK
posteriors under the truth-blind ``vague`` prior and the ``oracle`` prior.
"""

from __future__ import annotations

from dataclasses import dataclass

from bayesik import ls
from bayesik.bayes import Posterior, fit_posterior, prior_by_name
from bayesik.ls.result import LSResult
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.oracle import KEYWORDS
from bayesik.simulate import simulate
from bayesik.truth import Truth, from_truth
from bayesik.validate.stats import check_seed

DESIGN = "code-2021"
"""The simulation design of the checks (the corrected 2021 code's)."""


@dataclass(frozen=True, eq=False)
class FittedStudy:
    """One model's simulations with their LS and B-IK results.

    Parameters
    ----------
    model_name : str
    truth : Truth
    obs : ChainObservation or RotationObservation
    ls_results : dict of str to LSResult
        ``ls`` for every model; also ``soderkvist`` and ``halvorsen`` for the rotation.
    posteriors : dict of str to Posterior
        B-IK posteriors by prior name (``vague``, ``oracle``).
    """

    model_name: str
    truth: Truth
    obs: ChainObservation | RotationObservation
    ls_results: dict[str, LSResult]
    posteriors: dict[str, Posterior]


def fit_study(
    model_name: str,
    n_sims: int,
    seed: int = 0,
    priors=("vague", "oracle"),
    progress: bool = False,
) -> FittedStudy:
    """Simulate ``n_sims`` poses of ``model_name`` and fit LS and B-IK under ``priors``.

    Parameters
    ----------
    model_name : str
        One of :data:`bayesik.models.MODEL_NAMES`.
    n_sims : int
    seed : int
        Validation seed; the simulations and the B-IK keys get their own streams.
    priors : sequence of {"vague", "oracle"}
        ``oracle`` centres the prior on the true pose (the 2019 leak, built
        here explicitly from the truth).
    progress : bool

    Returns
    -------
    FittedStudy
    """
    index = MODEL_NAMES.index(model_name)
    model = model_by_name(model_name)
    truth, obs = simulate(
        model, DESIGN, n_sims, seed=check_seed(seed, "calibration", index), stream=0
    )
    methods = ("ls", "soderkvist", "halvorsen") if model.kind == "rotation" else ("ls",)
    ls_results = {method: ls.estimate(method, obs) for method in methods}
    posteriors = {}
    for prior in priors:
        # the oracles the prior cannot be built without (the oracle prior's: the 2019
        # leak, built here explicitly from the truth)
        oracles = {
            KEYWORDS[kind]: from_truth(truth, kind) for kind in prior_by_name(prior).requires
        }
        posteriors[prior] = fit_posterior(
            obs,
            prior=prior,
            seed=check_seed(seed, "calibration", index, purpose=1),
            pose_ids=truth.sim,
            centre=ls_results["ls"],
            progress=progress,
            **oracles,
        )
    return FittedStudy(model_name, truth, obs, ls_results, posteriors)
