"""Gaussian marker likelihoods from per-plate sufficient statistics.

For a rigid plate with local points ``l_k`` seen at ``y_k``, the residual sum of
squares of a pose that puts the plate at origin ``t`` and angle ``psi`` is

    sum_k |y_k - t - R(psi) l_k|^2
        = E + 4 rho sin^2((psi - psi*) / 2) + k |ybar - t - R(psi) lbar|^2

where ``ybar, lbar`` are the centroids, ``psi* = atan2(sum cross(l_c, y_c),
sum l_c . y_c)`` and ``rho = |(sum l_c . y_c, sum cross(l_c, y_c))|`` come from
the centred points, and ``E`` is the plate's own best-fit residual (computed
directly, so nothing cancels). The likelihood then costs a few flops per plate,
whatever the number of markers, is exactly 2 pi-periodic in every angle (no
split at +-180 deg), and missing markers simply drop out of the sums.

The rotation model (first frame taken as exact, ``a_i ~ N(r + R(dphi)(b_i - r),
sigma^2)``) reduces the same way with the before-frame as the "plate".

All functions here are written once for ``jax.numpy`` and used batched under
``jax.vmap``; :func:`direct_rss_chain` is the plain sum used to test them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesik.kinematics import chain_markers, rotate_about, rotation_matrix, translation_from_cor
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


def _plate_rss(stats_row, origin, angle):
    """RSS of plates placed at ``origin`` (n_plates, 2) with angle (n_plates,)."""
    count, best_rss, rho, best_angle, measured_mean, local_mean = stats_row
    c, s = jnp.cos(angle), jnp.sin(angle)
    rotated = jnp.stack(
        [c * local_mean[:, 0] - s * local_mean[:, 1], s * local_mean[:, 0] + c * local_mean[:, 1]],
        axis=-1,
    )
    offset = measured_mean - origin - rotated
    spin = jnp.sin(0.5 * (angle - best_angle))
    return jnp.sum(best_rss + 4.0 * rho * spin**2 + count * jnp.sum(offset**2, axis=-1))


def chain_rss(q, stats_row, lengths_m):
    """Residual sum of squares of one chain pose ``q`` (n + 2,) from one pose's statistics (m^2).

    ``stats_row`` is a :class:`PlateStats` of one pose (fields without the pose axis).
    """
    psi = jnp.cumsum(q[2:])
    steps = jnp.stack([lengths_m * jnp.cos(psi), lengths_m * jnp.sin(psi)], axis=-1)
    origins = q[None, :2] + jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(steps, axis=0)[:-1]])
    return _plate_rss(stats_row, origins, psi)


def rotation_rss(q, stats_row):
    """Residual sum of squares of one rotation ``q = (rx, ry, dphi)`` (m^2).

    The before-frame is mapped by ``x -> r + R(dphi)(x - r)``: a plate at angle
    ``dphi`` whose origin is the image of the global origin, ``(I - R) r``.
    """
    translation = translation_from_cor(q[:2], q[2], xp=jnp)
    return rotation_rss_translation(jnp.concatenate([translation, q[2:]]), stats_row)


def rotation_rss_translation(u, stats_row):
    """The same RSS for the rotation written as ``x -> R(dphi) x + d``, ``u = (dx, dy, dphi)``.

    The likelihood is Gaussian in ``d`` given the angle, so samplers move in
    these coordinates (see :func:`bayesik.bayes.fit_posterior`).
    """
    return _plate_rss(stats_row, u[None, :2], u[2:3])


def gaussian_loglik(rss, log_sigma, n_coords):
    """``log N(markers | pose, sigma^2 I)`` from the RSS, with ``sigma = exp(log_sigma)``."""
    return -n_coords * (log_sigma + 0.5 * np.log(2 * np.pi)) - 0.5 * rss * jnp.exp(-2 * log_sigma)


def direct_rss_chain(q: np.ndarray, obs: ChainObservation) -> np.ndarray:
    """The plain sum over markers (NumPy), for tests: shape (n_poses,)."""
    residual = obs.markers_m - chain_markers(q, obs.model)
    return np.nansum(residual**2, axis=(-2, -1))


def direct_rss_rotation(q: np.ndarray, obs: RotationObservation) -> np.ndarray:
    predicted = rotate_about(obs.markers_before_m, q[:, :2], q[:, 2])
    return np.nansum((obs.markers_after_m - predicted) ** 2, axis=(-2, -1))
