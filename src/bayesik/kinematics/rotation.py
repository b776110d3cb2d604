"""Planar rotations about a point."""

import numpy as np


def rotation_matrix(angle_rad, xp=np):
    """2-D rotation matrices, shape ``angle.shape + (2, 2)``.

    Examples
    --------
    >>> rotation_matrix(np.pi / 2).round(12).tolist()
    [[0.0, -1.0], [1.0, 0.0]]
    """
    c, s = xp.cos(angle_rad), xp.sin(angle_rad)
    return xp.stack([xp.stack([c, -s], axis=-1), xp.stack([s, c], axis=-1)], axis=-2)


def rotate_about(points_m, centre_m, angle_rad, xp=np):
    """Rotate points by ``angle_rad`` about ``centre_m``.

    Parameters
    ----------
    points_m : array, shape (..., k, 2)
        Points (m).
    centre_m : array, shape (..., 2)
        Centre of rotation (m).
    angle_rad : array, shape (...)
        Rotation angle (rad), counter-clockwise.

    Returns
    -------
    array, shape (..., k, 2)
        ``centre + R(angle) @ (points - centre)``.

    Examples
    --------
    >>> rotate_about(np.array([[2.0, 1.0]]), np.array([1.0, 1.0]), np.pi / 2).round(12).tolist()
    [[1.0, 2.0]]
    """
    centre = centre_m[..., None, :]
    rotation = rotation_matrix(angle_rad, xp=xp)
    return centre + xp.einsum("...ij,...kj->...ki", rotation, points_m - centre)
