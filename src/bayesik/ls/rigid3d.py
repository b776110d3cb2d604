"""Least-squares pose of a 3D marker cluster: SVD, Horn's quaternion, Gauss-Newton on SO(3).

The model: ``observed_k = R local_k + t + noise``, for the markers ``k``
present (a NaN row is a missing marker). Three estimators, batched over poses:

- :func:`svd_fit`, Soderkvist & Wedin (1993): the rotation from the SVD of the
  centred cross-covariance, with the reflection fix ``diag(1, 1, det)``;
- :func:`quaternion_fit`, Horn (1987): the rotation as the eigenvector of the
  largest eigenvalue of Horn's symmetric 4x4 matrix;
- :func:`gauss_newton_fit`: Gauss-Newton in the tangent space, ``R <- R
  exp([d]x)``, from the SVD solution (or a given start), iterated until the
  step is at rounding level; it also gives the Laplace covariance.

All three minimise the same sum of squares and reach its global minimum for
a cluster of three or more non-collinear markers. ``about=p`` fixes the
centre of rotation instead of estimating ``t``: ``observed = p + R (local -
p)`` (Serrien et al.'s design, a rotation about the origin, is ``about=0``).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bayesik.kinematics import so3
from bayesik.ls.laplace import laplace_covariance
from bayesik.ls.result import LSResult

STEP_TOLERANCE = 1e-14
"""Gauss-Newton stops when the rotation step is below this (rad): a hundred times
the rounding level of a rotation matrix's entries."""

MAX_ITERATIONS = 30


@dataclass(frozen=True, eq=False)
class RigidPose3DResult:
    """Least-squares poses of a 3D cluster for a batch of poses.

    Parameters
    ----------
    method : str
        ``svd``, ``quaternion`` or ``nlls``.
    rotation : ndarray, shape (n_poses, 3, 3)
    translation : ndarray, shape (n_poses, 3)
        The image of the local origin (m); ``p - R p`` when fitted ``about`` p.
    rss : ndarray, shape (n_poses,)
        Residual sum of squares (m^2).
    sigma_hat_m : ndarray, shape (n_poses,)
        ``sqrt(rss / dof)`` with ``dof = 3 * markers present - parameters``.
    cov : ndarray, shape (n_poses, p, p) or None
        Laplace covariance ``sigma_hat^2 (J^T J)^-1`` of ``(d, t)`` (rad, m),
        ``R = R_hat exp([d]x)`` (``p = 6``; ``3``, of ``d`` alone, ``about`` a
        point); only from ``nlls``.
    converged : ndarray of bool, shape (n_poses,)
    n_iter : ndarray of int, shape (n_poses,)
    duration_s : float
        Wall time of the whole batch (s).
    jtj : ndarray, shape (n_poses, p, p) or None
        ``J^T J`` of ``(d, t)`` at the estimate (NaN where it is not
        determined); only from ``nlls``.
    """

    method: str
    rotation: np.ndarray
    translation: np.ndarray
    rss: np.ndarray
    sigma_hat_m: np.ndarray
    cov: np.ndarray | None
    converged: np.ndarray
    n_iter: np.ndarray
    duration_s: float
    jtj: np.ndarray | None = None

    @property
    def n_poses(self) -> int:
        return self.rotation.shape[0]

    def subset(self, index) -> RigidPose3DResult:
        """The fit of poses ``index`` only."""
        per_pose = ("rotation", "translation", "rss", "sigma_hat_m", "converged", "n_iter")
        fields = {name: getattr(self, name)[index] for name in per_pose}
        for name in ("cov", "jtj"):
            value = getattr(self, name)
            fields[name] = None if value is None else value[index]
        return dataclasses.replace(self, **fields)

    def in_tangent(self, param_names) -> LSResult:
        """The fit as an :class:`~bayesik.ls.LSResult` in the coordinates B-IK samples:
        ``w = 0`` about the estimate (``R = R_hat exp([w]x)``), then ``t`` when
        ``param_names`` has it; its ``cov`` is the Laplace covariance of both."""
        q = np.zeros((self.n_poses, len(param_names)))
        if len(param_names) == 6:
            q[:, 3:] = self.translation
        return LSResult(
            "nlls", q, tuple(param_names), self.rss, self.sigma_hat_m, self.cov,
            self.converged, self.n_iter, self.duration_s,
        )  # fmt: skip

    @property
    def rotation_vector(self) -> np.ndarray:
        """The rotations as rotation vectors (rad), ``|w| <= pi``."""
        return so3.log(self.rotation)


class _Points(NamedTuple):
    """One batch's points, (n, k, 3): ``weight`` (n, k) 0 for a missing marker (its
    row 0), ``centre`` the known centre or None, and the points about their
    weighted centroids ``local_mean``, ``observed_mean`` (about the centre)."""

    local: np.ndarray
    observed: np.ndarray
    weight: np.ndarray
    centre: np.ndarray | None
    lc: np.ndarray
    oc: np.ndarray
    local_mean: np.ndarray
    observed_mean: np.ndarray


