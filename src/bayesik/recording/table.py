"""The per-frame results table, ``estimates.csv``, filled chunk by chunk."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.ls import LSFit
from bayesik.models import marker_noise_scale
from bayesik.recording import status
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


def reported_parameters(model_file) -> tuple[tuple[str, ...], np.ndarray]:
    """The parameters ``estimates.csv`` reports and which of them are angles: the
    model's, or a 3D cluster's three angles (named by the model file, in its
    sequence) and then ``tx, ty, tz`` unless it turns about a known point."""
    model = model_file.model
    if model.kind != "rigid3d":
        return tuple(model.param_names), np.asarray(model.angle_mask, dtype=bool)
    translation = () if model.about_m is not None else ("tx", "ty", "tz")
    names = tuple(model_file.angle_names) + translation
    return names, np.arange(len(names)) < 3


def table_columns(param_names) -> list[str]:
    """Numeric columns of ``estimates.csv``, after ``frame`` (and ``time``)."""
    columns = ["markers_present"]
    for name in param_names:
        columns += [f"{name}_{suffix}" for suffix in SUMMARY_SUFFIXES]
    columns += list(SIGMA_COLUMNS)
    columns += ["ess_tail_min", "rss_ls", "ls_converged", "bayes_fallback"]
    return columns


class FrameTable:
    """Per-frame results, filled chunk by chunk (a few hundred bytes per frame).

    The rows are frames ``first_frame, first_frame + 1, ...`` of a recording,
    addressed by their frame numbers (a part of a long recording fitted
    elsewhere holds only its own; :meth:`joined` puts parts together).
    ``extra_columns`` follow the common ones (a 3D cluster's quaternions...);
    ``dim`` is the markers' (2, or 3 for a 3D cluster).
    """

    def __init__(
        self,
        n_frames: int,
        param_names,
        n_markers: int = 0,
        dim: int = 2,
        extra_columns=(),
        first_frame: int = 0,
    ):
        self.param_names = tuple(param_names)
        self.first_frame = int(first_frame)
        columns = table_columns(param_names) + list(extra_columns)
        self.values = {c: np.full(n_frames, np.nan) for c in columns}
        self.start = np.full(n_frames, "", dtype=object)
        self.status = [[] for _ in range(n_frames)]
        # the LS residual of every marker (m), NaN where missing or not fitted
        self.residual_m = np.full((n_frames, n_markers, dim), np.nan)

    def rows(self, frames) -> np.ndarray:
        """The rows of frame numbers ``frames``."""
        return np.asarray(frames) - self.first_frame

    def put(self, column: str, frames, values):
        self.values[column][self.rows(frames)] = values

    def get(self, column: str, frames) -> np.ndarray:
        return self.values[column][self.rows(frames)]

    def put_start(self, frames, values):
        self.start[self.rows(frames)] = values

    def put_residual(self, frames, values):
        self.residual_m[self.rows(frames)] = values

    def flag(self, flag: Flag, frames, context) -> np.ndarray:
        """Run ``flag``'s test on ``context`` and add it to the status of ``frames[i]``
        wherever it applies; returns where (a boolean per frame)."""
        where, reason = flag.test(context)
        rows = np.atleast_1d(self.rows(frames))
        where = np.broadcast_to(where, rows.shape)
        for i in np.flatnonzero(where):
            self.status[rows[i]].append(flag.message(reason, i))
        return where

    @classmethod
    def joined(cls, parts) -> FrameTable:
        """One table of ``parts`` (tables of consecutive frames, in order)."""
        first = parts[0]
        for before, after in zip(parts, parts[1:], strict=False):
            if after.first_frame != before.first_frame + len(before.status):
                raise ValueError(
                    f"parts do not follow each other: frames from {before.first_frame} "
                    f"({len(before.status)}) then from {after.first_frame}"
                )
        table = cls.__new__(cls)
        table.param_names = first.param_names
        table.first_frame = first.first_frame
        table.values = {c: np.concatenate([p.values[c] for p in parts]) for c in first.values}
        table.start = np.concatenate([p.start for p in parts])
        table.status = [tokens for p in parts for tokens in p.status]
        table.residual_m = np.concatenate([p.residual_m for p in parts])
        return table

    def frame(self, time_values) -> pd.DataFrame:
        data = {"frame": self.first_frame + np.arange(len(self.status))}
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


def record_ls_common(
    table: FrameTable,
    frames,
    fit: LSFit,
    model,
    present,
    singular,
    residual,
    options,
    out_of_plane=None,
) -> np.ndarray:
    """The LS columns every model has (markers present, sigma-hat, RSS, convergence,
    start, residuals) and the LS flags of ``frames``; returns the frames B-IK can
    sample (identifiable, with residual degrees of freedom)."""
    result = fit.result
    dof = fit.n_coords - len(result.param_names)
    table.put("markers_present", frames, present.sum(axis=-1))
    noise_scale = marker_noise_scale(model)  # sigma-hat of the residual to the markers'
    table.put("sigma_ls", frames, np.where(singular, np.nan, result.sigma_hat_m * noise_scale))
    table.put("rss_ls", frames, np.where(singular, np.nan, result.rss))
    table.put("ls_converged", frames, result.converged.astype(float))
    table.put_start(frames, np.where(singular, "", fit.start))
    table.put_residual(frames, residual)
    context = status.LSFrames(
        fit=fit,
        kind=model.kind,
        marker_names=np.array(model.marker_names),
        present=present,
        singular=singular,
        dof=dof,
        groups=[(name, index) for name, index, _ in model.marker_groups()],
        residual_m=np.linalg.norm(residual, axis=-1),
        misfit_sigma_m=options.misfit_sigma_m,
        out_of_plane_m=out_of_plane,
        noise_scale=noise_scale,
    )
    for flag in status.flags_of("ls"):
        table.flag(flag, frames, context)
    with np.errstate(invalid="ignore"):
        noise_free = context.sigma_m < status.NOISE_FREE_M
    return ~singular & (dof > 0) & ~noise_free


def put_posterior_columns(table: FrameTable, frames, posterior, withhold, mean=None) -> None:
    """Each parameter's and sigma's posterior columns of ``frames``: summaries (NaN
    where ``withhold``), R-hat and ESS, and whether NUTS drew the frame; ``mean``
    (n, p) in place of the posterior's arithmetic means, where those are not the
    summary (a 3D cluster's angles: those of its mean rotation)."""
    low, high = posterior.interval(0.95)
    mean = posterior.mean if mean is None else mean
    sd = posterior.sd
    rhat, ess = posterior.rhat, posterior.ess_bulk
    for j, name in enumerate(posterior.param_names):
        table.put(f"{name}_mean", frames, np.where(withhold, np.nan, mean[:, j]))
        table.put(f"{name}_sd", frames, np.where(withhold, np.nan, sd[:, j]))
        table.put(f"{name}_ci_low", frames, np.where(withhold, np.nan, low[:, j]))
        table.put(f"{name}_ci_high", frames, np.where(withhold, np.nan, high[:, j]))
        table.put(f"{name}_rhat", frames, rhat[:, j])
        table.put(f"{name}_ess_bulk", frames, ess[:, j])
    sigma_low, sigma_high = posterior.sigma_interval(0.95)
    table.put("sigma_mean", frames, np.where(withhold, np.nan, posterior.sigma_mean))
    table.put("sigma_ci_low", frames, np.where(withhold, np.nan, sigma_low))
    table.put("sigma_ci_high", frames, np.where(withhold, np.nan, sigma_high))
    table.put("sigma_rhat", frames, rhat[:, -1])
    table.put("sigma_ess_bulk", frames, ess[:, -1])
    table.put("ess_tail_min", frames, np.nanmin(posterior.ess_tail, axis=-1))
    fallback = np.asarray(posterior.sample_stats.get("fallback", np.zeros(len(frames))))
    table.put("bayes_fallback", frames, fallback.astype(float))
