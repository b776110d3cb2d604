"""Marker trajectories as a lab file gives them (TRC, C3D), and their errors.

A :class:`MarkerTable` holds every labelled trajectory of the file under the
file's own labels (a subject prefix such as ``Subject:RKNE`` kept as is), in
metres, NaN where a marker was not seen. Which label is which model marker is
decided elsewhere. :func:`parse_tab_rows` turns tab-separated text rows into
numbers for the text formats (TRC here, OpenSim Storage in :mod:`.opensim`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bayesik.io.errors import BadInput, LabFileError, refuse_far_positions
from bayesik.io.markers import MISSING_TOKENS

MARKER_TABLE_SUFFIXES = (".trc", ".c3d")
"""File name endings :func:`read_marker_table` reads (case-insensitive)."""


@dataclass(frozen=True, eq=False)
class MarkerTable:
    """Marker trajectories of a lab file, in metres.

    Parameters
    ----------
    labels : tuple of str, length n_labels
        The file's labels in file order, stripped of surrounding white space,
        unique; a subject prefix (``Subject:RKNE``) is kept.
    positions_m : ndarray, shape (n_frames, n_labels, 3)
        Positions (m) in the file's coordinate system; NaN where a marker is
        missing (all three coordinates together). Read-only.
    time_s : ndarray, shape (n_frames,), or None
        Time of each frame (s): the file's time column (TRC) or the frame
        numbers over the rate (C3D); None when the file gives neither.
        Read-only.
    rate_hz : float or None
        The frame rate the file states (Hz). It may disagree with ``time_s``
        (a down-sampled file that kept its original rate).
    units_in : ``"mm"`` or ``"m"``
        The unit the file's coordinates were in.
    source : str
        The file, for messages.
    first_frame : int
        The file's number of its first frame (1 when the file gives none).
    dropped_labels : tuple of str
        Labels the file names that are not in the table: in a TRC file, names
        with no data columns; in a C3D file, the points it lists as model
        outputs (``POINT:ANGLES``, ``FORCES``, ``MOMENTS``, ``POWERS``,
        ``SCALARS``, ``REACTIONS``), which are not positions.
    """

    labels: tuple[str, ...]
    positions_m: np.ndarray
    time_s: np.ndarray | None
    rate_hz: float | None
    units_in: str
    source: str
    first_frame: int = 1
    dropped_labels: tuple[str, ...] = field(default=())

    def __post_init__(self):
        positions = np.asarray(self.positions_m, dtype=float)
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise ValueError(f"positions_m must be (n_frames, n_labels, 3), not {positions.shape}")
        if positions.shape[1] != len(self.labels):
            raise ValueError(f"{len(self.labels)} labels for {positions.shape[1]} trajectories")
        refuse_far_positions(positions, self.labels, self.source)
        positions.flags.writeable = False
        object.__setattr__(self, "positions_m", positions)
        object.__setattr__(self, "labels", tuple(self.labels))
        if self.time_s is not None:
            time = np.asarray(self.time_s, dtype=float)
            if time.shape != (positions.shape[0],):
                raise ValueError(f"time_s must be ({positions.shape[0]},), not {time.shape}")
            time.flags.writeable = False
            object.__setattr__(self, "time_s", time)

    @property
    def n_frames(self) -> int:
        return self.positions_m.shape[0]

    @property
    def n_labels(self) -> int:
        return self.positions_m.shape[1]

    @property
    def present(self) -> np.ndarray:
        """True where a marker was seen, shape (n_frames, n_labels)."""
        return ~np.isnan(self.positions_m).any(axis=-1)


def read_marker_table(path) -> MarkerTable:
    """Read a TRC or C3D file, chosen by its extension (case-insensitive).

    Parameters
    ----------
    path : str or path-like
        A ``.trc`` file (:func:`bayesik.io.trc.read_trc`) or a ``.c3d`` file
        (:func:`bayesik.io.c3d.read_c3d`).

    Returns
    -------
    MarkerTable

    Raises
    ------
    BadInput
        Any other extension (marker CSV files are read by
        :func:`bayesik.io.read_markers`).
    InputFileError, LabFileError
        From the reader.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".trc":
        from bayesik.io.trc import read_trc

        return read_trc(path)
    if suffix == ".c3d":
        from bayesik.io.c3d import read_c3d

        return read_c3d(path)
    kind = f"a {suffix!r} file" if suffix else "a file without an extension"
    raise BadInput(
        f"{path}: is {kind}; marker tables are read from "
        f"{' and '.join(MARKER_TABLE_SUFFIXES)} files (marker CSV files are read by read_markers)"
    )


