"""What a laboratory has: noisy markers and the model's known geometry.

An estimator receives an observation and nothing else. There is deliberately
no common base class with :class:`bayesik.truth.Truth`: no code can inherit its
way from an observation to the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.models import ChainModel, Rigid3DModel, RotationModel


def _frozen_markers(markers, n_markers: int, what: str, dim: int = 2) -> np.ndarray:
    array = np.array(markers, dtype=float)
    if array.ndim == 2:
        array = array[None]
    if array.ndim != 3 or array.shape[1:] != (n_markers, dim):
        raise ValueError(f"{what} must have shape (n_poses, {n_markers}, {dim}), got {array.shape}")
    if np.any(np.isinf(array)):
        raise ValueError(f"{what} contains inf")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ChainObservation:
    """Noisy marker positions of a chain, one row per pose.

    Parameters
    ----------
    model : ChainModel
        Known geometry (segment lengths, local marker positions).
    markers_m : ndarray, shape (n_poses, n_markers, 2)
        Measured global marker positions (m). NaN marks a missing marker.
    """

    model: ChainModel
    markers_m: np.ndarray

    def __post_init__(self):
        markers = _frozen_markers(self.markers_m, self.model.n_markers, "markers_m")
        object.__setattr__(self, "markers_m", markers)

    @property
    def n_poses(self) -> int:
        return self.markers_m.shape[0]

    def subset(self, index) -> ChainObservation:
        """The observation restricted to poses ``index`` (a slice or index array)."""
        return ChainObservation(self.model, self.markers_m[index])


@dataclass(frozen=True, eq=False)
class RotationObservation:
    """Noisy marker positions of a segment before and after a rotation.

    Parameters
    ----------
    model : RotationModel
        Used only for the number of markers; the local plate is not known to
        the estimators.
    markers_before_m, markers_after_m : ndarray, shape (n_poses, n_markers, 2)
        Measured marker positions in the two frames (m).
    """

    model: RotationModel
    markers_before_m: np.ndarray
    markers_after_m: np.ndarray

    def __post_init__(self):
        k = self.model.n_markers
        before = _frozen_markers(self.markers_before_m, k, "markers_before_m")
        after = _frozen_markers(self.markers_after_m, k, "markers_after_m")
        if before.shape != after.shape:
            raise ValueError(f"frames differ in shape: {before.shape} vs {after.shape}")
        object.__setattr__(self, "markers_before_m", before)
        object.__setattr__(self, "markers_after_m", after)

    @property
    def n_poses(self) -> int:
        return self.markers_before_m.shape[0]

    def subset(self, index) -> RotationObservation:
        """The observation restricted to poses ``index`` (a slice or index array)."""
        return RotationObservation(
            self.model, self.markers_before_m[index], self.markers_after_m[index]
        )


@dataclass(frozen=True, eq=False)
class Rigid3DObservation:
    """Noisy 3D markers of a cluster and its local marker positions, per pose.

    Parameters
    ----------
    model : Rigid3DModel
    local_m : ndarray, shape (n_markers, 3) or (n_poses, n_markers, 3)
        The markers in the cluster's frame (m): known, or a first frame
        measured (then noisy too; Serrien et al. take it as exact).
    markers_m : ndarray, shape (n_poses, n_markers, 3)
        The markers measured (m); NaN marks a missing marker.
    """

    model: Rigid3DModel
    local_m: np.ndarray
    markers_m: np.ndarray

    def __post_init__(self):
        k = self.model.n_markers
        markers = _frozen_markers(self.markers_m, k, "markers_m", dim=3)
        local = np.array(self.local_m, dtype=float)
        if local.ndim == 2:
            local = np.broadcast_to(local, markers.shape).copy()
        if local.shape != markers.shape or not np.all(np.isfinite(local)):
            raise ValueError(
                f"local_m must be finite, shape ({k}, 3) or {markers.shape}, got {local.shape}"
            )
        local.setflags(write=False)
        object.__setattr__(self, "markers_m", markers)
        object.__setattr__(self, "local_m", local)

    @property
    def n_poses(self) -> int:
        return self.markers_m.shape[0]

    def subset(self, index) -> Rigid3DObservation:
        """The observation restricted to poses ``index`` (a slice or index array)."""
        return Rigid3DObservation(self.model, self.local_m[index], self.markers_m[index])


Observation = ChainObservation | RotationObservation | Rigid3DObservation
