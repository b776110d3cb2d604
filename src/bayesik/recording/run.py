"""Fit a user's recording frame by frame: multi-start LS, B-IK, and a status per frame.

:func:`fit_recording` runs the pipeline on a :class:`~bayesik.io.Recording`
in chunks of frames (bounded working memory). For each chunk:

1. **LS** (:func:`bayesik.ls.fit_multistart`): chains from the per-plate rigid
   fit and from further starts, the lowest residual kept; rotations from the
   Soderkvist estimate (their residual has a single minimum in the angle).
2. **Identifiability.** A frame whose ``J^T J`` at the estimate is singular
   (too few markers, or no rotation to locate a centre by) gets NaN estimates
   and a status naming the parameters left undetermined; one with no residual
   degrees of freedom keeps its LS pose but gets no noise estimate and no B-IK.
3. **B-IK** (:func:`bayesik.bayes.fit_posterior`) on the identifiable frames,
   centred on the multi-start LS. A frame whose chains disagree is flagged and
   its posterior summaries withheld rather than averaged across modes; its
   draws stay in the posterior file.

Each stage's flags are those of :mod:`bayesik.recording.status`. A 3D
cluster (``kind = "rigid3d"``) runs the same stages in
:mod:`bayesik.recording.cluster`.
"""

from __future__ import annotations

