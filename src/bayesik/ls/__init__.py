"""Least-squares IK estimators.

==============  ==========  ==================================================
method          models      what it is
==============  ==========  ==================================================
``ls``          all         batched Levenberg-Marquardt, data-driven start,
                            sigma-hat and Laplace covariance
``ls-bfgs``     all         the paper's scipy BFGS, numeric gradient, per pose
``soderkvist``  rotation    SVD rigid fit (Soderkvist & Wedin 1993)
``halvorsen``   rotation    perpendicular bisectors (Halvorsen et al. 1999)
==============  ==========  ==================================================

:func:`estimate` runs any of them by name. None of these modules may import
:mod:`bayesik.truth`, :mod:`bayesik.simulate` or :mod:`bayesik.study`.
"""

from __future__ import annotations

from bayesik.ls.bfgs import fit_chain_bfgs, fit_rotation_bfgs
from bayesik.ls.chain import fit_chain_ls, plate_fit_start
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import (
    TRANSLATION_PARAM_NAMES,
    as_translation,
    fit_halvorsen,
    fit_rotation_ls,
    fit_soderkvist,
    translation_pose,
)
from bayesik.observation import ChainObservation, RotationObservation

METHODS = {
    "chain": {"ls": fit_chain_ls, "ls-bfgs": fit_chain_bfgs},
    "rotation": {
        "ls": fit_rotation_ls,
        "ls-bfgs": fit_rotation_bfgs,
        "soderkvist": fit_soderkvist,
        "halvorsen": fit_halvorsen,
    },
}


def estimate(method: str, obs: ChainObservation | RotationObservation, **options) -> LSResult:
    """Run the LS method called ``method`` on ``obs``.

    ``options`` go to the method (``init=`` for ``ls`` and ``ls-bfgs``).
    """
    methods = METHODS[obs.model.kind]
    if method not in methods:
        raise ValueError(
            f"unknown LS method {method!r} for a {obs.model.kind}; "
            f"choose one of {', '.join(methods)}"
        )
    return methods[method](obs, **options)


__all__ = [
    "LSResult",
    "METHODS",
    "TRANSLATION_PARAM_NAMES",
    "as_translation",
    "estimate",
    "fit_chain_bfgs",
    "fit_chain_ls",
    "fit_halvorsen",
    "fit_rotation_bfgs",
    "fit_rotation_ls",
    "fit_soderkvist",
    "plate_fit_start",
    "translation_pose",
]
