"""Tidy tables of a study: one row per estimate, one row per pose.

``estimates.csv`` keeps the output contract exactly (DESIGN.md): one row per
(config, model, sim, param, method), SI units, empty cells where a value does
not apply. What the contract has no column for, the posterior noise estimate
and whether the sampler converged, goes to ``poses.csv``, one row per
(config, model, sim, method).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from bayesik.ls import LSResult
from bayesik.models import marker_noise_scale, model_by_name
from bayesik.truth import Truth

ESTIMATE_COLUMNS = (
    "config",
    "model",
    "sim",
    "sigma",
    "param",
    "truth",
    "method",
    "estimate",
    "ci_low",
    "ci_high",
    "duration_s",
    "rhat",
    "ess_bulk",
)
"""Columns of ``estimates.csv``, in the contract's order."""

POSE_COLUMNS = (
    "config",
    "model",
    "sim",
    "method",
    "sigma",
    "sigma_estimate",
    "sigma_ci_low",
    "sigma_ci_high",
    "converged",
    "compile_s",
    "wall_s",
)
"""Columns of ``poses.csv``: per pose and method, the noise estimate (m) and convergence.

``converged`` is the LS method's own flag, or for ``bayes`` the sampler's
R-hat and ESS checks (``Posterior.converged()``); ``compile_s`` is the pose's
share of its batch's one-off compile time (s), for ``bayes`` only; ``wall_s``
the pose's share of the study's own clock around the method's call on the
batch (s; for ``bayes`` compile included), a check on each estimator's timing.
"""

CI_LEVEL = 0.95
"""Level of the intervals in ``estimates.csv`` (credible for bayes, Laplace for ls)."""


def method_summary(result, noise_scale: float = 1.0) -> dict:
    """Per-pose arrays of one method's result, LS or posterior, in one shape.

    ``noise_scale`` turns an LS result's sigma-hat (the residual sd) into the
    marker noise sd (:func:`bayesik.models.marker_noise_scale`); a posterior's
    sigma is the marker noise sd already.

    Returns
    -------
    dict
        ``estimate, ci_low, ci_high, rhat, ess_bulk`` of shape (n, p) (NaN
        where not applicable), ``duration_s`` (per pose), and per pose
        ``sigma_estimate, sigma_ci_low, sigma_ci_high, converged, compile_s``.
    """
    if isinstance(result, LSResult):
        return _ls_summary(result, noise_scale)
    return _posterior_summary(result)


def _ls_summary(result: LSResult, noise_scale: float) -> dict:
    n, p = result.q.shape
    missing = np.full((n, p), np.nan)
    if result.sd is None:
        low = high = missing
    else:
        half_width = stats.norm.ppf(0.5 + CI_LEVEL / 2) * result.sd
        low, high = result.q - half_width, result.q + half_width
    return {
        "estimate": result.q,
        "ci_low": low,
        "ci_high": high,
        "rhat": missing,
        "ess_bulk": missing,
        "duration_s": result.duration_per_pose_s,
        "sigma_estimate": result.sigma_hat_m * noise_scale,
        "sigma_ci_low": np.full(n, np.nan),
        "sigma_ci_high": np.full(n, np.nan),
        "converged": np.asarray(result.converged, dtype=bool),
        "compile_s": np.full(n, np.nan),
    }


def _posterior_summary(posterior) -> dict:
    p = len(posterior.param_names)
    low, high = posterior.interval(CI_LEVEL)
    sigma_low, sigma_high = posterior.sigma_interval(CI_LEVEL)
    n = posterior.n_poses
    return {
        "estimate": posterior.mean,
        "ci_low": low,
        "ci_high": high,
        "rhat": posterior.rhat[:, :p],
        "ess_bulk": posterior.ess_bulk[:, :p],
        "duration_s": posterior.duration_per_pose_s,
        "sigma_estimate": posterior.sigma_mean,
        "sigma_ci_low": sigma_low,
        "sigma_ci_high": sigma_high,
        "converged": np.asarray(posterior.converged(), dtype=bool),
        "compile_s": np.full(n, posterior.compile_s / max(n, 1)),
    }


