"""Writing results so that nothing half-written is ever left.

Every file is written to a hidden temporary file in its own folder and then
moved into place with :func:`os.replace`, so a killed run leaves the old
file, the new one, or nothing, never half of one. :func:`staged_output`
writes a set of files the same way, all or nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from bayesik.io.errors import OutputFolderError

TEMP_SUFFIX = ".tmp"
STAGING_PREFIX = ".bayesik-staging-"


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _file_mode() -> int:
    """Permissions of a new ordinary file under the current umask (mkstemp makes 0600)."""
    return 0o666 & ~_umask()


def write_bytes_atomic(path: Path | str, write) -> Path:
    """Call ``write(temp_path)`` to make a file, then move it to ``path`` atomically.

    For writers that want a file name (e.g. ``Figure.savefig``); the temporary
    name keeps ``path``'s suffix so format detection still works.
    """
    path = Path(path)
    handle, temp_name = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=TEMP_SUFFIX + path.suffix, dir=path.parent
    )
    os.close(handle)
    try:
        write(temp_name)
        os.chmod(temp_name, _file_mode())
        os.replace(temp_name, path)
    except BaseException:
        Path(temp_name).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: Path | str, text: str) -> Path:
    """Write ``text`` (UTF-8, line endings as given) to ``path`` atomically."""

    def write(name):
        with open(name, "w", encoding="utf-8", newline="") as stream:
            stream.write(text)

    return write_bytes_atomic(path, write)


def write_json_atomic(data, path: Path | str) -> Path:
    """``data`` as indented JSON (NumPy scalars and arrays, paths allowed), atomically."""
    return write_text_atomic(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def save_figure(fig, path: Path | str, dpi: int = 120) -> Path:
    """Save a matplotlib ``Figure`` atomically, in the format of ``path``'s suffix."""
    path = Path(path)
    return write_bytes_atomic(
        path, lambda name: fig.savefig(name, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    )


def remove_stale_temporaries(folder: Path | str) -> None:
    """Delete temporary files a killed run left in ``folder`` (hidden, ending in .tmp...)."""
    for path in Path(folder).glob(f".*{TEMP_SUFFIX}*"):
        if path.is_file():
            path.unlink()


def _contents(path: Path) -> list[str]:
    """What a folder holds (names), leftovers of a killed run's staging included."""
    return sorted(entry.name for entry in path.iterdir())


def refuse_to_overwrite(path: Path) -> None:
    """Refuse an output folder that already holds files (a run that did not happen there
    would be described by them); ``overwrite`` replaces it whole instead."""
    held = _contents(path)
    if held:
        shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
        raise OutputFolderError(
            f"output folder {path} is not empty (it holds {shown}): choose another, or "
            "overwrite it",
            argument="overwrite",
            suggestion=True,
        )


def prepare_output_folder(path: Path | str, resume: bool = False) -> Path:
    """Make ``path`` a folder and check that files can be written in it.

    A folder that already holds files is refused (:func:`refuse_to_overwrite`)
    unless the run ``resume``s in it (the caller checks that it is the same
    run); :func:`output_folder` replaces one instead. A probe file is created
    and removed. On failure every folder this call created is removed again,
    so a refused folder leaves nothing behind.

    Raises
    ------
    OutputFolderError
        With a one-line reason when the folder cannot be made, written or used.
    """
    path = Path(path).expanduser().absolute()
    created = []
    try:
        if path.exists() and not path.is_dir():
            raise OutputFolderError(f"output folder {path} exists and is not a folder")
        if path.exists() and not resume:
            refuse_to_overwrite(path)
        missing = [folder for folder in (path, *path.parents) if not folder.exists()]
        for folder in reversed(missing):
            try:
                folder.mkdir()
                created.append(folder)
            except FileExistsError:  # made meanwhile by a parallel study beside this one
                if not folder.is_dir():
                    raise
        handle, probe = tempfile.mkstemp(prefix=".write-probe.", suffix=TEMP_SUFFIX, dir=path)
        os.close(handle)
        os.unlink(probe)
    except (OSError, OutputFolderError) as problem:
        for folder in reversed(created):
            with contextlib.suppress(OSError):  # not emptied: a parallel study writes there
                folder.rmdir()
        if isinstance(problem, OutputFolderError):
            raise
        raise _folder_error(f"cannot write to output folder {path}", problem) from None
    return path


def _folder_error(what: str, problem: OSError) -> OutputFolderError:
    return OutputFolderError(f"{what}: {problem.strerror or type(problem).__name__}")


# ----------------------------------------------------------------------------- replacing a set

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(first: Path, second: Path) -> bool:
    """Swap two existing paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``).

    Returns False where the system or file system cannot (the caller then
    falls back to two renames); raises OSError on any other refusal.
    """
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    done = renameat2(
        _AT_FDCWD, os.fsencode(first), _AT_FDCWD, os.fsencode(second), _RENAME_EXCHANGE
    )
    if done == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(code, os.strerror(code), str(second))


def _leftovers(out: Path) -> tuple[list[Path], list[Path]]:
    """The staging folders a killed run left beside ``out``: new sets (never complete),
    and old sets moved aside (``.old.``), which hold ``out``'s previous contents."""
    pattern = re.compile(rf"{re.escape(STAGING_PREFIX + out.name)}\.(old\.)?[A-Za-z0-9_]{{8}}")
    new, old = [], []
    if out.parent.is_dir():
        for entry in out.parent.iterdir():
            match = pattern.fullmatch(entry.name)
            if match and entry.is_dir() and not entry.is_symlink():
                (old if match.group(1) else new).append(entry)
    return new, old


def recover_output_folder(out: Path | str) -> None:
    """Undo what a killed run left beside ``out``: its incomplete new sets are removed,
    and an old set it had moved aside goes back to ``out`` if ``out`` is missing.

    Call it only while holding ``out``'s :func:`folder_lock`: without the lock
    another run's staging would look like leftovers.
    """
    out = Path(out).expanduser().absolute()
    new, old = _leftovers(out)
    for folder in new:
        shutil.rmtree(folder, ignore_errors=True)
    for folder in sorted(old, key=lambda entry: entry.stat().st_mtime, reverse=True):
        _put_back(folder, out)


def _set_aside(out: Path) -> Path:
    """Move ``out`` into a new hidden folder beside it; return that folder."""
    aside = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}.old.", dir=out.parent))
    os.replace(out, aside / out.name)
    return aside