def _points(local, observed, about) -> _Points:
    """Broadcast to (n, k, 3), weigh the missing markers out, and centre."""
    local = np.asarray(local, dtype=float)
    observed = np.asarray(observed, dtype=float)
    if observed.ndim == 2:
        observed = observed[None]
    if local.shape[-1] != 3 or observed.shape[-1] != 3:
        raise ValueError(
            f"3D points: local {local.shape} and observed {observed.shape} must end in 3"
        )
    local, observed = np.broadcast_arrays(local, observed)
    weight = np.all(np.isfinite(observed), axis=-1).astype(float)
    observed = np.where(weight[..., None] > 0, observed, 0.0)
    centre = None if about is None else np.broadcast_to(np.asarray(about, float), (3,))
    return _Points(local, observed, weight, centre, *_centred(local, observed, weight, centre))


def _centred(local, observed, weight, centre):
    """Points about their weighted centroids (or about the fixed centre)."""
    if centre is not None:
        return local - centre, observed - centre, centre, centre
    total = weight.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        local_mean = np.einsum("...k,...kd->...d", weight, local) / total
        observed_mean = np.einsum("...k,...kd->...d", weight, observed) / total
    return (
        local - local_mean[..., None, :],
        observed - observed_mean[..., None, :],
        local_mean,
        observed_mean,
    )


def _finish(method, rotation, points: _Points, start, n_iter=None, settled=None):
    """The result of ``rotation`` (n, 3, 3) on ``points``: translation, RSS, sigma-hat."""
    local, observed, weight, centre = points.local, points.observed, points.weight, points.centre
    translation = points.observed_mean - np.einsum("...ij,...j->...i", rotation, points.local_mean)
    predicted = np.einsum("...ij,...kj->...ki", rotation, local) + translation[..., None, :]
    rss = np.einsum("...k,...kd->...", weight, (observed - predicted) ** 2)
    n_params = 3 if centre is not None else 6
    dof = 3 * weight.sum(axis=-1) - n_params
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_hat = np.sqrt(np.where(dof > 0, rss / dof, np.nan))
    determined = _determined(local, weight, centre)
    rotation = np.where(determined[:, None, None], rotation, np.nan)
    translation = np.where(determined[:, None], translation, np.nan)
    n = rotation.shape[0]
    return RigidPose3DResult(
        method=method,
        rotation=rotation,
        translation=translation,
        rss=np.where(determined, rss, np.nan),
        sigma_hat_m=np.where(determined, sigma_hat, np.nan),
        cov=None,
        converged=determined if settled is None else determined & settled,
        n_iter=np.zeros(n, int) if n_iter is None else n_iter,
        duration_s=time.perf_counter() - start,
    )


def _determined(local, weight, centre):
    """True where the markers present fix the rotation: three non-collinear ones
    (two, not collinear with the centre, ``about`` a point)."""
    lc, _, _, _ = _centred(local, np.zeros_like(local), weight, centre)
    spread = np.einsum("...k,...ki,...kj->...ij", weight, lc, lc)
    values = np.linalg.eigvalsh(np.where(np.isfinite(spread), spread, 0.0))
    size = np.maximum(values[..., -1], 1e-300)
    return values[..., -2] > 1e-12 * size  # at most one direction may be missing


def _cross_covariance(lc, oc, weight):
    """``H = sum_k w_k oc_k lc_k^T`` (..., 3, 3)."""
    return np.einsum("...k,...ki,...kj->...ij", weight, oc, lc)


def svd_fit(local, observed, about=None) -> RigidPose3DResult:
    """Soderkvist & Wedin (1993): ``R = U diag(1, 1, det(U V^T)) V^T`` from the SVD
    ``U S V^T`` of the centred cross-covariance; the ``det`` keeps ``R`` a rotation
    where noise would make the best orthogonal matrix a reflection.

    Parameters
    ----------
    local : array, shape (k, 3) or (n_poses, k, 3)
        The markers in the cluster's frame (m).
    observed : array, shape (n_poses, k, 3)
        The markers measured (m); NaN rows are missing.
    about : array, shape (3,), optional
        A known centre of rotation (m): ``t`` is then not estimated.
    """
    start = time.perf_counter()
    points = _points(local, observed, about)
    return _finish("svd", _svd_rotation(points), points, start)


def _svd_rotation(points: _Points) -> np.ndarray:
    """The rotation of :func:`svd_fit`: the nearest to the cross-covariance."""
    h = _cross_covariance(points.lc, points.oc, points.weight)
    return so3.nearest_rotation(np.where(np.isfinite(h), h, 0.0))


