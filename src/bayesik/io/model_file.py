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
from bayesik.kinematics import so3
from bayesik.models import ChainModel, Rigid3DModel, RotationModel
from bayesik.units import ANGLE_UNITS, LENGTH_UNITS, UNITS

AXES = "XYZ"
"""The lab's axes, by the names a model file's ``plane`` uses."""

LENGTH_SCALE_LIMIT = 30.0
"""A segment's length and its markers' distance from its proximal joint may differ by
at most this factor: beyond it one of them is in other units (mm against m)."""

MAX_SIZE_M = 1e3
"""A segment length or local position beyond this (m) describes no body: refused
(``length = 1e308`` would overflow every sum after it)."""

COINCIDENT_M = 1e-6
"""Markers closer than this to each other coincide (m): 1 um, far below any
motion-capture resolution."""

_POINT = {2: "[x, y]", 3: "[x, y, z]"}

PRIOR_FAMILIES = {"uniform": 2, "normal": 2, "student_t": 3}

MIN_PRIOR_WIDTH = 1e-9
"""A prior's width, sd or scale (m or rad) below this is narrower than any marker
data resolve (a nanometre): it would pin the pose, and sampling it never ends."""

MIN_PRIOR_DOF = 1.0
"""A Student-t prior needs at least this many degrees of freedom (1: Cauchy's tails);
fewer give tails no sampler here can cover."""
"""The families of a ``[priors]`` entry and how many numbers each takes."""


@dataclass(frozen=True)
class Plane:
    """The lab plane a planar model lives in: the lab axes of its x and y.

    ``axes`` are indices into (X, Y, Z) and ``signs`` +1 or -1: the model's x is
    ``signs[0] * lab[axes[0]]``, its y ``signs[1] * lab[axes[1]]``; the lab axis
    left out is :attr:`normal`, and counter-clockwise about ``x cross y`` is
    positive.
    """

    axes: tuple[int, int]
    signs: tuple[int, int]

    @property
    def normal(self) -> int:
        """The index of the lab axis the plane leaves out."""
        return ({0, 1, 2} - set(self.axes)).pop()

    @property
    def names(self) -> tuple[str, str]:
        return tuple(("-" if sign < 0 else "") + AXES[axis] for axis, sign in self)

    def __iter__(self):
        return iter(zip(self.axes, self.signs, strict=True))

    def project(self, positions: np.ndarray) -> np.ndarray:
        """Lab positions (..., 3) as the model's (..., 2)."""
        return np.stack([sign * positions[..., axis] for axis, sign in self], axis=-1)


