"""Reading a user's model file (``MODEL.toml``), refusing bad input in one line.

A model file describes a planar chain (ordered segments, each with a name, a
length and named markers at known local positions) or a two-frame rotation
(named markers, local positions optional); lengths and positions are in
metres. The schema is in the README ("Fitting your own data").
:func:`read_model` gives the :class:`~bayesik.models.ChainModel` or
:class:`~bayesik.models.RotationModel` it describes, with its optional
``[priors]`` table, as a :class:`ModelFile`.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field

import numpy as np

from bayesik.io.errors import ModelFileError
from bayesik.io.text import read_text
from bayesik.models import ChainModel, RotationModel
from bayesik.units import ANGLE_UNITS, LENGTH_UNITS, UNITS

COINCIDENT_M = 1e-6
"""Markers closer than this to each other coincide (m): 1 um, far below any
motion-capture resolution."""

PRIOR_FAMILIES = {"uniform": 2, "normal": 2, "student_t": 3}
"""The families of a ``[priors]`` entry and how many numbers each takes."""


@dataclass(frozen=True, eq=False)
class ModelFile:
    """What a model file holds: the model, its priors table and where it came from.

    Parameters
    ----------
    model : ChainModel or RotationModel
        The geometry (m), with the file's segment and marker names. A
        rotation's local positions, if the file gives them, serve only to
        check units and coincidence, never the estimators.
    source : str
        The file's path, for messages.
    priors : dict of str to tuple
        The optional ``[priors]`` table in SI units (m, rad):
        ``name -> ("uniform", low, high)``, ``("normal", mean, sd)``,
        ``("student_t", location, scale, dof)``, and ``"sigma" -> ("range",
        low, high)`` for the noise sd.
    """

    model: ChainModel | RotationModel
    source: str
    priors: dict = field(default_factory=dict)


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
    """Read and validate a model file.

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
    text = read_text(path)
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
    return ModelFile(chain, reader.source, priors)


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
    rotation = RotationModel(plate_m=positions, marker_names=tuple(names))
    priors = _read_priors(
        document.get("priors", {}), rotation.param_names, rotation.angle_mask, reader
    )
    return ModelFile(rotation, reader.source, priors)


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
        units = tuple(ANGLE_UNITS if is_angle else LENGTH_UNITS)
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
        factor = UNITS[unit]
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
