"""Standardised coordinates: ``theta = mu + L z`` with the posterior of ``z`` near N(0, I).

:func:`standardise` builds them per pose from the LS Laplace fit and the
Gaussian parts of the prior; :func:`prior_standardisation` from the prior
alone (for sampling it); :func:`to_translation_coordinates` carries a
rotation's to the translation coordinates its samplers move in. The samplers
are exact whatever these are: they only have to be close.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesik import kinematics
from bayesik.bayes.priors import NORMAL, STUDENT_T, PriorArrays
from bayesik.ls import LSResult


class Standardisation(NamedTuple):
    """``theta = mu + L z`` per pose: ``mu`` (n, d), ``chol`` (n, d, d); ``ok`` (n,).

    ``anchor`` (n, 2), rotations only: the point about which the sampler's
    translation coordinates are taken (see :func:`to_translation_coordinates`).
    ``coupling`` (n,): how the spread of the pose scales with sigma, ``d log
    sd(q) / d log sigma``: 1 when the likelihood alone sets it, less when a
    Gaussian prior adds precision that does not scale with sigma (the IMH
    proposal copies it). ``shift`` (n, d - 1): ``d z_q / d z_s``, how the
    posterior mean of the pose moves with sigma in standardised units (0 unless
    a Gaussian prior pulls it away from the LS estimate). ``noise_shape`` (n,):
    ``k = dof / 2`` where the marginal of log sigma has the shape of
    ``sigma^-2 ~ Gamma(k)`` (the likelihood alone sets it: coupling 1, its mode
    inside the noise prior; and dof >= 2), which the IMH proposal then copies;
    0 elsewhere.
    """

    mu: np.ndarray
    chol: np.ndarray
    ok: np.ndarray
    anchor: np.ndarray
    coupling: np.ndarray
    shift: np.ndarray
    noise_shape: np.ndarray

    def subset(self, index) -> Standardisation:
        return Standardisation(*(field[index] for field in self))


def standardise(laplace: LSResult, prior: PriorArrays, n_coords: np.ndarray) -> Standardisation:
    """Laplace approximation of the posterior of (q, log sigma) under ``prior``.

    The likelihood's Laplace fit ``N(q_LS, sigma_hat^2 (J^T J)^-1)`` is combined
    with the precision of the prior's normal and t families; ``log sigma`` gets
    the marginal mode and curvature of ``sigma^-(dof - slope) exp(-RSS / 2
    sigma^2)``. It only has to be close: the samplers are exact.
    """
    n, p = laplace.q.shape
    cov = laplace.cov
    ok = np.all(np.isfinite(cov), axis=(-2, -1)) & np.isfinite(laplace.q).all(axis=-1)
    cov = np.where(ok[:, None, None], cov, np.eye(p))
    q_ls = np.where(ok[:, None], laplace.q, 0.0)
    is_t = prior.family == STUDENT_T
    nu = np.where(is_t, prior.c, 1.0)
    weight = np.where(
        prior.family == NORMAL, 1 / prior.b**2, np.where(is_t, (nu + 1) / (nu * prior.b**2), 0.0)
    )
    dof = np.maximum(n_coords - p - prior.log_sigma_slope, 1.0)
    rss = np.where(np.isfinite(laplace.rss) & (laplace.rss > 0), laplace.rss, 1e-12)
    low, high = prior.log_sigma_low, prior.log_sigma_high
    s_margin = 0.01 * (high - low)
    mode_s = 0.5 * np.log(rss / dof)
    mu_s = np.clip(mode_s, low + s_margin, high - s_margin)
    sd_s = 1 / np.sqrt(2 * dof)
    gamma_shaped = mu_s == mode_s
    # a noise prior that excludes the mode (e.g. one built around the true
    # sigma, which sigma-hat misses with few markers): the marginal of log
    # sigma then decays from the bound like exp(-g |s - bound|), g its slope there
    with np.errstate(over="ignore"):
        slope_low = dof - rss * np.exp(-2 * low)
        slope_high = rss * np.exp(-2 * high) - dof
    for bound, slope, inward in ((low, slope_low, 1.0), (high, slope_high, -1.0)):
        cut = np.isfinite(slope) & (slope * sd_s > 1.0)
        scale = np.minimum(1 / np.where(cut, slope, 1.0), 0.25 * (high - low))
        mu_s = np.where(cut, bound + inward * scale, mu_s)
        sd_s = np.where(cut, scale, sd_s)
        gamma_shaped &= ~cut
    # the likelihood's precision at sigma = exp(mu_s), plus the prior's
    with np.errstate(invalid="ignore", divide="ignore"):
        rescale = np.where(ok, laplace.sigma_hat_m**2 * np.exp(-2 * mu_s), 1.0)
    precision_ls = np.linalg.inv(cov) * rescale[:, None, None]
    precision = precision_ls + weight[..., None] * np.eye(p) + prior.joint_precision
    rhs = (
        np.einsum("nij,nj->ni", precision_ls, q_ls)
        + weight * np.where(weight > 0, prior.a, 0)
        + np.einsum("nij,nj->ni", prior.joint_precision, prior.joint_mean)
    )
    mu_q = np.linalg.solve(precision, rhs[..., None])[..., 0]
    # the share of the precision that scales with sigma^-2, and how the mean
    # moves with log sigma: d mu / ds = -2 P^-1 P_ls (q_ls - mu)
    coupling = np.trace(np.linalg.solve(precision, precision_ls), axis1=-2, axis2=-1) / p
    pull = np.einsum("nij,nj->ni", precision_ls, q_ls - mu_q)
    mean_slope = -2 * np.linalg.solve(precision, pull[..., None])[..., 0]
    # start inside every bounded support (a prior may exclude the LS point)
    uniform = (prior.family != NORMAL) & (prior.family != STUDENT_T)
    margin = 0.01 * (prior.b - prior.a)
    mu_q = np.where(uniform, np.clip(mu_q, prior.a + margin, prior.b - margin), mu_q)
    chol_q = np.linalg.cholesky(np.linalg.inv(precision))
    shift = np.linalg.solve(chol_q, mean_slope[..., None])[..., 0] * sd_s[:, None]
    shift = np.where(np.isfinite(shift) & ok[:, None], shift, 0.0)
    mu = np.concatenate([mu_q, mu_s[:, None]], axis=-1)
    chol = np.zeros((n, p + 1, p + 1))
    chol[:, :p, :p] = chol_q
    chol[:, p, p] = sd_s
    anchor = np.zeros((n, 2))  # set for rotations by to_translation_coordinates
    coupling = np.clip(coupling, 0, 1)
    # the gamma component where it fits: the likelihood alone sets the spread,
    # and dof >= 2 (below, the Wilson-Hilferty cube strays from the gamma)
    likelihood_shaped = gamma_shaped & (coupling > 0.99) & ok & (dof >= 2)
    noise_shape = np.where(likelihood_shaped, 0.5 * dof, 0.0)
    return Standardisation(mu, chol, ok & (n_coords > p), anchor, coupling, shift, noise_shape)


def prior_standardisation(prior: PriorArrays) -> Standardisation:
    """Standardise by the prior's own location and spread (for sampling the prior alone)."""
    uniform = (prior.family != NORMAL) & (prior.family != STUDENT_T)
    centre = np.where(uniform, 0.5 * (prior.a + prior.b), prior.a)
    spread = np.where(uniform, (prior.b - prior.a) / np.sqrt(12), prior.b)
    s_centre = 0.5 * (prior.log_sigma_low + prior.log_sigma_high)
    s_spread = (prior.log_sigma_high - prior.log_sigma_low) / np.sqrt(12)
    mu = np.concatenate([centre, s_centre[:, None]], axis=-1)
    chol = np.zeros(mu.shape + mu.shape[-1:])
    diagonal = np.concatenate([spread, s_spread[:, None]], axis=-1)
    chol[:, np.arange(mu.shape[1]), np.arange(mu.shape[1])] = diagonal
    # no likelihood: the pose's spread does not depend on sigma, nor its mean
    n = len(mu)
    ok = np.ones(n, dtype=bool)
    return Standardisation(
        mu, chol, ok, np.zeros((n, 2)), np.zeros(n), np.zeros(centre.shape), np.zeros(n)
    )