@dataclass(frozen=True)
class NamedCoordinate:
    """A coordinate as a biomechanist reads it: ``sign * (parameter - zero)``.

    Parameters
    ----------
    name : str
        E.g. ``knee_flexion``.
    parameter : str
        The model parameter it is read from (e.g. ``phi2``).
    sign : int
        +1 or -1 (``knee_flexion = -phi2``).
    zero : float
        The parameter's value where the coordinate is 0 (SI: m or rad), e.g.
        its value in the static trial.
    is_angle : bool
        Shown in degrees (``<name>_deg``) when True, in metres (``<name>_m``) otherwise.
    """

    name: str
    parameter: str
    sign: int
    zero: float
    is_angle: bool

    @property
    def column(self) -> str:
        return f"{self.name}_{'deg' if self.is_angle else 'm'}"

    def record(self) -> dict:
        """The coordinate as ``config.json`` records it."""
        return {
            "column": self.name,
            "parameter": self.parameter,
            "sign": self.sign,
            "zero": self.zero,
            "is_angle": self.is_angle,
        }

    def of(self, values: np.ndarray) -> np.ndarray:
        """The coordinate (deg or m) of parameter values (rad or m)."""
        value = self.sign * (np.asarray(values, dtype=float) - self.zero)
        return np.degrees(value) if self.is_angle else value

    def interval(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The interval of the raw parameter ``[low, high]`` in this coordinate, its ends
        in order (a sign of -1 turns it round)."""
        low, high = self.of(low), self.of(high)
        return np.fmin(low, high), np.fmax(low, high)

    def rate(self, values: np.ndarray) -> np.ndarray:
        """The coordinate's rate of change (deg/s or m/s) of the parameter's (rad/s or
        m/s): ``sign`` times it, the zero dropping out."""
        value = self.sign * np.asarray(values, dtype=float)
        return np.degrees(value) if self.is_angle else value

    def rate_interval(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The interval of the parameter's rate ``[low, high]`` as the coordinate's, in order."""
        low, high = self.rate(low), self.rate(high)
        return np.fmin(low, high), np.fmax(low, high)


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
    plane : Plane or None
        The lab plane of the model (``plane = ["X", "Y"]``); needed to read a
        3D marker file, None for a CSV of planar coordinates.
    coordinates : tuple of NamedCoordinate
        The named, signed coordinates of the ``[coordinates]`` table, in file order.
    sequence : str or None
        A 3D cluster's Cardan/Euler sequence for its angles (``ZXY``; upper case
        intrinsic), None for the planar models.
    angle_names : tuple of str
        A 3D cluster's names of its three angles, in ``sequence`` order.

    A 3D cluster's ``priors`` hold ``tx``, ``ty``, ``tz`` (lab coordinates),
    ``sigma``, and ``"rotation" -> ("fisher", a1, a2, a3, sd)``: a
    matrix-Fisher prior about the rotation of angles ``a`` (rad, in
    ``sequence``) with sd ``sd`` (rad).
    """

    model: ChainModel | RotationModel | Rigid3DModel
    source: str
    priors: dict = field(default_factory=dict)
    plane: Plane | None = None
    coordinates: tuple = ()
    sequence: str | None = None
    angle_names: tuple = ()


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
    """The parts of a dotted TOML key, dots inside quotes kept (``"R.Knee".x``)."""
    parts, current, quote = [], "", None
    for char in text:
        if quote:
            if char == quote:
                quote = None
            else:
                current += char
        elif char in "'\"":
            quote = char
        elif char == ".":
            parts.append(current.strip())
            current = ""
        else:
            current += char
    parts.append(current.strip())
    return tuple(parts)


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


class ModelReader:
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
        allowed = r"[^\s,\"'](?:[^,\"']*[^\s,\"'])?"
        if not isinstance(value, str) or not re.fullmatch(allowed, value):
            self.fail(
                path,
                f"{what} must be a non-empty name without commas, quotes or white space at "
                f"either end, got {value!r}",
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
        if value > MAX_SIZE_M:
            self.fail(path, f"{what} is {value:g} m, over {MAX_SIZE_M:g} m: no body segment")
        return float(value)

    def position(self, value, path: tuple, what: str, dim: int = 2) -> tuple[float, ...]:
        """A point ``[x, y]`` (``[x, y, z]`` with ``dim = 3``) in metres."""
        if (
            not isinstance(value, list)
            or len(value) != dim
            or any(isinstance(x, bool) or not isinstance(x, int | float) for x in value)
            or not all(math.isfinite(x) for x in value)
        ):
            self.fail(path, f"{what} must be {_POINT[dim]} in metres, got {value!r}")
        if any(abs(x) > MAX_SIZE_M for x in value):
            self.fail(path, f"{what} is over {MAX_SIZE_M:g} m from its origin: no body's marker")
        return tuple(float(x) for x in value)

    def markers(self, value, path: tuple, where: str, positions_required: bool, dim: int = 2):
        """Names and positions (None where not given) of a markers entry."""
        if isinstance(value, list) and not positions_required:
            names = [self.name(v, path, f"a marker name in {where}") for v in value]
            return names, None
        if not isinstance(value, dict):
            kind = f"a table of name = {_POINT[dim]}" + ("" if positions_required else " or a list")
            self.fail(path, f"markers of {where} must be {kind}, got {type(value).__name__}")
        names, positions = [], []
        for name, position, key_path in _marker_entries(value, path):
            names.append(self.name(name, key_path, f"marker name in {where}"))
            positions.append(self.position(position, key_path, f"position of marker {name!r}", dim))
        return names, np.array(positions, dtype=float).reshape(-1, dim)

    def check_length_scale(self, length: float, plate: np.ndarray, path: tuple, where: str):
        """Refuse a length that is not in the units of its markers' positions."""
        reach = float(np.max(np.linalg.norm(plate, axis=-1)))
        if reach <= COINCIDENT_M:
            return
        ratio = length / reach
        if ratio > LENGTH_SCALE_LIMIT:
            self.fail(
                path,
                f"length of {where} is {length:g}, {ratio:.0f} times its markers' distance "
                f"from the joint ({reach:g}): is the length in millimetres? the file is in metres",
            )
        if ratio < 1 / LENGTH_SCALE_LIMIT:
            self.fail(
                path,
                f"length of {where} is {length:g}, 1/{1 / ratio:.0f} of its markers' distance "
                f"from the joint ({reach:g}): are the marker positions in millimetres? the file "
                "is in metres",
            )

    def check_distinct_positions(self, names, positions, path: tuple, where: str):
        for b in range(len(names)):
            for a in range(b):
                if np.allclose(positions[a], positions[b], rtol=0, atol=COINCIDENT_M):
                    self.fail(
                        path + (names[b],),
                        f"markers {names[a]!r} and {names[b]!r} of {where} coincide "
                        f"at {positions[b].tolist()}: coincident markers cannot orient it",
                    )


