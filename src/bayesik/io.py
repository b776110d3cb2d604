"""Reading users' model files and marker data, refusing bad input in one line.

Two inputs describe a recording (schema in the README, "Fitting your own
data"):

- ``MODEL.toml``: a planar chain (ordered segments, each with a name, a length
  and named markers at known local positions) or a two-frame rotation (named
  markers, local positions optional). Lengths and positions are in metres.
- ``DATA.csv``: one row per frame, columns ``<marker>_x,<marker>_y`` for every
  marker of the model (any order) and an optional ``time``. An empty cell,
  ``nan`` or ``NA`` marks a missing coordinate; a marker with either coordinate
  missing is missing in that frame.

Every problem raises a subclass of :class:`BadInput` (a ``ValueError``) whose
message is one line naming the file, and the line, key or column at fault.

Rotation frames pair as follows: one frame (the first, or the one chosen by
``reference_frame``) is the "before" frame, and every other frame is an
"after" frame estimated against it, so ``n`` frames give ``n - 1`` rotations.
"""

from __future__ import annotations

import csv
import difflib
import math
import pathlib
import re
import tomllib
from dataclasses import dataclass, field

import numpy as np

from bayesik.models import ChainModel, RotationModel
from bayesik.observation import ChainObservation, RotationObservation

UNITS = {"m": 1.0, "mm": 1e-3}
"""Accepted ``--units`` for marker data and their factor to metres."""

MISSING_TOKENS = frozenset({"", "nan", "na"})
"""Cell contents (case-insensitive, stripped) that mean "missing"."""

COINCIDENT_M = 1e-6
"""Markers closer than this to their common centroid coincide (m): 1 um, far
below any motion-capture resolution."""

SPACING_TOLERANCE = 1.5
"""Data marker spacing may differ from the model's by at most this factor."""


class BadInput(ValueError):
    """Input that cannot be fitted; the message is one line for the user."""


class InputFileError(BadInput):
    """A file that cannot be read at all (missing, a directory, not UTF-8 text)."""


class ModelFileError(BadInput):
    """``MODEL.toml`` is not valid TOML or does not follow the schema."""


class EmptyFileError(BadInput):
    """``DATA.csv`` has no header or no frames."""


class ColumnNameError(BadInput):
    """Columns that are not ``time``/``<marker>_x``/``<marker>_y``, duplicated or missing."""


class ColumnCountError(BadInput):
    """A row whose number of cells differs from the header's."""


class UnknownMarkerError(BadInput):
    """A column names a marker that the model does not have."""


class NonNumericError(BadInput):
    """A cell that is neither a number nor a missing-value marker."""


class InfiniteValueError(BadInput):
    """A cell that is infinite (or overflows to infinity)."""


class UnitsError(BadInput):
    """Marker spacing in the data does not match the model's (wrong ``--units``?)."""


class UnidentifiableRotationError(BadInput):
    """Markers coincide, so no rotation about them can be identified."""


class ReferenceFrameError(BadInput):
    """The rotation's reference frame does not exist."""


# ---------------------------------------------------------------------------
# MODEL.toml


