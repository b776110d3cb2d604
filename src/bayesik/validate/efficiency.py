"""Check 1: LS-IK is efficient, its error covariance attains the Cramér–Rao bound.

With iid Gaussian marker noise of sd ``sigma`` and known geometry, the LS
estimate is the maximum-likelihood estimate, and its error covariance tends to
the Cramér–Rao bound ``sigma^2 (J^T J)^-1``, ``J = d markers / d q`` at the true
pose (:func:`bayesik.kinematics.chain_jacobian`). At the paper's noise levels
the chain is so close to linear over the error's range that the bound holds at
every sample size. Here the markers of one fixed pose get ``n_sims`` fresh
noise draws and ``ls`` fits each.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.kinematics import chain_jacobian, chain_markers
from bayesik.models import model_by_name
from bayesik.observation import ChainObservation
from bayesik.study.scoring import errors
from bayesik.units import DEG
from bayesik.validate.stats import check_rng

FIXED_POSES = {
    "chain1": (0.0, 0.0, 30 * DEG),
    "chain2": (0.0, 0.0, 30 * DEG, -40 * DEG),
    "chain3": (0.0, 0.0, 30 * DEG, -40 * DEG, 50 * DEG),
}
"""The fixed true pose of each chain (m, rad): joint angles inside the code-2021 range."""

SIGMA_M = 1e-3
"""Marker noise sd of the check (m): mid-range of the paper's U[0.2, 2] mm."""

TOLERANCE = 0.10
"""Allowed relative gap between an empirical error variance and the bound (the issue's 10%)."""

MODEL_INDEX = {"chain1": 0, "chain2": 1, "chain3": 2}


def ls_efficiency(
    model_name: str,
    n_sims: int = 4000,
    sigma_m: float = SIGMA_M,
    seed: int = 0,
    estimator=None,
):
    """Empirical covariance of ``ls`` errors against the Cramér–Rao bound at a fixed pose.

    Parameters
    ----------
    model_name : {"chain1", "chain2", "chain3"}
    n_sims : int
        Noise draws at the fixed pose :data:`FIXED_POSES`.
    sigma_m : float
        Marker noise sd (m).
    seed : int
    estimator : callable, optional
        ``estimator(obs) -> LSResult``, the estimator judged (default ``ls``);
        the tests pass a deliberately inefficient one.

    Returns
    -------
    DataFrame
        One row per parameter: ``model, param, n, sigma_m, crb_var`` (the bound,
        m^2 or rad^2), ``empirical_var`` (of the errors, ddof 1), ``ratio``
        (empirical / bound), ``ratio_se`` (``sqrt(2 / (n - 1))``, the relative
        standard error of a normal sample variance), ``bias_z`` (mean error in
        standard errors of the mean), ``reported_ratio`` (mean of the LS
        Laplace variance ``sigma_hat^2 (J^T J)^-1`` over the bound) and
        ``converged`` (fraction of fits that converged).

    Examples
    --------
    >>> table = ls_efficiency("chain1", n_sims=200)
    >>> table["param"].tolist(), bool((table["ratio"] - 1).abs().max() < 0.5)
    (['rx', 'ry', 'phi1'], True)
    """
    model = model_by_name(model_name)
    q_true = np.array(FIXED_POSES[model_name])
    rng = check_rng(seed, "efficiency", MODEL_INDEX[model_name])
    noise = sigma_m * rng.standard_normal((n_sims, model.n_markers, 2))
    obs = ChainObservation(model, chain_markers(q_true, model) + noise)
    result = ls.estimate("ls", obs) if estimator is None else estimator(obs)
    error = errors(result.q, np.broadcast_to(q_true, result.q.shape), model.angle_mask)
    _, jacobian = chain_jacobian(q_true, model)
    jacobian = jacobian.reshape(-1, model.n_params)
    crb = sigma_m**2 * np.linalg.inv(jacobian.T @ jacobian)
    crb_var = np.diag(crb)
    empirical_var = error.var(axis=0, ddof=1)
    return pd.DataFrame(
        {
            "model": model_name,
            "param": model.param_names,
            "n": n_sims,
            "sigma_m": sigma_m,
            "crb_var": crb_var,
            "empirical_var": empirical_var,
            "ratio": empirical_var / crb_var,
            "ratio_se": np.sqrt(2 / (n_sims - 1)),
            "bias_z": error.mean(axis=0) / np.sqrt(crb_var / n_sims),
            "reported_ratio": np.mean(result.sd**2, axis=0) / crb_var,
            "converged": result.converged.mean(),
        }
    )


def efficiency_table(models=tuple(FIXED_POSES), n_sims: int = 4000, seed: int = 0):
    """:func:`ls_efficiency` for several chain models, stacked."""
    return pd.concat([ls_efficiency(name, n_sims, seed=seed) for name in models], ignore_index=True)


def plot_efficiency(table: pd.DataFrame, ax=None, tolerance: float = TOLERANCE):
    """Variance ratio (empirical / Cramér–Rao) per parameter, with 2-SE bars and the tolerance band.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`efficiency_table`.
    """
    from bayesik.validate.plotting import MODEL_LABEL, PARAM_LABEL, axes

    ax = axes(ax)
    labels = []
    for x, row in enumerate(table.itertuples(index=False)):
        ax.errorbar(x, row.ratio, yerr=2 * row.ratio_se * row.ratio, fmt="o", color="#1f77b4")
        ax.plot(x, row.reported_ratio, "x", color="#d62728")
        labels.append(f"{PARAM_LABEL.get(row.param, row.param)}\n{MODEL_LABEL[row.model][:6]}")
    ax.axhspan(1 - tolerance, 1 + tolerance, color="0.9", zorder=0, label=f"±{tolerance:.0%}")
    ax.axhline(1, color="0.4", lw=0.8)
    ax.plot([], [], "o", color="#1f77b4", label="empirical / bound (±2 SE)")
    ax.plot([], [], "x", color="#d62728", label="mean LS-reported / bound")
    ax.set_xticks(range(len(labels)), labels, fontsize=7)
    ax.set_ylabel("variance / Cramér–Rao bound")
    ax.legend(fontsize=7, loc="lower right")
    return ax
