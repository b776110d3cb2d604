"""Reading the points of a C3D file (the lab's binary standard) through ezc3d.

ezc3d (imported on first use) decodes the file; this module takes its
labelled points into a :class:`MarkerTable`:

- labels from ``POINT:LABELS``, continued in ``LABELS2``, ``LABELS3``, ...
  past 255 points; points the file lists as model outputs (``POINT:ANGLES``,
  ``FORCES``, ``MOMENTS``, ``POWERS``, ``SCALARS``, ``REACTIONS``) are left
  out, since they are not positions;
- a point is missing where its residual is negative (the standard's mark of
  an invalid point), where a coordinate is not finite, or where all three
  coordinates are exactly zero (the way many systems write a gap);
- ``POINT:UNITS`` (mm or m) gives the scale to metres, ``POINT:RATE`` the
  rate, and frame ``k`` (counted from the file's first frame, numbered 1
  in most files) is at ``(k - 1) / rate`` seconds, the convention of
  OpenSim's and Kinetics Toolkit's readers.

ezc3d reads a file cut short without complaint, so the frames it returns are
checked against the frame range of the file's header.
"""

from __future__ import annotations

import struct

import numpy as np

from bayesik.io.marker_table import LabFileError, MarkerTable
from bayesik.io.text import os_errors_named, refuse_special
from bayesik.units import LENGTH_UNITS

MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
"""``POINT`` parameters listing points that are model outputs, not positions."""

_PARAMETER_KEY = 0x50
"""The second byte of every C3D file (the standard's check byte)."""

_PROCESSOR_MIPS = 86
"""Processor type of a big-endian file (84 Intel and 85 DEC are little-endian)."""

_ERRORS_OF_EZC3D = (OSError, RuntimeError, ValueError, IndexError, TypeError)


def _header_bytes(path, source: str) -> bytes:
    """The first 512-byte block and the parameter block's first bytes; missing files refused."""
    with os_errors_named(source):
        refuse_special(path)
    with os_errors_named(source), open(path, "rb") as handle:
        head = handle.read(512)
        if len(head) < 512:
            raise LabFileError(f"{source}: not a C3D file ({len(head)} bytes, too short)")
        if head[1] != _PARAMETER_KEY:
            raise LabFileError(f"{source}: not a C3D file (no C3D header in its first block)")
        handle.seek(max(head[0] - 1, 0) * 512)
        return head + handle.read(4)


def _header_frame_range(head: bytes) -> tuple[int, int]:
    """First and last frame numbers in the file's header (words 4 and 5)."""
    order = ">" if len(head) >= 516 and head[515] == _PROCESSOR_MIPS else "<"
    return struct.unpack_from(f"{order}HH", head, 6)


def _value(group, name: str, default=None):
    entry = group.get(name) if group is not None else None
    if entry is None:
        return default
    return entry["value"]


def _labels(point, n_points: int, source: str) -> list[str]:
    labels = list(_value(point, "LABELS", []))
    k = 2
    while f"LABELS{k}" in point:
        labels.extend(_value(point, f"LABELS{k}"))
        k += 1
    labels = [str(label).strip() for label in labels]
    if len(labels) < n_points:
        raise LabFileError(f"{source}: POINT:LABELS names {len(labels)} of its {n_points} points")
    labels = labels[:n_points]
    seen: dict[str, int] = {}
    for k, label in enumerate(labels):
        if not label:
            raise LabFileError(f"{source}: point {k + 1} has an empty label (POINT:LABELS)")
        if label in seen:
            raise LabFileError(
                f"{source}: label {label!r} names points {seen[label] + 1} and {k + 1} "
                "(POINT:LABELS)"
            )
        seen[label] = k
    return labels


def _units(point, source: str) -> str:
    units = [str(unit).strip() for unit in _value(point, "UNITS", [])]
    if not units or not units[0]:
        raise LabFileError(f"{source}: no POINT:UNITS (bayesik needs the points in mm or m)")
    if units[0].lower() not in LENGTH_UNITS:
        raise LabFileError(
            f"{source}: POINT:UNITS is {units[0]!r}; bayesik reads C3D points in "
            f"{' or '.join(LENGTH_UNITS)}"
        )
    return units[0].lower()


