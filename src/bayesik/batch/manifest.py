"""A session's trials: a manifest CSV (one row per trial) or a glob with one model.

A manifest has the columns ``trial,markers,model`` (paths relative to the
manifest), or ``static,template`` in place of ``model`` (the model is then
calibrated from that static trial, as ``bayesik calibrate`` does), and
optionally any of :data:`OPTION_COLUMNS`, one trial's options for ``fit``
(an empty cell keeps the session's). Every problem is refused before any
trial runs, in one line naming the row.
"""

from __future__ import annotations

import csv
import glob
import pathlib
import re
from dataclasses import dataclass, field

from bayesik.io.errors import BadInput, ColumnNameError
from bayesik.io.text import open_text

REQUIRED = ("trial", "markers")
MODEL_COLUMNS = ("model", "static", "template")
OPTION_COLUMNS = {
    "units": str,
    "prior": str,
    "sampler": str,
    "seed": int,
    "bayes_every": int,
    "reference_frame": int,
    "misfit_mm": float,
}
"""Per-trial options a manifest may give, and their types."""

TRIAL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""A trial's name is its folder's: letters, digits, ``.``, ``_``, ``-``, at most 100,
not starting with a dot (so no hidden or parent folder)."""


class ManifestError(BadInput):
    """A manifest (or glob) that does not describe a session."""


@dataclass(frozen=True)
class Trial:
    """One trial of a session: its name, files and options for ``fit``.

    ``model``: the model file, or None when ``static`` and ``template``
    calibrate one; ``options``: the manifest's per-trial options (keys of
    :data:`OPTION_COLUMNS`), only those given.
    """

    name: str
    markers: pathlib.Path
    model: pathlib.Path | None = None
    static: pathlib.Path | None = None
    template: pathlib.Path | None = None
    options: dict = field(default_factory=dict)


def _check_name(name: str, where: str, seen: dict) -> None:
    if not TRIAL_NAME.fullmatch(name):
        raise ManifestError(
            f"{where}: trial name {name!r} is not a folder name bayesik writes (letters, "
            "digits, '.', '_', '-', at most 100, not starting with '.')"
        )
    folded = name.lower()  # two names one case apart would share a folder on macOS or Windows
    if folded in seen:
        raise ManifestError(f"{where}: trial {name!r} is named twice (also {seen[folded]})")
    seen[folded] = where


def read_manifest(path) -> list[Trial]:
    """The trials of the manifest CSV ``path``.

    Raises
    ------
    ManifestError, InputFileError
        One line naming the row and column.
    """
    path = pathlib.Path(path)
    base = path.parent.absolute()  # workers elsewhere resolve nothing against our folder
    with open_text(path) as handle:
        rows = [row for row in csv.reader(handle)]
    rows = [
        (number, row) for number, row in enumerate(rows, start=1) if any(c.strip() for c in row)
    ]
    if not rows:
        raise ManifestError(
            f"{path}: the manifest is empty (expected a header: trial,markers,model)"
        )
    (_, header), body = rows[0], rows[1:]
    header = [cell.strip() for cell in header]
    known = (*REQUIRED, *MODEL_COLUMNS, *OPTION_COLUMNS)
    for name in header:
        if name not in known:
            raise ColumnNameError(
                f"{path}: unknown column {name!r}; a manifest takes {', '.join(known)}"
            )
        if header.count(name) > 1:
            raise ColumnNameError(f"{path}: column {name!r} appears twice")
    for name in REQUIRED:
        if name not in header:
            raise ColumnNameError(
                f"{path}: no column {name!r} (a manifest needs trial,markers,model)"
            )
    if "model" not in header and not {"static", "template"} <= set(header):
        raise ColumnNameError(
            f"{path}: no column 'model' (or 'static' and 'template' to calibrate one)"
        )
    if not body:
        raise ManifestError(f"{path}: a header but no trials")
    trials, seen = [], {}
    for number, row in body:
        where = f"{path} line {number}"
        if len(row) != len(header):
            raise ManifestError(f"{where}: {len(row)} cells, but the header has {len(header)}")
        cells = {name: cell.strip() for name, cell in zip(header, row, strict=True)}
        for name in REQUIRED:
            if not cells[name]:
                raise ManifestError(f"{where}: column {name!r} is empty")
        _check_name(cells["trial"], where, seen)
        files = {
            name: base / cells[name] for name in ("markers", *MODEL_COLUMNS) if cells.get(name)
        }
        if "model" in files and ("static" in files or "template" in files):
            raise ManifestError(
                f"{where}: trial {cells['trial']!r} gives a model and a static trial to "
                "calibrate one: give one or the other"
            )
        if "model" not in files and not ("static" in files and "template" in files):
            raise ManifestError(
                f"{where}: trial {cells['trial']!r} has no model (give 'model', or 'static' "
                "and 'template')"
            )
        for name, file in files.items():
            if not file.is_file():
                raise ManifestError(f"{where}: {name} {str(file)!r} is not a file")
        options = {}
        for name, kind in OPTION_COLUMNS.items():
            text = cells.get(name, "")
            if not text:
                continue
            try:
                options[name] = kind(text)
            except ValueError:
                raise ManifestError(
                    f"{where}: {name} {text!r} is not a{'n integer' if kind is int else ' number'}"
                ) from None
            problem = _option_problem(name, options[name])
            if problem:
                raise ManifestError(f"{where}: {name} {text!r} {problem}")
        trials.append(
            Trial(
                cells["trial"],
                files["markers"],
                files.get("model"),
                files.get("static"),
                files.get("template"),
                options,
            )
        )
    return trials


def _option_problem(name: str, value) -> str:
    """Why a per-trial option's value cannot be used ("" if it can)."""
    from bayesik.bayes.settings import SAMPLER_NAMES
    from bayesik.recording.options import PRIOR_CHOICES
    from bayesik.units import LENGTH_UNITS

    choices = {"units": LENGTH_UNITS, "prior": PRIOR_CHOICES, "sampler": SAMPLER_NAMES}
    if name in choices and value not in choices[name]:
        return f"is not one of {', '.join(choices[name])}"
    if name in ("bayes_every", "reference_frame", "seed") and value < 0:
        return "must be 0 or more"
    if name == "misfit_mm" and not 0 < value < float("inf"):
        return "must be a positive number of mm"
    return ""


def trials_from_glob(pattern: str, model) -> list[Trial]:
    """One trial per marker file matching ``pattern``, all with the model file
    ``model``; each named by its file's name without the suffix (refused if
    two files share a name)."""
    paths = sorted(pathlib.Path(p).absolute() for p in glob.glob(pattern, recursive=True))
    paths = [p for p in paths if p.is_file()]
    if not paths:
        raise ManifestError(f"no marker file matches {pattern!r}")
    model = pathlib.Path(model).absolute()
    if not model.is_file():
        raise ManifestError(f"model {str(model)!r} is not a file")
    trials, seen = [], {}
    for path in paths:
        name = re.sub(r"[^A-Za-z0-9._-]", "_", path.stem).lstrip(".") or "trial"
        _check_name(name, str(path), seen)
        trials.append(Trial(name, path, model))
    return trials