def to_translation_coordinates(standard: Standardisation) -> Standardisation:
    """Carry a rotation's standardisation from CoR to translation coordinates.

    The coordinates are ``u = (I - R)(r - a)`` and the angle, about the anchor
    ``a`` = the CoR of ``mu``: ``mu`` maps to ``u = 0``, the covariance is
    carried by the Jacobian there (exact for a Laplace covariance at a mode),
    and moving the scene moves ``a`` with it, so the draws repeat to rounding.
    Poses where that is singular keep their CoR-space spread.
    """
    mu, chol = standard.mu, standard.chol
    anchor = mu[:, :2].copy()
    angle = mu[:, 2]
    moved = mu.copy()
    moved[:, :2] = 0.0
    jac = np.broadcast_to(np.eye(mu.shape[1]), chol.shape).copy()
    jac[:, :3, :3] = kinematics.translation_jacobian(np.zeros_like(anchor), angle)
    cov = jac @ chol @ np.swapaxes(jac @ chol, -1, -2)
    usable = standard.ok & np.all(np.isfinite(cov), axis=(-2, -1))
    usable &= np.abs(np.sin(0.5 * angle)) > 1e-6
    cov = np.where(usable[:, None, None], cov, chol @ np.swapaxes(chol, -1, -2))
    chol_u = np.linalg.cholesky(cov)
    jac = np.where(usable[:, None, None], jac, np.eye(mu.shape[1]))
    # the direction z moves in as sigma changes, in the new standardised units
    direction = np.concatenate([standard.shift, np.ones((len(mu), 1))], axis=-1)
    moved_direction = np.linalg.solve(chol_u, (jac @ chol @ direction[..., None]))[..., 0]
    shift = moved_direction[:, :-1] / moved_direction[:, -1:]
    return standard._replace(mu=moved, chol=chol_u, anchor=anchor, shift=shift)
