"""Writing study files atomically, and their Markdown twins.

Every file is written to a hidden temporary file in its own folder and then
moved into place with :func:`os.replace`, so a killed run leaves either the
old file, the new one, or nothing, never half of one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

TEMP_SUFFIX = ".tmp"


class StudyInputError(ValueError):
    """A study cannot start as asked (unwritable folder, a resume that does not match)."""


def _file_mode() -> int:
    """Permissions of a new ordinary file under the current umask (mkstemp makes 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_text_atomic(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    handle, temp_name = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent
    )
    try:
        with os.fdopen(handle, "w", encoding="utf-8", newline="") as stream:
            stream.write(text)
        os.chmod(temp_name, _file_mode())
        os.replace(temp_name, path)
    except BaseException:
        Path(temp_name).unlink(missing_ok=True)
        raise
    return path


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


def csv_text(frame: pd.DataFrame, header: bool = True) -> str:
    """The CSV text of ``frame``: floats as their shortest round-trip repr, NaN as empty."""
    return frame.to_csv(index=False, header=header, na_rep="", lineterminator="\n")


def write_csv_atomic(frame: pd.DataFrame, path: Path | str) -> Path:
    return write_text_atomic(path, csv_text(frame))


def read_csv(path: Path | str) -> pd.DataFrame:
    """Read a study CSV back with the exact floats it was written with.

    pandas 3 parses floats exactly by default (and deprecates the option);
    older pandas needs ``float_precision="round_trip"``.
    """
    if int(pd.__version__.split(".")[0]) >= 3:
        return pd.read_csv(path)
    return pd.read_csv(path, float_precision="round_trip")


def concatenate_csv(sources, path: Path | str) -> Path:
    """Join CSV files with one shared header into ``path``, byte for byte, atomically.

    The rows are copied as text, so the joined file holds exactly the numbers
    of its parts (no parse and re-format).
    """
    header, bodies = None, []
    for source in sources:
        lines = Path(source).read_text(encoding="utf-8").splitlines(keepends=True)
        if header is None:
            header = lines[0]
        elif lines[0] != header:
            raise ValueError(f"{source} has a different header from the files before it")
        bodies.append("".join(lines[1:]))
    if header is None:
        raise ValueError("no CSV files to join")
    return write_text_atomic(path, header + "".join(bodies))


def write_json_atomic(data, path: Path | str) -> Path:
    return write_text_atomic(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def markdown_table(frame: pd.DataFrame, float_format: str = "{:.4g}") -> str:
    """A GitHub Markdown table of ``frame``; NaN shows as an en dash.

    Examples
    --------
    >>> print(markdown_table(pd.DataFrame({"a": [1.0, np.nan], "b": ["x", "y"]})))
    | a | b |
    |---|---|
    | 1 | x |
    | – | y |
    """

    def cell(value) -> str:
        if isinstance(value, float | np.floating):
            return "–" if np.isnan(value) else float_format.format(value)
        if value is None or (isinstance(value, str) and value == ""):
            return "–"
        return str(value).replace("|", "\\|")

    lines = ["| " + " | ".join(map(str, frame.columns)) + " |"]
    lines.append("|" + "|".join("---" for _ in frame.columns) + "|")
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(cell(value) for value in row) + " |")
    return "\n".join(lines)


def write_table(frame: pd.DataFrame, csv_path: Path | str, float_format: str = "{:.4g}") -> Path:
    """Write ``frame`` as CSV and its Markdown twin (same name, ``.md``), both atomically."""
    csv_path = Path(csv_path)
    write_csv_atomic(frame, csv_path)
    write_text_atomic(csv_path.with_suffix(".md"), markdown_table(frame, float_format) + "\n")
    return csv_path


def remove_stale_temporaries(folder: Path | str) -> None:
    """Delete temporary files a killed run left in ``folder`` (hidden, ending in .tmp...)."""
    for path in Path(folder).glob(f".*{TEMP_SUFFIX}*"):
        if path.is_file():
            path.unlink()


def prepare_output_folder(path: Path | str) -> Path:
    """Make ``path`` a folder and check that files can be written in it.

    A probe file is created and removed. On failure every folder this call
    created is removed again, so a refused folder leaves nothing behind.

    Raises
    ------
    StudyInputError
        With a one-line reason when the folder cannot be made or written.
    """
    path = Path(path).expanduser().absolute()
    created = []
    try:
        if path.exists() and not path.is_dir():
            raise StudyInputError(f"output folder {path} exists and is not a folder")
        missing = [path, *path.parents]
        missing = [folder for folder in missing if not folder.exists()]
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        handle, probe = tempfile.mkstemp(prefix=".write-probe.", suffix=TEMP_SUFFIX, dir=path)
        os.close(handle)
        os.unlink(probe)
    except (OSError, StudyInputError) as problem:
        for folder in reversed(created):
            folder.rmdir()
        if isinstance(problem, StudyInputError):
            raise
        reason = problem.strerror or type(problem).__name__
        raise StudyInputError(f"cannot write to output folder {path}: {reason}") from None
    return path
