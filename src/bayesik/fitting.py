"""Fit a user's recording frame by frame: multi-start LS, B-IK, and a status per frame.

:func:`fit_recording` runs the pipeline on a :class:`~bayesik.io.Recording`
in chunks of frames (bounded working memory), and :func:`write_fit` writes
its outputs atomically. For each chunk:

1. **LS.** Chains: ``ls`` from the per-plate rigid fit and from the other
   starts of :func:`chain_starts` (each segment flipped by pi, the chain
   mirrored about the line from its proximal joint to its distal end, the whole
   chain turned by +-90 deg); the lowest residual wins. A frame whose
   plate-fit start settled in a worse minimum is flagged ``ls-local-minimum``,
   and one with another distinct minimum almost as good (``Delta chi^2 =
   Delta RSS / sigma_hat^2 <`` :data:`SECOND_MINIMUM_CHI2`) is flagged
   ``ls-second-minimum``. Rotations need no multi-start: for a fixed angle the
   residual is quadratic in the translation, so the profile in the angle is
   ``A - B cos(dphi - dphi*)``, with a single minimum.
2. **Identifiability.** A frame whose ``J^T J`` at the estimate is singular
   (too few markers, or no rotation to locate a centre by) gets NaN estimates
   and a status naming the parameters left undetermined; one with no residual
   degrees of freedom keeps its LS pose but gets no noise estimate and no B-IK.
3. **B-IK** (:func:`bayesik.bayes.fit_posterior`) on the identifiable frames,
   centred on the multi-start LS. A frame whose chains disagree (R-hat above
   :data:`RHAT_DISAGREE`) is flagged and its posterior summaries withheld
   rather than averaged across modes; its draws stay in ``posterior.nc``.

Outputs (SI units: m, rad): ``estimates.csv`` (one row per frame),
``posterior.nc`` (ArviZ InferenceData, dims ``chain, draw, frame``),
``estimates.png`` (parameters vs frame with 95% credible bands, mm and deg) and
``config.json``.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.io import BadInput, Recording
from bayesik.kinematics import joint_positions, wrap_angle
from bayesik.ls.chain import _chain_residuals, laplace_covariance
from bayesik.ls.levenberg_marquardt import levenberg_marquardt
from bayesik.ls.result import LSResult
from bayesik.ls.rotation import _rotation_residuals
from bayesik.observation import ChainObservation, RotationObservation

CHUNK_FRAMES = 2000
"""Frames per chunk: working memory is proportional to it, not to the recording."""

COND_MAX = 1e12
"""``J^T J`` with a larger condition number is singular (as in ``ls``'s Laplace covariance)."""

SECOND_MINIMUM_CHI2 = 9.0
"""A distinct LS minimum with ``Delta RSS / sigma_hat^2`` below this is flagged: its
likelihood is within ``exp(-4.5) ~ 1/90`` of the best, enough to hold posterior mass."""

SAME_MINIMUM = 1e-6
"""Two LS solutions closer than this in every coordinate (m, rad) are one minimum."""

RHAT_DISAGREE = 1.1
"""R-hat above this means chains sit in different places (Gelman and Rubin's classic
threshold): summaries are withheld. Between 1.01 and this, a frame is only flagged."""

FAR_FROM_LS_SD = 1.0
"""Vague prior only: a posterior mean this many posterior sd from the LS estimate is
flagged (the two agree to ~0.1 sd when the posterior is the LS mode's, see tests)."""

POOR_FIT_FACTOR = 3.0
"""sigma_hat above this multiple of the recording's median sigma_hat flags a frame
(for 12 degrees of freedom, chance gives that once in ~10^9 frames)."""

BAYES_BATCH = 512
"""Frames per compiled B-IK call."""


@dataclass(frozen=True)
class FitOptions:
    """How :func:`fit_recording` runs.

    Parameters
    ----------
    prior : str or prior object
        ``"vague"`` (default), ``"ls-normal"`` or a :class:`bayesik.bayes.Custom`.
    sampler : str
        A name of :data:`bayesik.bayes.SAMPLER_NAMES`.
    seed : int
        B-IK seed; frame ``f`` draws from its own stream, so results do not
        depend on chunking.
    bayes_every : int
        B-IK on frames ``0, k, 2k, ...`` (rotation: counted among all frames);
        0 for LS only.
    chunk_frames : int
        Frames per chunk.
    n_chains : int
    progress : bool
        A progress bar on stderr.
    """

    prior: object = "vague"
    sampler: str = "default"
    seed: int = 0
    bayes_every: int = 1
    chunk_frames: int = CHUNK_FRAMES
    n_chains: int = 4
    progress: bool = False

    def __post_init__(self):
        if self.bayes_every < 0:
            raise BadInput(f"bayes_every must be >= 0, got {self.bayes_every}")
        if self.chunk_frames < 1:
            raise BadInput(f"chunk_frames must be positive, got {self.chunk_frames}")


# ---------------------------------------------------------------------------
# LS with multi-start


def chain_starts(q_plate: np.ndarray, model) -> dict[str, np.ndarray]:
    """Starting poses besides the plate fit, each of shape (n, p).

    ``flip-<segment>`` turns one segment by pi, distal segments keeping their
    orientation; ``mirrored`` reflects the chain about the line from its
    proximal joint to its distal end (elbow up <-> down); ``turn+90``/``turn-90``
    rotate the whole chain. NaN start angles (plates with fewer than two
    markers) are taken as 0.
    """
    q = np.where(np.isfinite(q_plate), q_plate, 0.0)
    n = model.n_links
    starts = {}
    for i, name in enumerate(model.segment_names):
        flipped = q.copy()
        flipped[:, 2 + i] += np.pi
        if i + 1 < n:
            flipped[:, 3 + i] -= np.pi
        starts[f"flip-{name}"] = flipped
    if n > 1:
        joints = joint_positions(q, model)
        reach = joints[:, -1] - joints[:, 0]
        direction = np.arctan2(reach[:, 1], reach[:, 0])
        mirrored = q.copy()
        mirrored[:, 2] = 2 * direction - q[:, 2]
        mirrored[:, 3:] = -q[:, 3:]
        starts["mirrored"] = mirrored
    for turn in (90, -90):
        turned = q.copy()
        turned[:, 2] += np.radians(turn)
        starts[f"turn{turn:+d}"] = turned
    return {name: wrap_angle_columns(start, model.angle_mask) for name, start in starts.items()}


def wrap_angle_columns(q: np.ndarray, angle_mask: np.ndarray) -> np.ndarray:
    return np.where(angle_mask, wrap_angle(q), q)


def angle_aware_difference(a: np.ndarray, b: np.ndarray, angle_mask: np.ndarray) -> np.ndarray:
    """``a - b`` with angle differences wrapped to [-pi, pi)."""
    return wrap_angle_columns(a - b, angle_mask)


@dataclass(frozen=True, eq=False)
class LSFit:
    """Multi-start LS for a batch of frames.

    Parameters
    ----------
    result : LSResult
        The lowest-residual solution of every frame.
    start : ndarray of str, shape (n,)
        Name of the start that reached it.
    rss_plate_fit : ndarray, shape (n,)
        Residual reached from the plate-fit start (m^2).
    local_minimum : ndarray of bool, shape (n,)
        The plate-fit start settled in a distinct, worse minimum (zero gradient).
    stalled : ndarray of bool, shape (n,)
        The plate-fit start stopped at a worse point that is not stationary
        (the solver declared convergence early).
    second_chi2 : ndarray, shape (n,)
        ``Delta RSS / sigma_hat^2`` of the best distinct other minimum found
        (inf if none).
    second_start : ndarray of str, shape (n,)
    jtj : ndarray, shape (n, p, p)
        ``J^T J`` at the solution.
    n_coords : ndarray of int, shape (n,)
        Observed coordinates.
    """

    result: LSResult
    start: np.ndarray
    rss_plate_fit: np.ndarray
    local_minimum: np.ndarray
    stalled: np.ndarray
    second_chi2: np.ndarray
    second_start: np.ndarray
    jtj: np.ndarray
    n_coords: np.ndarray


STATIONARY_COSINE = 1e-6
"""A point is stationary when every Jacobian column is this close to orthogonal to
the residual (``|J_j . r| <= 1e-6 |J_j| |r|``): scale-free, unlike a raw gradient."""


def _stationary(residual: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """True where the gradient of the RSS vanishes, shape (n,) (residual (n, m), J (n, m, p))."""
    gradient = np.abs(np.einsum("nmp,nm->np", jacobian, residual))
    scale = np.linalg.norm(jacobian, axis=1) * np.linalg.norm(residual, axis=1)[:, None]
    return np.all(gradient <= STATIONARY_COSINE * scale + 1e-300, axis=-1)


def multistart_chain_ls(obs: ChainObservation) -> LSFit:
    """``ls`` from the plate fit and from :func:`chain_starts`; the lowest RSS per frame wins.

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> from bayesik.kinematics import chain_markers
    >>> model = paper_chain(2)
    >>> q_true = np.array([[0.0, 0.0, 0.4, -0.8]])
    >>> fit = multistart_chain_ls(ChainObservation(model, chain_markers(q_true, model)))
    >>> bool(np.allclose(fit.result.q, q_true)), fit.start.tolist(), bool(fit.local_minimum[0])
    (True, ['plate-fit'], False)
    """
    model = obs.model
    angle_mask = model.angle_mask
    # The plate-fit solution is exactly the engine's ``ls`` (its Laplace fit).
    plate = ls.fit_chain_ls(obs)
    # The same residuals ``ls`` minimises (a private helper of bayesik.ls): its
    # ``init`` takes only named starts or truth oracles, so the other
    # data-driven starts run the solver directly.
    residual_and_jacobian, n_coords = _chain_residuals(obs)
    n = obs.n_poses
    everything = np.arange(n)
    residual, jacobian, _ = residual_and_jacobian(plate.q, everything)
    jtj_plate = jacobian.transpose(0, 2, 1) @ jacobian
    plate_stationary = _stationary(residual, jacobian)
    solutions = {"plate-fit": (plate.q, plate.rss, jtj_plate, plate.converged, plate.n_iter)}
    for name, q0 in chain_starts(ls.plate_fit_start(obs), model).items():
        q, rss, jtj, converged, n_iter = levenberg_marquardt(residual_and_jacobian, q0)
        solutions[name] = (wrap_angle_columns(q, angle_mask), rss, jtj, converged, n_iter)

    names = list(solutions)
    rss_all = np.stack([solutions[s][1] for s in names])  # (starts, n)
    q_all = np.stack([solutions[s][0] for s in names])  # (starts, n, p)
    # A tie (the same minimum) keeps the earlier start, the plate fit first.
    best = np.argmin(
        rss_all + 1e-12 * rss_all.max(axis=0) * (np.arange(len(names))[:, None] > 0), axis=0
    )
    pick = lambda k: np.stack([solutions[s][k] for s in names])[best, everything]  # noqa: E731
    q_best, rss_best, jtj_best = q_all[best, everything], rss_all[best, everything], pick(2)
    converged, n_iter = pick(3), pick(4)
    dof = n_coords - model.n_params
    sigma_hat, cov = laplace_covariance(jtj_best, rss_best, dof)

    distinct = np.any(
        np.abs(angle_aware_difference(q_all, q_best[None], angle_mask)) > SAME_MINIMUM, axis=-1
    )  # (starts, n)
    tolerance = 1e-9 * rss_best + 1e-18
    worse = distinct[0] & (rss_all[0] > rss_best + tolerance)
    with np.errstate(invalid="ignore", divide="ignore"):
        chi2 = np.where(distinct, (rss_all - rss_best) / sigma_hat**2, np.inf)
    chi2 = np.where(np.isfinite(sigma_hat), chi2, np.inf)
    second = np.argmin(chi2, axis=0)
    second_chi2 = chi2[second, everything]
    result = LSResult(
        "ls",
        q_best,
        model.param_names,
        rss_best,
        sigma_hat,
        cov,
        converged,
        n_iter,
        plate.duration_s,
    )
    return LSFit(
        result=result,
        start=np.array(names)[best],
        rss_plate_fit=rss_all[0],
        local_minimum=worse & plate_stationary,
        stalled=worse & ~plate_stationary,
        second_chi2=second_chi2,
        second_start=np.array(names)[second],
        jtj=jtj_best,
        n_coords=n_coords,
    )


def rotation_ls(obs: RotationObservation) -> LSFit:
    """``ls`` for a rotation (single minimum: no multi-start), in :class:`LSFit` form."""
    result = ls.estimate("ls", obs)
    n = obs.n_poses
    residual_and_jacobian, n_coords = _rotation_residuals(obs)
    _, jacobian, _ = residual_and_jacobian(result.q, np.arange(n))
    jtj = jacobian.transpose(0, 2, 1) @ jacobian
    return LSFit(
        result=result,
        start=np.full(n, "soderkvist"),
        rss_plate_fit=result.rss,
        local_minimum=np.zeros(n, dtype=bool),
        stalled=np.zeros(n, dtype=bool),
        second_chi2=np.full(n, np.inf),
        second_start=np.full(n, ""),
        jtj=jtj,
        n_coords=n_coords,
    )


def undetermined_parameters(jtj: np.ndarray, param_names) -> list[str]:
    """Parameters with weight in the null space of a singular ``J^T J`` (p, p)."""
    if not np.all(np.isfinite(jtj)) or not np.any(jtj):
        return list(param_names)
    values, vectors = np.linalg.eigh(jtj)
    null = vectors[:, values < values.max() / COND_MAX]
    weight = np.sqrt(np.sum(null**2, axis=-1))
    return [name for name, w in zip(param_names, weight, strict=True) if w > 0.1]


def _singular(jtj: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        cond = np.linalg.cond(jtj)
    return ~(cond < COND_MAX)


# ---------------------------------------------------------------------------
# The per-frame table


SUMMARY_SUFFIXES = ("ls", "ls_sd", "mean", "sd", "ci_low", "ci_high", "rhat", "ess_bulk")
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


class _Table:
    """Per-frame results, filled chunk by chunk (a few hundred bytes per frame)."""

    def __init__(self, n_frames: int, param_names):
        self.param_names = tuple(param_names)
        self.values = {c: np.full(n_frames, np.nan) for c in table_columns(param_names)}
        self.start = np.full(n_frames, "", dtype=object)
        self.status = [[] for _ in range(n_frames)]

    def put(self, column: str, frames, values):
        self.values[column][frames] = values

    def flag(self, frames, where, message):
        """Append ``message(i)`` to the status of ``frames[i]`` wherever ``where[i]``."""
        frames = np.atleast_1d(frames)
        for i in np.flatnonzero(np.broadcast_to(where, frames.shape)):
            self.status[frames[i]].append(message(i))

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
        table["status"] = ["; ".join(tokens) if tokens else "ok" for tokens in self.status]
        return table


# ---------------------------------------------------------------------------
# The pipeline


@dataclass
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


def _fit_frames(recording: Recording) -> np.ndarray:
    """Frames that get estimates: all, except a rotation's reference frame."""
    frames = np.arange(recording.n_frames)
    if recording.model.kind == "rotation":
        frames = frames[frames != recording.reference_frame]
    return frames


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


BAYES_MIN_BATCH = 64
"""Smallest B-IK batch: compiling a new batch shape costs seconds, sampling 64 frames
a fraction of one, so small inputs share one compiled shape."""


def _pad_size(n: int, batch: int) -> int:
    """Batch sizes are powers of two from 64 up to ``batch``: few compiled shapes."""
    if n >= batch:
        return int(np.ceil(n / batch) * batch)
    return max(BAYES_MIN_BATCH, 1 << int(np.ceil(np.log2(max(n, 1)))))


def _record_ls(table: _Table, frames, obs, fit: LSFit, model_file):
    result = fit.result
    names = result.param_names
    present = (
        np.all(np.isfinite(obs.markers_m), axis=-1)
        if model_file.kind == "chain"
        else np.all(np.isfinite(obs.markers_before_m), axis=-1)
        & np.all(np.isfinite(obs.markers_after_m), axis=-1)
    )
    table.put("markers_present", frames, present.sum(axis=-1))
    singular = _singular(fit.jtj)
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

    marker_names = np.array(model_file.marker_names)
    missing = ~present.all(axis=-1)
    table.flag(frames, missing, lambda i: f"missing({' '.join(marker_names[~present[i]])})")
    groups = _marker_groups(model_file)

    def unidentifiable(i):
        lacking = " ".join(undetermined_parameters(fit.jtj[i], names))
        if model_file.kind == "rotation" and present[i].sum() >= 2:
            why = "no rotation to locate a centre by"
        else:
            counts = " ".join(f"{g} {present[i, idx].sum()}/{len(idx)}" for g, idx in groups)
            why = f"markers present: {counts}"
        return f"unidentifiable({lacking} not determined: {why})"

    table.flag(frames, singular, unidentifiable)
    ok = ~singular
    table.flag(
        frames,
        ok & (dof <= 0),
        lambda i: (
            f"noise-undetermined({int(fit.n_coords[i])} coordinates for {len(names)} parameters)"
        ),
    )
    table.flag(frames, ok & ~result.converged, lambda i: "ls-not-converged")
    table.flag(
        frames,
        ok & fit.local_minimum,
        lambda i: (
            f"ls-local-minimum(plate-fit start reached RSS {fit.rss_plate_fit[i]:.3g} "
            f"m^2; start {fit.start[i]} reached {result.rss[i]:.3g} m^2 and was kept)"
        ),
    )
    table.flag(
        frames,
        ok & fit.stalled,
        lambda i: (
            f"ls-stalled(plate-fit start stopped short at RSS {fit.rss_plate_fit[i]:.3g} "
            f"m^2, not a minimum; start {fit.start[i]} reached {result.rss[i]:.3g} m^2, kept)"
        ),
    )
    table.flag(
        frames,
        ok & (fit.second_chi2 < SECOND_MINIMUM_CHI2),
        lambda i: (
            f"ls-second-minimum(Delta chi2 {fit.second_chi2[i]:.2g} from start "
            f"{fit.second_start[i]})"
        ),
    )
    if model_file.kind == "rotation":
        dphi, dphi_sd = np.abs(result.q[:, 2]), sd[:, 2]
        table.flag(
            frames,
            ok & (dphi < 3 * dphi_sd),
            lambda i: f"small-rotation(|dphi| {dphi[i]:.2g} rad < 3 sd: centre poorly determined)",
        )
    return ~singular & (dof > 0)


def _marker_groups(model_file):
    if model_file.kind == "chain":
        segment = model_file.chain.marker_segment
        return [
            (name, np.flatnonzero(segment == i))
            for i, name in enumerate(model_file.chain.segment_names)
        ]
    return [("body", np.arange(model_file.n_markers))]


def _record_bayes(table: _Table, frames, posterior, ls_q, prior_name):
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        _record_bayes_quietly(table, frames, posterior, ls_q, prior_name)


def _record_bayes_quietly(table: _Table, frames, posterior, ls_q, prior_name):
    from bayesik.bayes.posterior import ESS_MIN, RHAT_MAX

    names = posterior.param_names
    rhat, ess = posterior.rhat, posterior.ess_bulk
    # R-hat is undefined (NaN) when chains do not move at all: a failed run.
    failed = ~np.all(np.isfinite(rhat), axis=-1)
    max_rhat = np.max(np.where(np.isfinite(rhat), rhat, -np.inf), axis=-1)
    disagree = ~failed & (max_rhat > RHAT_DISAGREE)
    withhold = failed | disagree
    low, high = posterior.interval(0.95)
    mean, sd = posterior.mean, posterior.sd
    for j, name in enumerate(names):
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
    ess_tail = np.nanmin(posterior.ess_tail, axis=-1)
    table.put("ess_tail_min", frames, ess_tail)
    fallback = np.asarray(posterior.sample_stats.get("fallback", np.zeros(len(frames))))
    table.put("bayes_fallback", frames, fallback.astype(float))
    all_names = posterior.diagnostic_names
    worst = np.argmax(np.where(np.isfinite(rhat), rhat, -np.inf), axis=-1)
    table.flag(
        frames,
        failed,
        lambda i: "bayes-failed(R-hat undefined: the chains did not move; summaries withheld)",
    )
    table.flag(
        frames,
        disagree,
        lambda i: (
            f"bayes-chains-disagree(R-hat {max_rhat[i]:.3g} on {all_names[worst[i]]}: "
            "summaries withheld)"
        ),
    )
    min_ess = np.minimum(np.nanmin(ess, axis=-1), ess_tail)
    kept = ~withhold
    table.flag(
        frames,
        kept & (max_rhat > RHAT_MAX),
        lambda i: f"bayes-not-converged(R-hat {max_rhat[i]:.3g})",
    )
    table.flag(frames, kept & (min_ess < ESS_MIN), lambda i: f"bayes-low-ess({min_ess[i]:.0f})")
    if prior_name == "vague":
        distance = np.abs(angle_aware_difference(mean, ls_q, posterior.angle_mask)) / sd
        far = np.nanmax(distance, axis=-1)
        table.flag(
            frames, kept & (far > FAR_FROM_LS_SD), lambda i: f"bayes-far-from-ls({far[i]:.2g} sd)"
        )


def _prior_name(prior) -> str:
    return prior if isinstance(prior, str) else getattr(prior, "name", type(prior).__name__)


def fit_recording(
    recording: Recording, options: FitOptions = FitOptions(), posterior_path=None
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
    model_file = recording.model
    names = model_file.param_names
    table = _Table(recording.n_frames, names)
    if recording.model.kind == "rotation":
        reference = recording.reference_frame
        table.flag([reference], True, lambda i: "reference-frame")
        table.put("markers_present", reference, recording.data.present[reference].sum())
    frames_all = _fit_frames(recording)
    writer = None
    timings = {"ls_s": 0.0, "bayes_s": 0.0, "write_posterior_s": 0.0}
    bar = _progress(len(frames_all), options.progress)
    try:
        for lo in range(0, len(frames_all), options.chunk_frames):
            frames = frames_all[lo : lo + options.chunk_frames]
            obs = recording.observation(frames)
            start = time.perf_counter()
            fit = multistart_chain_ls(obs) if model_file.kind == "chain" else rotation_ls(obs)
            eligible = _record_ls(table, frames, obs, fit, model_file)
            timings["ls_s"] += time.perf_counter() - start
            eligible &= options.bayes_every > 0 and frames % max(options.bayes_every, 1) == 0
            if eligible.any():
                index = np.flatnonzero(eligible)
                start = time.perf_counter()
                posterior = _sample(obs, fit.result, index, frames, options)
                prior_name = _prior_name(options.prior)
                _record_bayes(table, frames[index], posterior, fit.result.q[index], prior_name)
                timings["bayes_s"] += time.perf_counter() - start
                if posterior_path is not None:
                    start = time.perf_counter()
                    writer = writer or PosteriorWriter(posterior_path, model_file.marker_names)
                    writer.append(posterior, frames[index], _observed(obs.subset(index)))
                    timings["write_posterior_s"] += time.perf_counter() - start
                del posterior
            bar.update(len(frames))
    finally:
        bar.close()
    _flag_poor_fit(table)
    time_values = recording.data.time
    return FitResult(table.frame(time_values), writer.path if writer else None, timings)


def _sample(obs, ls_result: LSResult, index, frames, options: FitOptions):
    from bayesik.bayes import fit_posterior

    size = _pad_size(len(index), BAYES_BATCH)
    padded = np.concatenate([index, np.repeat(index[-1:], size - len(index))])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        posterior = fit_posterior(
            obs.subset(padded),
            prior=options.prior,
            sampler=options.sampler,
            seed=options.seed,
            pose_ids=frames[padded],
            centre=_subset_ls(ls_result, padded),
            n_chains=options.n_chains,
            chunk_size=BAYES_BATCH,
            progress=False,
        )
        return posterior.subset(slice(0, len(index)))


def _observed(obs) -> dict[str, np.ndarray]:
    if isinstance(obs, ChainObservation):
        return {"markers": np.asarray(obs.markers_m)}
    return {
        "markers_before": np.asarray(obs.markers_before_m),
        "markers_after": np.asarray(obs.markers_after_m),
    }


def _flag_poor_fit(table: _Table):
    sigma = table.values["sigma_ls"]
    if not np.isfinite(sigma).any():
        return
    median = np.nanmedian(sigma)
    poor = np.flatnonzero(sigma > POOR_FIT_FACTOR * median)
    table.flag(
        poor, True, lambda i: f"poor-fit(sigma_hat {sigma[poor[i]] / median:.3g}x the median)"
    )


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


# ---------------------------------------------------------------------------
# The posterior file, written chunk by chunk


class PosteriorWriter:
    """Append posteriors of successive chunks to one InferenceData netCDF file.

    The first chunk creates the file (groups ``posterior``, ``sample_stats``,
    ``observed_data``; the ``frame`` dimension unlimited); later chunks extend
    ``frame``. Read it with ``arviz.from_netcdf(path)``.
    """

    def __init__(self, path, marker_names=None):
        self.path = pathlib.Path(path)
        self.marker_names = marker_names
        self._created = False
        self._frames = 0

    def _datasets(self, posterior, frames, observed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            idata = posterior.to_inference_data(observed)
        for group in idata.groups():
            dataset = idata[group].rename({"pose": "frame"})
            dataset = dataset.assign_coords(frame=np.asarray(frames, dtype=np.int64))
            if group == "observed_data":
                dataset = self._name_marker_dims(dataset)
            yield group, dataset

    def _name_marker_dims(self, dataset):
        renames, coords = {}, {}
        for name in dataset.data_vars:
            renames[f"{name}_dim_1"] = "marker"
            renames[f"{name}_dim_2"] = "axis"
        renames = {k: v for k, v in renames.items() if k in dataset.dims}
        dataset = dataset.drop_vars([k for k in renames if k in dataset.coords]).rename(renames)
        if self.marker_names is not None and "marker" in dataset.dims:
            coords["marker"] = list(self.marker_names)
        if "axis" in dataset.dims:
            coords["axis"] = ["x", "y"]
        return dataset.assign_coords(coords)

    def append(self, posterior, frames, observed: dict[str, np.ndarray]) -> None:
        if not self._created:
            for i, (group, dataset) in enumerate(self._datasets(posterior, frames, observed)):
                # Compressed: per-chain sample statistics are broadcast over draws.
                encoding = {
                    name: {
                        "chunksizes": tuple(
                            min(64, max(len(frames), 1)) if d == "frame" else size
                            for d, size in zip(var.dims, var.shape, strict=True)
                        ),
                        "zlib": True,
                        "complevel": 1,
                        "shuffle": True,
                    }
                    for name, var in dataset.variables.items()
                    if "frame" in var.dims
                }
                dataset.to_netcdf(
                    self.path,
                    mode="w" if i == 0 else "a",
                    group=group,
                    engine="h5netcdf",
                    unlimited_dims=["frame"],
                    encoding=encoding,
                )
            self._created = True
            self._frames = len(frames)
            return
        import h5netcdf

        datasets = dict(self._datasets(posterior, frames, observed))
        start, stop = self._frames, self._frames + len(frames)
        with h5netcdf.File(self.path, "a") as handle:
            for group, dataset in datasets.items():
                target = handle[group]
                target.resize_dimension("frame", stop)
                for name, variable in dataset.variables.items():
                    if "frame" not in variable.dims:
                        continue
                    axis = variable.dims.index("frame")
                    where = [slice(None)] * variable.ndim
                    where[axis] = slice(start, stop)
                    target.variables[name][tuple(where)] = np.asarray(variable.values)
        self._frames = stop


# ---------------------------------------------------------------------------
# Figure


def _display(column: np.ndarray, is_angle: bool) -> np.ndarray:
    return np.degrees(column) if is_angle else column * 1e3


FLAGGED_IN_FIGURE = (
    "unidentifiable",
    "ls-local-minimum",
    "ls-stalled",
    "ls-second-minimum",
    "poor-fit",
    "bayes-chains-disagree",
    "bayes-failed",
)
"""Status flags marked under the curves of ``estimates.png``."""


def plot_estimates(table: pd.DataFrame, param_names, angle_mask, axes=None):
    """Parameters vs frame: LS, posterior mean and its 95% credible band (mm, deg).

    Without B-IK results (LS only) the band is the LS estimate +- 1.96 Laplace sd.

    Parameters
    ----------
    table : pandas.DataFrame
        ``estimates.csv`` content.
    param_names : sequence of str
    angle_mask : ndarray of bool
    axes : sequence of matplotlib Axes, optional
        One per parameter plus one for sigma.

    Returns
    -------
    list of matplotlib Axes
    """
    import matplotlib.pyplot as plt

    n_panels = len(param_names) + 1
    if axes is None:
        _, axes = plt.subplots(n_panels, 1, figsize=(9, 1.9 * n_panels + 0.6), sharex=True)
    x = table["time"].to_numpy() if "time" in table else table["frame"].to_numpy()
    flagged = table["status"].str.contains("|".join(FLAGGED_IN_FIGURE)).to_numpy()
    bayes = any(np.isfinite(table[f"{name}_mean"]).any() for name in param_names)
    band_label = "95% credible" if bayes else "LS +- 1.96 sd (Laplace)"
    for ax, name, is_angle in zip(axes, param_names, angle_mask, strict=False):
        ls_values = table[f"{name}_ls"].to_numpy()
        if bayes:
            columns = [table[f"{name}_{s}"].to_numpy() for s in ("mean", "ci_low", "ci_high")]
        else:
            half = 1.96 * table[f"{name}_ls_sd"].to_numpy()
            columns = [ls_values, ls_values - half, ls_values + half]
        if is_angle:
            # Draw angles on one continuous branch, following the LS estimates.
            reference = ls_values.copy()
            finite = np.isfinite(reference)
            reference[finite] = np.unwrap(reference[finite])
            shift = 2 * np.pi * np.round((reference - columns[0]) / (2 * np.pi))
            shift = np.where(np.isfinite(shift), shift, 0.0)
            ls_values, columns = reference, [c + shift for c in columns]
        centre, low, high = (_display(c, is_angle) for c in columns)
        ax.fill_between(x, low, high, color="tab:blue", alpha=0.3, lw=0, label=band_label)
        if bayes:
            ax.plot(x, centre, color="tab:blue", lw=1.0, label="posterior mean")
        ax.plot(x, _display(ls_values, is_angle), color="k", lw=0.6, ls="--", label="LS")
        if flagged.any():
            # a red tick under every flagged frame, visible even where estimates are NaN
            ax.plot(
                x[flagged],
                np.zeros(flagged.sum()),
                "|",
                color="tab:red",
                ms=8,
                transform=ax.get_xaxis_transform(),
                label="flagged (see status)",
            )
        unit = "deg" if is_angle else "mm"
        ax.set_ylabel(f"{name} ({unit})")
        widths = high - low
        if np.isfinite(widths).any():
            ax.text(
                0.01,
                0.04,
                f"median band width {np.nanmedian(widths):.3g} {unit}",
                transform=ax.transAxes,
                fontsize=7,
                color="tab:blue",
            )
    ax = axes[len(param_names)]
    if bayes:
        ax.fill_between(
            x,
            table["sigma_ci_low"] * 1e3,
            table["sigma_ci_high"] * 1e3,
            color="tab:green",
            alpha=0.3,
            lw=0,
        )
        ax.plot(x, table["sigma_mean"] * 1e3, color="tab:green", lw=1.0, label="posterior mean")
    ax.plot(x, table["sigma_ls"] * 1e3, color="k", lw=0.6, ls="--", label="LS sigma-hat")
    ax.set_ylabel("sigma (mm)")
    ax.set_xlabel("time" if "time" in table else "frame")
    axes[0].legend(loc="upper right", fontsize=7, ncol=4)
    return list(axes)


# ---------------------------------------------------------------------------
# Writing, atomically


@contextlib.contextmanager
def staged_output(out_dir):
    """Yield a temporary directory inside ``out_dir``; on success move its files into it.

    Each file lands by ``os.replace`` (atomic); on any failure the temporary
    directory is removed, and ``out_dir`` too if this call created it, so
    nothing half-written is ever left.
    """
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise BadInput(f"--out {out}: exists and is not a directory")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        staging = pathlib.Path(tempfile.mkdtemp(prefix=".bayesik-fit-", dir=out))
    except OSError as problem:
        raise BadInput(f"--out {out}: cannot create ({problem.strerror})") from None
    try:
        yield staging
        for path in sorted(staging.iterdir()):
            os.replace(path, out / path.name)
    except BaseException:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_fit(recording: Recording, out_dir, options: FitOptions = FitOptions(), config=None):
    """Fit ``recording`` and write its outputs into ``out_dir``, all or nothing.

    Writes ``estimates.csv``, ``posterior.nc`` (unless LS only),
    ``estimates.png`` and ``config.json`` (``config`` plus what was run).

    Returns
    -------
    FitResult
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = time.perf_counter()
    with staged_output(out_dir) as staging:
        posterior_path = staging / "posterior.nc" if options.bayes_every else None
        result = fit_recording(recording, options, posterior_path)
        result.table.to_csv(staging / "estimates.csv", index=False, float_format="%.10g")
        model = recording.model
        axes = plot_estimates(result.table, model.param_names, model.angle_mask)
        figure = axes[0].figure
        figure.suptitle(
            f"{pathlib.Path(recording.data.source).name}: {len(result.table)} frames, "
            + (
                f"prior {_prior_name(options.prior)}, sampler {options.sampler}"
                if options.bayes_every
                else "LS only"
            ),
            fontsize=9,
        )
        figure.tight_layout()
        figure.savefig(staging / "estimates.png", dpi=120)
        plt.close(figure)
        counts = _status_counts(result.table["status"])
        result.timings_s["total_s"] = time.perf_counter() - start
        document = dict(config or {})
        document.update(
            {
                "model_kind": model.kind,
                "param_names": list(model.param_names),
                "units_in": recording.units,
                "units_out": "m, rad",
                "reference_frame": recording.reference_frame,
                "marker_spacing_ratio": recording.spacing_ratio,
                "n_frames": recording.n_frames,
                "prior": _prior_name(options.prior),
                "sampler": options.sampler,
                "seed": options.seed,
                "bayes_every": options.bayes_every,
                "chunk_frames": options.chunk_frames,
                "n_chains": options.n_chains,
                "status_counts": counts,
                "timings_s": result.timings_s,
            }
        )
        (staging / "config.json").write_text(json.dumps(document, indent=2, default=str) + "\n")
    if result.posterior_path is not None:
        result.posterior_path = pathlib.Path(out_dir) / "posterior.nc"
    return result


def _status_counts(status: pd.Series) -> dict[str, int]:
    tokens = status.str.split("; ").explode().str.replace(r"\(.*", "", regex=True)
    return {k: int(v) for k, v in tokens.value_counts().sort_index().items()}