def _fit_width(text: str, number: int, width: int, pad: bool, describe, source: str):
    """``text`` cut or padded to ``width`` tab-separated cells, and its own number of cells.

    Cells past ``width`` may only be empty (trailing tabs); a row with fewer
    cells is padded with empty ones when ``pad``, refused otherwise.
    """
    n_cells = text.count("\t") + 1
    if n_cells == width:
        return text, n_cells
    if n_cells < width and not pad:
        raise LabFileError(
            f"{source} line {number}: {n_cells} cells, but the column labels name {width}"
        )
    body = text.rstrip("\t ")
    n_body = body.count("\t") + 1
    if n_body > width:
        cells = body.split("\t")
        extra = next(j for j in range(width, n_body) if cells[j].strip())
        raise LabFileError(
            f"{source} line {number}: {cells[extra].strip()!r} in cell {extra + 1}, "
            f"{describe(extra)}"
        )
    return body + "\t" * (width - n_body), n_cells


def _empty_to_nan(text: str) -> str:
    """Tab-separated rows (joined by newlines) with every empty cell written ``nan``."""
    if "\t\t" in text:  # (each test is cheaper than a copy)
        text = text.replace("\t\t", "\tnan\t").replace("\t\t", "\tnan\t")
    if "\t\n" in text:
        text = text.replace("\t\n", "\tnan\n")
    if "\n\t" in text:
        text = text.replace("\n\t", "\nnan\t")
    if text.startswith("\t"):
        text = "nan" + text
    if text.endswith("\t"):
        text += "nan"
    return text


def _cell_by_cell(rows: list[str], numbers: list[int], column_names, source: str) -> np.ndarray:
    """The slow path of :func:`parse_tab_rows`: each cell on its own, the bad one named."""
    values = np.empty((len(rows), len(column_names)))
    for i, row in enumerate(rows):
        for j, cell in enumerate(row.split("\t")):
            token = cell.strip()
            if token.lower() in MISSING_TOKENS:
                values[i, j] = np.nan
                continue
            try:
                values[i, j] = float(token)
            except ValueError:
                raise LabFileError(
                    f"{source} line {numbers[i]}, column {j + 1} ({column_names[j]}): "
                    f"{token!r} is not a number (leave the cell empty where a value is missing)"
                ) from None
    return values


def parse_tab_rows(
    rows: list[str],
    numbers: list[int],
    column_names: list[str],
    source: str,
    pad: bool,
    describe_extra=None,
) -> tuple[np.ndarray, int]:
    """Numbers of tab-separated text rows; an empty cell, ``nan`` or ``NA`` is NaN.

    NumPy's C parser reads the block; only when it refuses a cell are the
    cells read one by one, to name the bad one.

    Parameters
    ----------
    rows : list of str
        Lines without their line endings.
    numbers : list of int
        Each row's line number in the file, for messages.
    column_names : list of str, length width
        What each column holds, for messages.
    source : str
    pad : bool
        Pad short rows with empty cells (True) or refuse them (False).
    describe_extra : callable, optional
        ``describe_extra(j)`` says why a value in cell ``j + 1`` past the last
        column is wrong (default: it has no column label).

    Returns
    -------
    values : ndarray, shape (len(rows), width)
    max_cells : int
        The most cells any row had (trailing empty ones included).

    Raises
    ------
    LabFileError
        A cell that is not a number, an infinite value, a value past the last
        column, or (when not ``pad``) a short row; naming the line and column.
    """
    width = len(column_names)
    if describe_extra is None:

        def describe_extra(j):
            return f"past the {width} labelled columns"

    fitted, max_cells = [], 0
    for text, number in zip(rows, numbers, strict=True):
        row, n_cells = _fit_width(text, number, width, pad, describe_extra, source)
        fitted.append(row)
        max_cells = max(max_cells, n_cells)
    try:
        values = np.loadtxt(
            _empty_to_nan("\n".join(fitted)).split("\n"),
            delimiter="\t",
            comments=None,
            ndmin=2,
            dtype=float,
        )
    except ValueError:
        values = _cell_by_cell(fitted, numbers, column_names, source)
    infinite = np.argwhere(np.isinf(values))
    if len(infinite):
        i, j = infinite[0]
        raise LabFileError(
            f"{source} line {numbers[i]}, column {j + 1} ({column_names[j]}): "
            f"{fitted[i].split(chr(9))[j].strip()!r} is infinite"
        )
    return values, max_cells
