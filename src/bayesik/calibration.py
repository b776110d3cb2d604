"""A model file from a static trial: joint centres by rule, segments between them.

``bayesik calibrate --template TEMPLATE.toml --static FILE --out MODEL.toml``
reads a template that names, instead of lengths and positions,

- each **joint centre** by a rule over the static trial's markers (lab
  coordinates, m):

  - ``knee = { midpoint = ["R.Knee.Lat", "R.Knee.Med"] }``: the midpoint of
    two markers;
  - ``toe = { marker = "R.Toe.Tip" }``: a marker's own position;
  - ``origin = { point = [0.0, 0.9, 0.0] }``: an explicit lab point (m);
  - ``hip = { harrington = { side = "right", rasis = "R.ASIS", lasis =
    "L.ASIS", sacrum = "V.Sacral" } }``: Harrington et al. (2007)

  (Harrington's regression, in mm in the pelvis frame of the ASIS midpoint, x
  anterior, y superior, z right: x = -0.24 PD - 9.9, y = -0.30 PW - 10.9,
  z = +-(0.33 PW + 7.3), with PW the inter-ASIS distance and PD the distance
  from the ASIS midpoint to the PSIS midpoint, ``rpsis``/``lpsis``, or to a
  single ``sacrum`` marker);
- each **segment** by the joints it runs between (``from``, ``to``) and the
  markers it carries (their labels in the file);

and writes an ordinary model file: each segment's length (the mean distance
between its joint centres in the model's plane) and its markers' local
positions (the mean, over the static frames, of each marker in the segment's
frame: x from the proximal joint centre towards the distal one), with their
spread over the frames in comments. A ``[coordinates]`` entry may take
``zero = "static"``: its zero is then the parameter's value in the static
posture (the mean LS pose of the static frames). ``[priors]`` is copied.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from bayesik import ls
from bayesik.io.errors import BadInput
from bayesik.io.mapping import match_labels
from bayesik.io.marker_table import MarkerTable, read_marker_table
from bayesik.io.model_file import parse_model, read_plane, read_toml
from bayesik.io.output import write_text_atomic
from bayesik.kinematics import rotation_matrix
from bayesik.models import ChainModel
from bayesik.observation import ChainObservation
from bayesik.units import UNITS

JOINT_RULES = ("midpoint", "marker", "point", "harrington")


@dataclass(frozen=True)
class Segment:
    name: str
    proximal: str
    distal: str
    markers: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Template:
    """A calibration template (see the module docstring).

    ``joints``: name -> ``(rule, value)``; ``document``: the parsed TOML, for the
    tables copied through (``name``, ``description``, ``[coordinates]``,
    ``[priors]``).
    """

    source: str
    plane: object
    joints: dict
    segments: tuple[Segment, ...]
    document: dict = field(default_factory=dict)

    def labels(self) -> list[str]:
        """Every file label the template reads, joints' and segments' markers."""
        found = rule_labels(self.joints)
        for segment in self.segments:
            found += list(segment.markers)
        return list(dict.fromkeys(found))


def rule_labels(joints: dict) -> list[str]:
    """The file labels the joint rules of :func:`read_joint_rules` read, in order."""
    found = []
    for rule, value in joints.values():
        if rule == "midpoint":
            found += list(value)
        elif rule == "marker":
            found.append(value)
        elif rule == "harrington":
            found += [
                value[k] for k in ("rasis", "lasis", "sacrum", "rpsis", "lpsis") if k in value
            ]
    return found


def read_joint_rules(document: dict, reader) -> dict:
    """The ``[joints]`` table of a template: name -> ``(rule, value)``, checked."""
    joints = {}
    for name, spec in reader.table(document.get("joints", {}), ("joints",), "[joints]").items():
        path = ("joints", name)
        spec = reader.table(spec, path, f"joint {name}")
        given = [key for key in spec if key in JOINT_RULES]
        if len(given) != 1 or len(spec) != 1:
            reader.fail(path, f"joint {name} needs exactly one of {', '.join(JOINT_RULES)}")
        rule, value = given[0], spec[given[0]]
        if rule == "midpoint" and not (
            isinstance(value, list) and len(value) == 2 and all(isinstance(v, str) for v in value)
        ):
            reader.fail(path, f"midpoint of joint {name} needs two marker labels, got {value!r}")
        if rule == "marker" and not isinstance(value, str):
            reader.fail(path, f"marker of joint {name} must be a label, got {value!r}")
        if rule == "point" and not (
            isinstance(value, list)
            and len(value) == 3
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            reader.fail(path, f"point of joint {name} must be [x, y, z] in metres, got {value!r}")
        if rule == "harrington":
            value = reader.table(value, path, f"the Harrington rule of joint {name}")
            keys = ("side", "rasis", "lasis", "sacrum", "rpsis", "lpsis")
            reader.no_unknown_keys(value, keys, path, f"the Harrington rule of joint {name}")
            if value.get("side") not in ("right", "left"):
                reader.fail(path, f'side of joint {name} must be "right" or "left"')
            posterior = "sacrum" in value or {"rpsis", "lpsis"} <= set(value)
            if not ({"rasis", "lasis"} <= set(value) and posterior):
                reader.fail(
                    path,
                    f"the Harrington rule of joint {name} needs rasis, lasis and sacrum (or "
                    "rpsis and lpsis)",
                )
        joints[name] = (rule, value)
    return joints


def read_template(path) -> Template:
    """Read and check a calibration template.

    Raises
    ------
    InputFileError, ModelFileError
    """
    document, reader = read_toml(path)
    allowed = (
        "kind",
        "name",
        "description",
        "plane",
        "joints",
        "segments",
        "coordinates",
        "priors",
    )
    reader.no_unknown_keys(document, allowed, (), "the template")
    if document.get("kind", "chain") != "chain":
        reader.fail(("kind",), 'calibrate builds chains: kind must be "chain"')
    if "plane" not in document:
        reader.fail((), 'a template needs the model\'s plane, e.g. plane = ["X", "Y"]')
    plane = read_plane(document["plane"], reader)
    joints = read_joint_rules(document, reader)
    segments = []
    entries = document.get("segments")
    if not isinstance(entries, list) or not entries:
        reader.fail(("segments",), "a template needs [[segments]] tables, proximal to distal")
    for index, entry in enumerate(entries):
        path = ("segments", index)
        entry = reader.table(entry, path, f"segment {index + 1}")
        reader.no_unknown_keys(
            entry, ("name", "from", "to", "markers"), path, f"segment {index + 1}"
        )
        for key in ("name", "from", "to", "markers"):
            if key not in entry:
                reader.fail(path, f"segment {index + 1} has no key {key!r}")
        name = reader.name(entry["name"], path + ("name",), f"name of segment {index + 1}")
        for key in ("from", "to"):
            if entry[key] not in joints:
                reader.fail(
                    path + (key,),
                    f"segment {name} runs {key} joint {entry[key]!r}, which [joints] does not "
                    f"define (it has {', '.join(joints) or 'none'})",
                )
        markers = entry["markers"]
        if (
            not isinstance(markers, list)
            or len(markers) < 2
            or not all(isinstance(m, str) for m in markers)
        ):
            reader.fail(
                path + ("markers",), f"segment {name} needs a list of at least 2 marker labels"
            )
        if segments and segments[-1].distal != entry["from"]:
            reader.fail(
                path + ("from",),
                f"segment {name} starts at {entry['from']!r}, but the segment before ends at "
                f"{segments[-1].distal!r}: a chain's segments join end to start",
            )
        segments.append(Segment(name, entry["from"], entry["to"], tuple(markers)))
    return Template(reader.source, plane, joints, tuple(segments), document)


def _harrington(value: dict, point) -> np.ndarray:
    """Harrington et al. (2007) hip joint centre from the static markers (lab, m)."""
    right, left = point(value["rasis"]), point(value["lasis"])
    if "sacrum" in value:
        back = point(value["sacrum"])
    else:
        back = 0.5 * (point(value["rpsis"]) + point(value["lpsis"]))
    origin = 0.5 * (right + left)
    z = right - left
    width = np.linalg.norm(z, axis=-1, keepdims=True)
    z = z / width
    forward = origin - back
    x = forward - np.sum(forward * z, axis=-1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    depth = np.linalg.norm(origin - back, axis=-1, keepdims=True)
    pw, pd = width * 1e3, depth * 1e3  # the regression is in mm
    side = 1.0 if value["side"] == "right" else -1.0
    local = np.concatenate([-0.24 * pd - 9.9, -0.30 * pw - 10.9, side * (0.33 * pw + 7.3)], axis=-1)
    local *= 1e-3
    return origin + local[..., :1] * x + local[..., 1:2] * y + local[..., 2:] * z


def joint_centres(joints: dict, point, n_frames: int) -> dict:
    """Every joint centre of ``joints`` (:func:`read_joint_rules`) in every static
    frame, (n_frames, 3) (lab, m); ``point(label)`` gives a marker's."""
    centres = {}
    for name, (rule, value) in joints.items():
        if rule == "midpoint":
            centres[name] = 0.5 * (point(value[0]) + point(value[1]))
        elif rule == "marker":
            centres[name] = point(value)
        elif rule == "point":
            centres[name] = np.broadcast_to(np.asarray(value, dtype=float), (n_frames, 3))
        else:
            centres[name] = _harrington(value, point)
    return centres


