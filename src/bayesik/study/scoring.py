"""The one place where estimates meet the truth."""

from __future__ import annotations

import numpy as np

from bayesik.kinematics import wrap_angle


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
    difference = np.asarray(q_estimate, dtype=float) - np.asarray(q_true, dtype=float)
    return np.where(angle_mask, wrap_angle(difference), difference)
