"""biorbd's ``.bioMod`` files: read into a :class:`~bayesik.kinematics.tree.TreeModel`, and written.

What is read (everything the kinematics need): ``segment NAME`` ... ``endsegment``
with ``parent``, ``RTinMatrix``, ``RT`` (a 4 x 4 matrix, or three angles, their
sequence and a translation), ``translations``, ``rotations`` and
``rangesQ``; ``marker NAME`` ... ``endmarker`` with ``parent`` and
``position``. Mass, inertia, centre of mass, meshes and the rest describe
dynamics or display and are skipped; ``variables`` and ``$`` substitution are
refused with a message. A segment's joint kind is read from its degrees of
freedom (3 + 3 free, 3 ball, 2 universal, 1 rotation hinge, 1 translation
slider, none weld); other combinations are refused, as bayesik has no joint of
that kind.

A comment ``// bayesik coordinates: hip_flexion hip_adduction hip_rotation``
inside a segment block names its degrees of freedom (biorbd skips it;
without it they are ``<segment>_t<x>``, ``<segment>_r<z>``);
:func:`biomod_text` writes it.

biorbd's rotations are body-fixed, in the order written (``rotations zxy`` is
``Rz Rx Ry``), and its generalised coordinates are the segments' translations,
then rotations, in file order: the order of
:attr:`~bayesik.kinematics.tree.TreeModel.param_names` (``tests/test_tree.py``
checks the markers against biorbd's own).
"""

from __future__ import annotations

import pathlib

import numpy as np

from bayesik.kinematics import so3
from bayesik.kinematics.tree import JOINTS, Segment, TreeModel

_KINDS = {dofs: kind for kind, dofs in JOINTS.items()}


class BioModError(ValueError):
    """A ``.bioMod`` bayesik cannot read, with the file and line."""


REPORTED_COMMENT = "// bayesik reported:"
"""A top-level comment line ``// bayesik reported: NAME PARAMETER SIGN ZERO``: a
coordinate as the outputs report it, ``SIGN * (PARAMETER - ZERO)`` (ZERO in rad
or m; :class:`~bayesik.io.model_file.NamedCoordinate`)."""

NAMES_COMMENT = "// bayesik coordinates:"
"""A comment line inside a segment block that names its degrees of freedom (biorbd
skips it; bayesik reads it, and writes it)."""


def _tokens(text: str):
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip().startswith(NAMES_COMMENT):
            names = line.strip()[len(NAMES_COMMENT) :].split()
            yield from ((number, word) for word in ["\x00names", *names, "\x00end"])
            continue
        line = line.split("//")[0].strip()
        if line:
            for word in line.split():
                yield number, word


def parse_biomod(text: str, source: str = "<bioMod>", name: str | None = None) -> TreeModel:
    """The tree of a ``.bioMod``'s text (see the module doc for what is read)."""
    tokens = list(_tokens(text))
    position = 0

    def fail(message, at=None):
        line = tokens[min(position if at is None else at, len(tokens) - 1)][0] if tokens else 0
        raise BioModError(f"{source}, line {line}: {message}")

    def take(count=1):
        nonlocal position
        if position + count > len(tokens):
            fail("the file ends inside a block")
        words = [w for _, w in tokens[position : position + count]]
        position += count
        return words

    def numbers(count, what):
        words = take(count)
        try:
            return [float(w) for w in words]
        except ValueError:
            fail(f"{what}: expected {count} numbers, got {' '.join(words)}", position - count)

    segments: list[dict] = []
    markers: list[tuple] = []
    while position < len(tokens):
        (keyword,) = take()
        keyword = keyword.lower()
        if keyword == "version":
            take()
        elif keyword == "segment":
            (segment_name,) = take()
            segment = {"name": segment_name, "parent": None, "rt": np.eye(4), "matrix": False}
            segment.update(translations="", rotations="", ranges=None, names=())
            while True:
                (word,) = take()
                word = word.lower()
                if word == "endsegment":
                    break
                if word == "parent":
                    (parent,) = take()
                    segment["parent"] = None if parent.lower() == "root" else parent
                elif word == "rtinmatrix":
                    segment["matrix"] = bool(int(numbers(1, "RTinMatrix")[0]))
                elif word == "rt":
                    if segment["matrix"]:
                        segment["rt"] = np.array(numbers(16, "RT")).reshape(4, 4)
                    else:
                        angles = numbers(3, "RT angles")
                        (sequence,) = take()
                        shift = numbers(3, "RT translation")
                        rt = np.eye(4)
                        rt[:3, :3] = so3.matrix_from_euler(np.array(angles), sequence.upper())
                        rt[:3, 3] = shift
                        segment["rt"] = rt
                elif word in ("translations", "rotations"):
                    (axes,) = take()
                    segment[word] = axes.upper()
                elif word == "rangesq":
                    n = len(segment["translations"]) + len(segment["rotations"])
                    values = numbers(2 * n, "rangesQ")
                    segment["ranges"] = tuple(zip(values[::2], values[1::2], strict=True))
                elif word == "\x00names":
                    names = []
                    while (word := take()[0]) != "\x00end":
                        names.append(word)
                    segment["names"] = tuple(names)
                elif word.startswith("$") or word == "variables":
                    fail("variables are not supported; write the numbers out")
                # other keywords (mass, inertia, com, mesh, ...) take values we skip
            segments.append(segment)
        elif keyword == "marker":
            (marker_name,) = take()
            marker = {"name": marker_name, "parent": None, "position": None}
            while True:
                (word,) = take()
                word = word.lower()
                if word == "endmarker":
                    break
                if word == "parent":
                    marker["parent"] = take()[0]
                elif word == "position":
                    marker["position"] = tuple(numbers(3, f"marker {marker_name} position"))
            if marker["parent"] is None or marker["position"] is None:
                fail(f"marker {marker_name!r} needs a parent and a position")
            markers.append((marker["name"], marker["parent"], marker["position"]))
        elif keyword == "variables":
            fail("variables are not supported; write the numbers out")
        # anything else at top level (gravity, contacts, muscles...) is skipped

    if not segments:
        raise BioModError(f"{source}: no segment")
    by_segment: dict[str, list] = {s["name"]: [] for s in segments}
    for marker_name, parent, where in markers:
        if parent not in by_segment:
            raise BioModError(f"{source}: marker {marker_name!r} on unknown segment {parent!r}")
        by_segment[parent].append((marker_name, where))
    tree = []
    for s in segments:
        dofs = (len(s["translations"]), len(s["rotations"]))
        kind = _KINDS.get(dofs)
        if kind is None:
            raise BioModError(
                f"{source}: segment {s['name']!r} has {dofs[0]} translation(s) and {dofs[1]} "
                f"rotation(s), which no bayesik joint has ({dict(JOINTS)})"
            )
        rt = s["rt"]
        if not np.allclose(rt[3], [0, 0, 0, 1]):
            raise BioModError(f"{source}: segment {s['name']!r}: RT's last row is not 0 0 0 1")
        tree.append(
            Segment(
                s["name"],
                s["parent"],
                kind,
                rotations=s["rotations"],
                translations=s["translations"],
                offset_m=tuple(rt[:3, 3]),
                offset_rotation=tuple(map(tuple, so3.nearest_rotation(rt[:3, :3]))),
                markers=tuple(by_segment[s["name"]]),
                coordinates=s["names"],
                ranges=s["ranges"],
            )
        )
    return TreeModel(tuple(tree), name=name or pathlib.Path(source).stem)