@dataclass(frozen=True, eq=False)
class Calibration:
    """What :func:`calibrate` found (SI units): the model, and its spread over the frames.

    ``lengths_sd_m`` (segments,), ``positions_sd_m`` per segment (markers,) (the
    root-mean-square distance of a marker from its mean local position), the
    static trial's frames used, and the zero of each coordinate taken from the
    static posture (by name, m or rad).
    """

    model: ChainModel
    lengths_sd_m: np.ndarray
    positions_sd_m: tuple
    n_frames: int
    static_zeros: dict


def calibrate(template: Template, static: MarkerTable) -> Calibration:
    """Lengths and local marker positions of ``template``'s chain from a static trial.

    Raises
    ------
    BadInput
        A label the static trial lacks, or no frame where a segment's markers
        and joint centres are all seen.
    """
    labels = template.labels()
    index, _ = match_labels(labels, static.labels, static.source, template.source)
    lab = {
        label: np.asarray(static.positions_m)[:, i] for label, i in zip(labels, index, strict=True)
    }

    def point(label):
        return lab[label]

    centres = joint_centres(template.joints, point, static.n_frames)
    plane = template.plane
    lengths, lengths_sd, plates, spreads, names, markers = [], [], [], [], [], []
    used = np.ones(static.n_frames, dtype=bool)
    for segment in template.segments:
        proximal = plane.project(centres[segment.proximal])
        distal = plane.project(centres[segment.distal])
        seen = np.stack([plane.project(point(m)) for m in segment.markers], axis=1)
        ok = (
            np.isfinite(proximal).all(-1)
            & np.isfinite(distal).all(-1)
            & np.isfinite(seen).all((-2, -1))
        )
        if not ok.any():
            raise BadInput(
                f"{static.source}: no frame shows every marker and joint centre of segment "
                f"{segment.name} ({', '.join(segment.markers)})"
            )
        used &= ok
        axis = distal[ok] - proximal[ok]
        length = np.linalg.norm(axis, axis=-1)
        angle = np.arctan2(axis[:, 1], axis[:, 0])
        local = np.einsum("fji,fkj->fki", rotation_matrix(angle), seen[ok] - proximal[ok][:, None])
        mean_local = local.mean(axis=0)
        lengths.append(float(length.mean()))
        lengths_sd.append(float(length.std(ddof=1)) if len(length) > 1 else 0.0)
        plates.append(mean_local)
        spreads.append(np.sqrt(np.mean(np.sum((local - mean_local) ** 2, axis=-1), axis=0)))
        names.append(segment.name)
        markers += list(segment.markers)
    model = ChainModel(tuple(lengths), tuple(plates), tuple(names), tuple(markers))
    # the static posture: LS on the static frames (each marker at its label)
    obs = ChainObservation(
        model, np.stack([plane.project(point(m)) for m in markers], axis=1)[used]
    )
    fit = ls.fit_multistart(obs)
    zeros = {}
    for j, name in enumerate(model.param_names):
        values = fit.result.q[:, j]
        values = values[np.isfinite(values)]
        if model.angle_mask[j]:
            zeros[name] = float(np.arctan2(np.sin(values).mean(), np.cos(values).mean()))
        else:
            zeros[name] = float(values.mean())
    return Calibration(model, np.array(lengths_sd), tuple(spreads), int(used.sum()), zeros)


