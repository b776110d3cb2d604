"""Per-plate sufficient statistics of marker observations (NumPy).

For a rigid plate with local points ``l_k`` seen at ``y_k``, the residual sum of
squares of a pose that puts the plate at origin ``t`` and angle ``psi`` is

    sum_k |y_k - t - R(psi) l_k|^2
        = E + 4 rho sin^2((psi - psi*) / 2) + k |ybar - t - R(psi) lbar|^2

(see :mod:`bayesik.bayes.likelihood`). These statistics are computed once per
observation; the B-IK likelihood and the paper's BFGS objective both use them.
Missing markers (NaN) drop out of the sums.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesik.kinematics import rotation_matrix
from bayesik.observation import ChainObservation, RotationObservation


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
