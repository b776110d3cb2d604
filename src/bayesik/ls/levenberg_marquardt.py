"""Batched damped Newton (Levenberg-Marquardt) for small least-squares problems.

Each pose is its own problem with a few parameters; all poses advance together
with per-pose damping, so a batch of 1000 poses costs a handful of vectorised
NumPy calls per iteration instead of 1000 optimiser runs.

Plain Gauss-Newton converges only linearly when residuals are not small (noisy
markers on long lever arms: a factor of ~10 per step in the paper's 3-link
chain), so the model may supply the second-order term ``sum_k r_k d2 m_k`` of
the Hessian; the step then is a damped full Newton step, which converges
quadratically. Where the full Hessian is not positive definite (far from the
optimum) and the Newton step would point uphill, that pose takes the
Gauss-Newton step instead; the damping is scaled by the diagonal of ``J^T J``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

ResidualFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray | None]]


def _normal_equations(residual, jacobian, curvature):
    jacobian_t = jacobian.transpose(0, 2, 1)
    jtj = jacobian_t @ jacobian
    jtr = (jacobian_t @ residual[..., None])[..., 0]
    rss = np.einsum("bm,bm->b", residual, residual)
    hessian = jtj if curvature is None else jtj - curvature
    return rss, jtj, jtr, hessian


def levenberg_marquardt(
    residual_and_jacobian: ResidualFn,
    q0: np.ndarray,
    max_iter: int = 100,
    step_tol: float = 1e-12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Minimise ``sum(residual**2)`` per pose.

    Parameters
    ----------
    residual_and_jacobian : callable
        ``f(q, index) -> (residual, jacobian, curvature)`` for the poses
        ``index``, with ``q`` of shape (b, p): ``residual = observed -
        predicted``, shape (b, m); ``jacobian = d predicted / d q``, shape
        (b, m, p); ``curvature = sum_m residual_m * d2 predicted_m / dq dq``,
        shape (b, p, p), or None for Gauss-Newton. Rows of missing data must be
        zero in all three.
    q0 : ndarray, shape (n, p)
        Starting points.
    max_iter : int
    step_tol : float
        A pose has converged when a step is below ``step_tol * (1 + |q|)`` in
        every coordinate, or promises a decrease of the RSS below 1e-14 of it
        (rounding), or when no step reduces its residual any more (damping
        exhausted at the optimum).

    Returns
    -------
    q : ndarray, shape (n, p)
    rss : ndarray, shape (n,)
    jtj : ndarray, shape (n, p, p)
        ``J^T J`` at ``q``.
    converged : ndarray of bool, shape (n,)
    n_iter : ndarray of int, shape (n,)
    """
    q = np.array(q0, dtype=float)
    n, p = q.shape
    rss, jtj, jtr, hessian = _normal_equations(*residual_and_jacobian(q, np.arange(n)))
    damping = np.full(n, 1e-6)
    converged = np.zeros(n, dtype=bool)
    n_iter = np.zeros(n, dtype=int)
    eye = np.eye(p)
    for _ in range(max_iter):
        active = np.flatnonzero(~converged)
        if active.size == 0:
            break
        n_iter[active] += 1
        scale = np.diagonal(jtj[active], axis1=-2, axis2=-1)
        scale = np.where(scale > 0, scale, 1.0)
        damping_term = damping[active, None, None] * scale[:, None, :] * eye
        step = np.linalg.solve(hessian[active] + damping_term, jtr[active][..., None])[..., 0]
        # the step's predicted decrease of the RSS; negative means the Newton
        # Hessian is not positive definite there and the step points uphill:
        # take the Gauss-Newton step (J^T J is never indefinite) instead
        predicted = 2 * np.einsum("bi,bi->b", step, jtr[active])
        uphill = predicted < 0
        if uphill.any():
            gauss_newton = jtj[active[uphill]] + damping_term[uphill]
            step[uphill] = np.linalg.solve(gauss_newton, jtr[active[uphill]][..., None])[..., 0]
            predicted[uphill] = 2 * np.einsum("bi,bi->b", step[uphill], jtr[active[uphill]])
        trial = q[active] + step
        rss_t, jtj_t, jtr_t, hessian_t = _normal_equations(*residual_and_jacobian(trial, active))
        accept = (rss_t <= rss[active]) & (predicted >= 0)
        small = np.all(np.abs(step) <= step_tol * (1 + np.abs(q[active])), axis=-1)
        # or when the decrease it promises is lost in rounding of the RSS
        small |= predicted <= 1e-14 * rss[active]
        small &= predicted >= 0
        took = active[accept]
        q[took] = trial[accept]
        rss[took], jtj[took], jtr[took] = rss_t[accept], jtj_t[accept], jtr_t[accept]
        hessian[took] = hessian_t[accept]
        damping[took] = np.maximum(damping[took] / 10, 1e-12)
        refused = active[~accept]
        damping[refused] *= 10
        # A step below tolerance means the pose sits at its optimum to working
        # precision, whether or not rounding let it lower the residual.
        converged[active[small]] = True
        converged[refused[damping[refused] > 1e8]] = True
    return q, rss, jtj, converged, n_iter