@dataclass(frozen=True, eq=False)
class ModelFile:
    """What ``MODEL.toml`` describes.

    Parameters
    ----------
    kind : ``"chain"`` or ``"rotation"``
    marker_names : tuple of str
        Marker names in model order (segment by segment for a chain).
    chain : ChainModel or None
        The chain's geometry (m); None for a rotation.
    rotation_positions_m : ndarray, shape (k, 2), or None
        A rotation's local marker positions if the file gives them (m); they
        serve only to check units and coincidence, never the estimators.
    source : str
        The file's path, for messages.
    priors : dict of str to tuple
        The optional ``[priors]`` table in SI units (m, rad), for ``--prior
        custom``: ``name -> ("uniform", low, high)``, ``("normal", mean, sd)``,
        ``("student_t", location, scale, dof)``, and ``"sigma" -> ("range",
        low, high)`` for the noise sd.
    """

    kind: str
    marker_names: tuple[str, ...]
    chain: ChainModel | None
    rotation_positions_m: np.ndarray | None
    source: str
    priors: dict = field(default_factory=dict)

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)

    @property
    def param_names(self) -> tuple[str, ...]:
        model = self.chain if self.chain is not None else RotationModel()
        return model.param_names

    @property
    def angle_mask(self) -> np.ndarray:
        model = self.chain if self.chain is not None else RotationModel()
        return model.angle_mask

    def plates(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Rigid marker groups of known geometry: ``(name, marker indices, local (m))``."""
        if self.chain is not None:
            segment = self.chain.marker_segment
            return [
                (name, np.flatnonzero(segment == i), self.chain.plates_m[i])
                for i, name in enumerate(self.chain.segment_names)
            ]
        if self.rotation_positions_m is not None:
            return [("rotating body", np.arange(self.n_markers), self.rotation_positions_m)]
        return []


def _strip_comment(line: str) -> str:
    """``line`` without a trailing ``# comment`` (``#`` inside quotes kept)."""
    quote = None
    for i, char in enumerate(line):
        if quote:
            if char == quote:
                quote = None
        elif char in "'\"":
            quote = char
        elif char == "#":
            return line[:i]
    return line


def _key_parts(text: str) -> tuple[str, ...]:
    return tuple(part.strip().strip("'\"") for part in text.split("."))


def key_lines(text: str) -> dict[tuple, int]:
    """Line number (1-based) of every table header and key in a TOML text.

    Keys are paths like ``("segments", 1, "length")``; elements of arrays of
    tables are numbered from 0 in file order. It reads the simple TOML a model
    file is written in (headers, dotted keys); a path it cannot place is
    simply absent, and messages then fall back to naming the key.
    """
    lines: dict[tuple, int] = {}
    counts: dict[tuple, int] = {}
    prefix: tuple = ()

    def resolve(parts: tuple[str, ...]) -> tuple:
        path: tuple = ()
        for part in parts:
            path += (part,)
            if path in counts:
                path += (counts[path] - 1,)
        return path

    for number, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).strip()
        if line.startswith("[["):
            parts = _key_parts(line.strip("[] "))
            counts[parts] = counts.get(parts, 0) + 1
            prefix = resolve(parts)
            lines.setdefault(prefix, number)
        elif line.startswith("["):
            prefix = resolve(_key_parts(line.strip("[] ")))
            lines.setdefault(prefix, number)
        elif "=" in line:
            key = line.split("=", 1)[0]
            parts = _key_parts(key)
            for depth in range(1, len(parts) + 1):
                lines.setdefault(prefix + parts[:depth], number)
    return lines


class _ModelReader:
    """Validates a parsed model file, naming the line and key of each problem."""

    def __init__(self, source: str, text: str):
        self.source = source
        self.lines = key_lines(text)

    def fail(self, path: tuple, message: str):
        # the nearest enclosing path with a known line
        for depth in range(len(path), -1, -1):
            if path[:depth] in self.lines:
                raise ModelFileError(f"{self.source} line {self.lines[path[:depth]]}: {message}")
        raise ModelFileError(f"{self.source}: {message}")

    def table(self, value, path: tuple, what: str) -> dict:
        if not isinstance(value, dict):
            self.fail(path, f"{what} must be a table, got {type(value).__name__}")
        return value

    def no_unknown_keys(self, table: dict, allowed: tuple[str, ...], path: tuple, where: str):
        for key in table:
            if key not in allowed:
                self.fail(
                    path + (key,),
                    f"unknown key {key!r} in {where}; expected {', '.join(allowed)}",
                )

    def name(self, value, path: tuple, what: str) -> str:
        if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", value):
            self.fail(
                path,
                f"{what} must be a non-empty name of letters, digits, '_', '.' or '-', "
                f"got {value!r}",
            )
        return value

    def length(self, value, path: tuple, what: str) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or value <= 0
        ):
            self.fail(path, f"{what} must be a positive number of metres, got {value!r}")
        return float(value)

    def position(self, value, path: tuple, what: str) -> tuple[float, float]:
        if (
            not isinstance(value, list)
            or len(value) != 2
            or any(isinstance(x, bool) or not isinstance(x, int | float) for x in value)
            or not all(math.isfinite(x) for x in value)
        ):
            self.fail(path, f"{what} must be [x, y] in metres, got {value!r}")
        return float(value[0]), float(value[1])

    def markers(self, value, path: tuple, where: str, positions_required: bool):
        """Names and positions (None where not given) of a markers entry."""
        if isinstance(value, list) and not positions_required:
            names = [self.name(v, path, f"a marker name in {where}") for v in value]
            return names, None
        if not isinstance(value, dict):
            kind = "a table of name = [x, y]" + ("" if positions_required else " or a list")
            self.fail(path, f"markers of {where} must be {kind}, got {type(value).__name__}")
        names, positions = [], []
        for name, position in value.items():
            names.append(self.name(name, path + (name,), f"marker name in {where}"))
            positions.append(
                self.position(position, path + (name,), f"position of marker {name!r}")
            )
        return names, np.array(positions, dtype=float).reshape(-1, 2)

    def check_distinct_positions(self, names, positions, path: tuple, where: str):
        for b in range(len(names)):
            for a in range(b):
                if np.allclose(positions[a], positions[b], rtol=0, atol=COINCIDENT_M):
                    self.fail(
                        path + (names[b],),
                        f"markers {names[a]!r} and {names[b]!r} of {where} coincide "
                        f"at {positions[b].tolist()}: coincident markers cannot orient it",
                    )


