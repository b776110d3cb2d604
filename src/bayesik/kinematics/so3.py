"""Rotations in 3D (SO(3)): batch-first maps, written once for NumPy and JAX.

Conventions, fixed here and used everywhere in bayesik:

- A rotation matrix ``R`` acts on column vectors, ``x' = R x``; arrays of
  them have shape ``(..., 3, 3)``.
- A rotation vector ``w`` (shape ``(..., 3)``) is the axis times the angle in
  radians, ``R = exp([w]x)``; :func:`log` returns it with ``|w| <= pi``.
- A quaternion is scalar first, ``(w, x, y, z)`` (Horn 1987; scipy's
  ``as_quat(scalar_first=True)``), unit norm; ``q`` and ``-q`` are the same
  rotation, and the maps here return the one with ``w >= 0``.
- A Cardan/Euler sequence is named by its axes: upper case (``"ZXY"``) for
  intrinsic rotations about the moving axes, ``R = R_Z(a) R_X(b) R_Y(c)`` (the
  ISB joint coordinate systems, Wu et al. 2002, read this way), lower case
  (``"zxy"``) for extrinsic rotations about the fixed axes, ``R = R_y(c)
  R_x(b) R_z(a)``; as in ``scipy.spatial.transform.Rotation.from_euler``.

Every function takes ``xp`` (``numpy`` by default, ``jax.numpy`` in the
samplers). :func:`exp` is smooth, its derivatives included, at ``w = 0``, so
JAX can differentiate a density through it.
"""

import numpy as np

_SMALL_ANGLE = 1e-4
"""Below this angle (rad) the series of sin(t)/t and (1 - cos t)/t^2 are used:
their third terms are under 1e-17 there."""


def hat(w, xp=np):
    """The skew matrices ``[w]x`` with ``[w]x v = w x v``, shape ``(..., 3, 3)``."""
    zero = xp.zeros_like(w[..., 0])
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    rows = [
        xp.stack([zero, -z, y], axis=-1),
        xp.stack([z, zero, -x], axis=-1),
        xp.stack([-y, x, zero], axis=-1),
    ]
    return xp.stack(rows, axis=-2)


def vee(m, xp=np):
    """The vector of a skew matrix (the antisymmetric part of ``m``), shape ``(..., 3)``."""
    return 0.5 * xp.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def rodrigues_coefficients(angle_squared, xp=np):
    """``sin(t)/t`` and ``(1 - cos t)/t^2`` from ``t^2``, smooth at 0 (a safe ``t``
    inside the unused branch, so gradients stay finite)."""
    small = angle_squared < _SMALL_ANGLE**2
    safe = xp.where(small, 1.0, angle_squared)
    angle = xp.sqrt(safe)
    a = xp.where(small, 1.0 - angle_squared / 6.0, xp.sin(angle) / angle)
    b = xp.where(small, 0.5 - angle_squared / 24.0, (1.0 - xp.cos(angle)) / safe)
    return a, b