def _marker_entries(table: dict, path: tuple, prefix: str = ""):
    """``(name, position, key path)`` of a markers table, in file order.

    TOML reads an unquoted dotted key (``R.Knee.Lat = [x, y]``) as nested
    tables; a table whose values are tables is taken as such a name, its parts
    joined by dots, so marker names with dots need no quotes.
    """
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and value:
            yield from _marker_entries(value, path + (key,), name)
        else:
            yield name, value, path + (key,)


def _toml_hint(text: str, problem: tomllib.TOMLDecodeError) -> str:
    """A hint for a TOML error on a line whose key needs quotes (a colon, a space...)."""
    match = re.search(r"line (\d+)", str(problem))
    if not match:
        return ""
    lines = text.splitlines()
    number = int(match.group(1))
    if not 1 <= number <= len(lines) or "=" not in lines[number - 1]:
        return ""
    key = lines[number - 1].split("=", 1)[0].strip()
    if key and not re.fullmatch(r"[A-Za-z0-9_.\-]+|\"[^\"]*\"|'[^']*'", key):
        return f' (a key such as {key!r} must be quoted: "{key.strip(chr(34))}" = ...)'
    return ""


def read_toml(path) -> tuple[dict, ModelReader]:
    """Parse a model file or a calibration template: its document and a reader for its errors.

    Raises
    ------
    InputFileError, ModelFileError
    """
    return parse_toml(read_text(path), str(path))


def parse_toml(text: str, source: str) -> tuple[dict, ModelReader]:
    """:func:`read_toml` of text already read (``source`` names it in errors)."""
    try:
        document = tomllib.loads(text)
    except RecursionError:
        raise ModelFileError(f"{source}: tables nested too deeply to read") from None
    except tomllib.TOMLDecodeError as problem:
        hint = _toml_hint(text, problem)
        raise ModelFileError(f"{source}: not valid TOML: {problem}{hint}") from None
    return document, ModelReader(source, text)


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
    return parse_model(read_text(path), str(path))


def parse_model(text: str, source: str) -> ModelFile:
    """:func:`read_model` of text already read (``source`` names it in errors): a
    writer of model files checks what it writes with it."""
    document, reader = parse_toml(text, source)
    kind = document.get("kind")
    if kind not in KINDS:
        reader.fail(("kind",), f"key 'kind' must be {', '.join(map(repr, KINDS))}; got {kind!r}")
    return KINDS[kind](document, reader)