def _put_back(aside: Path, out: Path) -> None:
    """Undo :func:`_set_aside` where ``out`` is missing; remove ``aside`` either way."""
    kept = aside / out.name
    if not out.exists() and kept.is_dir():
        os.replace(kept, out)
    shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def output_folder(out_dir, overwrite: bool = False, resume: bool = False):
    """Yield ``out_dir`` made ready by :func:`prepare_output_folder`, for a run that
    writes into it as it goes (a study, a report).

    With ``overwrite``, a folder that holds files is moved aside first (beside
    it, hidden) and the run starts in an empty one: the old contents are
    removed when the run succeeds and put back if it fails or is interrupted,
    so they are intact until the new run has succeeded.
    """
    out = Path(out_dir).expanduser().absolute()
    aside = None
    if overwrite and not resume and out.is_dir() and _contents(out):
        try:
            aside = _set_aside(out)
        except OSError as problem:
            raise _folder_error(f"cannot move aside output folder {out}", problem) from None
    try:
        yield prepare_output_folder(out, resume=resume)
    except BaseException:
        if aside is not None:
            shutil.rmtree(out, ignore_errors=True)
            _put_back(aside, out)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def staged_output(out_dir, overwrite: bool = False):
    """Yield a temporary folder beside ``out_dir``; on success it becomes ``out_dir``.

    The files are written into a hidden folder next to ``out_dir`` and the
    whole set lands at once: the new folder and the old are exchanged in one
    step (where the file system cannot, the old is moved aside and the new
    moved in, and :func:`recover_output_folder` puts the old back if a kill
    falls between). So ``out_dir`` holds the old set or the new one, never a
    mix. An ``out_dir`` that holds files is refused unless ``overwrite``:
    then the old folder is kept until the new one is complete, and removed
    after the swap. On any failure the temporary folder is removed and
    ``out_dir`` is as it was.

    Raises
    ------
    OutputFolderError
        When ``out_dir`` cannot be made or written, or holds files and
        ``overwrite`` is False.
    """
    out = Path(out_dir).expanduser().absolute()
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"output folder {out} exists and is not a folder")
    if out.exists() and not overwrite:
        refuse_to_overwrite(out)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{out.name}.", dir=parent))
    except OSError as problem:
        raise _folder_error(f"cannot write beside output folder {out}", problem) from None
    try:
        yield staging
        os.chmod(staging, 0o777 & ~_umask())
        if not out.exists():
            os.replace(staging, out)
        elif not _exchange(staging, out):
            aside = _set_aside(out)
            os.replace(staging, out)
            shutil.rmtree(aside, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # after an exchange, the old set


LOCK_SUFFIX = ".bayesik-lock"


def lock_path(out) -> Path:
    """Where :func:`folder_lock` holds ``out``: beside it (``.<name>.bayesik-lock``), so
    that a folder replaced whole (as ``fit`` replaces its own) keeps its lock."""
    out = Path(out).expanduser().absolute()
    return out.parent / f".{out.name}{LOCK_SUFFIX}"


@contextlib.contextmanager
def folder_lock(out, command: str):
    """Hold the output folder ``out`` for one run of ``bayesik command``: a second run
    into it is refused in one line, naming the holder.

    The lock file names its holder (``host:pid``) and is put in place whole
    (written beside, then hard-linked: the link fails if a lock exists). A lock
    of a process on this host that is gone is taken over; one of another host,
    or unreadable, is not (its holder cannot be checked from here). Once held,
    what a killed run left beside ``out`` is undone (:func:`recover_output_folder`).

    Raises
    ------
    OutputFolderError
    """
    import socket

    lock = lock_path(out)
    holder = f"{socket.gethostname()}:{os.getpid()}"
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        handle, temp = tempfile.mkstemp(prefix=f"{lock.name}.", dir=lock.parent)
    except OSError as problem:
        raise OutputFolderError(
            f"cannot write beside output folder {out}: {problem.strerror}"
        ) from None
    try:
        os.write(handle, holder.encode())
        os.close(handle)
        for attempt in range(2):
            try:
                os.link(temp, lock)
                break
            except FileExistsError:
                try:
                    text = lock.read_text(errors="replace").strip()
                except OSError:
                    text = ""
                host, _, pid = text.rpartition(":")
                stale = host == socket.gethostname() and pid.isdigit() and not _alive(int(pid))
                if attempt == 0 and stale:
                    lock.unlink(missing_ok=True)
                    continue
                raise OutputFolderError(
                    f"{Path(out)} is in use by another bayesik run ({text or 'holder unknown'}); "
                    f"wait for it to end, or remove {lock} if it is gone"
                ) from None
    finally:
        Path(temp).unlink(missing_ok=True)
    try:
        recover_output_folder(out)
        yield
    finally:
        lock.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
