"""The result of a least-squares estimator on a batch of poses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class LSResult:
    """Least-squares estimates for a batch of poses.

    Parameters
    ----------
    method : str
        Estimator name (``ls``, ``ls-bfgs``, ``soderkvist``, ``halvorsen``).
    q : ndarray, shape (n_poses, n_params)
        Estimates (m, rad); angles wrapped to [-pi, pi).
    param_names : tuple of str
    rss : ndarray, shape (n_poses,)
        Residual sum of squares of the method's objective at ``q`` (m^2).
    sigma_hat_m : ndarray, shape (n_poses,)
        Noise sd estimate ``sqrt(rss / dof)`` (m); NaN where it does not apply.
    cov : ndarray, shape (n_poses, n_params, n_params) or None
        Laplace covariance ``sigma_hat^2 (J^T J)^-1`` (m^2, m rad, rad^2).
    converged : ndarray of bool, shape (n_poses,)
    n_iter : ndarray of int, shape (n_poses,)
    duration_s : float
        Wall time of the whole batch (s).
    """

    method: str
    q: np.ndarray
    param_names: tuple[str, ...]
    rss: np.ndarray
    sigma_hat_m: np.ndarray
    cov: np.ndarray | None
    converged: np.ndarray
    n_iter: np.ndarray
    duration_s: float

    @property
    def n_poses(self) -> int:
        return self.q.shape[0]

    @property
    def duration_per_pose_s(self) -> float:
        return self.duration_s / max(self.n_poses, 1)

    @property
    def sd(self) -> np.ndarray | None:
        """Laplace standard errors, shape (n_poses, n_params), or None."""
        if self.cov is None:
            return None
        return np.sqrt(np.diagonal(self.cov, axis1=-2, axis2=-1))
