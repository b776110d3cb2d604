"""The Laplace approximation of an LS fit, and what it says about identifiability."""

from __future__ import annotations

import warnings

import numpy as np

COND_MAX = 1e12
"""``J^T J`` with a larger condition number is singular: its parameters are not all
determined by the markers, and no Laplace covariance is given."""


def is_singular(jtj: np.ndarray) -> np.ndarray:
    """True where ``J^T J`` (..., p, p) is singular (condition number over :data:`COND_MAX`)."""
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        cond = np.linalg.cond(jtj)
    return ~(cond < COND_MAX)


def laplace_covariance(jtj: np.ndarray, rss: np.ndarray, dof: np.ndarray):
    """``sigma_hat = sqrt(rss / dof)`` and ``sigma_hat^2 (J^T J)^-1``.

    NaN where ``dof <= 0`` or ``J^T J`` is singular.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_hat = np.sqrt(np.where(dof > 0, rss / dof, np.nan))
    cov = np.full_like(jtj, np.nan)
    ok = np.isfinite(sigma_hat) & ~is_singular(jtj)
    cov[ok] = sigma_hat[ok, None, None] ** 2 * np.linalg.inv(jtj[ok])
    return sigma_hat, cov


def undetermined_parameters(jtj: np.ndarray, param_names) -> list[str]:
    """Parameters with weight in the null space of a singular ``J^T J`` (p, p)."""
    if not np.all(np.isfinite(jtj)) or not np.any(jtj):
        return list(param_names)
    values, vectors = np.linalg.eigh(jtj)
    null = vectors[:, values < values.max() / COND_MAX]
    weight = np.sqrt(np.sum(null**2, axis=-1))
    return [name for name, w in zip(param_names, weight, strict=True) if w > 0.1]
