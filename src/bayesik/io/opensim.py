"""OpenSim Storage files (``.mot``, ``.sto``): writing them, and reading them back.

A Storage file is a header ended by ``endheader``, then a tab-separated row
of column labels starting with ``time``, then one row of numbers per time::

    Coordinates
    version=1
    nRows=151
    nColumns=11
    inDegrees=yes
    endheader
    time    pelvis_tilt  ...      (tab-separated)
    0.0     10.33        ...

OpenSim 4 writes this header; older files (SIMM's) have a first line, some
``key=value`` lines and free text (``datacolumns 165``, ``range 0.4 1.6``)
before ``endheader``, and no ``inDegrees`` (their angles are in degrees).
"""

from __future__ import annotations

import numpy as np

from bayesik.io.marker_table import LabFileError, parse_tab_rows
from bayesik.io.output import write_text_atomic
from bayesik.io.text import open_text


def _format(value: float) -> str:
    """The shortest text that reads back as the same double; ``nan`` for NaN."""
    return repr(value)


def write_storage(path, columns: dict[str, np.ndarray], name: str, in_degrees: bool, header=None):
    """Write columns as an OpenSim 4 Storage file (``.mot``/``.sto``), atomically.

    Parameters
    ----------
    path : str or path-like
    columns : dict of str to ndarray, each shape (n_rows,)
        Column label to values, in file order; the first must be ``"time"``
        (s). Values are written exactly (the shortest decimal that reads back
        as the same double), NaN as ``nan``.
    name : str
        The first line (OpenSim's name of the table, e.g. ``"Coordinates"``).
    in_degrees : bool
        Written as ``inDegrees=yes`` or ``no``: whether the angles are in
        degrees (OpenSim's IK writes degrees; bayesik works in radians, so
        convert before writing ``True``).
    header : dict of str to str, optional
        More ``key=value`` lines for the header (OpenSim reads and keeps them).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        No columns, a first column other than ``time``, columns of different
        lengths or not one-dimensional, or a label or name that would break
        the format (white space in a label, which OpenSim's ``Storage``
        splits labels on; a line break, ``=`` or ``endheader`` as the name).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "q.mot"
    >>> _ = write_storage(path, {"time": np.array([0.0, 0.01]),
    ...                          "knee": np.array([0.5, np.nan])}, "Coordinates", False)
    >>> path.read_text().splitlines()  # doctest: +NORMALIZE_WHITESPACE
    ['Coordinates', 'version=1', 'nRows=2', 'nColumns=2', 'inDegrees=no', 'endheader',
     'time\\tknee', '0.0\\t0.5', '0.01\\tnan']
    """
    labels = list(columns)
    if not labels or labels[0] != "time":
        raise ValueError(f"the first column must be 'time', not {labels[:1]}")
    arrays = [np.asarray(columns[label], dtype=float) for label in labels]
    n_rows = arrays[0].shape[0] if arrays[0].ndim == 1 else -1
    for label, array in zip(labels, arrays, strict=True):
        if array.shape != (n_rows,):
            raise ValueError(
                f"column {label!r} has shape {array.shape}; every column must be 1-D like 'time'"
            )
        if not label or label != "".join(label.split()):
            raise ValueError(
                f"column label {label!r} is empty or holds white space "
                "(OpenSim's Storage splits labels on it)"
            )
    if (
        not name.strip()
        or any(c in name for c in "\r\n")
        or "=" in name
        or name.strip().lower() == "endheader"
    ):
        raise ValueError(f"name {name!r} cannot be a Storage file's first line")
    extra = [f"{key}={value}" for key, value in (header or {}).items()]
    for line in extra:
        key = line.split("=", 1)[0]
        if not key or key != "".join(key.split()) or any(c in line for c in "\r\n"):
            raise ValueError(f"header line {line!r} is not a key=value line")
    header = [
        name,
        "version=1",
        f"nRows={n_rows}",
        f"nColumns={len(labels)}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        *extra,
        "endheader",
        "\t".join(labels),
    ]
    table = np.column_stack(arrays).tolist() if n_rows else []
    body = ["\t".join(map(_format, row)) for row in table]
    return write_text_atomic(path, "\n".join(header + body) + "\n")