def read_model(path) -> ModelFile:
    """Read and validate ``MODEL.toml``.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ModelFile

    Raises
    ------
    InputFileError, ModelFileError
    """
    source = str(path)
    text = _read_text(path)
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as problem:
        raise ModelFileError(f"{source}: not valid TOML: {problem}") from None
    reader = _ModelReader(source, text)
    kind = document.get("kind")
    if kind not in ("chain", "rotation"):
        reader.fail(("kind",), f'key \'kind\' must be "chain" or "rotation", got {kind!r}')
    if kind == "chain":
        return _read_chain(document, reader)
    return _read_rotation(document, reader)


def _read_chain(document: dict, reader: _ModelReader) -> ModelFile:
    reader.no_unknown_keys(
        document, ("kind", "name", "description", "segments", "priors"), (), "the file"
    )
    segments = document.get("segments")
    if not isinstance(segments, list) or not segments:
        reader.fail(("segments",), "a chain needs [[segments]] tables, proximal to distal")
    names, lengths, plates, marker_names = [], [], [], []
    seen: dict[str, int] = {}
    for index, segment in enumerate(segments):
        path = ("segments", index)
        where = f"segment {index + 1}"
        segment = reader.table(segment, path, where)
        reader.no_unknown_keys(segment, ("name", "length", "markers"), path, where)
        for key in ("name", "length", "markers"):
            if key not in segment:
                reader.fail(path, f"{where} has no key {key!r}")
        name = reader.name(segment["name"], path + ("name",), f"name of {where}")
        if name in names:
            reader.fail(path + ("name",), f"segment name {name!r} is used twice")
        where = f"segment {index + 1} ({name!r})"
        lengths.append(reader.length(segment["length"], path + ("length",), f"length of {where}"))
        plate_names, plate = reader.markers(
            segment["markers"], path + ("markers",), where, positions_required=True
        )
        if len(plate_names) < 2:
            reader.fail(
                path + ("markers",),
                f"{where} needs at least 2 markers to be oriented, has {len(plate_names)}",
            )
        reader.check_distinct_positions(plate_names, plate, path + ("markers",), where)
        for marker in plate_names:
            if marker in seen:
                reader.fail(
                    path + ("markers", marker),
                    f"marker name {marker!r} is used twice (also on segment {seen[marker]})",
                )
            seen[marker] = index + 1
        names.append(name)
        plates.append(plate)
        marker_names.extend(plate_names)
    chain = ChainModel(
        lengths_m=tuple(lengths),
        plates_m=tuple(plates),
        segment_names=tuple(names),
        marker_names=tuple(marker_names),
    )
    priors = _read_priors(document.get("priors", {}), chain.param_names, chain.angle_mask, reader)
    return ModelFile("chain", tuple(marker_names), chain, None, reader.source, priors)


def _read_rotation(document: dict, reader: _ModelReader) -> ModelFile:
    reader.no_unknown_keys(
        document, ("kind", "name", "description", "markers", "priors"), (), "the file"
    )
    if "markers" not in document:
        reader.fail((), "a rotation needs a 'markers' list or table")
    names, positions = reader.markers(
        document["markers"], ("markers",), "the rotation", positions_required=False
    )
    if len(names) < 2:
        reader.fail(("markers",), f"a rotation needs at least 2 markers, has {len(names)}")
    for index, name in enumerate(names):
        if name in names[:index]:
            reader.fail(("markers",), f"marker name {name!r} is used twice")
    if positions is not None:
        reader.check_distinct_positions(names, positions, ("markers",), "the rotating body")
    rotation = RotationModel()
    priors = _read_priors(
        document.get("priors", {}), rotation.param_names, rotation.angle_mask, reader
    )
    return ModelFile("rotation", tuple(names), None, positions, reader.source, priors)


