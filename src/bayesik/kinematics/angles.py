"""Angles on the circle: wrapping, differences and branches.

The one place where angles are wrapped: estimators, priors, scoring and
figures all call these. ``angle_mask`` arguments mark which columns of a
parameter array are angles (rad); the others (m) pass through unchanged.
"""

import numpy as np


def wrap_angle(angle_rad):
    """Wrap angles to [-pi, pi).

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (angle_rad + np.pi) % (2 * np.pi) - np.pi


def wrap_angles(q, angle_mask):
    """``q`` (..., p) with its angle columns wrapped to [-pi, pi).

    Examples
    --------
    >>> wrap_angles(np.array([4.0, 4.0]), np.array([False, True])).round(4).tolist()
    [4.0, -2.2832]
    """
    return np.where(angle_mask, wrap_angle(q), q)


def angle_difference(a, b, angle_mask):
    """``a - b``, with the differences of angle columns wrapped to [-pi, pi).

    Examples
    --------
    >>> angle_difference(np.array([0.0, 3.1]), np.array([0.0, -3.1]),
    ...                  np.array([False, True])).round(4).tolist()
    [0.0, -0.0832]
    """
    return wrap_angles(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), angle_mask)


def branch_shift(angle, centre):
    """The multiple of 2 pi that moves ``angle`` to the branch nearest ``centre``."""
    return 2 * np.pi * np.round((centre - angle) / (2 * np.pi))


def nearest_branch(angle, centre):
    """``angle + 2 pi k`` nearest ``centre``.

    Examples
    --------
    >>> round(float(nearest_branch(-3.1, 3.0)), 4)
    3.1832
    """
    return angle + branch_shift(angle, centre)