def _read_chain(document: dict, reader: ModelReader) -> ModelFile:
    reader.no_unknown_keys(document, (*TOP_KEYS, "segments"), (), "the file")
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
        reader.check_length_scale(lengths[-1], plate, path + ("length",), where)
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
    return _model_from_document(chain, document, reader)


def _read_rotation(document: dict, reader: ModelReader) -> ModelFile:
    reader.no_unknown_keys(document, (*TOP_KEYS, "markers"), (), "the file")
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
    return _model_from_document(rotation, document, reader)


TOP_KEYS = ("kind", "name", "description", "priors", "plane", "coordinates")
"""Keys every planar model file may have; a chain adds ``segments``, a rotation ``markers``."""

RIGID3D_KEYS = ("kind", "name", "description", "priors", "markers", "about", "sequence", "angles")
"""Keys of a 3D cluster's model file."""

RESERVED_STEMS = frozenset(
    {"frame", "time", "markers", "tx", "ty", "tz", "sigma", "ess", "rss", "ls", "bayes"}
    | {"qw", "qx", "qy", "qz", "angle", "cone", "gimbal", "status"}
)
"""Stems of estimates.csv's own columns: an angle named with one (``sigma``,
``angle_x``) would write over them."""

DEFAULT_SEQUENCE = "ZXY"
"""A 3D cluster's angles by default: Cardan ``ZXY`` about rotating axes, the order
of Wu et al. (2002) for the lower limb (flexion about Z, then X, then Y) with
the lab's Y up."""


def _read_rigid3d(document: dict, reader: ModelReader) -> ModelFile:
    """``kind = "rigid3d"``: a 3D cluster, its markers with local ``[x, y, z]`` (m) or
    a list of names (the local positions then come from a reference frame),
    an optional centre ``about`` and the angles' ``sequence`` and names."""
    for key in ("plane", "coordinates"):
        if key in document:
            reader.fail(
                (key,),
                f"a 3D cluster takes no {key!r}: its markers are read in 3D and its angles "
                "are named by 'sequence' and 'angles'",
            )
    reader.no_unknown_keys(document, RIGID3D_KEYS, (), "the file")
    if "markers" not in document:
        reader.fail((), "a 3D cluster needs a 'markers' table (name = [x, y, z]) or list")
    names, local = reader.markers(
        document["markers"], ("markers",), "the cluster", positions_required=False, dim=3
    )
    if len(names) < 3:
        reader.fail(("markers",), f"a 3D cluster needs at least 3 markers, has {len(names)}")
    for index, name in enumerate(names):
        if name in names[:index]:
            reader.fail(("markers",), f"marker name {name!r} is used twice")
    if local is not None:
        reader.check_distinct_positions(names, local, ("markers",), "the cluster")
        centred = local - local.mean(axis=0)
        spread = np.linalg.svd(centred, compute_uv=False)
        if spread[1] <= COINCIDENT_M:
            reader.fail(
                ("markers",), "the cluster's markers are collinear: they cannot orient it in 3D"
            )
    about = None
    if "about" in document:
        about = np.array(reader.position(document["about"], ("about",), "about", dim=3))
    sequence = document.get("sequence", DEFAULT_SEQUENCE)
    try:
        so3.parse_sequence(sequence)
    except (ValueError, TypeError) as problem:
        reader.fail(("sequence",), f"sequence: {problem}")
    angles = document.get("angles")
    if angles is None:
        angle_names = tuple(f"rot{i + 1}_{axis.upper()}" for i, axis in enumerate(sequence))
    else:
        if not isinstance(angles, list) or len(angles) != 3:
            reader.fail(("angles",), f"angles must name the 3 angles of {sequence}, got {angles!r}")
        angle_names = tuple(reader.name(a, ("angles",), "an angle's name") for a in angles)
        for name in angle_names:
            if name.split("_")[0] in RESERVED_STEMS:
                reader.fail(
                    ("angles",),
                    f"angle name {name!r} would share estimates.csv's columns of "
                    f"{name.split('_')[0]!r}: choose another",
                )
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or angle_names.count(name) > 1:
                reader.fail(
                    ("angles",),
                    f"angle names must be distinct words (letters, digits, _): {name!r}",
                )
    model = Rigid3DModel(len(names), about_m=about, marker_names=tuple(names), local_m=local)
    priors = _read_rigid3d_priors(document.get("priors", {}), model, sequence, reader)
    return ModelFile(model, reader.source, priors, sequence=sequence, angle_names=angle_names)


