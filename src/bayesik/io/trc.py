"""Reading OpenSim's TRC marker files.

A TRC file is tab-separated text::

    PathFileType  4  (X/Y/Z)  walk.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  ...
    60.00     60.00       151        41          mm     60.00         ...
    Frame#  Time  R.ASIS  <empty>  <empty>  L.ASIS  <empty>  <empty>  ...
                  X1      Y1       Z1       X2      Y2       Z2       ...
    1       0.000 1234.5  987.6    54.3     ...

An empty cell (or ``NaN``) is a missing coordinate. Real files differ in the
details, and the reader takes them as they come: trailing tabs, a blank line
before the data, names that do not stand above their columns (OpenSim's own
``std_walking5_markers.trc`` puts them two cells apart), spaces and dots in
names, CRLF line endings, ``NumFrames`` and ``NumMarkers`` that disagree with
the data (the rows and the names are trusted). The names of line 4 are
matched to the data's (x, y, z) blocks in order; a name with no data columns
at all is dropped (:attr:`MarkerTable.dropped_labels`), a value in a block
with no name is an error.
"""

from __future__ import annotations

import numpy as np

from bayesik.io.marker_table import LabFileError, MarkerTable, parse_tab_rows
from bayesik.io.text import open_text
from bayesik.units import LENGTH_UNITS

HEADER_LINES = 5
"""Lines before the data: type, keys, values, marker names, coordinate names."""


def _cells(text: str) -> list[str]:
    return [cell.strip() for cell in text.split("\t")]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _header_values(keys_line: str, values_line: str, source: str) -> dict[str, str]:
    """Line 2's keys with line 3's values, keys in lower case."""
    if "\t" not in keys_line:
        raise LabFileError(
            f"{source} line 2: not tab-separated (a TRC file separates its cells by tabs)"
        )
    keys, values = _cells(keys_line), _cells(values_line)
    return {
        key.lower(): (values[k] if k < len(values) else "") for k, key in enumerate(keys) if key
    }


def _units(header: dict[str, str], source: str) -> str:
    if "units" not in header:
        raise LabFileError(f"{source} line 2: no 'Units' key (a TRC header gives Units mm or m)")
    units = header["units"].lower()
    if units not in LENGTH_UNITS:
        raise LabFileError(
            f"{source} line 3: Units {header['units']!r}; a TRC file must be in "
            f"{' or '.join(LENGTH_UNITS)}"
        )
    return units


def _rate(header: dict[str, str], source: str) -> float | None:
    text = header.get("datarate", "")
    if not text:
        return None
    try:
        rate = float(text)
    except ValueError:
        rate = float("nan")
    if not rate > 0 or not np.isfinite(rate):
        raise LabFileError(f"{source} line 3: DataRate {text!r} is not a positive number")
    return rate


def _labels(names_line: str, source: str) -> list[str]:
    """Marker names of line 4, in order: its non-empty cells after ``Frame#`` and ``Time``."""
    cells = _cells(names_line)
    if len(cells) < 2 or not cells[0].lower().startswith("frame") or cells[1].lower() != "time":
        raise LabFileError(
            f"{source} line 4: expected 'Frame#', 'Time' and the marker names, "
            f"found {names_line[:40].strip()!r}"
        )
    labels = [cell for cell in cells[2:] if cell]
    if not labels:
        raise LabFileError(f"{source} line 4: no marker names after 'Frame#' and 'Time'")
    seen: dict[str, int] = {}
    for k, label in enumerate(labels):
        if label in seen:
            raise LabFileError(
                f"{source} line 4: marker {label!r} is named twice (markers {seen[label] + 1} "
                f"and {k + 1})"
            )
        seen[label] = k
    return labels


def _read_rows(numbered, labels, column_names, source: str, block_rows: int):
    """The rows after line 4, as numbers, in blocks: values, their line numbers, the widest row."""

    def describe_extra(j):
        return f"beyond the {len(labels)} names of line 4 (a data block without a name)"

    blocks, number_blocks, max_cells = [], [], 0
    rows: list[str] = []
    numbers: list[int] = []

    def convert(rows, numbers) -> int:
        values, widest = parse_tab_rows(
            rows, numbers, column_names, source, pad=True, describe_extra=describe_extra
        )
        blocks.append(values)
        number_blocks.append(np.array(numbers))
        return widest

    coordinate_line_seen = False
    for number, text in numbered:
        if not text.strip():
            continue
        if not coordinate_line_seen:
            coordinate_line_seen = True
            cells = _cells(text)
            if "X1" in (cell.upper() for cell in cells) or not _is_number(cells[0] or "0"):
                continue  # the X1 Y1 Z1 line
        rows.append(text)
        numbers.append(number)
        if len(rows) == block_rows:
            max_cells = max(max_cells, convert(rows, numbers))
            rows, numbers = [], []
    if rows:
        max_cells = max(max_cells, convert(rows, numbers))
    if not blocks:
        raise LabFileError(f"{source}: a TRC header but no frames")
    return np.concatenate(blocks), np.concatenate(number_blocks), max_cells