def _split(text: str, tabbed: bool) -> str:
    """A row as tab-separated cells (a file without tabs is split on white space)."""
    return text if tabbed else "\t".join(text.split())


def read_storage(path, block_rows: int = 10_000):
    """Read an OpenSim Storage file (``.mot``/``.sto``), OpenSim 4's or the older SIMM form.

    Parameters
    ----------
    path : str or path-like
    block_rows : int
        Rows converted at a time.

    Returns
    -------
    header : dict of str to str
        ``"name"``: the first line (when it is not ``key=value``); then every
        ``key=value`` line before ``endheader`` (``version``, ``nRows``,
        ``nColumns``, ``inDegrees``, ...), keys and values stripped.
    table : pandas.DataFrame, shape (n_rows, n_columns)
        The columns under their labels, ``time`` first; values as written
        (degrees where the header says so); NaN for an empty cell or ``nan``.
        Labels may repeat: older ground-reaction files name each force
        plate's columns alike (``ground_force_vx`` twice).
        Its row count is that of the rows found (``nRows`` is not trusted).

    Raises
    ------
    InputFileError
        The file cannot be read as UTF-8 text.
    LabFileError
        No ``endheader``, no column labels, a first column other than
        ``time``, an empty label, ``nColumns`` disagreeing with the
        labels, a row of another length, or a cell that is not a number.
    """
    import pandas as pd

    source = str(path)
    header: dict[str, str] = {}
    with open_text(path, newline=None) as handle:
        numbered = enumerate((line.rstrip("\n") for line in handle), start=1)
        for number, text in numbered:
            stripped = text.strip()
            if stripped.lower() == "endheader":
                break
            if "=" in stripped:
                key, value = stripped.split("=", 1)
                header[key.strip()] = value.strip()
            elif number == 1 and stripped:
                header["name"] = stripped
        else:
            raise LabFileError(
                f"{source}: no 'endheader' line (not an OpenSim Storage .mot/.sto file)"
            )
        labels_line = next(((n, t) for n, t in numbered if t.strip()), None)
        if labels_line is None:
            raise LabFileError(f"{source}: no column labels after 'endheader'")
        labels_number, labels_text = labels_line
        tabbed = "\t" in labels_text
        labels = [label.strip() for label in _split(labels_text, tabbed).split("\t")]
        while labels and not labels[-1]:
            labels.pop()  # a trailing tab
        if not labels or labels[0].lower() != "time":
            raise LabFileError(
                f"{source} line {labels_number}: the first column is "
                f"{(labels or [''])[0]!r}; a Storage file's first column is 'time'"
            )
        if "" in labels:
            raise LabFileError(
                f"{source} line {labels_number}: column {labels.index('') + 1} has no label"
            )
        declared = header.get("nColumns")
        if declared is not None and declared != str(len(labels)):
            raise LabFileError(
                f"{source} line {labels_number}: {len(labels)} column labels, "
                f"but the header says nColumns={declared}"
            )

        blocks, rows, numbers = [], [], []
        for number, text in numbered:
            if not text.strip():
                continue
            rows.append(_split(text, tabbed))
            numbers.append(number)
            if len(rows) == block_rows:
                blocks.append(parse_tab_rows(rows, numbers, labels, source, pad=False)[0])
                rows, numbers = [], []
        if rows:
            blocks.append(parse_tab_rows(rows, numbers, labels, source, pad=False)[0])
    values = np.concatenate(blocks) if blocks else np.empty((0, len(labels)))
    return header, pd.DataFrame(values, columns=labels)
