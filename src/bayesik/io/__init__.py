"""Users' files in, results out.

=====================  ======================================================
module                 what it holds
=====================  ======================================================
:mod:`.errors`         :class:`BadInput` and one subclass per kind of problem
:mod:`.text`           opening a text file, its failures handled once
:mod:`.model_file`     the model file (TOML): a chain or a rotation
:mod:`.markers`        the marker file (CSV)
:mod:`.checks`         the data against the model: units, the reference frame
:mod:`.marker_table`   a lab file's labelled 3D trajectories: :class:`MarkerTable`
:mod:`.trc`, :mod:`.c3d`  reading TRC (OpenSim's) and C3D (through ezc3d) files
:mod:`.mapping`        a file's labels matched to a model's markers, on its plane
:mod:`.recording`      a model and its data, cross-checked: :class:`Recording`
:mod:`.opensim`        OpenSim Storage files (``.mot``, ``.sto``) written and read
:mod:`.output`         atomic writes, output folders, figures
:mod:`.tables`         tidy tables as CSV and Markdown
=====================  ======================================================

Every problem a user's input can cause raises a subclass of
:class:`BadInput` with a one-line message.
"""

from bayesik.io.checks import check_rotation_reference, check_units, marker_spacing_ratio
from bayesik.io.errors import (
    BadInput,
    ColumnCountError,
    ColumnNameError,
    EmptyFileError,
    InfiniteValueError,
    InputFileError,
    LabFileError,
    ModelFileError,
    NonNumericError,
    OutputFolderError,
    ReferenceFrameError,
    UnidentifiableRotationError,
    UnitsError,
    UnknownMarkerError,
)
from bayesik.io.mapping import match_labels, planar_data
from bayesik.io.marker_table import MarkerTable, read_marker_table
from bayesik.io.markers import MISSING_TOKENS, MarkerData, read_markers
from bayesik.io.model_file import COINCIDENT_M, ModelFile, NamedCoordinate, Plane, read_model
from bayesik.io.recording import Recording, load_recording

__all__ = [
    "COINCIDENT_M",
    "MISSING_TOKENS",
    "BadInput",
    "ColumnCountError",
    "ColumnNameError",
    "EmptyFileError",
    "InfiniteValueError",
    "InputFileError",
    "LabFileError",
    "MarkerData",
    "MarkerTable",
    "ModelFile",
    "ModelFileError",
    "NamedCoordinate",
    "NonNumericError",
    "OutputFolderError",
    "Plane",
    "Recording",
    "ReferenceFrameError",
    "UnidentifiableRotationError",
    "UnitsError",
    "UnknownMarkerError",
    "check_rotation_reference",
    "check_units",
    "load_recording",
    "marker_spacing_ratio",
    "match_labels",
    "planar_data",
    "read_marker_table",
    "read_markers",
    "read_model",
]