def estimate_rows(config: str, model: str, truth: Truth, results: dict) -> pd.DataFrame:
    """The ``estimates.csv`` rows of one batch, ordered by sim, then method, then param.

    Parameters
    ----------
    config, model : str
        Names written in the ``config`` and ``model`` columns.
    truth : Truth
        The batch's truth (its ``sim``, ``sigma_m`` and ``q`` fill the
        ``sim``, ``sigma`` and ``truth`` columns).
    results : dict of str to LSResult or Posterior
        Method name to its result on the batch, in the order to write.
    """
    n, p = truth.q.shape
    methods = list(results)
    summaries = [method_summary(results[m]) for m in methods]
    # index order (sim, method, param), C-order over an (n, m, p) grid
    shape = (n, len(methods), p)

    def grid(values_per_method) -> np.ndarray:
        return np.stack(values_per_method, axis=1).reshape(-1)

    def per_method(key) -> np.ndarray:
        return grid([np.asarray(s[key], dtype=float) for s in summaries])

    durations = [np.full((n, p), s["duration_s"]) for s in summaries]
    return pd.DataFrame(
        {
            "config": config,
            "model": model,
            "sim": np.broadcast_to(truth.sim[:, None, None], shape).reshape(-1),
            "sigma": np.broadcast_to(truth.sigma_m[:, None, None], shape).reshape(-1),
            "param": np.broadcast_to(np.array(truth.param_names), shape).reshape(-1),
            "truth": np.broadcast_to(truth.q[:, None, :], shape).reshape(-1),
            "method": np.broadcast_to(np.array(methods)[None, :, None], shape).reshape(-1),
            "estimate": per_method("estimate"),
            "ci_low": per_method("ci_low"),
            "ci_high": per_method("ci_high"),
            "duration_s": grid(durations),
            "rhat": per_method("rhat"),
            "ess_bulk": per_method("ess_bulk"),
        },
        columns=list(ESTIMATE_COLUMNS),
    )


def pose_rows(
    config: str, model: str, truth: Truth, results: dict, wall_s: dict | None = None
) -> pd.DataFrame:
    """The ``poses.csv`` rows of one batch, ordered by sim, then method. ``sigma`` and
    the ``sigma_*`` estimates are marker noise sds (a rotation's sigma-hat divided by
    ``sqrt(2)``: :meth:`bayesik.models.RotationModel.noise_frames`).

    ``wall_s`` maps a method to the wall time of its call on the batch (s).
    """
    n = truth.n_poses
    methods = list(results)
    scale = marker_noise_scale(model_by_name(model))
    summaries = [method_summary(results[m], scale) for m in methods]
    shape = (n, len(methods))

    def per_method(key, dtype=float) -> np.ndarray:
        return np.stack([np.asarray(s[key], dtype=dtype) for s in summaries], axis=1).reshape(-1)

    return pd.DataFrame(
        {
            "config": config,
            "model": model,
            "sim": np.broadcast_to(truth.sim[:, None], shape).reshape(-1),
            "method": np.broadcast_to(np.array(methods)[None, :], shape).reshape(-1),
            "sigma": np.broadcast_to(truth.sigma_m[:, None], shape).reshape(-1),
            "sigma_estimate": per_method("sigma_estimate"),
            "sigma_ci_low": per_method("sigma_ci_low"),
            "sigma_ci_high": per_method("sigma_ci_high"),
            "converged": per_method("converged", bool),
            "compile_s": per_method("compile_s"),
            "wall_s": np.repeat(
                [[(wall_s or {}).get(m, np.nan) / max(n, 1) for m in methods]], n, axis=0
            ).reshape(-1),
        },
        columns=list(POSE_COLUMNS),
    )
