"""The per-frame results table, ``estimates.csv``, filled chunk by chunk."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.recording.status import SEPARATOR, Flag

SUMMARY_SUFFIXES = ("ls", "ls_sd", "mean", "sd", "ci_low", "ci_high", "rhat", "ess_bulk")
"""The columns of every parameter, ``<param>_<suffix>``."""

SIGMA_COLUMNS = (
    "sigma_ls",
    "sigma_mean",
    "sigma_ci_low",
    "sigma_ci_high",
    "sigma_rhat",
    "sigma_ess_bulk",
)


def table_columns(param_names) -> list[str]:
    """Numeric columns of ``estimates.csv``, after ``frame`` (and ``time``)."""
    columns = ["markers_present"]
    for name in param_names:
        columns += [f"{name}_{suffix}" for suffix in SUMMARY_SUFFIXES]
    columns += list(SIGMA_COLUMNS)
    columns += ["ess_tail_min", "rss_ls", "ls_converged", "bayes_fallback"]
    return columns


class FrameTable:
    """Per-frame results, filled chunk by chunk (a few hundred bytes per frame)."""

    def __init__(self, n_frames: int, param_names, n_markers: int = 0):
        self.param_names = tuple(param_names)
        self.values = {c: np.full(n_frames, np.nan) for c in table_columns(param_names)}
        self.start = np.full(n_frames, "", dtype=object)
        self.status = [[] for _ in range(n_frames)]
        # the LS residual of every marker (m), NaN where missing or not fitted
        self.residual_m = np.full((n_frames, n_markers, 2), np.nan)

    def put(self, column: str, frames, values):
        self.values[column][frames] = values

    def flag(self, flag: Flag, frames, context) -> None:
        """Run ``flag``'s test on ``context`` and add it to the status of ``frames[i]``
        wherever it applies."""
        where, reason = flag.test(context)
        frames = np.atleast_1d(frames)
        for i in np.flatnonzero(np.broadcast_to(where, frames.shape)):
            self.status[frames[i]].append(flag.message(reason, i))

    def frame(self, time_values) -> pd.DataFrame:
        data = {"frame": np.arange(len(self.status))}
        if time_values is not None:
            data["time"] = time_values
        data.update(self.values)
        table = pd.DataFrame(data)
        for column in ("ls_converged", "bayes_fallback"):
            table[column] = table[column].map({1.0: True, 0.0: False}).astype("object")
        table["markers_present"] = table["markers_present"].astype("Int64")
        table["ls_start"] = self.start
        table["status"] = [SEPARATOR.join(tokens) if tokens else "ok" for tokens in self.status]
        return table