def _read_rigid3d_priors(table, model: Rigid3DModel, sequence: str, reader: ModelReader) -> dict:
    """A 3D cluster's ``[priors]``: ``tx``, ``ty``, ``tz`` and ``sigma`` as a planar
    file's, and ``rotation = { mean = [a1, a2, a3], sd = 5, unit = "deg" }``."""
    table = dict(reader.table(table, ("priors",), "[priors]"))
    rotation = table.pop("rotation", None)
    translation = ("tx", "ty", "tz")
    for name in table:
        if name != "sigma" and name not in translation:
            reader.fail(
                ("priors", name),
                f"[priors] of a 3D cluster names {name!r}; it takes rotation, "
                + ("" if model.about_m is not None else "tx, ty, tz, ")
                + "and sigma",
            )
        if name in translation and model.about_m is not None:
            reader.fail(
                ("priors", name),
                f"[priors] names {name!r}, and the cluster turns 'about' a known point: "
                "it has no translation",
            )
    priors = _read_priors(table, translation, np.zeros(3, dtype=bool), reader)
    if rotation is None:
        return priors
    path = ("priors", "rotation")
    rotation = reader.table(rotation, path, "the prior of rotation")
    reader.no_unknown_keys(rotation, ("mean", "sd", "unit"), path, "the prior of rotation")
    unit = rotation.get("unit", "deg")
    if unit not in ANGLE_UNITS:
        reader.fail(path, f"unit of the prior of rotation must be deg or rad, got {unit!r}")
    mean, sd = rotation.get("mean"), rotation.get("sd")
    if (
        not isinstance(mean, list)
        or len(mean) != 3
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in mean)
        or not all(math.isfinite(v) for v in mean)
    ):
        reader.fail(
            path, f"mean of the prior of rotation must be 3 angles of {sequence}, got {mean!r}"
        )
    factor = ANGLE_UNITS[unit]
    if isinstance(sd, bool) or not isinstance(sd, int | float) or not 0 < sd < math.inf:
        reader.fail(path, f"sd of the prior of rotation must be a positive angle, got {sd!r}")
    if sd * factor < MIN_PRIOR_WIDTH:
        reader.fail(path, f"sd of the prior of rotation must be at least {MIN_PRIOR_WIDTH:g} rad")
    priors["rotation"] = ("fisher", *(float(v) * factor for v in mean), float(sd) * factor)
    return priors


KINDS = {"chain": _read_chain, "rotation": _read_rotation, "rigid3d": _read_rigid3d}
"""The kinds of model file and their readers."""


def _model_from_document(model, document: dict, reader: ModelReader) -> ModelFile:
    priors = _read_priors(document.get("priors", {}), model.param_names, model.angle_mask, reader)
    plane = read_plane(document["plane"], reader) if "plane" in document else None
    coordinates = _read_coordinates(document.get("coordinates", {}), model, reader)
    return ModelFile(model, reader.source, priors, plane, coordinates)


def read_plane(value, reader: ModelReader) -> Plane:
    """``plane = ["X", "Y"]``: the lab axes of the model's x and y, ``-`` flipping one."""
    example = 'e.g. plane = ["X", "Y"] or ["Z", "-Y"]'
    if not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, str) for v in value):
        reader.fail(("plane",), f"plane must name two lab axes, {example}; got {value!r}")
    axes, signs = [], []
    for text in value:
        match = re.fullmatch(r"\s*([+-]?)\s*([XYZxyz])\s*", text)
        if not match:
            reader.fail(("plane",), f"plane axis {text!r} is not X, Y or Z ({example})")
        signs.append(-1 if match.group(1) == "-" else 1)
        axes.append(AXES.index(match.group(2).upper()))
    if axes[0] == axes[1]:
        reader.fail(("plane",), f"plane names the same axis twice: {value!r}")
    return Plane(tuple(axes), tuple(signs))


