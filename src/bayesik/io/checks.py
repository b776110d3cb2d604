"""Checks of a recording's marker data against its model."""

from __future__ import annotations

import math

import numpy as np

from bayesik.io.errors import (
    EmptyFileError,
    ReferenceFrameError,
    UnidentifiableRotationError,
    UnitsError,
)
from bayesik.io.markers import MarkerData
from bayesik.io.model_file import COINCIDENT_M

SPACING_TOLERANCE = 1.5
"""Data marker spacing may differ from the model's by at most this factor."""


def marker_spacing_ratio(model, data: MarkerData) -> float:
    """Median ratio of measured to modelled distances between markers of one rigid group.

    NaN when the model gives no local positions or no pair is ever measured.
    """
    ratios = []
    present = data.present
    for _, index, local in model.marker_groups():
        if local is None:
            continue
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


def check_units(model, data: MarkerData, units: str, model_source: str = "the model") -> float:
    """Refuse data whose marker spacing disagrees with the model's; return the ratio.

    Raises
    ------
    UnitsError
        When the median ratio of measured to modelled marker distances is
        outside ``[1 / SPACING_TOLERANCE, SPACING_TOLERANCE]``. Near 1000 or
        1/1000 the message names the likely mix-up, and where reading the data
        in other units would fix it, ``argument="units"`` and the
        ``suggestion`` say which.
    """
    ratio = marker_spacing_ratio(model, data)
    if math.isnan(ratio) or 1 / SPACING_TOLERANCE <= ratio <= SPACING_TOLERANCE:
        return ratio
    spacing = (
        f"{data.source}: markers are {ratio:.4g} times as far apart as {model_source} places "
        f"them (data read in {'its own units' if units == 'file' else units})"
    )
    if 300 <= ratio <= 3000 and units == "m":
        raise UnitsError(
            f"{spacing}: the data look like millimetres", argument="units", suggestion="mm"
        )
    if 1 / 3000 <= ratio <= 1 / 300 and units == "mm":
        raise UnitsError(f"{spacing}: the data look like metres", argument="units", suggestion="m")
    if 1 / 3000 <= ratio <= 1 / 300:
        raise UnitsError(f"{spacing}: is {model_source} in millimetres? it must be in metres")
    if units == "file":  # a TRC or C3D file states its units: no other to suggest
        raise UnitsError(f"{spacing}: check the file's units and the model file's (metres)")
    raise UnitsError(
        f"{spacing}: check the units (data in m or mm, model file in metres)", argument="units"
    )


def check_rotation_reference(data: MarkerData, reference_frame: int) -> None:
    """Refuse a reference frame whose markers cannot orient the body.

    In the plane two distinct points fix a rigid motion, so collinear markers
    still identify the rotation; coincident ones (all within
    :data:`~bayesik.io.model_file.COINCIDENT_M` of their centroid) do not. In
    3D (a cluster's reference frame, markers ``(..., 3)``) three markers not
    on one line are needed.

    Raises
    ------
    ReferenceFrameError, EmptyFileError, UnidentifiableRotationError
    """
    if not 0 <= reference_frame < data.n_frames:
        raise ReferenceFrameError(
            f"{data.source}: reference frame {reference_frame} does not exist "
            f"(frames are numbered 0 to {data.n_frames - 1})",
            argument="reference_frame",
        )
    if data.n_frames < 2:
        raise EmptyFileError(
            f"{data.source}: a rotation needs a reference frame and at least one more frame"
        )
    markers = data.markers_m[reference_frame]
    present = markers[data.present[reference_frame]]
    if markers.shape[-1] == 3:
        # the rms spread across the line the markers lie nearest (0 with fewer than 3)
        off_line = 0.0
        if len(present) >= 3:
            centred = present - present.mean(axis=0)
            off_line = np.linalg.svd(centred, compute_uv=False)[1] / np.sqrt(len(present))
        if off_line < COINCIDENT_M:
            raise UnidentifiableRotationError(
                f"{data.source}: reference frame {reference_frame} has {len(present)} markers "
                f"present, {off_line * 1e3:.3g} mm off their line: a 3D cluster needs 3 "
                "markers not on one line"
            )
        return
    spread = (
        np.max(np.linalg.norm(present - present.mean(axis=0), axis=-1)) if len(present) else 0.0
    )
    if len(present) < 2 or spread < COINCIDENT_M:
        raise UnidentifiableRotationError(
            f"{data.source}: reference frame {reference_frame} has {len(present)} markers "
            f"present, spread {spread * 1e3:.3g} mm: coincident markers (or fewer than 2) "
            "cannot identify a rotation"
        )