def read_trc(path, block_rows: int = 10_000) -> MarkerTable:
    """Read a TRC file into metres.

    Parameters
    ----------
    path : str or path-like
    block_rows : int
        Rows converted at a time (bounds the memory held as text).

    Returns
    -------
    MarkerTable
        ``time_s`` is the Time column (None if it is empty throughout),
        ``rate_hz`` the header's DataRate, ``first_frame`` the first row's
        Frame#.

    Raises
    ------
    InputFileError
        The file cannot be read as UTF-8 text.
    LabFileError
        A malformed file: no ``PathFileType`` line, a header cut short, units
        other than mm or m, a duplicated name, a cell that is not a number, a
        value with no marker name, no frames, or frames without a time in a
        file that has times. The message names the file and the line.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> text = ("PathFileType\\t4\\t(X/Y/Z)\\tx.trc\\nDataRate\\tNumFrames\\tUnits\\n"
    ...         "100\\t1\\tmm\\nFrame#\\tTime\\tA\\t\\t\\nX1\\tY1\\tZ1\\n1\\t0\\t1\\t2\\t3\\n")
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "x.trc"
    >>> _ = path.write_text(text)
    >>> table = read_trc(path)
    >>> table.labels, table.positions_m.tolist(), table.rate_hz
    (('A',), [[[0.001, 0.002, 0.003]]], 100.0)
    """
    source = str(path)
    with open_text(path, newline=None) as handle:
        numbered = enumerate((line.rstrip("\n") for line in handle), start=1)
        head = []
        for number, text in numbered:
            head.append(text)
            if number == HEADER_LINES - 1:
                break
        if not head or not head[0].strip():
            raise LabFileError(f"{source}: the file is empty or starts with a blank line")
        if not head[0].strip().lower().startswith("pathfiletype"):
            raise LabFileError(
                f"{source} line 1: not a TRC file (its first line should start with 'PathFileType')"
            )
        if len(head) < HEADER_LINES - 1:
            raise LabFileError(
                f"{source}: the header ends at line {len(head)}; a TRC header has "
                f"{HEADER_LINES} lines (PathFileType, keys, values, marker names, X1 Y1 Z1 ...)"
            )
        header = _header_values(head[1], head[2], source)
        units = _units(header, source)
        rate_hz = _rate(header, source)
        labels = _labels(head[3], source)
        column_names = ["Frame#", "Time"] + [
            f"{label} {axis}" for label in labels for axis in "XYZ"
        ]

        values, line_numbers, max_cells = _read_rows(
            numbered, labels, column_names, source, block_rows
        )

    time = values[:, 1]
    if np.isnan(time).all():
        time_s = None
    elif np.isnan(time).any():
        line = line_numbers[np.flatnonzero(np.isnan(time))[0]]
        raise LabFileError(f"{source} line {line}: no Time in this frame (other frames have one)")
    else:
        time_s = time.copy()
    frame = values[0, 0]
    first_frame = int(frame) if np.isfinite(frame) else 1

    n_frames = len(values)
    positions = values[:, 2:].reshape(n_frames, len(labels), 3) * LENGTH_UNITS[units]
    positions[np.isnan(positions).any(axis=-1)] = np.nan
    with_columns = max(0, -(-(max_cells - 2) // 3))  # blocks with at least one cell
    if with_columns == 0:
        raise LabFileError(f"{source}: no marker coordinates after the Frame# and Time columns")
    return MarkerTable(
        labels=tuple(labels[:with_columns]),
        positions_m=positions[:, :with_columns],
        time_s=time_s,
        rate_hz=rate_hz,
        units_in=units,
        source=source,
        first_frame=first_frame,
        dropped_labels=tuple(labels[with_columns:]),
    )


def write_trc(path, labels, positions_m, rate_hz: float, units: str = "mm"):
    """Write markers as a TRC file (``read_trc`` and OpenSim read it), atomically.

    ``positions_m`` (n_frames, n_markers, 3) in metres, NaN missing (an empty
    cell); written in ``units`` (``mm`` or ``m``) with 17 significant digits;
    frames numbered from 1, times ``frame / rate_hz``. Returns the path.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "two.trc"
    >>> _ = write_trc(path, ["a", "b"], np.zeros((3, 2, 3)), 100.0)
    >>> read_trc(path).positions_m.shape
    (3, 2, 3)
    """
    from bayesik.io.output import write_text_atomic

    positions = np.asarray(positions_m, dtype=float)
    labels = [str(label) for label in labels]
    if positions.ndim != 3 or positions.shape[1:] != (len(labels), 3):
        raise ValueError(f"positions_m must be (n_frames, {len(labels)}, 3), not {positions.shape}")
    if units not in ("mm", "m") or not rate_hz > 0:
        raise ValueError(f"units 'mm' or 'm' and a positive rate, not {units!r} and {rate_hz!r}")
    if any(not label or "\t" in label for label in labels):
        raise ValueError(f"marker labels must be non-empty and hold no tab: {labels}")
    n, k = positions.shape[:2]
    scale = 1e3 if units == "mm" else 1.0
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{getattr(path, 'name', path)}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"{rate_hz:g}\t{rate_hz:g}\t{n}\t{k}\t{units}\t{rate_hz:g}\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{label}\t\t" for label in labels),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, k + 1)),
        "",
    ]
    for f in range(n):
        cells = ["" if not np.isfinite(v) else f"{v * scale:.17g}" for v in positions[f].ravel()]
        lines.append(f"{f + 1}\t{f / rate_hz:.17g}\t" + "\t".join(cells))
    return write_text_atomic(path, "\n".join(lines) + "\n")
