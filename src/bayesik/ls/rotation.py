"""LS estimators of a planar rotation from two noisy frames of markers.

Each returns the centre of rotation ``(rx, ry)`` (m) and the angle ``dphi``
(rad), for a CoR anywhere in the plane. Markers missing (NaN) in either frame
drop out.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from bayesik.kinematics import (
    cor_from_translation,
    rotate_about,
    rotation_matrix,
    translation_from_cor,
    translation_jacobian,
    wrap_angle,
)
from bayesik.ls.laplace import laplace_covariance
from bayesik.ls.levenberg_marquardt import levenberg_marquardt
from bayesik.ls.result import LSResult
from bayesik.ls.rigid_fit import weighted_centroid
from bayesik.ls.start import resolve_start
from bayesik.observation import RotationObservation


def _paired(obs: RotationObservation):
    """Both frames with missing pairs zeroed, and the pair weights (n, k)."""
    before, after = obs.markers_before_m, obs.markers_after_m
    weight = np.all(np.isfinite(before), axis=-1) & np.all(np.isfinite(after), axis=-1)
    keep = weight[..., None]
    return np.where(keep, before, 0.0), np.where(keep, after, 0.0), weight.astype(float)


def _rss(obs_before, obs_after, weight, q):
    predicted = rotate_about(obs_before, q[:, :2], q[:, 2])
    return np.einsum("nk,nkd->n", weight, (obs_after - predicted) ** 2)


def _result(
    method, obs, q, rss, start_time, sigma_hat=None, cov=None, converged=None, n_iter=None
) -> LSResult:
    n = obs.n_poses
    return LSResult(
        method=method,
        q=q,
        param_names=obs.model.param_names,
        rss=rss,
        sigma_hat_m=np.full(n, np.nan) if sigma_hat is None else sigma_hat,
        cov=cov,
        converged=np.isfinite(q).all(axis=-1) if converged is None else converged,
        n_iter=np.zeros(n, dtype=int) if n_iter is None else n_iter,
        duration_s=time.perf_counter() - start_time,
    )


def soderkvist_transform(obs: RotationObservation) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform ``after ~ R before + d`` by SVD (Soderkvist & Wedin 1993).

    Returns
    -------
    rotation : ndarray, shape (n, 2, 2)
    translation : ndarray, shape (n, 2)
    """
    before, after, weight = _paired(obs)
    before_mean = weighted_centroid(before, weight)
    after_mean = weighted_centroid(after, weight)
    bc = before - before_mean[:, None]
    ac = after - after_mean[:, None]
    cross_cov = np.einsum("nk,nki,nkj->nij", weight, ac, bc)
    # a pose with too few markers has no fit: NaN, not an SVD error for the batch
    ok = np.isfinite(cross_cov).all(axis=(-2, -1))
    u, _, vt = np.linalg.svd(np.where(ok[:, None, None], cross_cov, np.eye(2)))
    reflect = np.ones(u.shape[:-1])
    reflect[:, -1] = np.sign(np.linalg.det(u @ vt))
    rotation = np.where(ok[:, None, None], (u * reflect[:, None, :]) @ vt, np.nan)
    translation = after_mean - np.einsum("nij,nj->ni", rotation, before_mean)
    return rotation, translation


def soderkvist_estimate(obs: RotationObservation) -> np.ndarray:
    """CoR and angle from the Soderkvist & Wedin (1993) SVD fit, shape (n, 3)."""
    rotation, translation = soderkvist_transform(obs)
    dphi = np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0])
    with np.errstate(invalid="ignore", divide="ignore"):  # no turn: no centre (NaN or inf)
        cor = cor_from_translation(translation, dphi)
    cor = np.where(np.isfinite(cor), cor, np.nan)
    return np.concatenate([cor, dphi[:, None]], axis=-1)


def fit_soderkvist(obs: RotationObservation) -> LSResult:
    """Method ``soderkvist``: SVD rigid fit, CoR as the transform's fixed point.

    ``R = U diag(1, det(U V^T)) V^T`` from the SVD of the cross-covariance of
    the centred frames, ``d = mean(after) - R mean(before)``, and the CoR is
    the fixed point ``r = (I - R)^-1 d``, valid for a CoR anywhere.
    """
    start_time = time.perf_counter()
    q = soderkvist_estimate(obs)
    before, after, weight = _paired(obs)
    return _result("soderkvist", obs, q, _rss(before, after, weight, q), start_time)


