"""3D kinematic trees: segments joined by joints, their markers, batch-first.

A :class:`TreeModel` is a tuple of :class:`Segment` s, parents before children.
Each segment hangs from its parent (or from the lab, for the root) by a joint:
a fixed offset, the joint frame ``(R0, p0)`` in the parent's frame, then the
joint's translations along the joint frame's axes, then its rotations about
body-fixed axes in the order named (intrinsic: ``ZXY`` is ``Rz(a) Rx(b)
Ry(c)``), as a ``.bioMod``'s ``RT``, ``translations`` and ``rotations`` declare
them (:mod:`bayesik.io.biomod`). The segment's frame is the joint frame moved by
those degrees of freedom; its markers have fixed positions in it.

The joint kinds and the degrees of freedom they allow (:data:`JOINTS`):

========== ============ =========
kind       translations rotations
========== ============ =========
free       3            3
ball       0            3
universal  0            2
hinge      0            1
slider     1            0
weld       0            0
========== ============ =========

The generalised coordinates ``q`` are the segments' degrees of freedom in
segment order, each segment's translations before its rotations (biorbd's
order); translations in m, angles in rad.

Every function takes ``q`` of shape ``(..., n_q)`` (leading axes are batch
axes) and an array namespace ``xp`` (NumPy, or ``jax.numpy`` for the samplers).
The Jacobian is analytic: a rotation's column for a marker downstream of it is
``axis x (marker - joint origin)``, a translation's is its axis
(:func:`tree_jacobian`; tested against ``jax.jacfwd``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bayesik.kinematics import so3

JOINTS = {
    "free": (3, 3),
    "ball": (0, 3),
    "universal": (0, 2),
    "hinge": (0, 1),
    "slider": (1, 0),
    "weld": (0, 0),
}
"""Joint kind -> (translations, rotations) it has."""

AXES = "XYZ"


def _axes(letters: str, what: str) -> tuple[int, ...]:
    if not isinstance(letters, str) or any(a not in AXES for a in letters.upper()):
        raise ValueError(f"{what} {letters!r}: axes are letters of x, y, z")
    axes = tuple(AXES.index(a) for a in letters.upper())
    if any(a == b for a, b in zip(axes, axes[1:], strict=False)):
        raise ValueError(f"{what} {letters!r}: two equal axes side by side")
    return axes


@dataclass(frozen=True)
class Segment:
    """One segment and the joint that carries it.

    Parameters
    ----------
    name : str
    parent : str or None
        The parent segment's name; None for a root (its joint is in the lab frame).
    joint : str
        A key of :data:`JOINTS`.
    rotations : str
        The rotation axes, body-fixed, in order (``"ZXY"``: flexion about Z,
        then the floating X, then Y, the ISB hip); as many as the joint has.
    translations : str
        The translation axes of the joint frame (``"XYZ"`` for a free joint, one
        for a slider).
    offset_m : (3,)
        The joint frame's origin in the parent's frame (m).
    offset_rotation : (3, 3)
        The joint frame's axes in the parent's frame.
    markers : tuple of (name, (x, y, z))
        Marker positions in the segment's frame (m).
    coordinates : tuple of str
        Names of the joint's degrees of freedom (translations, then rotations);
        by default ``<segment>_t<x>`` and ``<segment>_r<z>``.
    ranges : tuple of (low, high), optional
        Each degree of freedom's range (m, rad), for bounded priors and LS.
    """

    name: str
    parent: str | None
    joint: str
    rotations: str = ""
    translations: str = ""
    offset_m: tuple = (0.0, 0.0, 0.0)
    offset_rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    markers: tuple = ()
    coordinates: tuple = ()
    ranges: tuple | None = None

    def __post_init__(self):
        if self.joint not in JOINTS:
            raise ValueError(
                f"segment {self.name!r}: unknown joint {self.joint!r}; "
                f"choose one of {tuple(JOINTS)}"
            )
        n_t, n_r = JOINTS[self.joint]
        rotations = self.rotations.upper() or ("ZXY"[:n_r] if n_r else "")
        translations = self.translations.upper() or ("XYZ"[:n_t] if n_t else "")
        _axes(rotations, f"segment {self.name!r}: rotations")
        _axes(translations, f"segment {self.name!r}: translations")
        if len(rotations) != n_r or len(translations) != n_t:
            raise ValueError(
                f"segment {self.name!r}: a {self.joint} joint has {n_t} translation(s) and "
                f"{n_r} rotation(s), got {translations!r} and {rotations!r}"
            )
        if len(set(translations)) != n_t:
            raise ValueError(f"segment {self.name!r}: translations {translations!r} repeat an axis")
        offset = np.asarray(self.offset_m, dtype=float)
        turn = np.asarray(self.offset_rotation, dtype=float)
        if offset.shape != (3,) or turn.shape != (3, 3):
            raise ValueError(f"segment {self.name!r}: offset_m (3,) and offset_rotation (3, 3)")
        if not np.allclose(turn @ turn.T, np.eye(3), atol=1e-9) or np.linalg.det(turn) < 0:
            raise ValueError(f"segment {self.name!r}: offset_rotation is not a rotation")
        markers = tuple((str(n), tuple(float(v) for v in p)) for n, p in self.markers)
        if any(len(p) != 3 for _, p in markers):
            raise ValueError(f"segment {self.name!r}: marker positions are (x, y, z)")
        names = tuple(self.coordinates) or tuple(
            [f"{self.name}_t{a.lower()}" for a in translations]
            + [f"{self.name}_r{a.lower()}" for a in rotations]
        )
        if len(names) != n_t + n_r:
            raise ValueError(
                f"segment {self.name!r}: {n_t + n_r} coordinate name(s) needed, got {names}"
            )
        ranges = None
        if self.ranges is not None:
            ranges = tuple((float(lo), float(hi)) for lo, hi in self.ranges)
            if len(ranges) != n_t + n_r or any(not lo < hi for lo, hi in ranges):
                raise ValueError(
                    f"segment {self.name!r}: one (low, high) range with low < high per "
                    f"degree of freedom ({n_t + n_r}), got {self.ranges}"
                )
        set_ = object.__setattr__
        set_(self, "rotations", rotations)
        set_(self, "translations", translations)
        set_(self, "offset_m", tuple(offset))
        set_(self, "offset_rotation", tuple(map(tuple, turn)))
        set_(self, "markers", markers)
        set_(self, "coordinates", names)
        set_(self, "ranges", ranges)

    @property
    def n_dof(self) -> int:
        return len(self.translations) + len(self.rotations)


@dataclass(frozen=True)
class TreeModel:
    """Segments, parents first; what the fits and the samplers need, precomputed.

    Attributes (derived): ``param_names`` (every coordinate), ``angle_mask``,
    ``marker_names``, ``marker_segment`` (each marker's segment index),
    ``local_m`` (n_markers, 3), ``parent_index`` (-1 for a root),
    ``dof_segment`` (each coordinate's segment), ``moves`` (n_markers, n_q):
    whether a coordinate moves a marker.
    """

    segments: tuple[Segment, ...]
    name: str = "tree"
    kind: str = field(default="tree3d", init=False)

    def __post_init__(self):
        segments = tuple(self.segments)
        if not segments:
            raise ValueError("a tree needs at least one segment")
        index: dict[str, int] = {}
        parents = []
        for k, s in enumerate(segments):
            if s.name in index:
                raise ValueError(f"segment {s.name!r} is declared twice")
            if s.parent is not None and s.parent not in index:
                raise ValueError(
                    f"segment {s.name!r}: its parent {s.parent!r} must be declared before it"
                )
            parents.append(-1 if s.parent is None else index[s.parent])
            index[s.name] = k
        names = [c for s in segments for c in s.coordinates]
        if len(set(names)) != len(names):
            raise ValueError(f"coordinate names repeat: {names}")
        markers = [(m, p, k) for k, s in enumerate(segments) for m, p in s.markers]
        marker_names = [m for m, _, _ in markers]
        if len(set(marker_names)) != len(marker_names):
            raise ValueError(f"marker names repeat: {marker_names}")
        dof_segment = [k for k, s in enumerate(segments) for _ in range(s.n_dof)]
        angle = [
            False if i < len(s.translations) else True for s in segments for i in range(s.n_dof)
        ]
        ancestors = []
        for k in range(len(segments)):
            line, j = {k}, parents[k]
            while j >= 0:
                line.add(j)
                j = parents[j]
            ancestors.append(line)
        moves = np.array(
            [[dof_segment[d] in ancestors[k] for d in range(len(names))] for _, _, k in markers]
        )
        set_ = object.__setattr__
        set_(self, "segments", segments)
        set_(self, "param_names", tuple(names))
        set_(self, "angle_mask", _frozen(np.array(angle, dtype=bool)))
        set_(self, "marker_names", tuple(marker_names))
        set_(self, "marker_segment", _frozen(np.array([k for _, _, k in markers], dtype=int)))
        set_(
            self,
            "local_m",
            _frozen(np.array([p for _, p, _ in markers], dtype=float).reshape(-1, 3)),
        )
        set_(self, "parent_index", _frozen(np.array(parents, dtype=int)))
        set_(self, "dof_segment", _frozen(np.array(dof_segment, dtype=int)))
        set_(self, "moves", _frozen(moves.reshape(len(markers), len(names))))

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)

    def ranges(self) -> np.ndarray:
        """Every coordinate's (low, high), shape (n_q, 2); +-inf where a segment gives none."""
        rows = []
        for s in self.segments:
            rows += list(s.ranges) if s.ranges else [(-np.inf, np.inf)] * s.n_dof
        return np.array(rows, dtype=float).reshape(-1, 2)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _unit(axis: int, xp):
    return xp.asarray(np.eye(3)[axis])


# The kinematics batch first: a vector is a (..., 3) array. A rotation about
# axis ``a`` turns the frame's other two axes into each other (``R Rot_a``:
# ``c_i cos + c_j sin``, ``c_j cos - c_i sin``), and a segment's markers are
# placed by one broadcast product per axis: no 3 x 3 product, which XLA runs
# slowly on small batched matrices (measured interleaved, 2000 poses of the
# 12-DoF limb under jit: markers 1.35 ms against 3.8 ms with 3 x 3 products,
# markers and Jacobian 8.1 ms against 10.8 ms). Components first (a tuple of
# three scalars per vector) measured faster alone (0.3 against 3.8 us a pose
# for the RSS) but slower inside the sampler's vmapped program (13-14 against
# 9.5 ms a frame), and is not used.


def _frames(q, model: TreeModel, xp):
    """Every segment's axes (three (..., 3) vectors) and origin, every coordinate's
    axis and pivot, and each segment's markers as one (..., m, 3) block."""
    shape = q.shape[:-1]
    unit = [xp.broadcast_to(xp.asarray(np.eye(3)[k]), shape + (3,)) for k in range(3)]
    columns, origins, axes, pivots, markers = [], [], [], [], []
    d = 0
    for s, parent in zip(model.segments, model.parent_index, strict=True):
        turn, shift = np.array(s.offset_rotation), np.array(s.offset_m)
        base = unit if parent < 0 else columns[parent]
        p = xp.zeros(shape + (3,)) if parent < 0 else origins[parent]
        for i in np.flatnonzero(shift):
            p = p + base[i] * shift[i]
        c = list(base)
        if not np.array_equal(turn, np.eye(3)):
            c = [sum(base[i] * turn[i, j] for i in range(3)) for j in range(3)]
        for a in _axes(s.translations, "translations"):
            axes.append(c[a])
            pivots.append(p)
            p = p + c[a] * q[..., d, None]
            d += 1
        for a in _axes(s.rotations, "rotations"):
            axes.append(c[a])
            pivots.append(p)
            cos, sin = xp.cos(q[..., d, None]), xp.sin(q[..., d, None])
            i, j = (a + 1) % 3, (a + 2) % 3
            c[i], c[j] = c[i] * cos + c[j] * sin, c[j] * cos - c[i] * sin
            d += 1
        columns.append(c)
        origins.append(p)
        if s.markers:
            local = np.array([position for _, position in s.markers])
            block = p[..., None, :]
            for j in np.flatnonzero(np.any(local, axis=0)):
                block = block + xp.asarray(local[:, j])[:, None] * c[j][..., None, :]
            markers.append(xp.broadcast_to(block, shape + local.shape))
    return columns, origins, axes, pivots, markers


def tree_markers(q, model: TreeModel, xp=np):
    """Marker positions in the lab, shape (..., n_markers, 3) (m)."""
    return xp.concatenate(_frames(q, model, xp)[4], axis=-2)


def tree_markers_and_jacobian(q, model: TreeModel, xp=np):
    """Markers (..., M, 3) and their Jacobian d markers / d q, (..., M, 3, n_q):
    a rotation's column is ``axis x (marker - pivot)``, a translation's its axis,
    zero for a marker the coordinate does not move."""
    _, _, axes, pivots, markers = _frames(q, model, xp)
    markers = xp.concatenate(markers, axis=-2)
    axes, pivots = xp.stack(axes, axis=-2), xp.stack(pivots, axis=-2)
    lever = markers[..., :, None, :] - pivots[..., None, :, :]  # (..., M, n_q, 3)
    axis = xp.broadcast_to(axes[..., None, :, :], lever.shape)
    columns = xp.where(xp.asarray(model.angle_mask)[:, None], xp.cross(axis, lever), axis)
    columns = columns * xp.asarray(model.moves)[..., None]
    return markers, xp.swapaxes(columns, -1, -2)


def tree_jacobian(q, model: TreeModel, xp=np):
    """d markers / d q, shape (..., n_markers, 3, n_q)."""
    return tree_markers_and_jacobian(q, model, xp=xp)[1]


def canonical(q, model: TreeModel) -> np.ndarray:
    """``q`` with every angle in ``[-pi, pi)`` and every three-angle joint's middle
    angle in ``[-pi/2, pi/2]`` (Cardan) or ``[0, pi]`` (Euler): one of the two
    angle triples of each rotation, as :func:`~bayesik.kinematics.so3.euler_from_matrix`
    reports it. The markers do not change."""
    q = np.array(q, dtype=float)
    d = 0
    for s in model.segments:
        d += len(s.translations)
        if len(s.rotations) == 3:
            block = q[..., d : d + 3]
            turn = so3.matrix_from_euler(block, s.rotations)
            q[..., d : d + 3] = so3.euler_from_matrix(turn, s.rotations)
        d += len(s.rotations)
    angle = model.angle_mask
    q[..., angle] = (q[..., angle] + np.pi) % (2 * np.pi) - np.pi
    return q
