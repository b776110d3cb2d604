"""Tidy tables as files: CSV with exact floats, and their Markdown twins."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bayesik.io.output import write_text_atomic


def csv_text(frame: pd.DataFrame, header: bool = True) -> str:
    """The CSV text of ``frame``: floats as their shortest round-trip repr, NaN as empty."""
    return frame.to_csv(index=False, header=header, na_rep="", lineterminator="\n")


def write_csv_atomic(frame: pd.DataFrame, path: Path | str) -> Path:
    return write_text_atomic(path, csv_text(frame))


def read_csv(path: Path | str) -> pd.DataFrame:
    """Read a CSV file this toolkit wrote, with the exact floats it was written with.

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
