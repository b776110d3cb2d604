"""The paper's LS-IK: scipy BFGS with a numerical gradient, one pose at a time.

Kept as the faithful reference for accuracy and timing. The options are the
authors' (``tol = gtol = 1e-6`` on the sum of squares in m^2, infinity norm,
forward-difference step 1.5e-8). It starts from the same data-driven guess as
``ls`` unless a configuration passes an :class:`~bayesik.oracle.OracleStart`,
as the paper did.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import optimize

from bayesik.kinematics import chain_markers, rotate_about, wrap_angle
from bayesik.ls.chain import CHAIN_STARTS, resolve_start
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import ROTATION_STARTS
from bayesik.observation import ChainObservation, RotationObservation

PAPER_BFGS_OPTIONS = {"gtol": 1e-6, "eps": 1.5e-8, "norm": np.inf}
PAPER_BFGS_TOL = 1e-6


def _minimise_each(objective_for, q0: np.ndarray):
    q = np.empty_like(q0)
    rss = np.empty(len(q0))
    converged = np.empty(len(q0), dtype=bool)
    n_iter = np.empty(len(q0), dtype=int)
    for i in range(len(q0)):
        solution = optimize.minimize(
            objective_for(i), q0[i], method="BFGS", tol=PAPER_BFGS_TOL, options=PAPER_BFGS_OPTIONS
        )
        q[i], rss[i] = solution.x, solution.fun
        converged[i], n_iter[i] = solution.success, solution.nit
    return q, rss, converged, n_iter


def fit_chain_bfgs(obs: ChainObservation, init="plate-fit") -> LSResult:
    """Method ``ls-bfgs`` for chains: the paper's quasi-Newton LS-IK, pose by pose."""
    start_time = time.perf_counter()
    q0 = resolve_start(init, obs, CHAIN_STARTS)
    model = obs.model
    present = np.all(np.isfinite(obs.markers_m), axis=-1)

    def objective_for(i):
        observed = obs.markers_m[i][present[i]]

        def rss(q):
            return float(np.sum((observed - chain_markers(q, model)[present[i]]) ** 2))

        return rss

    q, rss, converged, n_iter = _minimise_each(objective_for, q0)
    q[:, 2:] = wrap_angle(q[:, 2:])
    return LSResult(
        "ls-bfgs",
        q,
        model.param_names,
        rss,
        np.full(len(q), np.nan),
        None,
        converged,
        n_iter,
        time.perf_counter() - start_time,
    )


def fit_rotation_bfgs(obs: RotationObservation, init="soderkvist") -> LSResult:
    """Method ``ls-bfgs`` for the rotation: BFGS on the ``ls`` objective, pose by pose."""
    start_time = time.perf_counter()
    q0 = resolve_start(init, obs, ROTATION_STARTS)
    present = np.all(np.isfinite(obs.markers_before_m), axis=-1) & np.all(
        np.isfinite(obs.markers_after_m), axis=-1
    )

    def objective_for(i):
        before = obs.markers_before_m[i][present[i]]
        after = obs.markers_after_m[i][present[i]]

        def rss(q):
            return float(np.sum((after - rotate_about(before, q[:2], q[2])) ** 2))

        return rss

    q, rss, converged, n_iter = _minimise_each(objective_for, q0)
    q[:, 2] = wrap_angle(q[:, 2])
    return LSResult(
        "ls-bfgs",
        q,
        obs.model.param_names,
        rss,
        np.full(len(q), np.nan),
        None,
        converged,
        n_iter,
        time.perf_counter() - start_time,
    )
