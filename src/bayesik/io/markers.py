"""Reading a user's marker data (a CSV file), refusing bad input in one line.

One row per frame, columns ``<marker>_x,<marker>_y`` for every marker of the
model (and ``<marker>_z`` for a 3D cluster; any order) and an optional
``time``. An empty cell, ``nan`` or ``NA`` marks a missing coordinate; a marker
with any coordinate missing is missing in that frame.
"""

from __future__ import annotations

import csv
import difflib
import re
from dataclasses import dataclass

import numpy as np

from bayesik.io.errors import (
    BadInput,
    ColumnCountError,
    ColumnNameError,
    EmptyFileError,
    InfiniteValueError,
    NonNumericError,
    UnknownMarkerError,
    refuse_far_positions,
)
from bayesik.io.text import open_text
from bayesik.units import LENGTH_UNITS

MISSING_TOKENS = frozenset({"", "nan", "na"})
"""Cell contents (case-insensitive, stripped) that mean "missing"."""


@dataclass(frozen=True, eq=False)
class MarkerData:
    """Marker coordinates of a recording, in the model's plane and marker order (SI units).

    Parameters
    ----------
    markers_m : ndarray, shape (n_frames, n_markers, 2) or (..., 3)
        Positions (m) in the model's marker order, in its plane (3D for a 3D
        cluster); NaN where missing (every coordinate, whenever one is missing).
    time : ndarray, shape (n_frames,), or None
        Time of each frame (s for a lab file; a CSV's ``time`` column as given).
    source : str
    rate_hz : float or None
        The file's frame rate, when it states one.
    file_labels : tuple of str
        The file's label of each model marker (a lab file's may carry a prefix).
    ignored_labels : tuple of str
        The file's labels that no model marker reads.
    out_of_plane_m : ndarray, shape (n_frames, n_markers), or None
        For a 3D file read into a planar model: each marker's coordinate along
        the axis the plane leaves out, less its median over the recording (m).
    """

    markers_m: np.ndarray
    time: np.ndarray | None
    source: str
    rate_hz: float | None = None
    file_labels: tuple = ()
    ignored_labels: tuple = ()
    out_of_plane_m: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return self.markers_m.shape[0]

    @property
    def present(self) -> np.ndarray:
        """True where a marker was measured, shape (n_frames, n_markers)."""
        return np.all(np.isfinite(self.markers_m), axis=-1)


def axes_of(model) -> str:
    """The coordinates a model's markers have: ``xy``, or ``xyz`` for a 3D cluster."""
    return "xyz" if model.kind == "rigid3d" else "xy"


