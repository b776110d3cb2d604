"""The errors of bad input: one class per kind of problem, each with a one-line message.

Every problem a user's files or folders can cause raises a subclass of
:class:`BadInput` (a ``ValueError``) whose message is one line naming the
file, and the line, key or column at fault. Messages speak of the library's
arguments, not of command-line flags; where a different argument would fix
the problem, the error says which (``argument`` and ``suggestion``), and the
command line turns that into its flag.
"""

from __future__ import annotations


class BadInput(ValueError):
    """Input that cannot be used; the message is one line for the user.

    Parameters
    ----------
    message : str
    argument : str, optional
        The argument whose value is at fault (e.g. ``"units"``).
    suggestion : str, optional
        A value of ``argument`` that would likely fix it (e.g. ``"mm"``).
    """

    def __init__(self, message: str, *, argument: str | None = None, suggestion=None):
        super().__init__(message)
        self.argument = argument
        self.suggestion = suggestion


class InputFileError(BadInput):
    """A file that cannot be read at all (missing, a directory, not UTF-8 text)."""


class ModelFileError(BadInput):
    """A model file that is not valid TOML or does not follow the schema."""


class EmptyFileError(BadInput):
    """A marker file with no header or no frames."""


class ColumnNameError(BadInput):
    """Columns that are not ``time``/``<marker>_x``/``<marker>_y``, duplicated or missing."""


class ColumnCountError(BadInput):
    """A row whose number of cells differs from the header's."""


class UnknownMarkerError(BadInput):
    """A column names a marker that the model does not have."""


class NonNumericError(BadInput):
    """A cell that is neither a number nor a missing-value marker."""


class InfiniteValueError(BadInput):
    """A cell that is infinite (or overflows to infinity), or a position too far to be one."""


MAX_POSITION_M = 1e9
"""A marker coordinate beyond this (m) is no position a lab records: refused, as an
infinity is (its square would overflow the sums of LS and B-IK)."""


def refuse_far_positions(positions_m, marker_names, source: str) -> None:
    """Refuse any coordinate of ``positions_m`` (frames, markers, dims) beyond
    :data:`MAX_POSITION_M`, naming the first: its frame (from 0) and marker."""
    import numpy as np

    with np.errstate(invalid="ignore"):
        far = np.argwhere(np.abs(np.asarray(positions_m)) > MAX_POSITION_M)
    if len(far):
        frame, marker, axis = far[0][:3] if far.shape[1] >= 3 else (*far[0], 0)
        value = np.asarray(positions_m)[tuple(far[0])]
        raise InfiniteValueError(
            f"{source}: frame {frame}, marker {marker_names[marker]!r}: {value:g} m is over "
            f"{MAX_POSITION_M:g} m from the origin, no marker position (are the units right?)"
        )


class UnitsError(BadInput):
    """Marker spacing in the data does not match the model's (wrong units?)."""


class UnidentifiableRotationError(BadInput):
    """Markers coincide, so no rotation about them can be identified."""


class ReferenceFrameError(BadInput):
    """The rotation's reference frame does not exist, or the model is not a rotation."""


class LabFileError(BadInput):
    """A lab file (TRC, C3D, OpenSim Storage) that is malformed or cannot be read as one."""


class OutputFolderError(BadInput):
    """An output folder that cannot be made or written, or a run that cannot start in it."""


def flag(argument: str) -> str:
    """The command-line flag of a library argument: ``reference_frame`` -> ``--reference-frame``."""
    return "--" + argument.replace("_", "-")


def bad_input_message(problem) -> str:
    """One line for a :class:`~bayesik.io.BadInput`: its message, and the flag that
    would fix it where the library names the argument."""
    message = str(problem).splitlines()[0] if str(problem) else type(problem).__name__
    argument = getattr(problem, "argument", None)
    suggestion = getattr(problem, "suggestion", None)
    if argument and suggestion is True:  # a switch
        return f"{message}; pass {flag(argument)}"
    if argument and suggestion is not None:
        return f"{message}; pass {flag(argument)} {suggestion}"
    if argument:
        return f"{message} ({flag(argument)})"
    return message
