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

Each stage's flags are those of :mod:`bayesik.recording.status`.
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
from bayesik.recording import status
from bayesik.recording.options import BAYES_BATCH, DEFAULT_OPTIONS, FitOptions
from bayesik.recording.posterior_file import PosteriorWriter
from bayesik.recording.table import FrameTable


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
    """

    table: pd.DataFrame
    posterior_path: pathlib.Path | None
    timings_s: dict = field(default_factory=dict)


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


def _record_ls(table: FrameTable, frames, obs, fit: LSFit, model) -> np.ndarray:
    """Write the LS columns and flags of ``frames``; returns the frames B-IK can sample."""
    result = fit.result
    names = result.param_names
    present = _present(obs)
    table.put("markers_present", frames, present.sum(axis=-1))
    singular = ls.is_singular(fit.jtj)
    dof = fit.n_coords - len(names)
    q = np.where(singular[:, None], np.nan, result.q)
    sd = result.sd
    for j, name in enumerate(names):
        table.put(f"{name}_ls", frames, q[:, j])
        table.put(f"{name}_ls_sd", frames, sd[:, j])
    table.put("sigma_ls", frames, np.where(singular, np.nan, result.sigma_hat_m))
    table.put("rss_ls", frames, np.where(singular, np.nan, result.rss))
    table.put("ls_converged", frames, result.converged.astype(float))
    table.start[frames] = np.where(singular, "", fit.start)
    context = status.LSFrames(
        fit=fit,
        kind=model.kind,
        marker_names=np.array(model.marker_names),
        present=present,
        singular=singular,
        dof=dof,
        groups=[(name, index) for name, index, _ in model.marker_groups()],
    )
    for flag in status.flags_of("ls"):
        table.flag(flag, frames, context)
    return ~singular & (dof > 0)


def _record_bayes(table: FrameTable, frames, posterior, ls_q, prior_name: str) -> None:
    """Write the B-IK columns and flags of ``frames`` (summaries withheld where the
    chains failed or disagree)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        verdict = status.bayes_frames(posterior, ls_q, prior_name)
        withhold = verdict.failed | verdict.disagree
        low, high = posterior.interval(0.95)
        mean, sd = posterior.mean, posterior.sd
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
        for flag in status.flags_of("bayes"):
            table.flag(flag, frames, verdict)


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


def _observed(obs) -> dict[str, np.ndarray]:
    if isinstance(obs, ChainObservation):
        return {"markers": np.asarray(obs.markers_m)}
    return {
        "markers_before": np.asarray(obs.markers_before_m),
        "markers_after": np.asarray(obs.markers_after_m),
    }


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="bayesik fit", file=sys.stderr, smoothing=0.1)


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
    model = recording.model
    table = FrameTable(recording.n_frames, model.param_names)
    if model.kind == "rotation":
        reference = recording.reference_frame
        for flag in status.flags_of("recording"):
            table.flag(flag, [reference], None)
        table.put("markers_present", reference, recording.data.present[reference].sum())
    frames_all = recording.fit_frames()
    writer = None
    timings = {"ls_s": 0.0, "bayes_s": 0.0, "write_posterior_s": 0.0}
    bar = _progress(len(frames_all), options.progress)
    try:
        for lo in range(0, len(frames_all), options.chunk_frames):
            frames = frames_all[lo : lo + options.chunk_frames]
            obs = recording.observation(frames)
            start = time.perf_counter()
            fit = ls.fit_multistart(obs)
            eligible = _record_ls(table, frames, obs, fit, model)
            timings["ls_s"] += time.perf_counter() - start
            eligible &= options.bayes_every > 0 and frames % max(options.bayes_every, 1) == 0
            if eligible.any():
                index = np.flatnonzero(eligible)
                start = time.perf_counter()
                posterior = _sample(obs, fit.result, index, frames, options)
                _record_bayes(
                    table, frames[index], posterior, fit.result.q[index], options.prior_name
                )
                timings["bayes_s"] += time.perf_counter() - start
                if posterior_path is not None:
                    start = time.perf_counter()
                    writer = writer or PosteriorWriter(posterior_path, model.marker_names)
                    writer.append(posterior, frames[index], _observed(obs.subset(index)))
                    timings["write_posterior_s"] += time.perf_counter() - start
                del posterior
            bar.update(len(frames))
    finally:
        bar.close()
    (poor_fit,) = status.flags_of("after")
    table.flag(poor_fit, np.arange(recording.n_frames), table.values["sigma_ls"])
    return FitResult(table.frame(recording.data.time), writer.path if writer else None, timings)