PRIOR_FAMILIES = {"uniform": 2, "normal": 2, "student_t": 3}
UNIT_FACTORS = {"m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180}


def _read_priors(table, param_names, angle_mask, reader: _ModelReader) -> dict:
    """The ``[priors]`` table in SI units; see :class:`ModelFile`."""
    table = reader.table(table, ("priors",), "[priors]")
    priors = {}
    for name, spec in table.items():
        path = ("priors", name)
        if name not in param_names and name != "sigma":
            reader.fail(
                path,
                f"[priors] names {name!r}; the parameters are {', '.join(param_names)} and sigma",
            )
        spec = reader.table(spec, path, f"prior of {name}")
        is_angle = name != "sigma" and bool(angle_mask[list(param_names).index(name)])
        units = ("rad", "deg") if is_angle else ("m", "mm")
        unit = spec.get("unit", units[0])
        if unit not in units:
            reader.fail(
                path, f"unit of the prior of {name} must be {' or '.join(units)}, got {unit!r}"
            )
        families = ("range",) if name == "sigma" else tuple(PRIOR_FAMILIES)
        given = [key for key in spec if key != "unit"]
        if len(given) != 1 or given[0] not in families:
            reader.fail(
                path,
                f"prior of {name} must have exactly one of {', '.join(families)} (and an "
                f"optional unit), got {', '.join(given) or 'none'}",
            )
        family = given[0]
        values = spec[family]
        size = 2 if family == "range" else PRIOR_FAMILIES[family]
        if (
            not isinstance(values, list)
            or len(values) != size
            or any(isinstance(v, bool) or not isinstance(v, int | float) for v in values)
            or not all(math.isfinite(v) for v in values)
        ):
            reader.fail(
                path, f"{family} prior of {name} needs {size} finite numbers, got {values!r}"
            )
        factor = UNIT_FACTORS[unit]
        scaled = [v * factor for v in values[:2]] + list(values[2:])
        if family == "uniform" and not scaled[0] < scaled[1]:
            problem = "low < high"
        elif family == "range" and not 0 < scaled[0] < scaled[1]:
            problem = "0 < low < high"
        elif family in ("normal", "student_t") and not scaled[1] > 0:
            problem = "a positive sd (scale)"
        elif family == "student_t" and not scaled[2] > 0:
            problem = "positive degrees of freedom"
        else:
            problem = ""
        if problem:
            reader.fail(path, f"{family} prior of {name} needs {problem}, got {values!r}")
        priors[name] = (family, *map(float, scaled))
    return priors


# ---------------------------------------------------------------------------
# DATA.csv


@dataclass(frozen=True, eq=False)
class MarkerData:
    """Marker coordinates of a recording, in SI units.

    Parameters
    ----------
    markers_m : ndarray, shape (n_frames, n_markers, 2)
        Positions (m) in the model's marker order; NaN where missing (both
        coordinates, whenever either is missing).
    time : ndarray, shape (n_frames,), or None
        The ``time`` column as given (its unit is the user's), if present.
    source : str
    """

    markers_m: np.ndarray
    time: np.ndarray | None
    source: str

    @property
    def n_frames(self) -> int:
        return self.markers_m.shape[0]

    @property
    def present(self) -> np.ndarray:
        """True where a marker was measured, shape (n_frames, n_markers)."""
        return np.all(np.isfinite(self.markers_m), axis=-1)


def _read_text(path) -> str:
    try:
        return pathlib.Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a directory, expected a file") from None
    except UnicodeDecodeError:
        raise InputFileError(f"{path}: not UTF-8 text") from None
    except OSError as problem:
        raise InputFileError(f"{path}: cannot read ({problem.strerror})") from None


def _column_map(header: list[str], model: ModelFile, source: str):
    """Column index of ``time`` (or None) and of each marker's x and y, shape (M, 2)."""
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        separator = next(sep for sep in ";\t|" if sep in header[0])
        raise ColumnNameError(
            f"{source}: the header is one column split by {separator!r}; "
            "bayesik reads comma-separated values"
        )
    time_column = None
    seen: dict[str, int] = {}
    found: dict[str, dict[str, int]] = {}
    for index, raw in enumerate(header):
        name = raw.strip()
        if name in seen:
            raise ColumnNameError(f"{source}: column {name!r} appears twice")
        seen[name] = index
        if name.lower() == "time":
            time_column = index
            continue
        match = re.fullmatch(r"(.+)_([xyXY])", name)
        if not match:
            raise ColumnNameError(
                f"{source}: column {index + 1} {name!r} is neither 'time' nor "
                "'<marker>_x' / '<marker>_y'"
            )
        marker, axis = match.group(1), match.group(2).lower()
        if marker not in model.marker_names:
            close = difflib.get_close_matches(marker, model.marker_names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UnknownMarkerError(
                f"{source}: column {name!r} names marker {marker!r}, which {model.source} "
                f"does not have (its markers: {', '.join(model.marker_names)}){hint}"
            )
        found.setdefault(marker, {})[axis] = index
    columns = np.zeros((model.n_markers, 2), dtype=int)
    for k, marker in enumerate(model.marker_names):
        axes = found.get(marker, {})
        lacking = [f"{marker}_{a}" for a in "xy" if a not in axes]
        if lacking:
            raise ColumnNameError(
                f"{source}: no column {' or '.join(map(repr, lacking))} for marker {marker!r} "
                "(a marker never seen still needs its columns, left empty)"
            )
        columns[k] = axes["x"], axes["y"]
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


def read_markers(path, model: ModelFile, units: str = "m", block_rows: int = 5000) -> MarkerData:
    """Read ``DATA.csv`` for ``model``, converting coordinates to metres.

    Parameters
    ----------
    path : str or path-like
    model : ModelFile
    units : ``"m"`` or ``"mm"``
        Unit of the coordinates in the file.
    block_rows : int
        Rows converted at a time (bounds the memory held as text).

    Returns
    -------
    MarkerData

    Raises
    ------
    InputFileError, EmptyFileError, ColumnNameError, UnknownMarkerError,
    ColumnCountError, NonNumericError, InfiniteValueError
    """
    if units not in UNITS:
        raise BadInput(f"unknown units {units!r}; choose one of {', '.join(UNITS)}")
    source = str(path)
    try:
        handle = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a directory, expected a file") from None
    except OSError as problem:
        raise InputFileError(f"{path}: cannot read ({problem.strerror})") from None
    blocks = []
    with handle:
        reader = csv.reader(handle)
        try:
            header = next((row for row in reader if any(c.strip() for c in row)), None)
            if header is None:
                raise EmptyFileError(f"{source}: the file is empty (expected a header row)")
            time_column, columns = _column_map(header, model, source)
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
        except UnicodeDecodeError:
            raise InputFileError(f"{path}: not UTF-8 text") from None
        except csv.Error as problem:
            raise ColumnCountError(f"{source} line {reader.line_num}: {problem}") from None
    if not blocks:
        raise EmptyFileError(f"{source}: a header but no frames")
    values = np.concatenate(blocks)
    markers = values[:, columns] * UNITS[units]
    markers[~np.all(np.isfinite(markers), axis=-1)] = np.nan
    time = None if time_column is None else values[:, time_column]
    return MarkerData(markers, time, source)


# ---------------------------------------------------------------------------
# Checks of the data against the model


def marker_spacing_ratio(model: ModelFile, data: MarkerData) -> float:
    """Median ratio of measured to modelled distances between markers of one rigid plate.

    NaN when the model gives no plate geometry or no pair is ever measured.
    """
    ratios = []
    present = data.present
    for _, index, local in model.plates():
        a, b = np.triu_indices(len(index), k=1)
        model_distance = np.linalg.norm(local[a] - local[b], axis=-1)
        keep = model_distance > COINCIDENT_M
        a, b, model_distance = a[keep], b[keep], model_distance[keep]
        measured = data.markers_m[:, index]
        distance = np.linalg.norm(measured[:, a] - measured[:, b], axis=-1)
        both = present[:, index[a]] & present[:, index[b]]
        ratios.append((distance / model_distance)[both])
    ratios = np.concatenate(ratios) if ratios else np.array([])
    return float(np.median(ratios)) if ratios.size else math.nan


def check_units(model: ModelFile, data: MarkerData, units: str) -> float:
    """Refuse data whose marker spacing disagrees with the model's; return the ratio.

    Raises
    ------
    UnitsError
        When the median ratio of measured to modelled marker distances is
        outside ``[1 / SPACING_TOLERANCE, SPACING_TOLERANCE]``; near 1000 or
        1/1000 the message names the likely unit mix-up and the fix.
    """
    ratio = marker_spacing_ratio(model, data)
    if math.isnan(ratio) or 1 / SPACING_TOLERANCE <= ratio <= SPACING_TOLERANCE:
        return ratio
    spacing = (
        f"{data.source}: markers are {ratio:.4g} times as far apart as {model.source} places "
        f"them (read with --units {units})"
    )
    if 300 <= ratio <= 3000 and units == "m":
        raise UnitsError(f"{spacing}: the data look like millimetres; pass --units mm")
    if 1 / 3000 <= ratio <= 1 / 300 and units == "mm":
        raise UnitsError(f"{spacing}: the data look like metres; pass --units m")
    if 1 / 3000 <= ratio <= 1 / 300:
        raise UnitsError(f"{spacing}: is {model.source} in millimetres? it must be in metres")
    raise UnitsError(f"{spacing}: check the units (data --units m|mm, model file in metres)")


def check_rotation_reference(data: MarkerData, reference_frame: int) -> None:
    """Refuse a rotation whose reference frame has fewer than two distinct markers.

    In the plane two distinct points fix a rigid motion, so collinear markers
    still identify the rotation; coincident ones (all within
    :data:`COINCIDENT_M` of their centroid) do not.

    Raises
    ------
    ReferenceFrameError, UnidentifiableRotationError
    """
    if not 0 <= reference_frame < data.n_frames:
        raise ReferenceFrameError(
            f"{data.source}: reference frame {reference_frame} does not exist "
            f"(frames are numbered 0 to {data.n_frames - 1})"
        )
    if data.n_frames < 2:
        raise EmptyFileError(
            f"{data.source}: a rotation needs a reference frame and at least one more frame"
        )
    markers = data.markers_m[reference_frame]
    present = markers[data.present[reference_frame]]
    spread = (
        np.max(np.linalg.norm(present - present.mean(axis=0), axis=-1)) if len(present) else 0.0
    )
    if len(present) < 2 or spread < COINCIDENT_M:
        raise UnidentifiableRotationError(
            f"{data.source}: reference frame {reference_frame} has {len(present)} markers "
            f"present, spread {spread * 1e3:.3g} mm: coincident markers (or fewer than 2) "
            "cannot identify a rotation"
        )


@dataclass(frozen=True, eq=False)
class Recording:
    """A validated model and its data, ready to be fitted.

    Parameters
    ----------
    model : ModelFile
    data : MarkerData
    units : str
        Unit the data file was read in.
    reference_frame : int or None
        The rotation's "before" frame; None for a chain.
    spacing_ratio : float
        Measured / modelled marker spacing (NaN if not checkable).
    """

    model: ModelFile
    data: MarkerData
    units: str
    reference_frame: int | None
    spacing_ratio: float

    @property
    def n_frames(self) -> int:
        return self.data.n_frames

    def observation(self, frames) -> ChainObservation | RotationObservation:
        """The observation of frames ``frames`` (index array).

        For a rotation, frame ``f`` is paired with the reference frame; the
        reference frame itself must not be among ``frames``.
        """
        markers = self.data.markers_m[frames]
        if self.model.kind == "chain":
            return ChainObservation(self.model.chain, markers)
        before = np.broadcast_to(self.data.markers_m[self.reference_frame], markers.shape)
        return RotationObservation(self.rotation_model(), before, markers)

    def rotation_model(self) -> RotationModel:
        """A RotationModel for the observations; its plate (the given positions, or the
        reference frame about its centroid) only sizes them, the estimators never read it."""
        plate = self.model.rotation_positions_m
        if plate is None:
            reference = self.data.markers_m[self.reference_frame]
            centred = reference - np.nanmean(reference, axis=0)
            plate = np.where(np.isfinite(centred), centred, 0.0)
        return RotationModel(length_m=1.0, plate_m=plate)


def load_recording(
    model_path, data_path, units: str = "m", reference_frame: int | None = None
) -> Recording:
    """Read and cross-check ``MODEL.toml`` and ``DATA.csv``.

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
    model = read_model(model_path)
    data = read_markers(data_path, model, units)
    ratio = check_units(model, data, units)
    if model.kind == "rotation":
        reference_frame = 0 if reference_frame is None else reference_frame
        check_rotation_reference(data, reference_frame)
    elif reference_frame is not None:
        raise BadInput(f"{model.source} is a chain: --reference-frame applies to rotations only")
    return Recording(model, data, units, reference_frame, ratio)