def horn_matrix(h):
    """Horn's (1987) symmetric 4x4 matrix of ``H = sum oc lc^T`` (..., 3, 3); its top
    eigenvector is the best quaternion ``(w, x, y, z)``. With ``S = H^T``
    (Horn's ``S_ab = sum l_a o_b``)."""
    s = np.swapaxes(h, -1, -2)
    sxx, sxy, sxz = s[..., 0, 0], s[..., 0, 1], s[..., 0, 2]
    syx, syy, syz = s[..., 1, 0], s[..., 1, 1], s[..., 1, 2]
    szx, szy, szz = s[..., 2, 0], s[..., 2, 1], s[..., 2, 2]
    rows = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def quaternion_fit(local, observed, about=None) -> RigidPose3DResult:
    """Horn (1987): the unit quaternion maximising ``q^T N q``, the eigenvector of
    the largest eigenvalue of :func:`horn_matrix`. Arguments as :func:`svd_fit`."""
    start = time.perf_counter()
    points = _points(local, observed, about)
    n = horn_matrix(_cross_covariance(points.lc, points.oc, points.weight))
    _, vectors = np.linalg.eigh(np.where(np.isfinite(n), n, 0.0))
    rotation = so3.matrix_from_quaternion(vectors[..., :, -1])
    return _finish("quaternion", rotation, points, start)


def _jacobian(rotation, lc, weight, centre):
    """d(residual)/d(d, t) at ``R``, rows of missing markers 0: ``R [l]x`` and ``-I``.

    Shape (n, 3k, p). The residual is ``o - R l - t`` and ``R exp([d]x) l ~ R l -
    R [l]x d``.
    """
    n, k = lc.shape[:2]
    d_rotation = np.einsum("nij,nkjl->nkil", rotation, so3.hat(lc))  # (n, k, 3, 3)
    blocks = [d_rotation]
    if centre is None:
        blocks.append(np.broadcast_to(-np.eye(3), (n, k, 3, 3)))
    jacobian = np.concatenate(blocks, axis=-1) * weight[..., None, None]
    return jacobian.reshape(n, 3 * k, -1)


def gauss_newton_fit(local, observed, about=None, start_rotation=None) -> RigidPose3DResult:
    """Gauss-Newton on SO(3) x R^3 in the tangent space, ``R <- R exp([d]x)``.

    Starts from :func:`svd_fit` (or ``start_rotation``, shape (n_poses, 3, 3))
    and iterates until every step is below :data:`STEP_TOLERANCE` (rad) or
    :data:`MAX_ITERATIONS`. ``t`` enters linearly and is profiled out: for any
    ``R`` the best ``t`` is the centroid solution, and the centred residuals'
    Jacobian ``R [l_c]x`` is orthogonal to ``t``'s. Gives ``sigma_hat`` and
    the Laplace covariance of ``(d, t)`` at the optimum.
    """
    start = time.perf_counter()
    points = _points(local, observed, about)
    local, observed, weight, centre, lc, oc = points[:6]
    n = observed.shape[0]
    if start_rotation is None:
        rotation = _svd_rotation(points)
    else:
        rotation = np.array(np.broadcast_to(start_rotation, (n, 3, 3)), dtype=float)
    n_iter = np.zeros(n, int)
    active = np.ones(n, bool)
    settled = np.zeros(n, bool)  # the last step was below the tolerance
    for _ in range(MAX_ITERATIONS):
        if not active.any():
            break
        r = rotation[active]
        residual = (oc[active] - np.einsum("nij,nkj->nki", r, lc[active])) * weight[active][
            ..., None
        ]
        jacobian = _jacobian(r, lc[active], weight[active], centre)[..., :3]  # t profiled out
        jtj = np.einsum("nri,nrj->nij", jacobian, jacobian)
        jtr = np.einsum("nri,nr->ni", jacobian, residual.reshape(len(r), -1))
        with np.errstate(invalid="ignore"):  # a frame without markers: NaN, not ok
            ok = np.linalg.det(jtj) > 0
        step = np.zeros_like(jtr)
        step[ok] = -np.linalg.solve(jtj[ok], jtr[ok][..., None])[..., 0]
        rotation[active] = r @ so3.exp(step)
        n_iter[active] += 1
        done = np.linalg.norm(step, axis=-1) < STEP_TOLERANCE
        still = np.flatnonzero(active)
        settled[still[done]] = True
        active[still[done | ~ok]] = False
    # the covariance of (d, t) at the optimum, t the centroid solution
    jacobian = _jacobian(rotation, local - (0.0 if centre is None else centre), weight, centre)
    jtj = np.einsum("nri,nrj->nij", jacobian, jacobian)
    result = _finish("nlls", rotation, points, start, n_iter=n_iter, settled=settled)
    dof = 3 * weight.sum(axis=-1) - jtj.shape[-1]
    _, cov = laplace_covariance(jtj, np.where(np.isfinite(result.rss), result.rss, 0.0), dof)
    cov = np.where(np.isfinite(result.rss)[:, None, None], cov, np.nan)
    jtj = np.where(np.isfinite(result.rss)[:, None, None], jtj, np.nan)
    return RigidPose3DResult(
        **{**result.__dict__, "cov": cov, "jtj": jtj, "duration_s": time.perf_counter() - start}
    )
