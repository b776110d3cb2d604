"""The paper's LS-IK: scipy BFGS with a numerical gradient, one pose at a time.

Kept as the faithful reference for accuracy and timing. The options are the
authors' (``tol = gtol = 1e-6`` on the sum of squares in m^2, infinity norm,
forward-difference step 1.5e-8). It starts from the same data-driven guess as
``ls`` unless a configuration passes an :class:`~bayesik.oracle.OracleStart`,
as the paper did.

The objective, the sum of squared marker residuals, is evaluated from each
plate's sufficient statistics (:mod:`bayesik.plates`) in plain floats: the
same function as the direct sum over markers (to rounding; tested), and
cheaper to evaluate, while the optimiser, its options and its numerical
gradient are the paper's: ``ls-bfgs`` stays the paper's method, run no slower
than it need be (``bayesik bench`` times it).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy import optimize

from bayesik.kinematics import wrap_angle
from bayesik.ls.chain import CHAIN_STARTS
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import ROTATION_STARTS
from bayesik.ls.start import resolve_start
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.plates import PlateStats, chain_plate_stats, plate_rss, rotation_plate_stats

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


def _plates_of(stats: PlateStats, i: int) -> list[tuple]:
    """Pose ``i``'s plates as plain floats for :func:`~bayesik.plates.plate_rss`, each
    ``(count, 0, rho, best angle, ybar, lbar)``: the best-fit residuals ``E`` are
    summed once, apart (the floor of the objective)."""
    rows = zip(
        stats.count[i].tolist(),
        stats.rho[i].tolist(),
        stats.best_angle[i].tolist(),
        stats.measured_mean[i].tolist(),
        stats.local_mean[i].tolist(),
        strict=True,
    )
    return [(n, 0.0, rho, star, tuple(y), tuple(lb)) for n, rho, star, y, lb in rows]


def chain_objective(stats: PlateStats, i: int, lengths_m):
    """The sum of squared marker residuals of pose ``i`` as a function of ``q`` (m^2)."""
    plates = _plates_of(stats, i)
    floor = float(stats.best_rss[i].sum())
    lengths = [float(x) for x in lengths_m]

    def rss(q):
        x, y, *angles = q.tolist()
        total, psi = floor, 0.0
        for plate, angle, length in zip(plates, angles, lengths, strict=True):
            psi += angle
            total += plate_rss(plate, x, y, psi, xp=math)
            x += length * math.cos(psi)
            y += length * math.sin(psi)
        return total

    return rss


def rotation_objective(stats: PlateStats, i: int):
    """The sum of squared residuals of ``after ~ r + R(dphi)(before - r)`` for pose ``i`` (m^2)."""
    (plate,) = _plates_of(stats, i)
    floor = float(stats.best_rss[i].sum())

    def rss(q):
        x, y, angle = q.tolist()
        c, s = math.cos(angle), math.sin(angle)
        # the before-frame is a plate whose origin is the image of the global origin
        return floor + plate_rss(plate, x - (c * x - s * y), y - (s * x + c * y), angle, xp=math)

    return rss


def fit_chain_bfgs(obs: ChainObservation, init="plate-fit") -> LSResult:
    """Method ``ls-bfgs`` for chains: the paper's quasi-Newton LS-IK, pose by pose."""
    start_time = time.perf_counter()
    q0 = resolve_start(init, obs, CHAIN_STARTS)
    model = obs.model
    stats = chain_plate_stats(obs)

    def objective_for(i):
        return chain_objective(stats, i, model.lengths_m)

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
    stats = rotation_plate_stats(obs)

    def objective_for(i):
        return rotation_objective(stats, i)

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
