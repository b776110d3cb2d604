"""A lab file's labelled 3D trajectories read into a model: labels matched, plane projected.

A model names its markers; a lab file (TRC, C3D) may carry many more, and its
labels may carry a subject prefix (``Subject:RKNE``). :func:`match_labels`
finds each model marker's label: the same label, or else the only label that
is the same after its prefix (up to the last ``:``). Labels no marker reads are
ignored and listed. :func:`planar_data` then projects the matched markers on
the model's plane (:class:`~bayesik.io.model_file.Plane`), keeping what the
projection drops: each marker's distance along the plane's normal from its
median, so a movement out of the plane can be reported.
"""

from __future__ import annotations

import dataclasses
import difflib
import warnings

import numpy as np

from bayesik.io.errors import ColumnNameError, UnknownMarkerError
from bayesik.io.markers import MarkerData
from bayesik.io.model_file import Plane


def _bare(label: str) -> str:
    """A label without its subject prefix: ``Subject:RKNE`` -> ``RKNE``."""
    return label.rsplit(":", 1)[-1].strip()


def match_labels(
    marker_names, labels, source: str, model_source: str = "the model"
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Each model marker's index among a file's ``labels``, and the labels left unread.

    Raises
    ------
    ColumnNameError
        A label the file gives twice, or two prefixed labels a marker could mean.
    UnknownMarkerError
        A model marker with no label, naming the file's nearest labels.
    """
    labels = [str(label).strip() for label in labels]
    seen: dict[str, int] = {}
    for index, label in enumerate(labels):
        if label in seen:
            raise ColumnNameError(f"{source}: label {label!r} appears twice")
        seen[label] = index
    bare: dict[str, list[int]] = {}
    for index, label in enumerate(labels):
        bare.setdefault(_bare(label), []).append(index)
    indices = []
    for name in marker_names:
        if name in seen:
            indices.append(seen[name])
            continue
        candidates = bare.get(_bare(name), [])
        if len(candidates) == 1:
            indices.append(candidates[0])
            continue
        if len(candidates) > 1:
            options = ", ".join(repr(labels[i]) for i in candidates)
            raise ColumnNameError(
                f"{source}: marker {name!r} of {model_source} could be any of {options}; "
                "name it in full (with its prefix) in the model file"
            )
        near = difflib.get_close_matches(_bare(name), list(bare), n=3, cutoff=0.5)
        folded = [label for label in labels if _bare(label).lower() == _bare(name).lower()]
        hint = (
            f"; nearest labels: {', '.join(repr(labels[bare[n][0]]) for n in near)}" if near else ""
        )
        if folded:
            hint = f"; {folded[0]!r} differs only in case" + hint
        raise UnknownMarkerError(f"{source}: no label for marker {name!r} of {model_source}{hint}")
    used = set(indices)
    return np.array(indices, dtype=int), tuple(
        label for i, label in enumerate(labels) if i not in used
    )


def planar_data(table, model, plane: Plane, model_source: str = "the model") -> MarkerData:
    """The markers of ``model`` from a lab file's ``table``, in the model's plane.

    Parameters
    ----------
    table : MarkerTable
        Labelled trajectories (m), shape (n_frames, n_labels, 3).
    model : ChainModel or RotationModel
    plane : Plane
    model_source : str
        How messages name the model.

    Returns
    -------
    MarkerData
        With ``rate_hz``, ``file_labels``, ``ignored_labels`` and
        ``out_of_plane_m`` filled in.
    """
    data = lab_data(table, model, model_source)
    positions = data.markers_m
    markers = plane.project(positions)
    markers[~np.all(np.isfinite(markers), axis=-1)] = np.nan
    across = positions[..., plane.normal]
    with warnings.catch_warnings():  # a never-seen marker's median is NaN: no warning
        warnings.simplefilter("ignore", RuntimeWarning)
        out_of_plane = across - np.nanmedian(across, axis=0)
    return dataclasses.replace(data, markers_m=markers, out_of_plane_m=out_of_plane)


def lab_data(table, model, model_source: str = "the model") -> MarkerData:
    """The markers of ``model`` from a lab file's ``table`` in 3D, in the model's order
    (a 3D cluster's data; :func:`planar_data` projects them for a planar model)."""
    index, ignored = match_labels(model.marker_names, table.labels, table.source, model_source)
    positions = np.array(np.asarray(table.positions_m)[:, index], dtype=float)
    positions[~np.all(np.isfinite(positions), axis=-1)] = np.nan
    return MarkerData(
        positions,
        None if table.time_s is None else np.asarray(table.time_s, dtype=float),
        table.source,
        rate_hz=table.rate_hz,
        file_labels=tuple(table.labels[i] for i in index),
        ignored_labels=ignored,
    )
