"""The one place where estimates meet the truth."""

from __future__ import annotations

import numpy as np

from bayesik.kinematics import angle_difference, nearest_branch


def errors(q_estimate: np.ndarray, q_true: np.ndarray, angle_mask: np.ndarray) -> np.ndarray:
    """Signed estimation errors, angles on the circle.

    Parameters
    ----------
    q_estimate, q_true : ndarray, shape (n, p)
        Estimates and truths (m, rad).
    angle_mask : ndarray of bool, shape (p,)
        True where a parameter is an angle; its error is wrapped to [-pi, pi).

    Returns
    -------
    ndarray, shape (n, p)

    Examples
    --------
    >>> errors(np.array([[0.0, 3.1]]), np.array([[0.0, -3.1]]), np.array([False, True])).round(4)
    array([[ 0.    , -0.0832]])
    """
    return angle_difference(q_estimate, q_true, angle_mask)


def covered(
    q_true: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    q_estimate: np.ndarray,
    angle_mask: np.ndarray,
) -> np.ndarray:
    """Whether each interval holds the truth: 1.0, 0.0, or NaN where there is no interval.

    Interval bounds of an angle lie on the branch of its estimate (they may
    cross +-pi), so the true angle is first moved to that branch.

    Parameters
    ----------
    q_true, low, high, q_estimate : ndarray, same shape
        Truth, interval bounds and estimate (m, rad).
    angle_mask : ndarray of bool, broadcastable to that shape

    Returns
    -------
    ndarray of float

    Examples
    --------
    >>> covered(np.array([-3.1]), np.array([3.0]), np.array([3.3]), np.array([3.1]),
    ...         np.array([True]))
    array([1.])
    """
    q_true, q_estimate = np.asarray(q_true, dtype=float), np.asarray(q_estimate, dtype=float)
    on_branch = np.where(angle_mask, nearest_branch(q_true, q_estimate), q_true)
    inside = ((low <= on_branch) & (on_branch <= high)).astype(float)
    return np.where(np.isfinite(low) & np.isfinite(high), inside, np.nan)