def _column_map(header: list[str], model, source: str, model_source: str):
    """Column index of ``time`` (or None) and of each marker's coordinates, (M, 2 or 3)."""
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        separator = next(sep for sep in ";\t|" if sep in header[0])
        raise ColumnNameError(
            f"{source}: the header is one column split by {separator!r}; "
            "bayesik reads comma-separated values"
        )
    axes = axes_of(model)
    time_column = None
    seen: dict[str, int] = {}
    found: dict[str, dict[str, int]] = {}
    for index, raw in enumerate(header):
        name = raw.strip()
        if name.lower() in seen:  # thigh1_x beside thigh1_X would mean one coordinate twice
            other = header[seen[name.lower()]].strip()
            if other == name:
                raise ColumnNameError(f"{source}: column {name!r} appears twice")
            raise ColumnNameError(
                f"{source}: columns {other!r} and {name!r} differ only in case: which is it?"
            )
        seen[name.lower()] = index
        if name.lower() == "time":
            time_column = index
            continue
        match = re.fullmatch(rf"(.+)_([{axes}{axes.upper()}])", name)
        if not match:
            raise ColumnNameError(
                f"{source}: column {index + 1} {name!r} is neither 'time' nor "
                + " / ".join(f"'<marker>_{a}'" for a in axes)
            )
        marker, axis = match.group(1), match.group(2).lower()
        if marker not in model.marker_names:
            close = difflib.get_close_matches(marker, model.marker_names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UnknownMarkerError(
                f"{source}: column {name!r} names marker {marker!r}, which {model_source} "
                f"does not have (its markers: {', '.join(model.marker_names)}){hint}"
            )
        found.setdefault(marker, {})[axis] = index
    columns = np.zeros((model.n_markers, len(axes)), dtype=int)
    for k, marker in enumerate(model.marker_names):
        given = found.get(marker, {})
        lacking = [f"{marker}_{a}" for a in axes if a not in given]
        if lacking:
            raise ColumnNameError(
                f"{source}: no column {' or '.join(map(repr, lacking))} for marker {marker!r} "
                "(a marker never seen still needs its columns, left empty)"
            )
        columns[k] = [given[a] for a in axes]
    return time_column, columns


def _parse_block(rows: list[list[str]], line_numbers: list[int], header: list[str], source):
    """Floats of a block of rows, NaN for missing cells; bad cells raise with line and column."""
    cells = np.array(rows, dtype=str)
    tokens = np.char.lower(np.char.strip(cells))
    missing = np.isin(tokens, list(MISSING_TOKENS))
    cells = np.where(missing, "nan", cells)
    try:
        values = cells.astype(float)
    except ValueError:
        values = np.full(cells.shape, np.nan)
        for i, row in enumerate(cells):
            for j, cell in enumerate(row):
                try:
                    values[i, j] = float(cell)
                except ValueError:
                    raise NonNumericError(
                        f"{source} line {line_numbers[i]}, column {header[j].strip()!r}: "
                        f"{rows[i][j].strip()!r} is not a number (leave the cell empty "
                        "for a missing marker)"
                    ) from None
    infinite = np.argwhere(np.isinf(values))
    if len(infinite):
        i, j = infinite[0]
        raise InfiniteValueError(
            f"{source} line {line_numbers[i]}, column {header[j].strip()!r}: "
            f"{rows[i][j].strip()!r} is infinite (leave the cell empty for a missing marker)"
        )
    return values


def read_markers(
    path, model, units: str = "m", block_rows: int = 5000, model_source: str = "the model"
) -> MarkerData:
    """Read a marker CSV file for ``model``, converting coordinates to metres.

    Parameters
    ----------
    path : str or path-like
    model : ChainModel, RotationModel or Rigid3DModel
        Gives the marker names the columns must match (and, for a 3D
        cluster, a ``_z`` column each).
    units : ``"m"`` or ``"mm"``
        Unit of the coordinates in the file.
    block_rows : int
        Rows converted at a time (bounds the memory held as text).
    model_source : str
        How messages name the model (e.g. its file).

    Returns
    -------
    MarkerData

    Raises
    ------
    InputFileError, EmptyFileError, ColumnNameError, UnknownMarkerError,
    ColumnCountError, NonNumericError, InfiniteValueError
    """
    if units not in LENGTH_UNITS:
        raise BadInput(
            f"unknown units {units!r}; choose one of {', '.join(LENGTH_UNITS)}", argument="units"
        )
    source = str(path)
    blocks = []
    with open_text(path) as handle:
        reader = csv.reader(handle)
        try:
            header = next((row for row in reader if any(c.strip() for c in row)), None)
            if header is None:
                raise EmptyFileError(f"{source}: the file is empty (expected a header row)")
            time_column, columns = _column_map(header, model, source, model_source)
            rows, line_numbers = [], []
            for row in reader:
                if not any(cell.strip() for cell in row):
                    continue
                if len(row) != len(header):
                    raise ColumnCountError(
                        f"{source} line {reader.line_num}: {len(row)} cells, "
                        f"but the header has {len(header)} columns"
                    )
                rows.append(row)
                line_numbers.append(reader.line_num)
                if len(rows) == block_rows:
                    blocks.append(_parse_block(rows, line_numbers, header, source))
                    rows, line_numbers = [], []
            if rows:
                blocks.append(_parse_block(rows, line_numbers, header, source))
        except csv.Error as problem:
            raise ColumnCountError(f"{source} line {reader.line_num}: {problem}") from None
    if not blocks:
        raise EmptyFileError(f"{source}: a header but no frames")
    values = np.concatenate(blocks)
    markers = values[:, columns] * LENGTH_UNITS[units]
    refuse_far_positions(markers, model.marker_names, source)
    markers[~np.all(np.isfinite(markers), axis=-1)] = np.nan
    time = None if time_column is None else values[:, time_column]
    return MarkerData(markers, time, source)
