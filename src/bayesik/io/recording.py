"""A user's recording: a model file and its marker data, read and cross-checked.

Rotation frames pair as follows: one frame (the first, or the one chosen by
``reference_frame``) is the "before" frame, and every other frame is an
"after" frame estimated against it, so ``n`` frames give ``n - 1`` rotations.
A 3D cluster whose model file gives its markers' local positions has a pose
in every frame; one whose file lists only their names is posed relative to
its reference frame, as a rotation is.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np

from bayesik.io.checks import check_rotation_reference, check_units
from bayesik.io.errors import ModelFileError, ReferenceFrameError, UnitsError
from bayesik.io.mapping import lab_data, planar_data
from bayesik.io.marker_table import MARKER_TABLE_SUFFIXES as LAB_FORMATS
from bayesik.io.marker_table import read_marker_table
from bayesik.io.markers import MarkerData, read_markers
from bayesik.io.model_file import ModelFile, read_model
from bayesik.observation import ChainObservation, Rigid3DObservation, RotationObservation


@dataclass(frozen=True, eq=False)
class Recording:
    """A validated model and its data, ready to be fitted.

    Parameters
    ----------
    model_file : ModelFile
    data : MarkerData
    units : str
        Unit the data file was read in (``m``, ``mm``; ``file`` for a TRC or C3D,
        which states its own).
    reference_frame : int or None
        The rotation's "before" frame (a 3D cluster's, where the model file
        gives no local positions); None for a chain.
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
        """The :class:`~bayesik.models.ChainModel`, :class:`~bayesik.models.RotationModel`
        or :class:`~bayesik.models.Rigid3DModel`."""
        return self.model_file.model

    @property
    def n_frames(self) -> int:
        return self.data.n_frames

    def fit_frames(self) -> np.ndarray:
        """Frames that get estimates: all, except a rotation's reference frame."""
        frames = np.arange(self.n_frames)
        if self.reference_frame is not None:
            frames = frames[frames != self.reference_frame]
        return frames

    def observation(self, frames) -> ChainObservation | RotationObservation | Rigid3DObservation:
        """The observation of frames ``frames`` (index array).

        For a rotation (and a 3D cluster without local positions), frame ``f``
        is paired with the reference frame, which must not be among ``frames``;
        a marker missing there is missing in every frame.
        """
        markers = self.data.markers_m[frames]
        if self.model.kind == "chain":
            return ChainObservation(self.model, markers)
        if self.model.kind == "rigid3d" and self.model.local_m is not None:
            return Rigid3DObservation(self.model, self.model.local_m, markers)
        before = self.data.markers_m[self.reference_frame]
        if self.model.kind == "rotation":
            return RotationObservation(self.model, np.broadcast_to(before, markers.shape), markers)
        unseen = ~np.all(np.isfinite(before), axis=-1)
        markers = np.where(unseen[:, None], np.nan, markers)
        return Rigid3DObservation(self.model, np.where(unseen[:, None], 0.0, before), markers)


def read_recording_markers(
    model_file: ModelFile, data_path, units: str | None = None
) -> MarkerData:
    """The marker data of ``data_path`` for ``model_file``: a CSV of planar coordinates
    (3D for a 3D cluster), or a TRC or C3D file of labelled 3D trajectories,
    projected on a planar model's plane.

    ``units`` is the CSV's (default ``"m"``); a TRC or C3D file states its own,
    and a ``units`` that contradicts it is refused.
    """
    suffix = pathlib.Path(data_path).suffix.lower()
    if suffix not in LAB_FORMATS:
        return read_markers(
            data_path, model_file.model, units or "m", model_source=model_file.source
        )
    if model_file.model.kind == "rigid3d":
        table = _marker_table(data_path, units)
        return lab_data(table, model_file.model, model_file.source)
    if model_file.plane is None:
        raise ModelFileError(
            f"{model_file.source}: {data_path} holds 3D trajectories and the model is planar: "
            'say which lab axes span its plane, e.g. plane = ["X", "Y"] (first: the model\'s '
            "x; a leading - flips an axis)"
        )
    table = _marker_table(data_path, units)
    return planar_data(table, model_file.model, model_file.plane, model_file.source)


def _marker_table(data_path, units: str | None):
    """A TRC or C3D file's table; ``units``, if given, must be the file's own."""
    table = read_marker_table(data_path)
    if units is not None and units != table.units_in:
        raise UnitsError(
            f"{data_path}: the file is in {table.units_in}, not {units}; its own units are used",
            argument="units",
        )
    return table


def load_recording(
    model_path, data_path, units: str | None = None, reference_frame: int | None = None
) -> Recording:
    """Read and cross-check a model file and its marker file (CSV, TRC or C3D).

    Parameters
    ----------
    model_path, data_path : str or path-like
    units : ``"m"`` or ``"mm"``, optional
        Unit of a CSV's coordinates (default m); a TRC or C3D file states its own.
    reference_frame : int, optional
        Rotation (or 3D cluster without local positions) only: the "before"
        frame (default 0, the first data row).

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
    data = read_recording_markers(model_file, data_path, units)
    units = units or ("m" if pathlib.Path(data_path).suffix.lower() not in LAB_FORMATS else "file")
    ratio = check_units(model, data, units, model_file.source)
    relative = model.kind == "rotation" or (model.kind == "rigid3d" and model.local_m is None)
    if relative:
        reference_frame = 0 if reference_frame is None else reference_frame
        check_rotation_reference(data, reference_frame)
    elif reference_frame is not None:
        what = (
            "a 3D cluster with its markers' local positions: every frame has its own pose"
            if model.kind == "rigid3d"
            else "a chain"
        )
        raise ReferenceFrameError(
            f"{model_file.source} is {what}; a reference frame applies to rotations (and to "
            "clusters whose markers are listed without positions) only",
            argument="reference_frame",
        )
    return Recording(model_file, data, units, reference_frame, ratio)