def reported_coordinates(text: str, model: TreeModel, source: str = "<bioMod>") -> list:
    """The coordinates the outputs report, from the text's ``// bayesik reported:``
    lines: one :class:`~bayesik.io.model_file.NamedCoordinate` per degree of
    freedom of ``model``, in its order (the raw coordinate, sign 1 and zero 0,
    where no line names it)."""
    from bayesik.io.model_file import NamedCoordinate

    given = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip().startswith(REPORTED_COMMENT):
            continue
        words = line.strip()[len(REPORTED_COMMENT) :].split()
        try:
            name, parameter, sign, zero = words[0], words[1], int(words[2]), float(words[3])
        except (IndexError, ValueError):
            raise BioModError(
                f"{source}, line {number}: {REPORTED_COMMENT} NAME PARAMETER SIGN ZERO"
            ) from None
        if parameter not in model.param_names or sign not in (-1, 1):
            raise BioModError(
                f"{source}, line {number}: {parameter!r} is not a coordinate of the model, "
                f"or the sign {sign} is not 1 or -1"
            )
        given[parameter] = (name, sign, zero)
    out = []
    for parameter, angle in zip(model.param_names, model.angle_mask, strict=True):
        name, sign, zero = given.get(parameter, (parameter, 1, 0.0))
        out.append(NamedCoordinate(name, parameter, sign, zero, bool(angle)))
    return out


def read_biomod(path) -> TreeModel:
    """The tree of a ``.bioMod`` file."""
    path = pathlib.Path(path)
    return parse_biomod(path.read_text(encoding="utf-8"), str(path), name=path.stem)


def biomod_text(model: TreeModel, reported=()) -> str:
    """A ``.bioMod`` biorbd reads as ``model`` (offsets written as 4 x 4 matrices),
    with a ``// bayesik reported:`` line for each of ``reported``
    (:class:`~bayesik.io.model_file.NamedCoordinate`)."""
    lines = ["version 4", ""]
    for c in reported:
        lines.append(f"{REPORTED_COMMENT} {c.name} {c.parameter} {c.sign} {c.zero:.17g}")
    if reported:
        lines.append("")
    for s in model.segments:
        lines.append(f"segment {s.name}")
        if s.parent is not None:
            lines.append(f"    parent {s.parent}")
        rt = np.eye(4)
        rt[:3, :3] = np.array(s.offset_rotation)
        rt[:3, 3] = s.offset_m
        lines.append("    RTinMatrix 1")
        lines.append("    RT")
        lines += ["        " + " ".join(f"{v:.17g}" for v in row) for row in rt]
        if s.n_dof:
            lines.append(f"    {NAMES_COMMENT} {' '.join(s.coordinates)}")
        if s.translations:
            lines.append(f"    translations {s.translations.lower()}")
        if s.rotations:
            lines.append(f"    rotations {s.rotations.lower()}")
        if s.ranges:
            lines.append("    rangesQ")
            lines += [f"        {lo:.17g} {hi:.17g}" for lo, hi in s.ranges]
        lines += ["endsegment", ""]
        for marker_name, where in s.markers:
            lines.append(f"marker {marker_name}")
            lines.append(f"    parent {s.name}")
            lines.append("    position " + " ".join(f"{v:.17g}" for v in where))
            lines += ["endmarker", ""]
    return "\n".join(lines)


def write_biomod(model: TreeModel, path) -> pathlib.Path:
    """Write ``model`` as a ``.bioMod`` file; returns its path."""
    path = pathlib.Path(path)
    path.write_text(biomod_text(model), encoding="utf-8")
    return path