def _read_coordinates(table, model, reader: ModelReader) -> tuple:
    """The ``[coordinates]`` table: ``name = "-phi2"`` or ``name = { parameter = "phi2",
    sign = -1, zero = 5.0, unit = "deg" }``; ``zero`` in ``unit`` (deg or rad for an
    angle, m or mm for a position; deg and m by default)."""
    table = reader.table(table, ("coordinates",), "[coordinates]")
    names = list(model.param_names)
    coordinates = []
    for name, spec in table.items():
        path = ("coordinates", name)
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            reader.fail(
                path, f"a coordinate's name must be a word (letters, digits, _), got {name!r}"
            )
        if isinstance(spec, str):
            match = re.fullmatch(r"\s*([+-]?)\s*(\w+)\s*", spec)
            spec = (
                {"parameter": match.group(2), "sign": -1 if match.group(1) == "-" else 1}
                if match
                else {"parameter": spec}
            )
        spec = reader.table(spec, path, f"coordinate {name}")
        reader.no_unknown_keys(
            spec, ("parameter", "sign", "zero", "unit"), path, f"coordinate {name}"
        )
        parameter = spec.get("parameter")
        if parameter not in names:
            reader.fail(
                path,
                f"coordinate {name} reads parameter {parameter!r}; the parameters are "
                f"{', '.join(names)}",
            )
        is_angle = bool(model.angle_mask[names.index(parameter)])
        sign = spec.get("sign", 1)
        if sign not in (1, -1) or isinstance(sign, bool):
            reader.fail(path, f"sign of coordinate {name} must be 1 or -1, got {sign!r}")
        units = ANGLE_UNITS if is_angle else LENGTH_UNITS
        unit = spec.get("unit", "deg" if is_angle else "m")
        if unit not in units:
            reader.fail(
                path, f"unit of coordinate {name} must be {' or '.join(units)}, got {unit!r}"
            )
        zero = spec.get("zero", 0.0)
        if isinstance(zero, bool) or not isinstance(zero, int | float) or not math.isfinite(zero):
            reader.fail(path, f"zero of coordinate {name} must be a number, got {zero!r}")
        if any(c.name == name for c in coordinates) or name in names:
            reader.fail(path, f"coordinate name {name!r} is used twice (or is a parameter's)")
        coordinates.append(
            NamedCoordinate(name, parameter, int(sign), zero * units[unit], is_angle)
        )
    return tuple(coordinates)


def _read_priors(table, param_names, angle_mask, reader: ModelReader) -> dict:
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
        width = scaled[1] - scaled[0] if family in ("uniform", "range") else scaled[1]
        if family == "uniform" and not scaled[0] < scaled[1]:
            problem = "low < high"
        elif family == "range" and not 0 < scaled[0] < scaled[1]:
            problem = "0 < low < high"
        elif family in ("normal", "student_t") and not scaled[1] > 0:
            problem = "a positive sd (scale)"
        elif family == "student_t" and not scaled[2] >= MIN_PRIOR_DOF:
            problem = f"degrees of freedom of at least {MIN_PRIOR_DOF:g} (1 is Cauchy's)"
        elif width < MIN_PRIOR_WIDTH:
            problem = (
                f"a width (sd, scale) of at least {MIN_PRIOR_WIDTH:g} m or rad: narrower, no "
                "data can resolve it and it cannot be sampled"
            )
        elif name != "sigma" and max(abs(v) for v in scaled[:2]) > MAX_SIZE_M:
            problem = f"values within {MAX_SIZE_M:g} m or rad (a pose, not a distance to the stars)"
        else:
            problem = ""
        if problem:
            reader.fail(path, f"{family} prior of {name} needs {problem}, got {values!r}")
        priors[name] = (family, *map(float, scaled))
    return priors
