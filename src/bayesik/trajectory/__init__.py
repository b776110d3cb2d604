"""Whole trajectories: a posterior over every frame at once, and the baselines users pick.

=========================  ====================================================
module                     what it holds
=========================  ====================================================
:mod:`.prior`              the prior linking frames (integrated Wiener processes)
:mod:`.banded`             block-tridiagonal Gaussians (the smoother's algebra)
:mod:`.laplace`            the mode, its Laplace approximation, the evidence
:mod:`.fit`                :func:`fit_trajectory` for a chain's recording
=========================  ====================================================

The names below are loaded on first use (they pull in JAX).
"""

from bayesik._lazy import lazy_exports

_EXPORTS = {
    "SmoothnessPrior": "bayesik.trajectory.prior",
    "TrajectoryFit": "bayesik.trajectory.fit",
    "fit_trajectory": "bayesik.trajectory.fit",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
