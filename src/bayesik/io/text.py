"""Opening a user's text file: every way it can fail, handled once."""

from __future__ import annotations

import contextlib
import os
import stat

from bayesik.io.errors import InputFileError


@contextlib.contextmanager
def os_errors_named(source: str):
    """A missing file, a directory or an unreadable one as an InputFileError naming ``source``."""
    try:
        yield
    except FileNotFoundError:
        raise InputFileError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{source}: is a directory, expected a file") from None
    except OSError as problem:
        raise InputFileError(f"{source}: cannot read ({problem.strerror})") from None


def refuse_special(path) -> None:
    """Refuse what is not a regular file (a FIFO would wait for a writer for ever,
    ``/dev/zero`` never ends) with an InputFileError; a missing file or a folder
    is left to ``open`` to name."""
    info = os.stat(path)
    if not stat.S_ISREG(info.st_mode) and not stat.S_ISDIR(info.st_mode):
        raise InputFileError(f"{path}: not a regular file (a pipe or a device); give a file")


@contextlib.contextmanager
def open_text(path, newline: str | None = ""):
    """``path`` opened as UTF-8 text, a byte-order mark skipped.

    ``newline=""`` (the default) keeps line endings for the ``csv`` module;
    ``None`` translates every ending to ``\\n``.

    Raises
    ------
    InputFileError
        A missing file, a directory, a file that cannot be read, or one that
        is not UTF-8 (also when that shows only while reading it).
    """
    with os_errors_named(str(path)):
        refuse_special(path)
        handle = open(path, newline=newline, encoding="utf-8-sig")  # noqa: SIM115
    with handle, os_errors_named(str(path)):
        try:
            yield handle
        except UnicodeDecodeError:
            raise InputFileError(f"{path}: not UTF-8 text") from None


def read_text(path) -> str:
    """The whole of a UTF-8 text file, line endings as ``\\n`` (see :func:`open_text`)."""
    with open_text(path, newline=None) as handle:
        return handle.read()