def exp(w, xp=np):
    """Rotation matrices of rotation vectors (Rodrigues), shape ``(..., 3, 3)``.

    Examples
    --------
    >>> exp(np.array([0.0, 0.0, np.pi / 2])).round(12).tolist()
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    a, b = rodrigues_coefficients(xp.sum(w * w, axis=-1), xp)
    k = hat(w, xp=xp)
    eye = xp.eye(3, dtype=k.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def nearest_rotation(m, xp=np):
    """The rotation nearest ``m`` (..., 3, 3) in the Frobenius norm: ``U diag(1, 1,
    det(U V^T)) V^T`` from the SVD ``U S V^T`` (the ``det`` keeps it a rotation where
    the nearest orthogonal matrix is a reflection; Soderkvist & Wedin 1993)."""
    u, _, vt = xp.linalg.svd(m)
    d = xp.sign(xp.linalg.det(u @ vt))
    d = xp.where(d == 0, 1.0, d)
    fix = xp.stack([xp.ones_like(d), xp.ones_like(d), d], axis=-1)
    return (u * fix[..., None, :]) @ vt


def quaternion_from_matrix(r, xp=np):
    """Unit quaternions ``(w, x, y, z)``, ``w >= 0``, of rotation matrices.

    Shepperd's method: the largest of ``4w^2, 4x^2, 4y^2, 4z^2`` (read from
    the trace and the diagonal) is taken as the pivot, so no division is by a
    small number, at any angle.
    """
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    trace = m00 + m11 + m22
    s21, s02, s10 = (
        r[..., 2, 1] - r[..., 1, 2],
        r[..., 0, 2] - r[..., 2, 0],
        r[..., 1, 0] - r[..., 0, 1],
    )
    a01, a02, a12 = (
        r[..., 0, 1] + r[..., 1, 0],
        r[..., 0, 2] + r[..., 2, 0],
        r[..., 1, 2] + r[..., 2, 1],
    )
    # four candidates, each (4 * pivot * q) for its pivot; the pivot is sqrt of its first entry
    candidates = xp.stack(
        [
            xp.stack([1.0 + trace, s21, s02, s10], axis=-1),
            xp.stack([s21, 1.0 + m00 - m11 - m22, a01, a02], axis=-1),
            xp.stack([s02, a01, 1.0 - m00 + m11 - m22, a12], axis=-1),
            xp.stack([s10, a02, a12, 1.0 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4 components)
    diagonal = xp.stack(
        [1.0 + trace, candidates[..., 1, 1], candidates[..., 2, 2], candidates[..., 3, 3]], axis=-1
    )
    pivot = xp.argmax(diagonal, axis=-1)
    chosen = xp.take_along_axis(candidates, pivot[..., None, None], axis=-2)[..., 0, :]
    q = chosen / xp.linalg.norm(chosen, axis=-1, keepdims=True)
    return q * xp.where(q[..., :1] < 0, -1.0, 1.0)


def matrix_from_quaternion(q, xp=np):
    """Rotation matrices of quaternions ``(w, x, y, z)`` (normalised first)."""
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ]
    return xp.stack(rows, axis=-2)


def quaternion_from_rotation_vector(w, xp=np):
    """Quaternions ``(cos(t/2), sin(t/2) axis)`` of rotation vectors, ``w >= 0`` for ``t <= pi``."""
    angle_squared = xp.sum(w * w, axis=-1)
    small = angle_squared < _SMALL_ANGLE**2
    angle = xp.sqrt(xp.where(small, 1.0, angle_squared))
    half_sinc = xp.where(small, 0.5 - angle_squared / 48.0, xp.sin(0.5 * angle) / angle)
    scalar = xp.cos(0.5 * xp.sqrt(angle_squared))
    q = xp.concatenate([scalar[..., None], half_sinc[..., None] * w], axis=-1)
    return q * xp.where(q[..., :1] < 0, -1.0, 1.0)


def rotation_vector_from_quaternion(q, xp=np):
    """Rotation vectors (``|w| <= pi``) of quaternions, either sign of ``q``."""
    q = q * xp.where(q[..., :1] < 0, -1.0, 1.0)
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    v = q[..., 1:]
    norm_v = xp.linalg.norm(v, axis=-1)
    angle = 2.0 * xp.arctan2(norm_v, q[..., 0])
    small = norm_v < 0.5 * _SMALL_ANGLE
    # angle / |v| = 2 atan(|v| / w) / |v| = 2 / w * (1 - |v|^2 / (3 w^2) + ...) where |v| is small
    scale = xp.where(
        small,
        2.0 / q[..., 0] * (1.0 - norm_v**2 / (3.0 * q[..., 0] ** 2)),
        angle / xp.where(small, 1.0, norm_v),
    )
    return scale[..., None] * v


def log(r, xp=np):
    """Rotation vectors of rotation matrices, ``|w| <= pi`` (through the quaternion,
    accurate at every angle, ``pi`` included, where the axis's sign is either).

    Examples
    --------
    >>> log(exp(np.array([0.1, -0.2, 0.3]))).round(12).tolist()
    [0.1, -0.2, 0.3]
    """
    return rotation_vector_from_quaternion(quaternion_from_matrix(r, xp=xp), xp=xp)


def angle(r, xp=np):
    """The rotation angle in ``[0, pi]`` of rotation matrices (the geodesic distance
    from the identity); accurate at small angles too, unlike ``arccos``."""
    return xp.linalg.norm(log(r, xp=xp), axis=-1)


def angular_distance(r1, r2, xp=np):
    """The angle of ``r1 r2^T`` (rad): the geodesic distance between rotations."""
    return angle(r1 @ xp.swapaxes(r2, -1, -2), xp=xp)


_AXES = {"x": 0, "y": 1, "z": 2}


def parse_sequence(sequence: str) -> tuple[tuple[int, int, int], bool]:
    """The axis indices of a sequence name and whether it is intrinsic (upper case).

    Raises
    ------
    ValueError
        Not three of x, y, z in one case, or two equal axes side by side.
    """
    if (
        not isinstance(sequence, str)
        or len(sequence) != 3
        or not (sequence.isupper() or sequence.islower())
    ):
        raise ValueError(
            f"sequence {sequence!r}: three axes, all upper case (intrinsic, e.g. 'ZXY') "
            "or all lower case (extrinsic, e.g. 'zxy')"
        )
    try:
        axes = tuple(_AXES[letter] for letter in sequence.lower())
    except KeyError:
        raise ValueError(f"sequence {sequence!r}: axes are x, y and z") from None
    if axes[0] == axes[1] or axes[1] == axes[2]:
        raise ValueError(f"sequence {sequence!r}: two equal axes side by side")
    return axes, sequence.isupper()


def axis_rotation(axis: int, angle_rad, xp=np):
    """Rotations by ``angle_rad`` about coordinate axis ``axis`` (0, 1, 2), ``(..., 3, 3)``."""
    c, s = xp.cos(angle_rad), xp.sin(angle_rad)
    one, zero = xp.ones_like(c), xp.zeros_like(c)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    entries = [[None] * 3 for _ in range(3)]
    entries[axis][axis] = one
    entries[axis][i] = entries[axis][j] = entries[i][axis] = entries[j][axis] = zero
    entries[i][i], entries[i][j], entries[j][i], entries[j][j] = c, -s, s, c
    return xp.stack([xp.stack(row, axis=-1) for row in entries], axis=-2)


def matrix_from_euler(angles_rad, sequence: str, xp=np):
    """Rotation matrices of Cardan (three axes) or Euler (first = last) angles.

    ``angles_rad`` has shape ``(..., 3)``, in the order the sequence names the
    axes; see the module's note for intrinsic (upper case) and extrinsic.
    """
    axes, intrinsic = parse_sequence(sequence)
    factors = [axis_rotation(a, angles_rad[..., n], xp=xp) for n, a in enumerate(axes)]
    if not intrinsic:
        factors = factors[::-1]
    return factors[0] @ factors[1] @ factors[2]


def euler_from_matrix(r, sequence: str, xp=np):
    """Cardan or Euler angles ``(..., 3)`` of rotation matrices, in the sequence's order.

    The middle angle is in ``[-pi/2, pi/2]`` for a Cardan sequence and
    ``[0, pi]`` for an Euler one; the others in ``(-pi, pi]``. At gimbal lock
    (middle angle at ``+-pi/2``, resp. ``0`` or ``pi``) only the sum or the
    difference of the outer angles is defined; :func:`gimbal_margin` says how
    near a rotation is.
    """
    axes, intrinsic = parse_sequence(sequence)
    if not intrinsic:  # extrinsic abc = intrinsic CBA, angles reversed
        return euler_from_matrix(r, sequence[::-1].upper(), xp=xp)[..., ::-1]
    i, j, k = axes
    if i != k:  # Cardan (Tait-Bryan): R = R_i(a) R_j(b) R_k(c)
        e = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for cyclic (x, y, z) order
        b = xp.arctan2(
            e * r[..., i, k], xp.hypot(r[..., i, i], r[..., i, j])
        )  # asin loses digits near lock
        a = xp.arctan2(-e * r[..., j, k], r[..., k, k])
        c = xp.arctan2(-e * r[..., i, j], r[..., i, i])
    else:  # Euler: R = R_i(a) R_j(b) R_i(c), with m the third axis
        m = 3 - i - j
        e = 1.0 if (j - i) % 3 == 1 else -1.0
        b = xp.arctan2(xp.hypot(r[..., i, j], r[..., i, m]), r[..., i, i])
        a = xp.arctan2(r[..., j, i], -e * r[..., m, i])
        c = xp.arctan2(r[..., i, j], e * r[..., i, m])
    return xp.stack([a, b, c], axis=-1)


def gimbal_margin(r, sequence: str, xp=np):
    """How far (rad) each rotation's middle angle is from gimbal lock (see
    :func:`lock_margin`)."""
    return lock_margin(euler_from_matrix(r, sequence, xp=xp)[..., 1], sequence, xp=xp)


GIMBAL_MARGIN_RAD = np.radians(10.0)
"""Within this of gimbal lock (:func:`lock_margin`) a sequence's outer angles are
ill-defined enough to warn of: B-IK's Cardan intervals warn, ``fit`` flags
``gimbal-lock``."""


def lock_margin(middle_angle, sequence: str, xp=np):
    """How far (rad) a middle angle of :func:`euler_from_matrix` is from gimbal lock:
    ``pi/2 - |b|`` for a Cardan sequence, ``min(b, pi - b)`` for an Euler one."""
    axes, _ = parse_sequence(sequence)
    if axes[0] != axes[2]:
        return 0.5 * np.pi - xp.abs(middle_angle)
    return xp.minimum(middle_angle, np.pi - middle_angle)
