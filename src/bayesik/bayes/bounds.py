"""The Laplace fit of a pose whose LS estimate lies beyond a prior's bound.

Where a bounded uniform prior excludes the LS estimate (a knee range that
excludes a hyperextended LS knee), the posterior's mass sits at the bound,
some sd from the LS point, where the quadratic expansion about the LS point is
off by the kinematics' curvature (at a straight leg, the hip height moves with
the square of the angles). :func:`relinearised` moves the expansion to where
the mass is: it refits each such pose by LS with the bounded parameter held at
its bound (:func:`~bayesik.ls.levenberg_marquardt.levenberg_marquardt` on the
other parameters), and returns the Gauss-Newton quadratic there, written as an
LS result: the minimiser of that quadratic (beyond the bound), its minimum
RSS, and ``sigma_hat^2 (J^T J)^-1`` with ``J`` at the restricted fit. Then
:func:`~bayesik.bayes.standardise.standardise` built on it centres the pose
on the restricted fit itself.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bayesik import kinematics, ls
from bayesik.bayes.standardise import Standardisation
from bayesik.ls import LSResult
from bayesik.ls.levenberg_marquardt import levenberg_marquardt
from bayesik.observation import ChainObservation, RotationObservation


def _held_at(residual_and_jacobian, k: int, bound: np.ndarray, rows: np.ndarray):
    """The residual function of poses ``rows`` in the parameters other than ``k``,
    ``k`` held at ``bound`` (one per row)."""

    def reduced(q, index):
        full = np.insert(q, k, bound[index], axis=1)
        residual, jacobian, curvature = residual_and_jacobian(full, rows[index])
        keep = np.arange(full.shape[1]) != k
        if curvature is not None:
            curvature = curvature[:, keep][:, :, keep]
        return residual, jacobian[..., keep], curvature

    return reduced


def relinearised(
    obs: ChainObservation | RotationObservation,
    laplace: LSResult,
    standard: Standardisation,
    translation: bool = False,
):
    """``laplace`` with every pose whose mode rests on a bound refitted there (see the
    module doc), or None where no pose's does.

    ``laplace`` is in the model's own parameters (a rotation's CoR); a rotation
    is refitted only where its angle is the bounded parameter. Poses whose
    restricted fit fails keep their LS fit. ``translation``: return a
    rotation's result in the translation parameters ``(dx, dy, dphi)``, the
    quadratic carried there by the Jacobian at the restricted fit (where the
    mass is), not at its minimiser.
    """
    rotation = obs.model.kind == "rotation"
    held = (standard.fold_index >= 0) & (standard.fold_scale > 0) & standard.ok
    if rotation:
        held &= standard.fold_index == 2
    index = np.flatnonzero(held)
    own_parameters = laplace.param_names == obs.model.param_names
    if not len(index) or laplace.cov is None or not own_parameters:
        return None
    sub = obs.subset(index)
    residual_and_jacobian, n_coords = (
        ls.rotation_residuals(sub) if rotation else ls.chain_residuals(sub)
    )
    p = obs.model.n_params
    own = ls.as_translation(laplace) if translation else laplace
    q = np.array(own.q, dtype=float)
    rss = np.array(own.rss, dtype=float)
    sigma_hat = np.array(own.sigma_hat_m, dtype=float)
    cov = np.array(own.cov, dtype=float)
    fold_index, bound = standard.fold_index[index], standard.fold_bound[index]
    for k in np.unique(fold_index):
        rows = np.flatnonzero(fold_index == k)
        start = np.delete(q[index[rows]], k, axis=1)
        reduced = _held_at(residual_and_jacobian, k, bound[rows], rows)
        free, _, _, converged, _ = levenberg_marquardt(reduced, start)
        held_fit = np.insert(free, k, bound[rows], axis=1)
        residual, jacobian, _ = residual_and_jacobian(held_fit, rows)
        jtj = np.einsum("nmi,nmj->nij", jacobian, jacobian)
        gradient = np.einsum("nmi,nm->ni", jacobian, residual)
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.linalg.solve(jtj, gradient[..., None])[..., 0]
            minimum = np.sum(residual**2, axis=-1) - np.einsum("ni,ni->n", gradient, step)
        sigma, moved = ls.laplace_covariance(jtj, minimum, n_coords[rows] - p)
        good = (
            converged
            & (minimum > 0)
            & np.all(np.isfinite(step), axis=-1)
            & np.all(np.isfinite(moved), axis=(-2, -1))
        )
        centre = held_fit + step
        if translation:  # the quadratic about the restricted fit, in (d, dphi)
            jac = kinematics.translation_jacobian(held_fit[:, :2], held_fit[:, 2])
            centre = ls.translation_pose(held_fit) + np.einsum("nij,nj->ni", jac, step)
            moved = jac @ moved @ np.swapaxes(jac, -1, -2)
        target = index[rows[good]]
        q[target] = centre[good]
        rss[target], sigma_hat[target], cov[target] = minimum[good], sigma[good], moved[good]
    return replace(own, q=q, rss=rss, sigma_hat_m=sigma_hat, cov=cov)
