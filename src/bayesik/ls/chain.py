"""LS-IK for planar chains: batched Levenberg-Marquardt from a per-plate rigid fit."""

from __future__ import annotations

import time

import numpy as np

from bayesik.kinematics import chain_jacobian, chain_markers, joint_positions, wrap_angle
from bayesik.ls.laplace import laplace_covariance
from bayesik.ls.levenberg_marquardt import levenberg_marquardt
from bayesik.ls.result import LSResult
from bayesik.ls.rigid_fit import rigid_fit
from bayesik.ls.start import resolve_start
from bayesik.observation import ChainObservation


def plate_fit_start(obs: ChainObservation) -> np.ndarray:
    """A data-driven starting pose: each plate fitted rigidly on its own.

    Segment ``i``'s global orientation ``psi_i`` comes from the closed-form
    rigid fit of its plate; then ``phi1 = psi1``, ``phi_i = psi_i - psi_{i-1}``
    and ``r`` is the fitted origin of segment 1. It uses the markers and the
    known geometry only.

    Returns
    -------
    ndarray, shape (n_poses, n_links + 2)
        Starting poses (m, rad). A plate with fewer than two markers present
        gives NaN for the parameters it alone determines.
    """
    model = obs.model
    segment = model.marker_segment
    psi, origin = [], None
    for i, plate in enumerate(model.plates_m):
        angle, translation = rigid_fit(plate, obs.markers_m[:, segment == i])
        psi.append(angle)
        if i == 0:
            origin = translation
    psi = np.stack(psi, axis=-1)
    phi = np.concatenate([psi[:, :1], np.diff(psi, axis=-1)], axis=-1)
    return np.concatenate([origin, wrap_angle(phi)], axis=-1)


def chain_curvature(q: np.ndarray, model, residual: np.ndarray) -> np.ndarray:
    """Second-order term ``sum_k r_k . d2 m_k / dq dq`` of the LS Hessian.

    Markers are linear in ``r``; for angles ``j, l`` and every marker distal
    to both, ``d2 m_k / dphi_j dphi_l = -(m_k - p_max(j, l))`` (two quarter
    turns about the more distal joint).

    Parameters
    ----------
    q : ndarray, shape (b, n + 2)
    residual : ndarray, shape (b, n_markers, 2)
        ``observed - predicted``, zero for missing markers.

    Returns
    -------
    ndarray, shape (b, n + 2, n + 2)
    """
    n = model.n_links
    markers = chain_markers(q, model)
    joints = joint_positions(q, model)
    segment = model.marker_segment
    curvature = np.zeros(q.shape + (q.shape[-1],))
    for k in range(n):
        lever = markers - joints[..., k : k + 1, :]
        moment = -np.einsum("bmd,bmd->b", residual[:, segment >= k], lever[:, segment >= k])
        # joints j, l with max(j, l) == k
        curvature[:, 2 + k, 2 : 3 + k] = moment[:, None]
        curvature[:, 2 : 3 + k, 2 + k] = moment[:, None]
    return curvature


CHAIN_STARTS = {"plate-fit": plate_fit_start}


def chain_residuals(obs: ChainObservation):
    """The residuals ``ls`` minimises, in the form the solver takes them.

    The solver is :func:`~bayesik.ls.levenberg_marquardt.levenberg_marquardt`.

    Returns ``(residual_and_jacobian, n_coords)``: the function of ``(q, index)``
    giving the residuals, Jacobian and curvature of poses ``index`` at ``q``, and
    the observed coordinates of every pose (missing markers drop out).
    """
    model = obs.model
    present = np.all(np.isfinite(obs.markers_m), axis=-1)
    observed = np.where(present[..., None], obs.markers_m, 0.0)

    def residual_and_jacobian(q, index):
        predicted, jacobian = chain_jacobian(q, model)
        keep = present[index][..., None]
        residual = np.where(keep, observed[index] - predicted, 0.0)
        jacobian = np.where(keep[..., None], jacobian, 0.0)
        curvature = chain_curvature(q, model, residual)
        b = q.shape[0]
        return residual.reshape(b, -1), jacobian.reshape(b, -1, q.shape[-1]), curvature

    return residual_and_jacobian, 2 * present.sum(axis=-1)


def fit_chain_ls(obs: ChainObservation, init="plate-fit") -> LSResult:
    """The toolkit's LS-IK for chains (method ``ls``).

    Batched Levenberg-Marquardt with the analytic Jacobian, started from
    :func:`plate_fit_start` (or an explicit :class:`~bayesik.oracle.OracleStart`),
    by damped Newton steps (exact Hessian via :func:`chain_curvature`) until
    a step is below 1e-12 (relative) or lost in rounding. Missing (NaN)
    markers drop out.

    Parameters
    ----------
    obs : ChainObservation
    init : ``"plate-fit"`` or OracleStart

    Returns
    -------
    LSResult
        With ``sigma_hat_m = sqrt(rss / (2 M - n_params))`` and the Laplace
        covariance ``sigma_hat^2 (J^T J)^-1``.

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> from bayesik.kinematics import chain_markers
    >>> model = paper_chain(2)
    >>> q_true = np.array([[0.01, -0.02, 0.5, -1.0]])
    >>> obs = ChainObservation(model, chain_markers(q_true, model))
    >>> bool(np.allclose(fit_chain_ls(obs).q, q_true, atol=1e-12))
    True
    """
    start_time = time.perf_counter()
    q0 = resolve_start(init, obs, CHAIN_STARTS)
    residual_and_jacobian, n_coords = chain_residuals(obs)
    q0 = np.where(np.isfinite(q0), q0, 0.0)
    q, rss, jtj, converged, n_iter = levenberg_marquardt(residual_and_jacobian, q0)
    q[:, 2:] = wrap_angle(q[:, 2:])
    sigma_hat, cov = laplace_covariance(jtj, rss, n_coords - obs.model.n_params)
    return LSResult(
        "ls",
        q,
        obs.model.param_names,
        rss,
        sigma_hat,
        cov,
        converged,
        n_iter,
        time.perf_counter() - start_time,
    )
