"""A fitted recording as OpenSim reads it: ``.mot`` and ``.sto`` files, and marker residuals.

Written beside ``estimates.csv`` by :func:`~bayesik.recording.write_fit`:

- ``ik_ls.mot`` (LS) and ``ik.mot`` (posterior mean): OpenSim Storage,
  ``inDegrees=yes``, ``time`` first, then one column per coordinate in the
  model's order: a named coordinate (``[coordinates]`` of the model file)
  where one reads the parameter, else the raw parameter; angles in degrees,
  positions in metres;
- ``ik_sd.sto``: the posterior sd and 95% bounds of each coordinate;
- ``ik_marker_errors.sto``: OpenSim's columns ``total_squared_error``,
  ``marker_error_RMS`` and ``marker_error_max`` (m^2, m, m), over the markers
  seen in a frame (a missing marker lowers the count, it adds no zero), and
  ``worst_marker``, the 1-based index of the marker with the largest error
  among the model's markers (listed in the header); ``marker_residuals.csv``
  gives every marker's error (m) and the worst one's name.

An LS-only fit writes ``ik_ls.mot``, ``ik_marker_errors.sto`` and
``marker_residuals.csv``. A trajectory fit adds ``ik_velocity.sto``: each
coordinate's posterior mean velocity (deg/s, m/s), its sd and 95% bounds.
"""

from __future__ import annotations

import pathlib
import warnings

import numpy as np
import pandas as pd

from bayesik.io import Recording
from bayesik.io.model_file import NamedCoordinate
from bayesik.io.opensim import write_storage
from bayesik.io.tables import write_csv_atomic
from bayesik.recording.table import reported_parameters


def coordinates_of(model_file) -> list[NamedCoordinate]:
    """The coordinates of the ``.mot`` files, in the model's order: each parameter's
    named coordinate(s), or the raw parameter (zero 0, sign 1) where none reads it
    (a 3D cluster's: its angles and translation as ``estimates.csv`` reports them)."""
    model = model_file.model
    if model.kind == "rigid3d":
        names, mask = reported_parameters(model_file)
        return [NamedCoordinate(n, n, 1, 0.0, bool(a)) for n, a in zip(names, mask, strict=True)]
    named = {}
    for coordinate in model_file.coordinates:
        named.setdefault(coordinate.parameter, []).append(coordinate)
    columns = []
    for name, is_angle in zip(model.param_names, model.angle_mask, strict=True):
        columns += named.get(name, [NamedCoordinate(name, name, 1, 0.0, bool(is_angle))])
    return columns


def frame_times(recording: Recording) -> np.ndarray:
    """Each frame's time (s): the file's, else frame / rate, else the frame number."""
    data = recording.data
    if data.time is not None:
        return np.asarray(data.time, dtype=float)
    frames = np.arange(recording.n_frames, dtype=float)
    return frames / data.rate_hz if data.rate_hz else frames


def _values(coordinate: NamedCoordinate, table: pd.DataFrame, suffix: str) -> np.ndarray:
    return coordinate.of(table[f"{coordinate.parameter}_{suffix}"].to_numpy(dtype=float))


def write_lab_outputs(
    folder,
    recording: Recording,
    table: pd.DataFrame,
    residual_m,
    bayes: bool,
    velocities: bool = False,
):
    """Write the OpenSim files and ``marker_residuals.csv`` of a fit into ``folder``.

    Parameters
    ----------
    folder : path-like
    recording : Recording
    table : DataFrame
        The fit's per-frame table (``estimates.csv``).
    residual_m : ndarray, shape (n_frames, n_markers, 2 or 3)
        LS residuals (m), NaN where missing or not fitted.
    bayes : bool
        Whether the fit ran B-IK (``ik.mot`` and ``ik_sd.sto`` too).
    velocities : bool
        Whether the table holds velocities (a trajectory fit: ``ik_velocity.sto``).

    Returns
    -------
    list of str
        The names of the files written.
    """
    return write_storage_files(
        folder,
        frame_times(recording),
        coordinates_of(recording.model_file),
        recording.model.marker_names,
        table,
        residual_m,
        bayes,
        velocities,
    )


def write_storage_files(
    folder, time, coordinates, marker_names, table, residual_m, bayes: bool, velocities=False
):
    """:func:`write_lab_outputs` given the frames' ``time``, the ``coordinates``
    (:class:`~bayesik.io.model_file.NamedCoordinate`, in file order) and the
    markers' names, for any model (a 3D tree's too)."""
    folder = pathlib.Path(folder)
    written = []

    def motion(name: str, suffix: str) -> None:
        columns = {"time": time} | {c.name: _values(c, table, suffix) for c in coordinates}
        write_storage(folder / name, columns, name=pathlib.Path(name).stem, in_degrees=True)
        written.append(name)

    motion("ik_ls.mot", "ls")
    if bayes:
        motion("ik.mot", "mean")
        columns = {"time": time}
        for c in coordinates:
            scale = np.degrees(1.0) if c.is_angle else 1.0
            raw = (
                table[f"{c.parameter}_{end}"].to_numpy(dtype=float) for end in ("ci_low", "ci_high")
            )
            columns[f"{c.name}_sd"] = scale * table[f"{c.parameter}_sd"].to_numpy(dtype=float)
            columns[f"{c.name}_ci_low"], columns[f"{c.name}_ci_high"] = c.interval(*raw)
        write_storage(folder / "ik_sd.sto", columns, name="ik_sd", in_degrees=True)
        written.append("ik_sd.sto")
    if velocities:
        columns = {"time": time}
        for c in coordinates:
            raw = {
                end: table[f"{c.parameter}_vel_{end}"].to_numpy(dtype=float)
                for end in ("mean", "sd", "ci_low", "ci_high")
            }
            columns[c.name] = c.rate(raw["mean"])
            columns[f"{c.name}_sd"] = np.abs(c.rate(raw["sd"]))
            columns[f"{c.name}_ci_low"], columns[f"{c.name}_ci_high"] = c.rate_interval(
                raw["ci_low"], raw["ci_high"]
            )
        write_storage(folder / "ik_velocity.sto", columns, name="ik_velocity", in_degrees=True)
        written.append("ik_velocity.sto")

    markers = marker_names
    error = np.linalg.norm(residual_m, axis=-1)  # (n_frames, n_markers), NaN where missing
    seen = np.isfinite(error)
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # frames with no marker fitted
        squared = np.where(seen, error**2, 0.0).sum(axis=-1)
        count = seen.sum(axis=-1)
        rms = np.sqrt(squared / count)
        worst = np.argmax(np.where(seen, error, -1.0), axis=-1)
        largest = np.where(count > 0, error[np.arange(len(worst)), worst], np.nan)
    fitted = count > 0
    write_storage(
        folder / "ik_marker_errors.sto",
        {
            "time": time,
            "total_squared_error": np.where(fitted, squared, np.nan),
            "marker_error_RMS": rms,
            "marker_error_max": largest,
            "worst_marker": np.where(fitted, worst + 1.0, np.nan),
        },
        name="ik_marker_errors",
        in_degrees=False,
        header={"markers": ",".join(markers)},
    )
    written.append("ik_marker_errors.sto")
    residuals = pd.DataFrame({"frame": np.arange(len(time)), "time": time})
    for k, marker in enumerate(markers):
        residuals[f"{marker}_residual_m"] = error[:, k]
    residuals["worst_marker"] = np.where(fitted, np.asarray(markers, dtype=object)[worst], "")
    write_csv_atomic(residuals, folder / "marker_residuals.csv")
    written.append("marker_residuals.csv")
    return written
