"""Forward kinematics and analytic Jacobian of a planar n-link chain.

Pose ``q = (rx, ry, phi1, ..., phin)`` (m, rad): ``r`` is the proximal joint of
segment 1, segment ``i``'s global orientation is ``psi_i = phi1 + ... + phii``
and segment ``i + 1`` starts at segment ``i``'s distal end.
"""

from __future__ import annotations

import numpy as np

from bayesik.models import ChainModel


def _segment_frames(q, model: ChainModel, xp):
    """Global orientations ``psi`` (..., n) and joint positions (..., n + 1, 2)."""
    psi = xp.cumsum(q[..., 2:], axis=-1)
    cos_psi, sin_psi = xp.cos(psi), xp.sin(psi)
    lengths = xp.asarray(model.lengths_m)
    steps = xp.stack([lengths * cos_psi, lengths * sin_psi], axis=-1)
    offsets = xp.cumsum(steps, axis=-2)
    zeros = xp.zeros_like(offsets[..., :1, :])
    joints = q[..., None, :2] + xp.concatenate([zeros, offsets], axis=-2)
    return cos_psi, sin_psi, joints


def joint_positions(q, model: ChainModel, xp=np):
    """Positions of the n + 1 joints (proximal joint first, distal end last).

    Parameters
    ----------
    q : array, shape (..., n + 2)
        Poses (m, rad).
    model : ChainModel

    Returns
    -------
    array, shape (..., n + 1, 2)
        Joint positions (m).

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> joint_positions(np.array([0.0, 0.0, np.pi / 2]), paper_chain(1)).round(12).tolist()
    [[0.0, 0.0], [0.0, 0.45]]
    """
    return _segment_frames(q, model, xp)[2]


def chain_markers(q, model: ChainModel, xp=np, offsets=None):
    """Global marker positions of a chain in pose ``q``.

    Parameters
    ----------
    q : array, shape (..., n + 2)
        Poses (m, rad).
    model : ChainModel
    offsets : array, shape (..., n, 2), optional
        Each segment's marker cluster moved rigidly by this much in the
        segment's frame (m): added to its markers' local positions.

    Returns
    -------
    array, shape (..., n_markers, 2)
        Marker positions (m), in the order of ``model.markers_local_m``.

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> chain_markers(np.array([1.0, 2.0, 0.0]), paper_chain(1))[0].round(4).tolist()
    [1.265, 1.98]
    """
    cos_psi, sin_psi, joints = _segment_frames(q, model, xp)
    segment = model.marker_segment
    local = xp.asarray(model.markers_local_m)
    if offsets is not None:
        local = local + offsets[..., segment, :]
    c, s = cos_psi[..., segment], sin_psi[..., segment]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return joints[..., segment, :] + xp.stack([x, y], axis=-1)


def clustered_markers(q, model: ChainModel, xp=np):
    """:func:`chain_markers` of coordinates ``(..., n + 2)`` (a pose) or ``(..., n + 2
    + 2 n)``: a pose, then every segment's cluster offset ``(x, y)`` in its frame
    (a trajectory's ``residual="cluster"``, segment 1 first)."""
    p = model.n_params
    if q.shape[-1] == p:
        return chain_markers(q, model, xp=xp)
    offsets = q[..., p:].reshape(q.shape[:-1] + (model.n_links, 2))
    return chain_markers(q[..., :p], model, xp=xp, offsets=offsets)


def chain_jacobian(q, model: ChainModel) -> tuple[np.ndarray, np.ndarray]:
    """Markers and their analytic Jacobian with respect to the pose.

    ``d m_k / d r = I`` and, for every joint ``j`` proximal to marker ``k``'s
    segment, ``d m_k / d phi_j = rot90(m_k - p_j)``: turning joint ``j`` swings
    everything distal to it about ``p_j``.

    Parameters
    ----------
    q : ndarray, shape (..., n + 2)
    model : ChainModel

    Returns
    -------
    markers : ndarray, shape (..., n_markers, 2)
        Marker positions (m).
    jacobian : ndarray, shape (..., n_markers, 2, n + 2)
        ``d markers / d q`` (m per m, m per rad).
    """
    q = np.asarray(q, dtype=float)
    markers = chain_markers(q, model)
    joints = joint_positions(q, model)
    n = model.n_links
    jacobian = np.zeros(markers.shape + (n + 2,))
    jacobian[..., 0, 0] = 1.0
    jacobian[..., 1, 1] = 1.0
    segment = model.marker_segment
    for j in range(n):
        lever = markers - joints[..., j : j + 1, :]
        distal = (segment >= j)[:, None]
        jacobian[..., 0, 2 + j] = np.where(distal[:, 0], -lever[..., 1], 0.0)
        jacobian[..., 1, 2 + j] = np.where(distal[:, 0], lever[..., 0], 0.0)
    return markers, jacobian