def halvorsen_estimate(obs: RotationObservation) -> np.ndarray:
    """CoR by perpendicular bisectors (Halvorsen et al. 1999), angle by cosines; (n, 3)."""
    before, after, weight = _paired(obs)
    displacement = after - before
    midpoint = 0.5 * (after + before)
    a = displacement * np.sqrt(weight)[..., None]
    b = np.einsum("nkd,nkd->nk", a, midpoint)
    ata = np.einsum("nki,nkj->nij", a, a)
    atb = np.einsum("nki,nk->ni", a, b)
    cor = np.full((obs.n_poses, 2), np.nan)
    ok = np.linalg.cond(ata) < 1e14
    cor[ok] = np.linalg.solve(ata[ok], atb[ok][..., None])[..., 0]
    # Law of cosines on the two frames' marker centroids about the CoR, with
    # the sign of the turn taken from their cross product.
    arm_before = weighted_centroid(before, weight) - cor
    arm_after = weighted_centroid(after, weight) - cor
    chord = np.linalg.norm(arm_after - arm_before, axis=-1)
    len_before = np.linalg.norm(arm_before, axis=-1)
    len_after = np.linalg.norm(arm_after, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = (len_before**2 + len_after**2 - chord**2) / (2 * len_before * len_after)
    turn = arm_before[:, 0] * arm_after[:, 1] - arm_before[:, 1] * arm_after[:, 0]
    dphi = np.where(turn < 0, -1.0, 1.0) * np.arccos(np.clip(cosine, -1.0, 1.0))
    return np.concatenate([cor, dphi[:, None]], axis=-1)


def fit_halvorsen(obs: RotationObservation) -> LSResult:
    """Method ``halvorsen``: the CoR solves ``dp_i . r = dp_i . (p0_i + p1_i) / 2`` in LS."""
    start_time = time.perf_counter()
    q = halvorsen_estimate(obs)
    before, after, weight = _paired(obs)
    return _result("halvorsen", obs, q, _rss(before, after, weight, q), start_time)


ROTATION_STARTS = {"soderkvist": soderkvist_estimate}


def rotation_residuals(obs: RotationObservation):
    """The residuals of the rotation's ``ls`` (as :func:`~bayesik.ls.chain.chain_residuals`)."""
    before, after, weight = _paired(obs)
    keep = weight[..., None] > 0

    def residual_and_jacobian(q, index):
        cor, dphi = q[:, :2], q[:, 2]
        arm = np.einsum("nij,nkj->nki", rotation_matrix(dphi), before[index] - cor[:, None])
        predicted = cor[:, None] + arm
        jacobian = np.zeros(predicted.shape + (3,))
        jacobian[..., :2] = np.eye(2) - rotation_matrix(dphi)[:, None]
        jacobian[..., 0, 2] = -arm[..., 1]
        jacobian[..., 1, 2] = arm[..., 0]
        k = keep[index]
        residual = np.where(k, after[index] - predicted, 0.0)
        jacobian = np.where(k[..., None], jacobian, 0.0)
        # d2 pred / d dphi^2 = -arm; d2 pred / dr d dphi = -rot90 applied to R's columns
        curvature = np.zeros((q.shape[0], 3, 3))
        curvature[:, 2, 2] = -np.einsum("nkd,nkd->n", residual, arm)
        d_rotation = np.stack([-rotation_matrix(dphi)[:, 1], rotation_matrix(dphi)[:, 0]], axis=1)
        cross = -np.einsum("nkd,nde->ne", residual, d_rotation)
        curvature[:, :2, 2] = cross
        curvature[:, 2, :2] = cross
        b = q.shape[0]
        return residual.reshape(b, -1), jacobian.reshape(b, -1, 3), curvature

    return residual_and_jacobian, 2 * weight.sum(axis=-1)


def fit_rotation_ls(obs: RotationObservation, init="soderkvist") -> LSResult:
    """Method ``ls`` for the rotation: nonlinear LS on (CoR, dphi).

    Minimises ``sum_i |p1_i - r - R(dphi) (p0_i - r)|^2``, the B-IK likelihood's
    model (first frame taken as exact), by batched Levenberg-Marquardt from the
    Soderkvist estimate; returns the Laplace covariance as for chains.
    """
    start_time = time.perf_counter()
    q0 = resolve_start(init, obs, ROTATION_STARTS)
    residual_and_jacobian, n_coords = rotation_residuals(obs)
    q0 = np.where(np.isfinite(q0), q0, 0.0)
    q, rss, jtj, converged, n_iter = levenberg_marquardt(residual_and_jacobian, q0)
    q[:, 2] = wrap_angle(q[:, 2])
    # fewer than 2 markers seen in both frames: no fit (not the start it kept)
    fitted = n_coords >= 4
    q[~fitted], rss = np.nan, np.where(fitted, rss, np.nan)
    converged = converged & fitted
    sigma_hat, cov = laplace_covariance(jtj, rss, n_coords - 3)
    return _result("ls", obs, q, rss, start_time, sigma_hat, cov, converged, n_iter)


TRANSLATION_PARAM_NAMES = ("dx", "dy", "dphi")
"""Parameters of a rotation written as ``x -> R(dphi) x + d`` (the 2019/2021 code's)."""


def translation_pose(q: np.ndarray) -> np.ndarray:
    """Rotations ``(rx, ry, dphi)`` (n, 3) as ``(dx, dy, dphi)``, ``d = (I - R) r``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([translation_from_cor(q[:, :2], q[:, 2]), q[:, 2:]], axis=-1)


def as_translation(result: LSResult) -> LSResult:
    """``result`` with the CoR ``r`` replaced by the translation ``d = (I - R) r``.

    The 2019 and 2021 code parameterised the rotation as ``x -> R x + d``; its
    ``d`` is the CoR only when the CoR is the origin. The Laplace covariance,
    if any, is carried over by the Jacobian. A result already in this form is
    returned as it is.
    """
    if result.param_names == TRANSLATION_PARAM_NAMES:
        return result
    q = np.asarray(result.q, dtype=float)
    moved = translation_pose(q)
    cov = None
    if result.cov is not None:
        jac = translation_jacobian(q[:, :2], q[:, 2])
        cov = jac @ result.cov @ np.swapaxes(jac, -1, -2)
    return replace(result, q=moved, param_names=TRANSLATION_PARAM_NAMES, cov=cov)
