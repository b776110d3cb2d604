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


def translation_from_cor(centre_m, angle_rad, xp=np):
    """The translation ``d = (I - R) r`` of ``x -> R x + d``, the rotation about ``r``.

    Parameters
    ----------
    centre_m : array, shape (..., 2)
        Centre of rotation (m).
    angle_rad : array, shape (...)

    Returns
    -------
    array, shape (..., 2)
        The image of the global origin (m).

    Examples
    --------
    >>> translation_from_cor(np.array([1.0, 0.0]), np.pi / 2).round(12).tolist()
    [1.0, -1.0]
    """
    c, s = xp.cos(angle_rad), xp.sin(angle_rad)
    x, y = centre_m[..., 0], centre_m[..., 1]
    return xp.stack([(1 - c) * x + s * y, (1 - c) * y - s * x], axis=-1)


def cor_from_translation(translation_m, angle_rad, xp=np):
    """The fixed point ``r = (I - R)^-1 d`` of ``x -> R x + d`` (inf or NaN at angle 0).

    The inverse of :func:`translation_from_cor`; ``I - R`` has determinant
    ``4 sin^2(angle / 2)``.

    Examples
    --------
    >>> d = translation_from_cor(np.array([0.3, -0.2]), 0.7)
    >>> cor_from_translation(d, 0.7).round(12).tolist()
    [0.3, -0.2]
    """
    c, s = xp.cos(angle_rad), xp.sin(angle_rad)
    x, y = translation_m[..., 0], translation_m[..., 1]
    det = 4 * xp.sin(0.5 * angle_rad) ** 2
    return xp.stack([(1 - c) * x - s * y, s * x + (1 - c) * y], axis=-1) / det[..., None]


def translation_jacobian(centre_m, angle_rad, xp=np):
    """``d(d, angle) / d(r, angle)``, shape (..., 3, 3), for :func:`translation_from_cor`."""
    c, s = xp.cos(angle_rad), xp.sin(angle_rad)
    x, y = centre_m[..., 0], centre_m[..., 1]
    zero, one = xp.zeros_like(c), xp.ones_like(c)
    rows = [
        xp.stack([1 - c, s, s * x + c * y], axis=-1),
        xp.stack([-s, 1 - c, s * y - c * x], axis=-1),
        xp.stack([zero, zero, one], axis=-1),
    ]
    return xp.stack(rows, axis=-2)