import pathlib
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.io import Recording
from bayesik.ls import LSFit, LSResult
from bayesik.observation import ChainObservation
from bayesik.recording import cluster, status
from bayesik.recording.options import BAYES_BATCH, DEFAULT_OPTIONS, FitOptions
from bayesik.recording.posterior_file import (
    PosteriorWriter,
    chain_predictive,
    merge_posterior_files,
    rotation_predictive,
)
from bayesik.recording.table import (
    FrameTable,
    put_posterior_columns,
    record_ls_common,
    reported_parameters,
)


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit_recording` produced.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per frame (the content of ``estimates.csv``).
    posterior_path : pathlib.Path or None
        The posterior file written (None for LS only).
    timings_s : dict
        Wall time per stage (s).
    residual_m : ndarray, shape (n_frames, n_markers, 2 or 3)
        Every marker's LS residual (m), NaN where missing or not fitted.
    independence : dict
        :func:`residual_independence` of those residuals.
    warnings : list of str
        What the fit warned of (a trajectory fit's: a fit that did not converge,
        a noise sd of zero, ...).
    """

    table: pd.DataFrame
    posterior_path: pathlib.Path | None
    timings_s: dict = field(default_factory=dict)
    residual_m: np.ndarray | None = None
    independence: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


def _subset_ls(result: LSResult, index) -> LSResult:
    return LSResult(
        result.method,
        result.q[index],
        result.param_names,
        result.rss[index],
        result.sigma_hat_m[index],
        None if result.cov is None else result.cov[index],
        result.converged[index],
        result.n_iter[index],
        result.duration_s,
    )


def _present(obs) -> np.ndarray:
    """Markers seen in a frame (both frames of a rotation), shape (n, markers)."""
    if isinstance(obs, ChainObservation):
        return np.all(np.isfinite(obs.markers_m), axis=-1)
    return np.all(np.isfinite(obs.markers_before_m), axis=-1) & np.all(
        np.isfinite(obs.markers_after_m), axis=-1
    )


def _record_ls(
    table: FrameTable, frames, obs, fit: LSFit, model, options: FitOptions, out_of_plane=None
) -> np.ndarray:
    """Write the LS columns and flags of ``frames``; returns the frames B-IK can sample."""
    result = fit.result
    singular = ls.is_singular(fit.jtj)
    q = np.where(singular[:, None], np.nan, result.q)
    sd = result.sd
    for j, name in enumerate(result.param_names):
        table.put(f"{name}_ls", frames, q[:, j])
        table.put(f"{name}_ls_sd", frames, sd[:, j])
    residual = np.where(singular[:, None, None], np.nan, ls.marker_residuals(obs, result.q))
    return record_ls_common(
        table, frames, fit, model, _present(obs), singular, residual, options, out_of_plane
    )


def _record_bayes(table: FrameTable, frames, posterior, ls_q, prior_name: str) -> None:
    """Write the B-IK columns and flags of ``frames`` (summaries withheld where the
    chains failed or disagree)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        verdict = status.bayes_frames(posterior, ls_q, prior_name)
        put_posterior_columns(table, frames, posterior, verdict.failed | verdict.disagree)
        for flag in status.flags_of("bayes"):
            table.flag(flag, frames, verdict)


def _flag_prior_conflict(table: FrameTable, frames, result: LSResult, model, options) -> np.ndarray:
    """Flag the frames whose LS estimate a custom prior contradicts (they get no B-IK:
    :data:`status.PRIOR_CONFLICT_SD`); returns where."""
    conflict = getattr(options.prior, "conflict", None)
    if conflict is None:
        return np.zeros(len(frames), dtype=bool)
    with np.errstate(all="ignore"):
        z = conflict(result.param_names, result.q, result.sd, model.angle_mask)
    context = status.PriorFrames(z, result.q, result.param_names, options.prior)
    (flag,) = status.flags_of("prior")
    return table.flag(flag, frames, context)


def _sample(obs, ls_result: LSResult, index, frames, options: FitOptions):
    from bayesik.bayes import fit_posterior

    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fit_posterior(
            obs.subset(index),
            prior=options.prior,
            sampler=options.sampler,
            seed=options.seed,
            pose_ids=frames[index],
            centre=_subset_ls(ls_result, index),
            n_chains=options.n_chains,
            chunk_size=BAYES_BATCH,
            progress=False,
        )


def _predictive(model, seed: int):
    """A chain's or a planar rotation's ``posterior_predictive`` maker for
    :class:`PosteriorWriter` (a rotation's from the first frame's observed
    markers); None for a 3D cluster: not there yet."""
    if model.kind not in ("chain", "rotation"):
        return None

    def predictive(posterior, frames, block, observed):
        q = np.moveaxis(np.asarray(posterior.draws[block]), 0, 2)  # (C, N, B, p)
        sigma = np.moveaxis(np.asarray(posterior.sigma_draws[block]), 0, 2)
        if model.kind == "chain":
            return chain_predictive(model, q, sigma, frames[block], seed)
        before = observed["markers_before"][block]
        return rotation_predictive(model, before, q, sigma, frames[block], seed)

    return predictive


def _observed(obs) -> dict[str, np.ndarray]:
    if isinstance(obs, ChainObservation):
        return {"markers": np.asarray(obs.markers_m)}
    if obs.model.kind == "rigid3d":
        return {"markers": np.asarray(obs.markers_m), "local": np.asarray(obs.local_m)}
    return {
        "markers_before": np.asarray(obs.markers_before_m),
        "markers_after": np.asarray(obs.markers_after_m),
    }


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def progress_bar(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="bayesik fit", file=sys.stderr, smoothing=0.1)


@dataclass(frozen=True, eq=False)
class FitPart:
    """A fitted run of consecutive frames of a recording (see :func:`fit_part`).

    ``table``: their :class:`~bayesik.recording.table.FrameTable`;
    ``posterior_path``: the file their posterior went to (None: no draws
    kept, or none sampled); ``timings_s``: wall time per stage.
    """

    table: FrameTable
    posterior_path: pathlib.Path | None
    timings_s: dict


def _empty_table(recording: Recording, first: int, stop: int) -> FrameTable:
    model = recording.model
    names, _ = reported_parameters(recording.model_file)
    if model.kind == "rigid3d":
        extra, dim = cluster.CLUSTER_COLUMNS, 3
    else:
        extra, dim = (), 2
    return FrameTable(stop - first, names, model.n_markers, dim, extra, first_frame=first)


def fit_part(
    recording: Recording,
    first: int = 0,
    stop: int | None = None,
    options: FitOptions = DEFAULT_OPTIONS,
    posterior_path=None,
) -> FitPart:
    """Fit frames ``first`` to ``stop - 1`` of ``recording`` (default: all), in chunks.

    Each frame draws from its own random stream, so a recording fitted in
    parts (on other processes or machines) gives what one fit gives;
    :func:`join_parts` puts the parts together.

    Parameters
    ----------
    recording : Recording
    first, stop : int
    options : FitOptions
    posterior_path : path-like, optional
        Where to write these frames' posterior (InferenceData, netCDF) as
        chunks finish, so draws never accumulate in memory; None keeps none.
    """
    stop = recording.n_frames if stop is None else stop
    if not 0 <= first <= stop <= recording.n_frames:
        raise ValueError(f"frames {first} to {stop} are not within 0 to {recording.n_frames}")
    model = recording.model
    is_cluster = model.kind == "rigid3d"
    table = _empty_table(recording, first, stop)
    out_of_plane = recording.data.out_of_plane_m
    reference = recording.reference_frame
    if reference is not None and first <= reference < stop:
        for flag in status.flags_of("recording"):
            table.flag(flag, [reference], None)
        table.put("markers_present", reference, recording.data.present[reference].sum())
    frames_all = recording.fit_frames()
    frames_all = frames_all[(frames_all >= first) & (frames_all < stop)]
    writer = None
    timings = {"ls_s": 0.0, "bayes_s": 0.0, "write_posterior_s": 0.0}
    bar = progress_bar(len(frames_all), options.progress)
    try:
        for lo in range(0, len(frames_all), options.chunk_frames):
            frames = frames_all[lo : lo + options.chunk_frames]
            obs = recording.observation(frames)
            start = time.perf_counter()
            if is_cluster:
                fit, rigid, eligible = cluster.record_ls(
                    table, frames, obs, recording.model_file, options
                )
            else:
                fit, rigid = ls.fit_multistart(obs), None
                eligible = _record_ls(
                    table,
                    frames,
                    obs,
                    fit,
                    model,
                    options,
                    None if out_of_plane is None else out_of_plane[frames],
                )
            timings["ls_s"] += time.perf_counter() - start
            eligible &= options.bayes_every > 0 and frames % max(options.bayes_every, 1) == 0
            if not is_cluster and eligible.any():
                eligible &= ~_flag_prior_conflict(table, frames, fit.result, model, options)
            if eligible.any():
                index = np.flatnonzero(eligible)
                start = time.perf_counter()
                ls_q = fit.result.q[index]
                if is_cluster:
                    sampled = cluster.sample(obs, index, frames, options, rigid)
                    posterior = cluster.record_bayes(
                        table, frames[index], sampled, ls_q, recording.model_file, options
                    )
                    del sampled
                else:
                    posterior = _sample(obs, fit.result, index, frames, options)
                    _record_bayes(table, frames[index], posterior, ls_q, options.prior_name)
                timings["bayes_s"] += time.perf_counter() - start
                if posterior_path is not None:
                    start = time.perf_counter()
                    writer = writer or PosteriorWriter(
                        posterior_path, model.marker_names, _predictive(model, options.seed)
                    )
                    writer.append(posterior, frames[index], _observed(obs.subset(index)))
                    timings["write_posterior_s"] += time.perf_counter() - start
                del posterior
            bar.update(len(frames))
    finally:
        bar.close()
    if is_cluster:
        cluster.flag_gimbal(table, frames_all, recording.model_file.sequence)
    return FitPart(table, writer.path if writer else None, timings)


def join_parts(recording: Recording, parts, posterior_path=None) -> FitResult:
    """The fit of ``recording`` from ``parts`` (:class:`FitPart` of consecutive frames
    covering it, in order): their tables joined, the flags that judge the whole
    recording added, and their posterior files copied in order into
    ``posterior_path`` (a part whose file is already there is the whole)."""
    table = FrameTable.joined([part.table for part in parts])
    if table.first_frame != 0 or len(table.status) != recording.n_frames:
        raise ValueError(f"the parts cover {len(table.status)} of {recording.n_frames} frames")
    timings = {}
    for part in parts:
        for stage, seconds in part.timings_s.items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    files = [part.posterior_path for part in parts if part.posterior_path is not None]
    path = None
    if posterior_path is not None and files:
        path = pathlib.Path(posterior_path)
        if files != [path]:
            start = time.perf_counter()
            merge_posterior_files(files, path, recording.model.marker_names)
            timings["write_posterior_s"] = timings.get("write_posterior_s", 0.0) + (
                time.perf_counter() - start
            )
    (poor_fit,) = status.flags_of("after")
    table.flag(poor_fit, np.arange(recording.n_frames), table.values["sigma_ls"])
    return FitResult(
        with_named_coordinates(table.frame(recording.data.time), recording.model_file.coordinates),
        path,
        timings,
        table.residual_m,
        residual_independence(table.residual_m),
    )


def fit_recording(
    recording: Recording, options: FitOptions = DEFAULT_OPTIONS, posterior_path=None
) -> FitResult:
    """Fit every frame of ``recording``; see the module docstring for the steps.

    Parameters
    ----------
    recording : Recording
    options : FitOptions
    posterior_path : path-like, optional
        Where to write the posterior (InferenceData, netCDF) as chunks finish,
        so draws never accumulate in memory; None keeps no draws.

    Returns
    -------
    FitResult
    """
    part = fit_part(recording, 0, recording.n_frames, options, posterior_path)
    return join_parts(recording, [part], posterior_path)


def with_named_coordinates(table: pd.DataFrame, coordinates, before="ls_start") -> pd.DataFrame:
    """``table`` with each named coordinate (deg or m) of ``coordinates``
    (:class:`~bayesik.io.model_file.NamedCoordinate`): ``<name>_deg_ls``,
    ``_mean``, ``_ci_low``, ``_ci_high`` (a sign of -1 turns the interval round),
    after the raw parameters, which stay, and before the column ``before``."""
    columns = {}
    for c in coordinates:
        for suffix in ("ls", "mean"):
            columns[f"{c.column}_{suffix}"] = c.of(table[f"{c.parameter}_{suffix}"])
        low, high = c.interval(table[f"{c.parameter}_ci_low"], table[f"{c.parameter}_ci_high"])
        columns[f"{c.column}_ci_low"], columns[f"{c.column}_ci_high"] = low, high
    if not columns:
        return table
    status = table.columns.get_loc(before)
    named = pd.DataFrame(columns, index=table.index)
    return pd.concat([table.iloc[:, :status], named, table.iloc[:, status:]], axis=1)


LAG1_WARNING = 0.5
CROSS_WARNING = 0.3
"""Residuals whose median lag-1 autocorrelation or median |cross-correlation| exceed
these are far from the independent noise per-frame intervals assume."""


def residual_independence(residual_m: np.ndarray) -> dict:
    """How far the LS residuals are from independent noise, over a recording.

    Parameters
    ----------
    residual_m : ndarray, shape (n_frames, n_markers, 2 or 3)
        NaN where a marker is missing or a frame was not fitted.

    Returns
    -------
    dict
        ``lag1_autocorrelation``: the median over the residual series (each
        marker coordinate across frames) of its correlation with itself one
        frame later; ``cross_correlation``: the median |correlation| between
        different series at the same frame; ``independent``: False where either
        exceeds :data:`LAG1_WARNING` or :data:`CROSS_WARNING`, and ``note``
        saying what that means for the intervals. NaN with fewer than 10 frames.
    """
    series = residual_m.reshape(len(residual_m), -1)
    series = series[:, np.isfinite(series).sum(axis=0) >= 10]
    if len(series) < 10 or series.shape[1] == 0:
        return {
            "lag1_autocorrelation": float("nan"),
            "cross_correlation": float("nan"),
            "independent": None,
            "note": "too few frames to judge",
        }
    frame = pd.DataFrame(series)
    lag1 = [frame[c].autocorr(1) for c in frame.columns]
    cross = frame.corr(min_periods=10).to_numpy()
    off = cross[~np.eye(len(cross), dtype=bool)]
    lag1_median = float(np.nanmedian(lag1))
    cross_median = float(np.nanmedian(np.abs(off))) if off.size else float("nan")
    independent = not (lag1_median > LAG1_WARNING or cross_median > CROSS_WARNING)
    note = (
        "the residuals look like independent noise"
        if independent
        else (
            f"per-frame intervals assume independent noise, and these residuals are far from it "
            f"(lag-1 autocorrelation {lag1_median:.2f}, cross-correlation {cross_median:.2f}): "
            "soft-tissue motion or a model mismatch; read the intervals as too narrow"
        )
    )
    return {
        "lag1_autocorrelation": lag1_median,
        "cross_correlation": cross_median,
        "independent": independent,
        "note": note,
    }
