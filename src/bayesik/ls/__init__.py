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

:func:`estimate` runs any of them by name. :func:`fit_multistart` runs ``ls``
from several starts and reports what each found (:mod:`.multistart`), and
:mod:`.laplace` says which parameters a fit leaves undetermined. None of these
modules may import :mod:`bayesik.truth`, :mod:`bayesik.simulate` or
:mod:`bayesik.study`, directly or through another.
"""

from __future__ import annotations

from bayesik.ls.bfgs import fit_chain_bfgs, fit_rotation_bfgs
from bayesik.ls.chain import chain_residuals, fit_chain_ls, plate_fit_start
from bayesik.ls.laplace import is_singular, laplace_covariance, undetermined_parameters
from bayesik.ls.multistart import (
    LSFit,
    chain_starts,
    fit_chain_multistart,
    fit_multistart,
    fit_rotation_multistart,
    marker_residuals,
)
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import (
    TRANSLATION_PARAM_NAMES,
    as_translation,
    fit_halvorsen,
    fit_rotation_ls,
    fit_soderkvist,
    rotation_residuals,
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
    "LSFit",
    "LSResult",
    "METHODS",
    "TRANSLATION_PARAM_NAMES",
    "as_translation",
    "chain_residuals",
    "chain_starts",
    "estimate",
    "fit_chain_bfgs",
    "fit_chain_ls",
    "fit_chain_multistart",
    "fit_halvorsen",
    "fit_multistart",
    "fit_rotation_bfgs",
    "fit_rotation_ls",
    "fit_rotation_multistart",
    "fit_soderkvist",
    "is_singular",
    "laplace_covariance",
    "marker_residuals",
    "plate_fit_start",
    "rotation_residuals",
    "translation_pose",
    "undetermined_parameters",
]
