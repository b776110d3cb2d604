"""A user's recording: a model file and its marker data, read and cross-checked.

Rotation frames pair as follows: one frame (the first, or the one chosen by
``reference_frame``) is the "before" frame, and every other frame is an
"after" frame estimated against it, so ``n`` frames give ``n - 1`` rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.io.checks import check_rotation_reference, check_units
from bayesik.io.errors import ReferenceFrameError
from bayesik.io.markers import MarkerData, read_markers
from bayesik.io.model_file import ModelFile, read_model
from bayesik.observation import ChainObservation, RotationObservation


@dataclass(frozen=True, eq=False)
class Recording:
    """A validated model and its data, ready to be fitted.

    Parameters
    ----------
    model_file : ModelFile
    data : MarkerData
    units : str
        Unit the data file was read in.
    reference_frame : int or None
        The rotation's "before" frame; None for a chain.
    spacing_ratio : float
        Measured / modelled marker spacing (NaN if not checkable).
    """

    model_file: ModelFile
    data: MarkerData
    units: str
    reference_frame: int | None
    spacing_ratio: float

    @property
    def model(self):
        """The :class:`~bayesik.models.ChainModel` or :class:`~bayesik.models.RotationModel`."""
        return self.model_file.model

    @property
    def n_frames(self) -> int:
        return self.data.n_frames

    def fit_frames(self) -> np.ndarray:
        """Frames that get estimates: all, except a rotation's reference frame."""
        frames = np.arange(self.n_frames)
        if self.model.kind == "rotation":
            frames = frames[frames != self.reference_frame]
        return frames

    def observation(self, frames) -> ChainObservation | RotationObservation:
        """The observation of frames ``frames`` (index array).

        For a rotation, frame ``f`` is paired with the reference frame; the
        reference frame itself must not be among ``frames``.
        """
        markers = self.data.markers_m[frames]
        if self.model.kind == "chain":
            return ChainObservation(self.model, markers)
        before = np.broadcast_to(self.data.markers_m[self.reference_frame], markers.shape)
        return RotationObservation(self.model, before, markers)


def load_recording(
    model_path, data_path, units: str = "m", reference_frame: int | None = None
) -> Recording:
    """Read and cross-check a model file and its marker CSV file.

    Parameters
    ----------
    model_path, data_path : str or path-like
    units : ``"m"`` or ``"mm"``
        Unit of the data's coordinates.
    reference_frame : int, optional
        Rotation only: the "before" frame (default 0, the first data row).

    Returns
    -------
    Recording

    Raises
    ------
    BadInput
        One of its subclasses, with a one-line message.
    """
    model_file = read_model(model_path)
    model = model_file.model
    data = read_markers(data_path, model, units, model_source=model_file.source)
    ratio = check_units(model, data, units, model_file.source)
    if model.kind == "rotation":
        reference_frame = 0 if reference_frame is None else reference_frame
        check_rotation_reference(data, reference_frame)
    elif reference_frame is not None:
        raise ReferenceFrameError(
            f"{model_file.source} is a chain: a reference frame applies to rotations only",
            argument="reference_frame",
        )
    return Recording(model_file, data, units, reference_frame, ratio)
