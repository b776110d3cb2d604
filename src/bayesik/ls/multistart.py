"""LS from several starts: the lowest residual wins, and what the others found is kept.

Chains: ``ls`` from the per-plate rigid fit and from the other starts of
:func:`chain_starts` (each segment flipped by pi, the chain mirrored about the
line from its proximal joint to its distal end, the whole chain turned by
+-90 deg). A frame whose plate-fit start settled in a worse minimum, or
stalled short of one, is marked, and the best distinct other minimum is
reported with its ``Delta chi^2 = Delta RSS / sigma_hat^2``. Rotations need
one start (:func:`fit_rotation_multistart`). :func:`fit_multistart` runs the
right one for an observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.kinematics import (
    angle_difference,
    chain_markers,
    joint_positions,
    rotate_about,
    wrap_angles,
)
from bayesik.ls.chain import chain_residuals, fit_chain_ls, plate_fit_start
from bayesik.ls.laplace import laplace_covariance
from bayesik.ls.levenberg_marquardt import levenberg_marquardt
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import fit_rotation_ls, rotation_residuals
from bayesik.observation import ChainObservation, RotationObservation

EXACT_RSS_M2 = 1e-12
"""A residual sum of squares below (1 um)^2: the markers fitted exactly, as a frame with
as many coordinates as parameters is."""

SAME_MINIMUM = 1e-6
"""Two LS solutions closer than this in every coordinate (m, rad) are one minimum."""


def chain_starts(q_plate: np.ndarray, model) -> dict[str, np.ndarray]:
    """Starting poses besides the plate fit, each of shape (n, p).

    ``flip-<segment>`` turns one segment by pi, distal segments keeping their
    orientation; ``mirrored`` reflects the chain about the line from its
    proximal joint to its distal end (elbow up <-> down); ``turn+90``/``turn-90``
    rotate the whole chain. NaN start angles (plates with fewer than two
    markers) are taken as 0.
    """
    q = np.where(np.isfinite(q_plate), q_plate, 0.0)
    n = model.n_links
    starts = {}
    for i, name in enumerate(model.segment_names):
        flipped = q.copy()
        flipped[:, 2 + i] += np.pi
        if i + 1 < n:
            flipped[:, 3 + i] -= np.pi
        starts[f"flip-{name}"] = flipped
    if n > 1:
        joints = joint_positions(q, model)
        reach = joints[:, -1] - joints[:, 0]
        direction = np.arctan2(reach[:, 1], reach[:, 0])
        mirrored = q.copy()
        mirrored[:, 2] = 2 * direction - q[:, 2]
        mirrored[:, 3:] = -q[:, 3:]
        starts["mirrored"] = mirrored
    for turn in (90, -90):
        turned = q.copy()
        turned[:, 2] += np.radians(turn)
        starts[f"turn{turn:+d}"] = turned
    return {name: wrap_angles(start, model.angle_mask) for name, start in starts.items()}


@dataclass(frozen=True, eq=False)
class LSFit:
    """Multi-start LS for a batch of frames.

    Parameters
    ----------
    result : LSResult
        The lowest-residual solution of every frame.
    start : ndarray of str, shape (n,)
        Name of the start that reached it.
    rss_plate_fit : ndarray, shape (n,)
        Residual reached from the plate-fit start (m^2).
    local_minimum : ndarray of bool, shape (n,)
        The plate-fit start settled in a distinct, worse minimum (zero gradient).
    stalled : ndarray of bool, shape (n,)
        The plate-fit start stopped at a worse point that is not stationary
        (the solver declared convergence early).
    second_chi2 : ndarray, shape (n,)
        ``Delta RSS / sigma_hat^2`` of the best distinct other minimum found
        (inf if none).
    second_start : ndarray of str, shape (n,)
    jtj : ndarray, shape (n, p, p)
        ``J^T J`` at the solution.
    n_coords : ndarray of int, shape (n,)
        Observed coordinates.
    """

    result: LSResult
    start: np.ndarray
    rss_plate_fit: np.ndarray
    local_minimum: np.ndarray
    stalled: np.ndarray
    second_chi2: np.ndarray
    second_start: np.ndarray
    jtj: np.ndarray
    n_coords: np.ndarray


STATIONARY_COSINE = 1e-6
"""A point is stationary when every Jacobian column is this close to orthogonal to
the residual (``|J_j . r| <= 1e-6 |J_j| |r|``): scale-free, unlike a raw gradient."""


def _stationary(residual: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """True where the gradient of the RSS vanishes, shape (n,) (residual (n, m), J (n, m, p))."""
    gradient = np.abs(np.einsum("nmp,nm->np", jacobian, residual))
    scale = np.linalg.norm(jacobian, axis=1) * np.linalg.norm(residual, axis=1)[:, None]
    return np.all(gradient <= STATIONARY_COSINE * scale + 1e-300, axis=-1)


def fit_chain_multistart(obs: ChainObservation) -> LSFit:
    """``ls`` from the plate fit and from :func:`chain_starts`; the lowest RSS per frame wins.

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> from bayesik.kinematics import chain_markers
    >>> model = paper_chain(2)
    >>> q_true = np.array([[0.0, 0.0, 0.4, -0.8]])
    >>> fit = fit_chain_multistart(ChainObservation(model, chain_markers(q_true, model)))
    >>> bool(np.allclose(fit.result.q, q_true)), fit.start.tolist(), bool(fit.local_minimum[0])
    (True, ['plate-fit'], False)
    """
    model = obs.model
    angle_mask = model.angle_mask
    # The plate-fit solution is exactly the engine's ``ls`` (its Laplace fit).
    plate = fit_chain_ls(obs)
    # The same residuals ``ls`` minimises: its ``init`` takes only named
    # starts or truth oracles, so the other data-driven starts run the solver
    # directly.
    residual_and_jacobian, n_coords = chain_residuals(obs)
    n = obs.n_poses
    everything = np.arange(n)
    residual, jacobian, _ = residual_and_jacobian(plate.q, everything)
    jtj_plate = jacobian.transpose(0, 2, 1) @ jacobian
    plate_stationary = _stationary(residual, jacobian)
    solutions = {"plate-fit": (plate.q, plate.rss, jtj_plate, plate.converged, plate.n_iter)}
    for name, q0 in chain_starts(plate_fit_start(obs), model).items():
        q, rss, jtj, converged, n_iter = levenberg_marquardt(residual_and_jacobian, q0)
        solutions[name] = (wrap_angles(q, angle_mask), rss, jtj, converged, n_iter)

    names = list(solutions)
    rss_all = np.stack([solutions[s][1] for s in names])  # (starts, n)
    q_all = np.stack([solutions[s][0] for s in names])  # (starts, n, p)
    # A tie (the same minimum) keeps the earlier start, the plate fit first.
    best = np.argmin(
        rss_all + 1e-12 * rss_all.max(axis=0) * (np.arange(len(names))[:, None] > 0), axis=0
    )
    pick = lambda k: np.stack([solutions[s][k] for s in names])[best, everything]  # noqa: E731
    q_best, rss_best, jtj_best = q_all[best, everything], rss_all[best, everything], pick(2)
    converged, n_iter = pick(3), pick(4)
    dof = n_coords - model.n_params
    sigma_hat, cov = laplace_covariance(jtj_best, rss_best, dof)

    distinct = np.any(
        np.abs(angle_difference(q_all, q_best[None], angle_mask)) > SAME_MINIMUM, axis=-1
    )  # (starts, n)
    tolerance = 1e-9 * rss_best + 1e-18
    worse = distinct[0] & (rss_all[0] > rss_best + tolerance)
    with np.errstate(invalid="ignore", divide="ignore"):
        chi2 = np.where(distinct, (rss_all - rss_best) / sigma_hat**2, np.inf)
    # no sigma-hat (as many coordinates as parameters): another start that fits
    # the markers exactly too is an equally good pose, Delta chi^2 = 0
    exact = distinct & (rss_all <= EXACT_RSS_M2)
    chi2 = np.where(np.isfinite(sigma_hat), chi2, np.where(exact, 0.0, np.inf))
    second = np.argmin(chi2, axis=0)
    second_chi2 = chi2[second, everything]
    result = LSResult(
        "ls",
        q_best,
        model.param_names,
        rss_best,
        sigma_hat,
        cov,
        converged,
        n_iter,
        plate.duration_s,
    )
    return LSFit(
        result=result,
        start=np.array(names)[best],
        rss_plate_fit=rss_all[0],
        local_minimum=worse & plate_stationary,
        stalled=worse & ~plate_stationary,
        second_chi2=second_chi2,
        second_start=np.array(names)[second],
        jtj=jtj_best,
        n_coords=n_coords,
    )


def fit_rotation_multistart(obs: RotationObservation) -> LSFit:
    """``ls`` for a rotation in :class:`LSFit` form: one start suffices.

    For a fixed angle the residual is quadratic in the translation, so its
    profile in the angle is ``A - B cos(dphi - dphi*)``, with a single minimum.
    """
    result = fit_rotation_ls(obs)
    n = obs.n_poses
    residual_and_jacobian, n_coords = rotation_residuals(obs)
    _, jacobian, _ = residual_and_jacobian(result.q, np.arange(n))
    jtj = jacobian.transpose(0, 2, 1) @ jacobian
    return LSFit(
        result=result,
        start=np.full(n, "soderkvist"),
        rss_plate_fit=result.rss,
        local_minimum=np.zeros(n, dtype=bool),
        stalled=np.zeros(n, dtype=bool),
        second_chi2=np.full(n, np.inf),
        second_start=np.full(n, ""),
        jtj=jtj,
        n_coords=n_coords,
    )


def marker_residuals(obs: ChainObservation | RotationObservation, q: np.ndarray) -> np.ndarray:
    """Observed less predicted marker positions at poses ``q``, shape (n, markers, 2) (m).

    A rotation's are those of the after frame, predicted from the before
    frame; NaN where a marker is missing (in either frame).
    """
    if isinstance(obs, ChainObservation):
        return obs.markers_m - chain_markers(q, obs.model)
    predicted = rotate_about(obs.markers_before_m, q[:, :2], q[:, 2])
    return obs.markers_after_m - predicted


def fit_multistart(obs: ChainObservation | RotationObservation) -> LSFit:
    """:func:`fit_chain_multistart` or :func:`fit_rotation_multistart`, by the model's kind."""
    if obs.model.kind == "chain":
        return fit_chain_multistart(obs)
    return fit_rotation_multistart(obs)
