"""Angles on the circle."""

import numpy as np


def wrap_angle(angle_rad):
    """Wrap angles to [-pi, pi).

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (angle_rad + np.pi) % (2 * np.pi) - np.pi
