"""A 3D tree (``.bioMod``) from a static trial: joint centres, segment frames, marker positions.

``bayesik calibrate --template TEMPLATE.toml --static FILE --out MODEL.bioMod``
with a template of ``kind = "tree"``:

- ``[joints]``: named points by the rules of :mod:`bayesik.calibration`
  (``midpoint``, ``marker``, ``point``, ``harrington``);
- ``[[segments]]``, parents before children, each with ``name``, ``parent``
  (absent for the root), ``joint`` (a kind of
  :data:`bayesik.kinematics.tree.JOINTS`), ``rotations`` (its body-fixed axes,
  e.g. ``"ZXY"``), ``translations`` (a free joint's or slider's), optional
  ``coordinates`` (names of its degrees of freedom), ``ranges`` (one
  ``[low, high]`` per degree of freedom, in degrees for angles and metres for
  translations), how the outputs report them (``signs``: one 1 or -1 each;
  ``zero = "static"``: zero in the static posture; ``reported``: their names
  there, by default ``coordinates``; written as ``// bayesik reported:`` lines
  of the ``.bioMod``), ``markers`` (the labels it carries), and its **anatomical
  frame**: ``origin`` (a joint or marker), ``primary = ["y", FROM, TO]`` (the
  axis that points from FROM to TO exactly) and ``secondary = ["z", FROM,
  TO]`` (an axis made perpendicular to the primary), the third axis
  completing a right-handed frame. ISB's frames (Wu et al. 2002) are of this
  form, e.g. the femur: origin the hip centre, y from the knee centre to the
  hip centre, z from the medial to the lateral epicondyle (right leg).

From the static trial (the mean over its frames where every point a segment
needs is seen): each segment's anatomical frame; each joint frame where the
child's origin lies, with the parent's axes (so a joint's angles are the
rotation of the child's frame relative to the parent's, in the joint's
sequence: zero where the two frames are aligned, as ISB defines them). A
joint of fewer than three rotations cannot reproduce the static relative
rotation exactly; the child's frame is then the parent's turned by the
joint's angles nearest it (the residual rotation is reported as
``joint_misfit_deg``), and the child's markers are placed in that frame.
Each marker's local position is its mean, over the static frames, in its
segment's frame (the spread is reported).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.calibration import joint_centres, read_joint_rules, rule_labels
from bayesik.io.errors import BadInput
from bayesik.io.mapping import match_labels
from bayesik.io.marker_table import MarkerTable, read_marker_table
from bayesik.io.model_file import NamedCoordinate, read_toml
from bayesik.kinematics import so3
from bayesik.kinematics.tree import JOINTS, Segment, TreeModel

AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class SegmentSpec:
    name: str
    parent: str | None
    joint: str
    rotations: str
    translations: str
    coordinates: tuple
    ranges: tuple | None
    markers: tuple
    origin: str
    primary: tuple
    secondary: tuple
    signs: tuple = ()
    zero_static: bool = False
    reported: tuple | None = None


@dataclass(frozen=True, eq=False)
class TreeTemplate:
    source: str
    name: str
    joints: dict
    segments: tuple

    def labels(self) -> list[str]:
        """Every file label the template reads."""
        found = rule_labels(self.joints)
        for s in self.segments:
            found += list(s.markers)
            found += [
                p for p in (s.origin, *s.primary[1:], *s.secondary[1:]) if p not in self.joints
            ]
        return list(dict.fromkeys(found))


def read_tree_template(path) -> TreeTemplate:
    """Read and check a tree template (see the module doc)."""
    document, reader = read_toml(path)
    reader.no_unknown_keys(document, ("kind", "name", "joints", "segments"), (), "the template")
    joints = read_joint_rules(document, reader)
    entries = document.get("segments")
    if not isinstance(entries, list) or not entries:
        reader.fail(("segments",), "a tree template needs [[segments]] tables, parents first")
    keys = ("name", "parent", "joint", "rotations", "translations", "coordinates", "ranges",
            "markers", "origin", "primary", "secondary", "signs", "zero", "reported")  # fmt: skip
    segments, names = [], []
    for index, entry in enumerate(entries):
        path = ("segments", index)
        entry = reader.table(entry, path, f"segment {index + 1}")
        reader.no_unknown_keys(entry, keys, path, f"segment {index + 1}")
        for key in ("name", "joint", "markers", "origin", "primary", "secondary"):
            if key not in entry:
                reader.fail(path, f"segment {index + 1} has no key {key!r}")
        name = reader.name(entry["name"], path + ("name",), f"name of segment {index + 1}")
        parent = entry.get("parent")
        if parent is not None and parent not in names:
            reader.fail(path + ("parent",), f"segment {name}: parent {parent!r} is not above it")
        if (parent is None) != (index == 0):
            reader.fail(path, f"segment {name}: the first segment, and only it, has no parent")
        if entry["joint"] not in JOINTS:
            reader.fail(path + ("joint",), f"segment {name}: joint is one of {tuple(JOINTS)}")
        for axis_key in ("primary", "secondary"):
            value = entry[axis_key]
            if not (
                isinstance(value, list)
                and len(value) == 3
                and all(isinstance(v, str) for v in value)
                and value[0] in AXIS
            ):
                reader.fail(
                    path + (axis_key,),
                    f'segment {name}: {axis_key} is ["x"|"y"|"z", FROM, TO], got {value!r}',
                )
        if entry["primary"][0] == entry["secondary"][0]:
            reader.fail(path, f"segment {name}: primary and secondary are the same axis")
        markers = entry["markers"]
        if not isinstance(markers, list) or not all(isinstance(m, str) for m in markers):
            reader.fail(path + ("markers",), f"segment {name}: markers is a list of labels")
        ranges = entry.get("ranges")
        n_dof = sum(JOINTS[entry["joint"]])
        signs = entry.get("signs", [1] * n_dof)
        if (
            not isinstance(signs, list)
            or len(signs) != n_dof
            or any(v not in (1, -1) for v in signs)
        ):
            reader.fail(path + ("signs",), f"segment {name}: signs is {n_dof} of 1 or -1")
        if entry.get("zero", "static") not in ("static", "none"):
            reader.fail(path + ("zero",), f'segment {name}: zero is "static" or "none"')
        reported = entry.get("reported", list(entry.get("coordinates", [])) or None)
        if reported is not None and (not isinstance(reported, list) or len(reported) != n_dof):
            reader.fail(path + ("reported",), f"segment {name}: reported names {n_dof} coordinates")
        segments.append(
            SegmentSpec(
                name,
                parent,
                entry["joint"],
                str(entry.get("rotations", "")),
                str(entry.get("translations", "")),
                tuple(entry.get("coordinates", ())),
                None if ranges is None else tuple(tuple(r) for r in ranges),
                tuple(markers),
                entry["origin"],
                tuple(entry["primary"]),
                tuple(entry["secondary"]),
                tuple(signs),
                entry.get("zero") == "static",
                None if reported is None else tuple(reported),
            )
        )
        names.append(name)
    return TreeTemplate(reader.source, document.get("name", "tree"), joints, tuple(segments))


def anatomical_frame(origin, primary, secondary, primary_axis: str, secondary_axis: str):
    """The rotation (..., 3, 3) whose ``primary_axis`` column is ``primary`` (unit) and
    whose ``secondary_axis`` column is ``secondary`` made perpendicular to it."""
    a, b = AXIS[primary_axis], AXIS[secondary_axis]
    c = 3 - a - b
    e_a = primary / np.linalg.norm(primary, axis=-1, keepdims=True)
    e_b = secondary - np.sum(secondary * e_a, axis=-1, keepdims=True) * e_a
    e_b = e_b / np.linalg.norm(e_b, axis=-1, keepdims=True)
    cyclic = (b - a) % 3 == 1
    e_c = np.cross(e_a, e_b) if cyclic else np.cross(e_b, e_a)
    columns = [None] * 3
    columns[a], columns[b], columns[c] = e_a, e_b, e_c
    return np.stack(columns, axis=-1)


@dataclass(frozen=True, eq=False)
class TreeCalibration:
    """The calibrated tree, the static trial's frames used, each marker's spread
    and each joint's misfit of the static relative rotation, the static posture
    (``static_q``, m and rad), and the coordinates as reported (sign, zero)."""

    model: TreeModel
    n_frames: int
    positions_sd_m: dict
    joint_misfit_deg: dict
    static_q: np.ndarray
    reported: tuple = ()


def calibrate_tree(template: TreeTemplate, static: MarkerTable) -> TreeCalibration:
    """The tree of ``template`` from the static trial (see the module doc)."""
    from bayesik.ls.tree import _joint_angles

    labels = template.labels()
    index, _ = match_labels(labels, static.labels, static.source, template.source)
    lab = {
        label: np.asarray(static.positions_m)[:, i] for label, i in zip(labels, index, strict=True)
    }

    def point(label):
        return lab[label]

    points = dict(lab)
    points.update(joint_centres(template.joints, point, static.n_frames))
    needed = set()
    for s in template.segments:
        needed |= {s.origin, *s.primary[1:], *s.secondary[1:], *s.markers}
    missing = sorted(needed - set(points))
    if missing:
        raise BadInput(f"{template.source}: {missing} are neither joints nor markers of the file")
    seen = np.all([np.isfinite(points[p]).all(axis=-1) for p in sorted(needed)], axis=0)
    if not seen.any():
        raise BadInput(f"{static.source}: no static frame shows every point the template needs")
    p = {name: points[name][seen] for name in needed}
    frames, origins = {}, {}
    for s in template.segments:
        frames[s.name] = anatomical_frame(
            p[s.origin],
            p[s.primary[2]] - p[s.primary[1]],
            p[s.secondary[2]] - p[s.secondary[1]],
            s.primary[0],
            s.secondary[0],
        )
        origins[s.name] = p[s.origin]
    segments, spreads, misfits, static_q = [], {}, {}, []
    model_frames = {}
    for s in template.segments:
        n_t, n_r = JOINTS[s.joint]
        rotations = s.rotations.upper() or "ZXY"[:n_r]
        translations = s.translations.upper() or "XYZ"[:n_t]
        if s.parent is None:
            offset_m = np.zeros(3)
            model_frames[s.name] = frames[s.name]
            relative = frames[s.name]
            shift = origins[s.name]
        else:
            parent_r = model_frames[s.parent]
            offset_m = np.einsum("fji,fj->fi", parent_r, origins[s.name] - origins[s.parent]).mean(
                0
            )
            relative = np.swapaxes(parent_r, -1, -2) @ frames[s.name]
            shift = np.zeros_like(origins[s.name])
        angles = _joint_angles(relative, rotations) if rotations else np.zeros((len(relative), 0))
        turned = np.broadcast_to(np.eye(3), relative.shape).copy()
        for k, axis in enumerate(rotations):
            turned = turned @ so3.axis_rotation("XYZ".index(axis), angles[:, k])
        if s.parent is not None:
            model_frames[s.name] = model_frames[s.parent] @ turned
            misfits[s.name] = float(np.degrees(np.median(so3.angular_distance(turned, relative))))
        values = [shift[:, "XYZ".index(a)] for a in translations] + list(angles.T)
        static_q += [np.mean(v) for v in values]
        frame = model_frames[s.name]
        local = {m: np.einsum("fji,fj->fi", frame, p[m] - origins[s.name]) for m in s.markers}
        means = {m: v.mean(axis=0) for m, v in local.items()}
        spreads.update(
            {
                m: float(np.sqrt(np.mean(np.sum((v - means[m]) ** 2, axis=-1))))
                for m, v in local.items()
            }
        )
        ranges = None
        if s.ranges is not None:
            scale = [1.0] * n_t + [np.pi / 180.0] * n_r
            ranges = tuple((lo * k, hi * k) for (lo, hi), k in zip(s.ranges, scale, strict=True))
        segments.append(
            Segment(
                s.name,
                s.parent,
                s.joint,
                rotations,
                translations,
                offset_m=tuple(offset_m),
                markers=tuple((m, tuple(means[m])) for m in s.markers),
                coordinates=s.coordinates,
                ranges=ranges,
            )
        )
    model = TreeModel(tuple(segments), name=template.name)
    static_q = np.array(static_q)
    reported, d = [], 0
    for spec, segment in zip(template.segments, model.segments, strict=True):
        for k, parameter in enumerate(segment.coordinates):
            zero = static_q[d] if spec.zero_static else 0.0
            name = spec.reported[k] if spec.reported else parameter
            sign = spec.signs[k] if spec.signs else 1
            if (name, sign, zero) != (parameter, 1, 0.0):
                angle = bool(model.angle_mask[d])
                reported.append(NamedCoordinate(name, parameter, sign, float(zero), angle))
            d += 1
    return TreeCalibration(model, int(seen.sum()), spreads, misfits, static_q, tuple(reported))


def write_calibrated_tree(template_path, static_path, out_path, overwrite: bool = False):
    """Calibrate a tree template on a static trial and write the ``.bioMod``; returns
    the :class:`TreeCalibration`. The text is read back before it is written."""
    import pathlib

    from bayesik.io.biomod import biomod_text, parse_biomod
    from bayesik.io.output import write_text_atomic

    out = pathlib.Path(out_path)
    if out.exists() and not overwrite:
        raise BadInput(
            f"{out} exists: choose another name, or overwrite it", argument="overwrite",
            suggestion=True,
        )  # fmt: skip
    if out.suffix.lower() != ".biomod":
        raise BadInput(f"{out}: a tree template is written as a .bioMod file", argument="out")
    template = read_tree_template(template_path)
    calibration = calibrate_tree(template, read_marker_table(static_path))
    header = [
        f"// Calibrated by bayesik calibrate from {static_path} ({calibration.n_frames} static "
        f"frames) with the template {template_path}.",
        "// Marker spreads over the static frames (mm): "
        + ", ".join(f"{m} {1e3 * v:.2f}" for m, v in calibration.positions_sd_m.items()),
        "// Joints' misfit of the static relative rotation (deg): "
        + (", ".join(f"{k} {v:.1f}" for k, v in calibration.joint_misfit_deg.items()) or "none"),
    ]
    text = "\n".join(header) + "\n" + biomod_text(calibration.model, calibration.reported)
    parse_biomod(text, str(out))
    write_text_atomic(out, text)
    return calibration
