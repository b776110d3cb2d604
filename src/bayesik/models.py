"""Model descriptions: geometry, parameter names and units.

Two models are described here, both planar and in SI units (m, rad):

- :class:`ChainModel`, an n-link kinematic chain whose segments each carry a
  rigid plate of markers with known local positions. Its pose is
  ``q = (rx, ry, phi1, ..., phin)``: ``r`` is the proximal joint of segment 1,
  ``phi1`` is the global orientation of segment 1 and ``phi2..`` are joint
  angles, so segment ``i`` points along ``phi1 + ... + phii``.
- :class:`RotationModel`, one segment observed in two frames, rotated by
  ``dphi`` about a centre of rotation (CoR) ``r``. Its parameters are
  ``(rx, ry, dphi)``. The estimators are not told the local marker positions;
  the geometry here is what the *simulation* uses to place the markers.

Both are frozen dataclasses and hold no pose: a pose is an array passed to the
pure functions of :mod:`bayesik.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PAPER_SEGMENT_LENGTHS_M = (0.45, 0.35, 0.25)
"""Segment lengths proximal to distal in the paper (m)."""


def paper_plate(length_m: float) -> np.ndarray:
    """Local positions of the paper's 4-marker plate on a segment.

    A 0.10 x 0.04 m rectangle centred at ``0.7 * length_m`` on the segment's
    long axis, in the segment frame (x from the proximal towards the distal
    joint).

    Parameters
    ----------
    length_m : float
        Segment length (m).

    Returns
    -------
    ndarray, shape (4, 2)
        Marker positions in the segment frame (m).

    Examples
    --------
    >>> paper_plate(0.45).round(4).tolist()
    [[0.265, -0.02], [0.365, -0.02], [0.365, 0.02], [0.265, 0.02]]
    """
    half_length, half_width = 0.05, 0.02
    corners = np.array(
        [
            [-half_length, -half_width],
            [half_length, -half_width],
            [half_length, half_width],
            [-half_length, half_width],
        ]
    )
    return corners + np.array([0.7 * length_m, 0.0])


def _frozen_array(values, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
    array = np.array(values, dtype=float)
    if array.ndim != len(shape_tail) + 1 or array.shape[1:] != shape_tail:
        raise ValueError(
            f"{what} must have shape (k, {', '.join(map(str, shape_tail))}), got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ChainModel:
    """A planar n-link chain with one rigid marker plate per segment.

    Parameters
    ----------
    lengths_m : tuple of float, length n
        Segment lengths, proximal to distal (m).
    plates_m : tuple of ndarray, each shape (k_i, 2)
        Local marker positions of segment ``i`` in its own frame (m); x points
        from the proximal joint to the distal one. ``k_i >= 2``.
    segment_names, marker_names : tuple of str, optional
        Names for reports and user data; defaults ``seg1..`` and ``m1..``.
    """

    lengths_m: tuple[float, ...]
    plates_m: tuple[np.ndarray, ...]
    segment_names: tuple[str, ...] = ()
    marker_names: tuple[str, ...] = ()
    kind: str = field(default="chain", init=False)

    def __post_init__(self):
        lengths = tuple(float(x) for x in self.lengths_m)
        if len(lengths) < 1:
            raise ValueError("a chain needs at least one segment")
        if any(not np.isfinite(x) or x <= 0 for x in lengths):
            raise ValueError(f"segment lengths must be positive and finite, got {lengths}")
        if len(self.plates_m) != len(lengths):
            raise ValueError(f"{len(lengths)} segments but {len(self.plates_m)} marker plates")
        plates = tuple(
            _frozen_array(p, (2,), f"plate of segment {i + 1}") for i, p in enumerate(self.plates_m)
        )
        for i, plate in enumerate(plates):
            if len(plate) < 2:
                raise ValueError(f"segment {i + 1} needs at least 2 markers, has {len(plate)}")
        object.__setattr__(self, "lengths_m", lengths)
        object.__setattr__(self, "plates_m", plates)
        names = self.segment_names or tuple(f"seg{i + 1}" for i in range(len(lengths)))
        markers = self.marker_names or tuple(f"m{k + 1}" for k in range(self.n_markers))
        if len(names) != len(lengths):
            raise ValueError(f"{len(names)} segment names for {len(lengths)} segments")
        if len(markers) != self.n_markers:
            raise ValueError(f"{len(markers)} marker names for {self.n_markers} markers")
        if len(set(markers)) != len(markers):
            raise ValueError("marker names must be unique")
        object.__setattr__(self, "segment_names", tuple(names))
        object.__setattr__(self, "marker_names", tuple(markers))

    @property
    def n_links(self) -> int:
        return len(self.lengths_m)

    @property
    def n_markers(self) -> int:
        return sum(len(p) for p in self.plates_m)

    @property
    def n_params(self) -> int:
        return 2 + self.n_links

    @property
    def param_names(self) -> tuple[str, ...]:
        return ("rx", "ry") + tuple(f"phi{i + 1}" for i in range(self.n_links))

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask over parameters: True for angles (rad), False for lengths (m)."""
        return np.array([False, False] + [True] * self.n_links)

    @property
    def noise_frames(self) -> int:
        """Noisy frames in each residual: 1 (the model is exact, the markers noisy)."""
        return 1

    @property
    def marker_segment(self) -> np.ndarray:
        """Segment index (0-based) of each marker, shape (n_markers,)."""
        return np.concatenate([np.full(len(p), i) for i, p in enumerate(self.plates_m)])

    @property
    def markers_local_m(self) -> np.ndarray:
        """All local marker positions stacked in segment order, shape (n_markers, 2) (m)."""
        return np.concatenate(self.plates_m, axis=0)

    def marker_groups(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The rigid marker groups: ``(segment name, marker indices, local positions (m))``."""
        segment = self.marker_segment
        return [
            (name, np.flatnonzero(segment == i), self.plates_m[i])
            for i, name in enumerate(self.segment_names)
        ]


@dataclass(frozen=True, eq=False)
class RotationModel:
    """A segment observed before and after a planar rotation about a CoR.

    Parameters
    ----------
    length_m : float
        Segment length (m).
    plate_m : ndarray, shape (k, 2), or None
        Local marker positions in the segment frame (m), used only to simulate
        and to check a user's data for units; the estimators see markers, not
        this plate. None when they are not known (a user's model file may give
        marker names only).
    marker_names : tuple of str, optional
        Names for reports and user data; default ``m1..``. Required when
        ``plate_m`` is None (they give the number of markers).
    """

    length_m: float = 0.45
    plate_m: np.ndarray | None = field(default_factory=lambda: paper_plate(0.45))
    marker_names: tuple[str, ...] = ()
    kind: str = field(default="rotation", init=False)

    def __post_init__(self):
        if not np.isfinite(self.length_m) or self.length_m <= 0:
            raise ValueError(f"segment length must be positive, got {self.length_m}")
        if self.plate_m is None:
            if not self.marker_names:
                raise ValueError("a rotation with unknown local positions needs marker names")
            n_markers = len(self.marker_names)
        else:
            plate = _frozen_array(self.plate_m, (2,), "rotation plate")
            object.__setattr__(self, "plate_m", plate)
            n_markers = len(plate)
        if n_markers < 2:
            raise ValueError("a rotation needs at least 2 markers")
        markers = tuple(self.marker_names) or tuple(f"m{k + 1}" for k in range(n_markers))
        if len(markers) != n_markers:
            raise ValueError(f"{len(markers)} marker names for {n_markers} markers")
        if len(set(markers)) != len(markers):
            raise ValueError("marker names must be unique")
        object.__setattr__(self, "marker_names", markers)

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)

    @property
    def n_params(self) -> int:
        return 3

    @property
    def param_names(self) -> tuple[str, ...]:
        return ("rx", "ry", "dphi")

    @property
    def angle_mask(self) -> np.ndarray:
        return np.array([False, False, True])

    @property
    def noise_frames(self) -> int:
        """Noisy frames in each residual: 2. The residual ``after - r - R (before - r)``
        is ``e_after - R e_before``, of sd ``sqrt(2) sigma`` for marker noise sd
        ``sigma``; integrating the true local positions out under a flat prior gives
        exactly this likelihood with variance ``2 sigma^2`` per coordinate. So
        sigma-hat and the posterior of the residual sd are divided by ``sqrt(2)`` to
        report ``sigma``, the marker noise (:func:`marker_noise_scale`)."""
        return 2

    def marker_groups(self) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
        """The one rigid group, ``("body", marker indices, local positions (m) or None)``."""
        return [("body", np.arange(self.n_markers), self.plate_m)]


@dataclass(frozen=True, eq=False)
class Rigid3DModel:
    """A 3D marker cluster: its pose ``(R, t)``, or a rotation about a known point.

    The local marker positions come with each observation
    (:class:`~bayesik.observation.Rigid3DObservation`): known ones, or a noisy
    first frame (Serrien et al.'s design). Parameters: the rotation as
    ``R = R_hat exp([w]x)`` about the LS estimate, ``(wx, wy, wz)`` (rad), then
    the translation ``(tx, ty, tz)`` (m) unless ``about_m`` fixes the centre.

    Parameters
    ----------
    n_markers : int
        At least 3 (non-collinear, checked where the fit is made).
    about_m : array, shape (3,), optional
        A known centre of rotation (m); ``observed = p + R (local - p)``.
    marker_names : tuple of str, optional
    local_m : array, shape (n_markers, 3), optional
        Known local marker positions (m), as a model file gives them; None
        where each observation brings its own (a reference frame, Serrien et
        al.'s noisy first frame).
    """

    n_markers: int
    about_m: np.ndarray | None = None
    marker_names: tuple[str, ...] = ()
    local_m: np.ndarray | None = None
    kind: str = field(default="rigid3d", init=False)

    def __post_init__(self):
        if self.n_markers < 3:
            raise ValueError(f"a 3D cluster needs at least 3 markers, got {self.n_markers}")
        if self.about_m is not None:
            about = np.array(self.about_m, dtype=float)
            if about.shape != (3,) or not np.all(np.isfinite(about)):
                raise ValueError(f"about_m must be a finite point (3,), got {self.about_m!r}")
            about.setflags(write=False)
            object.__setattr__(self, "about_m", about)
        names = tuple(self.marker_names) or tuple(f"m{k + 1}" for k in range(self.n_markers))
        if len(names) != self.n_markers or len(set(names)) != len(names):
            raise ValueError(f"{self.n_markers} unique marker names needed, got {names}")
        object.__setattr__(self, "marker_names", names)
        if self.local_m is not None:
            local = np.array(self.local_m, dtype=float)
            if local.shape != (self.n_markers, 3) or not np.all(np.isfinite(local)):
                raise ValueError(
                    f"local_m must be finite, shape ({self.n_markers}, 3), got {local.shape}"
                )
            local.setflags(write=False)
            object.__setattr__(self, "local_m", local)

    @property
    def n_params(self) -> int:
        return 3 if self.about_m is not None else 6

    def marker_groups(self) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
        """The one rigid group, ``("cluster", marker indices, local positions (m) or None)``."""
        return [("cluster", np.arange(self.n_markers), self.local_m)]

    @property
    def param_names(self) -> tuple[str, ...]:
        return ("wx", "wy", "wz", "tx", "ty", "tz")[: self.n_params]

    @property
    def angle_mask(self) -> np.ndarray:
        # the rotation vector's components are not angles on a circle each
        return np.zeros(self.n_params, dtype=bool)

    @property
    def noise_frames(self) -> int:
        """Noisy frames in each residual: 1 with known local positions (``local_m``);
        2 where each observation brings its own, from a measured frame (a reference
        frame), whose noise the residual carries too (as :class:`RotationModel`)."""
        return 1 if self.local_m is not None else 2


def paper_chain(n_links: int) -> ChainModel:
    """The paper's n-link chain (n = 1, 2 or 3): lengths 0.45, 0.35, 0.25 m, 4-marker plates.

    Examples
    --------
    >>> paper_chain(3).param_names
    ('rx', 'ry', 'phi1', 'phi2', 'phi3')
    """
    if n_links not in (1, 2, 3):
        raise ValueError(f"the paper's chains have 1, 2 or 3 links, got {n_links}")
    lengths = PAPER_SEGMENT_LENGTHS_M[:n_links]
    return ChainModel(lengths_m=lengths, plates_m=tuple(paper_plate(x) for x in lengths))


MODEL_NAMES = ("chain1", "chain2", "chain3", "rotation")


def model_by_name(name: str) -> ChainModel | RotationModel:
    """The paper's model called ``name``, one of :data:`MODEL_NAMES`."""
    if name == "rotation":
        return RotationModel()
    if name in MODEL_NAMES:
        return paper_chain(int(name[-1]))
    raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")


def marker_noise_scale(model) -> float:
    """The factor from the residual sd to the marker noise sd ``sigma`` that bayesik
    reports: ``1 / sqrt(model.noise_frames)`` (1 for a chain, ``1 / sqrt(2)`` for a
    rotation, whose residuals carry the noise of both frames)."""
    return 1.0 / np.sqrt(getattr(model, "noise_frames", 1))


def lower_limb():
    """A right lower limb of 12 degrees of freedom, in ISB axes (X forward, Y up, Z right).

    Pelvis free (translations ``XYZ``, rotations ``ZXY``: tilt, obliquity,
    rotation), hip ball (``ZXY``: flexion, adduction, internal rotation;
    Wu et al. 2002), knee hinge (flexion about Z), ankle universal (``ZX``:
    dorsiflexion, inversion); a cluster of 3-4 markers on each segment (m, in
    the segment's frame). Segment lengths are an adult's: thigh and shank 0.40
    m. Signs follow the axes (a knee flexion is a negative ``knee_flexion``
    about Z).

    Examples
    --------
    >>> limb = lower_limb()
    >>> limb.n_params, limb.n_markers, limb.param_names[6:9]
    (12, 14, ('hip_flexion', 'hip_adduction', 'hip_rotation'))
    """
    from bayesik.kinematics.tree import Segment, TreeModel

    pelvis = (
        ("RASI", (0.0, 0.0, 0.12)),
        ("LASI", (0.0, 0.0, -0.12)),
        ("RPSI", (-0.16, 0.03, 0.05)),
        ("LPSI", (-0.16, 0.03, -0.05)),
    )
    thigh = (
        ("THI1", (0.03, -0.12, 0.07)),
        ("THI2", (-0.03, -0.18, 0.075)),
        ("THI3", (0.02, -0.26, 0.07)),
        ("THI4", (-0.01, -0.32, 0.06)),
    )
    shank = (
        ("SHK1", (0.03, -0.10, 0.06)),
        ("SHK2", (-0.03, -0.16, 0.065)),
        ("SHK3", (0.02, -0.24, 0.055)),
    )
    foot = (
        ("HEEL", (-0.05, -0.05, 0.0)),
        ("TOE", (0.15, -0.06, 0.0)),
        ("MT5", (0.12, -0.06, 0.04)),
    )
    pelvis_names = (
        "pelvis_tx",
        "pelvis_ty",
        "pelvis_tz",
        "pelvis_tilt",
        "pelvis_list",
        "pelvis_rotation",
    )
    return TreeModel(
        (
            Segment("pelvis", None, "free", "ZXY", "XYZ", markers=pelvis, coordinates=pelvis_names),
            Segment(
                "thigh",
                "pelvis",
                "ball",
                "ZXY",
                offset_m=(-0.03, -0.08, 0.08),
                markers=thigh,
                coordinates=("hip_flexion", "hip_adduction", "hip_rotation"),
            ),
            Segment(
                "shank",
                "thigh",
                "hinge",
                "Z",
                offset_m=(0.0, -0.40, 0.0),
                markers=shank,
                coordinates=("knee_flexion",),
            ),
            Segment(
                "foot",
                "shank",
                "universal",
                "ZX",
                offset_m=(0.0, -0.40, 0.0),
                markers=foot,
                coordinates=("ankle_dorsiflexion", "ankle_inversion"),
            ),
        ),
        name="lower_limb",
    )
