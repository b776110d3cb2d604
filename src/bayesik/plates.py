"""Per-plate sufficient statistics of marker observations (NumPy).

For a rigid plate with local points ``l_k`` seen at ``y_k``, the residual sum of
squares of a pose that puts the plate at origin ``t`` and angle ``psi`` is

    sum_k |y_k - t - R(psi) l_k|^2
        = E + 4 rho sin^2((psi - psi*) / 2) + k |ybar - t - R(psi) lbar|^2

These statistics are computed once per observation, and :func:`plate_rss`
evaluates the sum from them, for the B-IK likelihood (in JAX) and the paper's
BFGS objective (in plain floats) alike. Missing markers (NaN) drop out of the
sums.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesik.kinematics import rotation_matrix
from bayesik.observation import ChainObservation, RotationObservation


def plate_rss(plate, origin_x, origin_y, angle, xp=np):
    """``E + 4 rho sin^2((psi - psi*) / 2) + k |ybar - t - R(psi) lbar|^2`` of one plate.

    Parameters
    ----------
    plate : sequence
        The plate's ``(count, best_rss, rho, best_angle, ybar, lbar)``, as one
        pose's fields of :class:`PlateStats` for one plate (``ybar`` and
        ``lbar`` indexable by 0 and 1).
    origin_x, origin_y, angle : float or array
        Where the plate's frame is put (m, rad); arrays broadcast alike.
    xp : module
        ``math`` for plain floats, ``jax.numpy`` or ``numpy`` for arrays.
    """
    count, best_rss, rho, best_angle, ybar, lbar = plate
    c, s = xp.cos(angle), xp.sin(angle)
    offset_x = ybar[0] - origin_x - (c * lbar[0] - s * lbar[1])
    offset_y = ybar[1] - origin_y - (s * lbar[0] + c * lbar[1])
    spin = xp.sin(0.5 * (angle - best_angle))
    return best_rss + 4.0 * rho * spin * spin + count * (offset_x * offset_x + offset_y * offset_y)


class PlateStats(NamedTuple):
    """Sufficient statistics of every plate of every pose.

    Each field has shape (n_poses, n_plates) or (n_poses, n_plates, 2).
    ``count`` markers present; ``best_rss`` E; ``rho``; ``best_angle`` psi*
    (rad); ``measured_mean`` ybar (m); ``local_mean`` lbar (m, plate frame).
    """

    count: np.ndarray
    best_rss: np.ndarray
    rho: np.ndarray
    best_angle: np.ndarray
    measured_mean: np.ndarray
    local_mean: np.ndarray

    @property
    def n_coords(self) -> np.ndarray:
        """Observed coordinates per pose, shape (n_poses,)."""
        return 2 * self.count.sum(axis=-1)


def _plate_stats(local: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, ...]:
    """Statistics of plates (..., k, 2); NaN rows of ``measured`` are missing."""
    local = np.broadcast_to(local, measured.shape)
    present = np.all(np.isfinite(measured), axis=-1)
    weight = present.astype(float)
    count = weight.sum(axis=-1)
    safe = np.where(present[..., None], measured, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        measured_mean = np.einsum("...k,...kd->...d", weight, safe) / count[..., None]
        local_mean = np.einsum("...k,...kd->...d", weight, local) / count[..., None]
    measured_mean = np.where(count[..., None] > 0, measured_mean, 0.0)
    local_mean = np.where(count[..., None] > 0, local_mean, 0.0)
    lc = (local - local_mean[..., None, :]) * weight[..., None]
    yc = (safe - measured_mean[..., None, :]) * weight[..., None]
    dot = np.sum(lc * yc, axis=(-2, -1))
    cross = np.sum(lc[..., 0] * yc[..., 1] - lc[..., 1] * yc[..., 0], axis=-1)
    best_angle = np.arctan2(cross, dot)
    rho = np.hypot(dot, cross)
    fitted = np.einsum("...ij,...kj->...ki", rotation_matrix(best_angle), lc)
    best_rss = np.sum(((yc - fitted) * weight[..., None]) ** 2, axis=(-2, -1))
    return count, best_rss, rho, best_angle, measured_mean, local_mean


def chain_plate_stats(obs: ChainObservation) -> PlateStats:
    """Per-plate statistics of a chain observation."""
    model = obs.model
    segment = model.marker_segment
    parts = [
        _plate_stats(plate, obs.markers_m[:, segment == i])
        for i, plate in enumerate(model.plates_m)
    ]
    return PlateStats(*(np.stack(field, axis=1) for field in zip(*parts, strict=True)))


def rotation_plate_stats(obs: RotationObservation) -> PlateStats:
    """Statistics of the rotation model, the before-frame playing the plate (one plate)."""
    before, after = obs.markers_before_m, obs.markers_after_m
    missing = ~(np.all(np.isfinite(before), axis=-1) & np.all(np.isfinite(after), axis=-1))
    after = np.where(missing[..., None], np.nan, after)
    before = np.where(missing[..., None], 0.0, before)
    parts = _plate_stats(before, after)
    return PlateStats(*(field[:, None] for field in parts))
