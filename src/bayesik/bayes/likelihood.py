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
``jax.vmap``; the tests check them against the plain sum over markers.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bayesik.kinematics import translation_from_cor
from bayesik.plates import PlateStats, chain_plate_stats, plate_rss, rotation_plate_stats


def _plate_rss(stats_row, j, origin_x, origin_y, angle):
    """RSS of plate ``j`` placed at ``(origin_x, origin_y)`` with ``angle`` (arrays alike)."""
    return plate_rss(tuple(field[j] for field in stats_row), origin_x, origin_y, angle, xp=jnp)


def chain_rss(q, stats_row, lengths_m):
    """Residual sum of squares of chain poses ``q`` (n + 2, ...) from one pose's statistics (m^2).

    ``stats_row`` is a :class:`PlateStats` of one pose (fields without the
    pose axis). Components come first and any further axes are batch axes
    (e.g. every proposal of a chain at once): each operation then runs
    elementwise over them.
    """
    x, y, psi = q[0], q[1], 0.0
    total = 0.0
    for j in range(lengths_m.shape[0]):
        psi = psi + q[2 + j]
        total = total + _plate_rss(stats_row, j, x, y, psi)
        x = x + lengths_m[j] * jnp.cos(psi)
        y = y + lengths_m[j] * jnp.sin(psi)
    return total


def chain_marker_offset(angles, stats_row, lengths_m):
    """The centroid of a pose's markers, as the chain's angles (n, ...) place them,
    less the root's position: its x and y (each shaped as an angle, m). The
    root's position enters every marker alike, so given the angles the
    likelihood's centre in the centroid ``root + offset`` does not move with them.

    Returned as two arrays, not stacked: stacked, XLA computed it four times as
    slowly over a chain's proposals."""
    x, y, psi = 0.0, 0.0, 0.0
    total_x, total_y = 0.0, 0.0
    share = stats_row.count / jnp.maximum(jnp.sum(stats_row.count), 1.0)
    for j in range(lengths_m.shape[0]):
        psi = psi + angles[j]
        c, s = jnp.cos(psi), jnp.sin(psi)
        local_x, local_y = stats_row.local_mean[j][0], stats_row.local_mean[j][1]
        total_x = total_x + share[j] * (x + c * local_x - s * local_y)
        total_y = total_y + share[j] * (y + s * local_x + c * local_y)
        x = x + lengths_m[j] * c
        y = y + lengths_m[j] * s
    return total_x, total_y


def rotation_rss(q, stats_row):
    """Residual sum of squares of rotations ``q = (rx, ry, dphi)`` (3, ...) (m^2).

    The before-frame is mapped by ``x -> r + R(dphi)(x - r)``: a plate at angle
    ``dphi`` whose origin is the image of the global origin, ``(I - R) r``.
    """
    translation = translation_from_cor(jnp.moveaxis(q[:2], 0, -1), q[2], xp=jnp)
    return rotation_rss_translation(
        jnp.concatenate([jnp.moveaxis(translation, -1, 0), q[2:]]), stats_row
    )


def rotation_rss_translation(u, stats_row):
    """The same RSS for rotations ``x -> R(dphi) x + d``, ``u = (dx, dy, dphi)`` (3, ...).

    The likelihood is Gaussian in ``d`` given the angle, so samplers move in
    these coordinates (see :func:`bayesik.bayes.fit_posterior`).
    """
    return _plate_rss(stats_row, 0, u[0], u[1], u[2])


def gaussian_loglik(rss, log_sigma, n_coords):
    """``log N(markers | pose, sigma^2 I)`` from the RSS, with ``sigma = exp(log_sigma)``."""
    return -n_coords * (log_sigma + 0.5 * np.log(2 * np.pi)) - 0.5 * rss * jnp.exp(-2 * log_sigma)


__all__ = [
    "PlateStats",
    "chain_plate_stats",
    "chain_marker_offset",
    "chain_rss",
    "gaussian_loglik",
    "rotation_plate_stats",
    "rotation_rss",
    "rotation_rss_translation",
]
