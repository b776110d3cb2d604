"""Closed-form planar rigid fit of known local points to measured ones.

The rotation maximising ``sum w_i (R l_i) . m_i`` over centred points is
``atan2(sum w_i cross(l_i, m_i), sum w_i dot(l_i, m_i))``: the planar case of
the SVD solution (Soderkvist & Wedin 1993), in two sums.
"""

from __future__ import annotations

import numpy as np

from bayesik.kinematics import rotation_matrix


def weighted_centroid(points: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Centroid of points (..., k, 2) with weights (..., k); NaN where all weights are 0."""
    total = weight.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.einsum("...k,...kd->...d", weight, points) / total[..., None]


def rigid_fit(
    local: np.ndarray, measured: np.ndarray, weight: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform ``measured ~ t + R(angle) @ local``, in closed form.

    Parameters
    ----------
    local : ndarray, shape (..., k, 2)
        Points in the body frame (m).
    measured : ndarray, shape (..., k, 2)
        The same points measured globally (m); NaN rows are ignored.
    weight : ndarray, shape (..., k), optional
        Point weights; defaults to 1 for finite measurements, 0 otherwise.

    Returns
    -------
    angle : ndarray, shape (...)
        Rotation (rad), in (-pi, pi]; NaN where fewer than two points are present.
    translation : ndarray, shape (..., 2)
        Image of the body frame's origin (m).

    Examples
    --------
    >>> local = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.5]])
    >>> measured = np.array([[2.0, 1.0], [2.0, 2.0], [1.5, 1.0]])
    >>> angle, t = rigid_fit(local, measured)
    >>> round(float(angle), 12), t.round(12).tolist()
    (1.570796326795, [2.0, 1.0])
    """
    local, measured = np.broadcast_arrays(local, measured)
    if weight is None:
        weight = np.all(np.isfinite(measured), axis=-1).astype(float)
    measured = np.where(np.isfinite(measured), measured, 0.0)
    local_mean = weighted_centroid(local, weight)
    measured_mean = weighted_centroid(measured, weight)
    lc = local - local_mean[..., None, :]
    mc = measured - measured_mean[..., None, :]
    cross = np.einsum("...k,...k->...", weight, lc[..., 0] * mc[..., 1] - lc[..., 1] * mc[..., 0])
    dot = np.einsum("...k,...k->...", weight, lc[..., 0] * mc[..., 0] + lc[..., 1] * mc[..., 1])
    # fewer than two points present leave the angle undetermined
    angle = np.where(np.count_nonzero(weight, axis=-1) >= 2, np.arctan2(cross, dot), np.nan)
    rotated_mean = np.einsum("...ij,...j->...i", rotation_matrix(angle), local_mean)
    return angle, measured_mean - rotated_mean