def _rate(point, c3d) -> float | None:
    """``POINT:RATE``, else the header's rate; None if neither is positive."""
    rate = _value(point, "RATE")
    rate_hz = float(np.ravel(rate)[0]) if rate is not None and np.size(rate) else 0.0
    if not rate_hz > 0:
        rate_hz = float(c3d["header"]["points"]["frame_rate"])
    return rate_hz if rate_hz > 0 and np.isfinite(rate_hz) else None


def _first_frame(c3d) -> int:
    """The file's number of its first frame: the header's, or TRIAL:ACTUAL_START_FIELD past 65535.

    The header holds 16 bits; Vicon's ``ACTUAL_START_FIELD`` (two 16-bit
    words, low first) holds larger numbers. Below that the header is trusted,
    since a program that rewrites a file (cutting frames, say) rewrites the
    header and may copy ``TRIAL`` as it was.
    """
    header = int(c3d["header"]["points"]["first_frame"]) + 1  # ezc3d counts from 0
    start = _value(c3d["parameters"].get("TRIAL"), "ACTUAL_START_FIELD")
    if start is not None and np.size(start) >= 2:
        low, high = (int(word) & 0xFFFF for word in np.ravel(start)[:2])
        if high:
            return low + (high << 16)
    return header


def read_c3d(path) -> MarkerTable:
    """Read the labelled points of a C3D file into metres.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    MarkerTable
        ``time_s`` is ``(first_frame - 1 + arange(n_frames)) / rate_hz``
        (None without a rate), ``units_in`` the file's ``POINT:UNITS``.

    Raises
    ------
    InputFileError
        A missing file or a directory.
    LabFileError
        Not a C3D file, one ezc3d cannot decode, one cut short, units other
        than mm or m, or labels missing, empty or repeated.
    """
    source = str(path)
    head = _header_bytes(path, source)
    import ezc3d

    try:
        c3d = ezc3d.c3d(source)
    except _ERRORS_OF_EZC3D as problem:
        reason = str(problem).splitlines()[0] if str(problem) else type(problem).__name__
        raise LabFileError(f"{source}: not a readable C3D file ({reason})") from None
    point = c3d["parameters"].get("POINT")
    if point is None:
        raise LabFileError(f"{source}: no POINT group (a C3D file's points are described there)")
    points = c3d["data"]["points"]
    n_points, n_frames = points.shape[1], points.shape[2]
    if n_points == 0:
        raise LabFileError(f"{source}: no points (a C3D file without marker trajectories)")
    first, last = _header_frame_range(head)
    if last >= first and n_frames < last - first + 1:
        raise LabFileError(
            f"{source}: cut short: its header gives frames {first} to {last} "
            f"({last - first + 1}), the file holds {n_frames}"
        )
    labels = _labels(point, n_points, source)

    units_in = _units(point, source)
    rate_hz = _rate(point, c3d)

    xyz = np.ascontiguousarray(points[:3].transpose(2, 1, 0), dtype=float)  # (frames, points, 3)
    residuals = c3d["data"]["meta_points"]["residuals"]
    missing = ~np.isfinite(xyz).all(axis=-1) | (xyz == 0).all(axis=-1)
    if residuals.size:
        missing |= residuals[0].T < 0
    xyz *= LENGTH_UNITS[units_in]
    xyz[missing] = np.nan

    outputs = set()
    for name in MODEL_OUTPUT_GROUPS:
        outputs.update(str(label).strip() for label in _value(point, name, []) or [])
    keep = [k for k, label in enumerate(labels) if label not in outputs]
    first_frame = _first_frame(c3d)
    time_s = None if rate_hz is None else (first_frame - 1 + np.arange(n_frames)) / rate_hz
    return MarkerTable(
        labels=tuple(labels[k] for k in keep),
        positions_m=xyz[:, keep],
        time_s=time_s,
        rate_hz=rate_hz,
        units_in=units_in,
        source=source,
        first_frame=first_frame,
        dropped_labels=tuple(label for label in labels if label in outputs),
    )