def _toml_key(name: str) -> str:
    """``name`` as a TOML key: bare where TOML allows (ASCII letters, digits, ``_``
    and ``-``), else quoted."""
    if re.fullmatch(r"[A-Za-z0-9_-]+", name):
        return name
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def model_text(template: Template, calibration: Calibration, static_source: str) -> str:
    """The model file (TOML) of ``calibration``, with its spread in comments."""
    document = template.document
    model = calibration.model
    lines = [
        f"# Calibrated by bayesik calibrate from {static_source} ({calibration.n_frames} static "
        f"frames) with the template {template.source}.",
        "# Lengths and positions in metres; after each, its spread over the static frames.",
        'kind = "chain"',
    ]
    for key in ("name", "description"):
        if key in document:
            lines.append(f"{key} = {_toml_value(document[key])}")
    lines.append(f"plane = {_toml_value(list(template.plane.names))}")
    for i, segment in enumerate(template.segments):
        lines += [
            "",
            "[[segments]]",
            f"name = {_toml_value(segment.name)}",
            f"length = {model.lengths_m[i]:.6f}  # sd {calibration.lengths_sd_m[i] * 1e3:.2f} mm; "
            f"{segment.proximal} to {segment.distal}",
            "[segments.markers]",
        ]
        for name, position, spread in zip(
            segment.markers, model.plates_m[i], calibration.positions_sd_m[i], strict=True
        ):
            lines.append(
                f"{_toml_key(name)} = [{position[0]:.6f}, {position[1]:.6f}]  # spread "
                f"{spread * 1e3:.2f} mm"
            )
    coordinates = document.get("coordinates", {})
    if coordinates:
        lines += ["", "[coordinates]"]
        for name, spec in coordinates.items():
            if isinstance(spec, dict) and spec.get("zero") == "static":
                spec = dict(spec)
                zero = calibration.static_zeros[spec["parameter"]]
                is_angle = bool(model.angle_mask[list(model.param_names).index(spec["parameter"])])
                unit = spec.get("unit", "deg" if is_angle else "m")
                spec["zero"] = round(zero / UNITS[unit], 6)
                spec["unit"] = unit
                lines.append(f"{_toml_key(name)} = {_toml_value(spec)}  # zero: the static posture")
            else:
                lines.append(f"{_toml_key(name)} = {_toml_value(spec)}")
    priors = document.get("priors", {})
    if priors:
        lines += ["", "[priors]"]
        lines += [f"{_toml_key(name)} = {_toml_value(spec)}" for name, spec in priors.items()]
    return "\n".join(lines) + "\n"


def write_calibrated_model(template_path, static_path, out_path, overwrite: bool = False):
    """Calibrate ``template_path`` on ``static_path`` and write the model file ``out_path``.

    The text is checked as a model file (:func:`~bayesik.io.model_file.parse_model`)
    before it is written, so what is written always loads and nothing is
    written that would not.

    Returns
    -------
    (Calibration, ModelFile)
    """
    import pathlib

    out = pathlib.Path(out_path)
    if out.exists() and not overwrite:
        raise BadInput(
            f"{out} exists: choose another name, or overwrite it",
            argument="overwrite",
            suggestion=True,
        )
    template = read_template(template_path)
    static = read_marker_table(static_path)
    calibration = calibrate(template, static)
    text = model_text(template, calibration, str(static_path))
    model_file = parse_model(text, str(out))
    write_text_atomic(out, text)
    return calibration, model_file
