"""The units the toolkit reads and writes, and their factors to SI (m, rad).

Everything inside bayesik is in metres and radians; these are the only
conversion factors, for files in other units and for display.
"""

from __future__ import annotations

import math

MM = 1e-3
"""One millimetre in metres."""

DEG = math.pi / 180
"""One degree in radians."""

LENGTH_UNITS = {"m": 1.0, "mm": MM}
"""Length units a file may be in, and their factor to metres."""

ANGLE_UNITS = {"rad": 1.0, "deg": DEG}
"""Angle units a file may give, and their factor to radians."""

UNITS = {**LENGTH_UNITS, **ANGLE_UNITS}
"""Every unit by name, with its factor to SI."""
