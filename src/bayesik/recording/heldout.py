"""Calibration without ground truth: predict each marker from the others.

For every marker in turn, its cells are blanked in every frame, the pose is
inferred from the other markers (per frame by B-IK, or as one trajectory),
and the marker is predicted from the posterior: its model position at each
posterior draw plus the noise model's own N(0, sigma^2) per coordinate (the
posterior predictive). The check is how often the 95% predictive interval of
each coordinate holds what the marker really read. Nothing about the truth is
needed, only the recording: a posterior whose noise model fits the data gives
about 95%, and one that takes correlated, structured residuals (soft-tissue
motion, a model mismatch) for independent noise gives less.

Cells are correlated across frames, so the coverage of one recording has no
binomial error bar; compare methods on the same recording.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import clustered_markers
from bayesik.observation import ChainObservation

METHODS = ("per-frame", "trajectory")


def _without(obs: ChainObservation, marker: int) -> ChainObservation:
    markers = np.array(obs.markers_m)
    markers[:, marker] = np.nan
    return ChainObservation(obs.model, markers)


def _predictive(q_draws, sigma_draws, model, marker: int, rng) -> np.ndarray:
    """Draws of marker ``marker``'s reading, (..., 2), from pose draws (..., p), or
    (..., p + 2 n) where they end with each cluster's offset (``residual="cluster"``)."""
    position = clustered_markers(q_draws, model)[..., marker, :]
    noise = rng.standard_normal(position.shape) * np.asarray(sigma_draws)[..., None]
    return position + noise


def _per_frame(obs, marker, seed, n_draws, rng):
    from bayesik.bayes import fit_posterior

    posterior = fit_posterior(obs, seed=seed)
    draws = np.asarray(posterior.draws)  # (T, C, N, p)
    sigma = np.asarray(posterior.sigma_draws)  # (T, C, N)
    take = slice(0, min(n_draws, draws.shape[2]))
    predicted = _predictive(draws[:, :, take], sigma[:, :, take], obs.model, marker, rng)
    return predicted.reshape(len(draws), -1, 2)  # (T, draws, 2)


def _trajectory(obs, marker, seed, n_draws, rng, rate_hz, residual, noise):
    from bayesik.trajectory import fit_trajectory
    from bayesik.trajectory.sample import sample_trajectory

    fit = fit_trajectory(obs, rate_hz, residual=residual, noise=noise)
    posterior = sample_trajectory(fit, seed=seed, n_chains=4, n_draws=n_draws)
    q = np.moveaxis(posterior.q, 2, 0)  # (T, C, N, p)
    predicted = _predictive(q, fit.sigma_t[:, None, None], obs.model, marker, rng)
    return predicted.reshape(len(q), -1, 2), posterior.ok


def heldout_marker_coverage(
    obs: ChainObservation,
    rate_hz: float,
    methods=METHODS,
    markers=None,
    prob: float = 0.95,
    seed: int = 0,
    n_draws: int = 1000,
    residual: str = "independent",
    noise: str = "constant",
) -> pd.DataFrame:
    """Coverage of each held-out marker's posterior predictive interval.

    Parameters
    ----------
    obs : ChainObservation
        A recording, frames in time order.
    rate_hz : float
        Its frame rate (for the trajectory).
    methods : tuple of ``"per-frame"``, ``"trajectory"``
    markers : sequence of int, optional
        Markers to hold out (default: every one).
    prob : float
        Of the equal-tailed predictive interval.
    seed : int
        Seeds the samplers and the predictive noise (marker by marker).
    n_draws : int
        Per chain (4 chains): the trajectory's draws, and at most this many
        of each per-frame chain's.
    residual : str
        The trajectory's residual model (:func:`~bayesik.trajectory.fit_trajectory`).
        A held-out marker's whole series is unseen, so its predictive is
        its model position plus N(0, sigma^2) under either model; AR(1)
        residuals change the pose's posterior and sigma.
    noise : str
        The trajectory's noise sd model (``"constant"``, ``"varying"`` or
        ``"evidence"``): the predictive noise is each frame's sd.

    Returns
    -------
    DataFrame
        One row per method and marker: ``method``, ``marker``, ``cells`` (the
        marker's observed coordinates), ``coverage``, ``width_mm`` (median
        interval width), ``ok`` (the trajectory draws' diagnostics passed;
        NaN for per-frame).
    """
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(f"methods must be among {METHODS}, got {sorted(unknown)}")
    markers = range(obs.model.n_markers) if markers is None else markers
    tail = (1 - prob) / 2
    rows = []
    for marker in markers:
        seen = np.all(np.isfinite(obs.markers_m[:, marker]), axis=-1)
        held = _without(obs, marker)
        for method in methods:
            rng = np.random.default_rng([seed, marker, METHODS.index(method)])
            ok = np.nan
            if method == "per-frame":
                predicted = _per_frame(held, marker, seed, n_draws, rng)
            else:
                predicted, ok = _trajectory(
                    held, marker, seed, n_draws, rng, rate_hz, residual, noise
                )
            low, high = draw_quantile(predicted, [tail, 1 - tail], axis=1)
            actual = obs.markers_m[:, marker]
            usable = seen[:, None] & np.isfinite(low) & np.isfinite(high)
            inside = (actual >= low) & (actual <= high)
            rows.append(
                {
                    "method": method,
                    "marker": obs.model.marker_names[marker],
                    "cells": int(usable.sum()),
                    "coverage": float(inside[usable].mean()) if usable.any() else np.nan,
                    "width_mm": float(1e3 * np.median((high - low)[usable]))
                    if usable.any()
                    else np.nan,
                    "ok": ok,
                }
            )
    return pd.DataFrame(rows)
