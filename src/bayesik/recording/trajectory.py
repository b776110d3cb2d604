"""Fit a chain's recording as one trajectory: ``bayesik fit --trajectory``.

:func:`fit_recording_trajectory` gives the table per-frame ``fit`` gives, with
its posterior columns from the whole recording's posterior instead of each
frame's:

1. **LS per frame**, its columns and flags, as per-frame ``fit`` writes them
   (:func:`~bayesik.recording.fit_part`, LS only).
2. **The trajectory posterior** (:func:`bayesik.trajectory.fit_trajectory`):
   a smoothness prior linking frames and a residual model (independent, or
   AR(1) per marker coordinate: each chosen by evidence unless stated), the
   noise sd, its correlation and the smoothness fitted by type-II maximum
   likelihood,
   and exact draws of every frame's pose and velocity
   (:func:`~bayesik.trajectory.sample.sample_trajectory`).
3. **Per frame**, the draws' mean, sd, 95% interval, R-hat and ESS in the
   columns of per-frame B-IK, each angle on the branch of its LS estimate;
   the velocities in ``<param>_vel_mean``, ``_vel_sd``, ``_vel_ci_low``,
   ``_vel_ci_high`` (rad/s, m/s). ``sigma_mean`` is the fitted noise sd (a
   point estimate: its interval columns are empty). Frames whose markers do
   not fix the pose (per-frame LS ``unidentifiable``) are flagged
   ``bridged``: the prior carries them. The per-frame LS flags stay as they
   are: they describe each frame's own LS fit, not the trajectory.

The draws and their posterior predictive go to the posterior file frame block
by frame block (:func:`write_trajectory_posterior`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from bayesik.bayes.quantiles import draw_quantile
from bayesik.io import BadInput, Recording
from bayesik.kinematics import branch_shift, wrap_angles
from bayesik.recording import status
from bayesik.recording.options import FitOptions
from bayesik.recording.posterior_file import (
    PREDICTIVE_BLOCK_FRAMES,
    PosteriorWriter,
    chain_predictive,
)
from bayesik.recording.run import FitResult, fit_part, join_parts
from bayesik.recording.table import FrameTable

_SUMMARIES = ("mean", "sd", "ci_low", "ci_high")
VELOCITY_SUFFIXES = tuple(f"vel_{s}" for s in _SUMMARIES)
"""The velocity columns of every parameter, ``<param>_<suffix>`` (rad/s, m/s)."""

RATE_TOLERANCE = 1e-2
"""A ``time`` column (s) gives the frame rate where every step is within this
fraction of the mean step: a column written to a few decimals (120 Hz to the
microsecond is 1e-4 off) passes, a dropped frame (a step twice as long) does not."""


def frame_rate(recording: Recording, rate_hz: float | None = None) -> float:
    """The recording's frame rate (Hz): the file's (TRC, C3D), else a ``time``
    column's (in seconds, equal steps), else ``rate_hz``.

    Raises
    ------
    BadInput
        No rate stated or given, unequal time steps, a rate that is not
        positive, or a ``rate_hz`` that contradicts the file's.
    """
    data = recording.data
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise BadInput(f"the frame rate must be positive, got {rate_hz}", argument="rate-hz")
    stated = _stated_rate(data)
    if stated is None:
        if rate_hz is None:
            raise BadInput(
                f"{data.source} states no frame rate and has no time column: give --rate-hz",
                argument="rate-hz",
            )
        return float(rate_hz)
    if rate_hz is not None and abs(rate_hz - stated) > RATE_TOLERANCE * stated:
        raise BadInput(
            f"--rate-hz {rate_hz:g} contradicts {data.source}, whose frames are "
            f"{stated:.6g} Hz apart: leave --rate-hz out",
            argument="rate-hz",
        )
    return stated


def _stated_rate(data) -> float | None:
    """The rate a file states, or its ``time`` column's (s); None if neither."""
    if data.rate_hz:
        return float(data.rate_hz)
    if data.time is None or len(data.time) < 2:
        return None
    time = np.asarray(data.time, dtype=float)
    step = (time[-1] - time[0]) / (len(time) - 1)
    steps = np.diff(time)
    if not step > 0 or np.any(np.abs(steps - step) > RATE_TOLERANCE * step):
        raise BadInput(
            f"{data.source}: the time column's steps are unequal ({steps.min():.6g} to "
            f"{steps.max():.6g} s); a trajectory needs equally spaced frames: resample, or "
            "fill the missing frames with empty cells",
            argument="rate-hz",
        )
    return 1.0 / step


def with_frame_rate(recording: Recording, rate_hz: float) -> Recording:
    """``recording`` whose data states ``rate_hz`` (where it stated none), so that
    the output files' times are ``frame / rate``."""
    if recording.data.rate_hz or recording.data.time is not None:
        return recording
    data = dataclasses.replace(recording.data, rate_hz=float(rate_hz))
    return dataclasses.replace(recording, data=data)


def check_trajectory_options(recording: Recording, options: FitOptions) -> None:
    """Refuse what a trajectory fit cannot do (a rotation or a 3D cluster, a per-frame
    prior, B-IK on every k-th frame only, an unknown sampler)."""
    from bayesik.trajectory.sample import SAMPLERS

    if recording.model.kind != "chain":
        raise BadInput(
            f"--trajectory fits planar chains; {recording.model_file.source} is a "
            f"{recording.model.kind}",
            argument="trajectory",
        )
    if options.prior_name != "vague":
        raise BadInput(
            "--trajectory replaces the per-frame pose prior by its smoothness prior: "
            f"--prior {options.prior_name} does not apply",
            argument="prior",
        )
    if options.bayes_every != 1:
        raise BadInput(
            "--trajectory fits every frame at once: --bayes-every and --ls-only do not apply",
            argument="bayes-every",
        )
    if options.sampler not in SAMPLERS:
        raise BadInput(
            f"--trajectory samples with {', '.join(SAMPLERS)}, not {options.sampler!r}",
            argument="sampler",
        )


@dataclasses.dataclass(frozen=True, eq=False)
class TrajectoryResult:
    """:func:`fit_recording_trajectory`'s result: the table and files of
    :class:`~bayesik.recording.FitResult` (``result``), and the trajectory's fit
    (``fit``, a :class:`~bayesik.trajectory.fit.TrajectoryFit`) and draws
    (``posterior``, a :class:`~bayesik.trajectory.sample.TrajectoryPosterior`); what
    the fit warned of is in ``result.warnings``."""

    result: FitResult
    fit: object
    posterior: object


def fit_recording_trajectory(
    recording: Recording, options: FitOptions, rate_hz: float | None = None, posterior_path=None
) -> TrajectoryResult:
    """Fit ``recording`` (a chain's) as one trajectory; see the module docstring.

    Parameters
    ----------
    recording : Recording
    options : FitOptions
        ``smoothness`` (``"evidence"``, 1 or 2), ``residual``, ``sampler`` (``default``,
        ``imh``, ``nuts``), ``seed``, ``n_chains`` and ``n_draws`` are read;
        the prior must be the default and every frame fitted.
    rate_hz : float, optional
        The frame rate, where the file states none (:func:`frame_rate`).
    posterior_path : path-like, optional
        Where to write the draws and their predictive markers.

    Returns
    -------
    TrajectoryResult
    """
    from bayesik.trajectory import SmoothnessPrior, fit_trajectory
    from bayesik.trajectory.sample import PARETO_K_MAX, sample_trajectory

    check_trajectory_options(recording, options)
    rate = frame_rate(recording, rate_hz)
    n_frames = recording.n_frames
    part = fit_part(recording, 0, n_frames, dataclasses.replace(options, bayes_every=0))
    obs = recording.observation(np.arange(n_frames))
    start = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            fit = fit_trajectory(
                obs,
                rate,
                SmoothnessPrior(options.smoothness),
                residual=options.residual,
                noise=options.noise,
            )
    except (ValueError, FloatingPointError) as error:  # too few frames that fix a pose
        raise BadInput(f"{recording.data.source}: {error}", argument="trajectory") from error
    said = sorted({str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)})
    fit_s = time.perf_counter() - start
    if options.progress:
        print(
            f"bayesik fit --trajectory: fitted order {fit.order}, {fit.residual} residuals, "
            f"a {fit.noise} noise sd, in {fit_s:.1f} s; "
            f"drawing {options.n_chains} x {options.n_draws}",
            flush=True,
        )
    posterior = sample_trajectory(
        fit,
        seed=options.seed,
        n_chains=options.n_chains,
        n_draws=options.n_draws,
        sampler=options.sampler,
    )
    table = part.table
    ls_q = np.column_stack([table.values[f"{name}_ls"] for name in fit.param_names[: fit.n_pose]])
    shift = _branch_shifts(fit.q[:, : fit.n_pose], ls_q, obs.model.angle_mask)
    shift = np.pad(shift, ((0, 0), (0, len(fit.param_names) - fit.n_pose)))  # offsets: none
    _put_summaries(table, posterior, shift, fit.sigma_t, fallback=options.sampler != "nuts")
    verdict = status.TrajectoryFrames(
        usable=~np.all(np.isnan(ls_q), axis=1),
        converged=fit.laplace.converged,
        reason=fit.laplace.reason,
        sampler=posterior.sampler,
        pareto_k=posterior.pareto_k,
        pareto_k_max=PARETO_K_MAX,
        divergences=posterior.divergences,
    )
    frames = np.arange(n_frames)
    for flag in status.flags_of("trajectory"):
        table.flag(flag, frames, verdict)
    timings = dict(part.timings_s)
    timings["trajectory_fit_s"] = fit_s
    timings["bayes_s"] = posterior.duration_s
    path = None
    if posterior_path is not None:
        start = time.perf_counter()
        path = write_trajectory_posterior(
            posterior_path, posterior, obs, shift, recording.model.marker_names, options.seed
        )
        timings["write_posterior_s"] = time.perf_counter() - start
    joined = join_parts(
        recording, [dataclasses.replace(part, table=table, timings_s=timings)], None
    )
    result = dataclasses.replace(
        joined,
        table=_with_named_velocities(joined.table, recording.model_file),
        posterior_path=path,
        independence=_independence_with(joined.independence, fit),
        warnings=said,
    )
    return TrajectoryResult(result, fit, posterior)


def _independence_with(independence: dict, fit) -> dict:
    """The LS residuals' independence verdict, its note saying what the trajectory's
    residual model makes of it."""
    if independence.get("independent") is not False:
        return independence
    lag1 = independence["lag1_autocorrelation"]
    cross = independence["cross_correlation"]
    if fit.residual == "ar1":
        note = (
            f"the LS residuals are far from independent noise (lag-1 autocorrelation "
            f"{lag1:.2f}, cross-correlation {cross:.2f}): the trajectory's AR(1) residuals "
            f"(lag-1 correlation {fit.rho:.3f}) model the first; the second, markers moving "
            "together, they do not"
        )
    elif fit.residual == "cluster":
        note = (
            f"the LS residuals are far from independent noise (lag-1 autocorrelation "
            f"{lag1:.2f}, cross-correlation {cross:.2f}): the trajectory moves every "
            "segment's cluster rigidly by a smoothly drifting offset (markers moving "
            "together); what is left it takes as independent noise"
        )
    else:
        note = (
            f"the trajectory assumes independent noise, and these residuals are far from it "
            f"(lag-1 autocorrelation {lag1:.2f}, cross-correlation {cross:.2f}): read the "
            "intervals as too narrow, or fit with --residual ar1 or cluster"
        )
    return independence | {"note": note}


def _branch_shifts(mode: np.ndarray, ls_q: np.ndarray, angle_mask) -> np.ndarray:
    """Multiples of 2 pi (T, d) that move each frame's angles (the mode's, unwrapped
    across the recording) to the branch of its LS estimate, or into [-pi, pi) where
    LS has none; zero for positions."""
    wrapped = wrap_angles(mode, angle_mask)
    centre = np.where(np.isfinite(ls_q), ls_q, wrapped)
    return np.where(angle_mask, branch_shift(mode, centre), 0.0)


def _put_summaries(
    table: FrameTable, posterior, shift: np.ndarray, sigma_t: np.ndarray, fallback: bool
) -> None:
    """Every frame's posterior columns and velocity columns from the draws, and
    ``sigma_mean`` the fitted noise sd of each frame (``sigma_t``, (T,))
    (``bayes_fallback``: NUTS drew where ``fallback`` allowed another sampler).
    The pose's columns only: a cluster model's offsets are in the posterior file;
    its verdicts read every coordinate."""
    names = posterior.fit.param_names
    n_frames, n_coords = shift.shape
    d = posterior.fit.n_pose
    draws = (posterior.q.reshape((-1, n_frames, n_coords)) + shift)[..., :d]
    velocity = posterior.velocity.reshape((-1, n_frames, n_coords))[..., :d]
    rhat = posterior.per_frame["rhat"]
    ess_bulk = posterior.per_frame["ess_bulk"]
    ess_tail = posterior.per_frame["ess_tail"]
    verdict = _draw_verdicts(posterior, names)
    withhold = verdict.failed | verdict.disagree
    frames = np.arange(n_frames)
    for values, suffixes in (
        (draws, _SUMMARIES),
        (velocity, VELOCITY_SUFFIXES),
    ):
        low, high = draw_quantile(values, (0.025, 0.975), axis=0)
        summaries = (values.mean(axis=0), values.std(axis=0, ddof=1), low, high)
        for j, name in enumerate(names[:d]):
            for suffix, summary in zip(suffixes, summaries, strict=True):
                column = f"{name}_{suffix}"
                if column not in table.values:
                    table.values[column] = np.full(n_frames, np.nan)
                table.put(column, frames, np.where(withhold, np.nan, summary[:, j]))
    for j, name in enumerate(names[:d]):
        table.put(f"{name}_rhat", frames, rhat[:, j])
        table.put(f"{name}_ess_bulk", frames, ess_bulk[:, j])
    table.put("sigma_mean", frames, np.where(withhold, np.nan, sigma_t))
    table.put("ess_tail_min", frames, np.nanmin(ess_tail, axis=-1))
    drawn_again = fallback and posterior.sampler == "nuts"
    table.put("bayes_fallback", frames, np.full(n_frames, float(drawn_again)))
    for flag in status.flags_of("bayes"):
        table.flag(flag, frames, verdict)


def _draw_verdicts(posterior, names) -> status.BayesFrames:
    """Per-frame verdicts on the draws, over every coordinate and velocity, as the
    per-frame B-IK flags read them (no far-from-LS test: a smoothed trajectory is
    not expected to sit on each frame's LS estimate)."""
    rhat = posterior.per_frame["rhat"]
    ess = np.minimum(posterior.per_frame["ess_bulk"], posterior.per_frame["ess_tail"])
    finite = np.where(np.isfinite(rhat), rhat, -np.inf)
    failed = ~np.all(np.isfinite(rhat), axis=-1)
    max_rhat = finite.max(axis=-1)
    n_frames = len(rhat)
    return status.BayesFrames(
        diagnostic_names=tuple(names) + tuple(f"{name}_velocity" for name in names),
        failed=failed,
        disagree=~failed & (max_rhat > status.RHAT_DISAGREE),
        max_rhat=max_rhat,
        worst=finite.argmax(axis=-1),
        min_ess=np.nanmin(ess, axis=-1),
        far_sd=None,
        nuts_skipped=np.zeros(n_frames, dtype=bool),
    )


def _with_named_velocities(table, model_file):
    """``table`` with each named coordinate's velocity (deg/s or m/s):
    ``<name>_deg_per_s_mean``, ``_ci_low``, ``_ci_high`` (``_m_per_s_`` for a
    position), after the raw velocity columns."""
    columns = {}
    for c in model_file.coordinates:
        name = f"{c.name}_{'deg' if c.is_angle else 'm'}_per_s"
        raw = {s: table[f"{c.parameter}_vel_{s}"].to_numpy(dtype=float) for s in _SUMMARIES}
        columns[f"{name}_mean"] = c.rate(raw["mean"])
        columns[f"{name}_ci_low"], columns[f"{name}_ci_high"] = c.rate_interval(
            raw["ci_low"], raw["ci_high"]
        )
    if not columns:
        return table
    import pandas as pd

    return pd.concat([table, pd.DataFrame(columns, index=table.index)], axis=1)


def write_trajectory_posterior(path, posterior, obs, shift, marker_names, seed: int):
    """The draws as ArviZ InferenceData (netCDF), written ``PREDICTIVE_BLOCK_FRAMES`` frames
    at a time.

    Groups: ``posterior`` (each parameter, on the branch of its frame's LS
    estimate, and ``<param>_velocity``; dims ``chain, draw, frame``; a cluster
    model's offsets too, ``offset1_x``...),
    ``posterior_predictive`` (:func:`~bayesik.recording.posterior_file.chain_predictive`:
    each model marker's reading at every draw, the noise model included, its
    cluster's offset where the model moves clusters; for AR(1) residuals each
    frame's marginal, N(0, sigma^2), without the correlation across frames),
    ``sample_stats`` (each chain's acceptance rate) and ``observed_data``
    (the markers, NaN where missing).
    """
    import xarray as xr

    names = posterior.fit.param_names
    n_chains, n_draws, n_frames, d = posterior.q.shape
    writer = PosteriorWriter(path, marker_names)
    chain = np.arange(n_chains)
    draw = np.arange(n_draws)
    sigma_t = posterior.fit.sigma_t
    for lo in range(0, n_frames, PREDICTIVE_BLOCK_FRAMES):
        frames = np.arange(lo, min(lo + PREDICTIVE_BLOCK_FRAMES, n_frames))
        coords = {"chain": chain, "draw": draw, "frame": frames}
        dims = ("chain", "draw", "frame")
        q = posterior.q[:, :, frames] + shift[frames]
        variables = {name: (dims, q[..., j]) for j, name in enumerate(names)}
        variables |= {
            f"{name}_velocity": (dims, posterior.velocity[:, :, frames, j])
            for j, name in enumerate(names)
        }
        predictive = chain_predictive(obs.model, q, sigma_t[frames], frames, seed)
        shape = (n_chains, n_draws, len(frames))
        acceptance = np.broadcast_to(posterior.acceptance[:, None, None], shape)
        stats = {"acceptance_rate": (dims, np.array(acceptance))}
        observed = xr.Dataset(
            {"markers": (("frame", "marker", "axis"), np.asarray(obs.markers_m[frames]))},
            coords={"frame": frames, "marker": list(marker_names), "axis": ["x", "y"]},
        )
        datasets = {
            "posterior": xr.Dataset(variables, coords=coords, attrs=_attrs(posterior)),
            "posterior_predictive": predictive,
            "sample_stats": xr.Dataset(stats, coords=coords),
            "observed_data": observed,
        }
        writer.append_datasets(datasets, len(frames))
    return writer.path


def _attrs(posterior) -> dict:
    fit = posterior.fit
    return {
        "model": "trajectory",
        "sampler": posterior.sampler,
        "order": fit.order,
        "residual": fit.residual,
        "noise": fit.noise,
        "rho": fit.rho,
        "divergences": posterior.divergences,
        "sigma_m": fit.sigma_m,
        "rate_hz": fit.rate_hz,
        "pareto_k": posterior.pareto_k,
        "rhat_max": posterior.rhat_max,
        "ess_bulk_min": posterior.ess_bulk_min,
        "ess_tail_min": posterior.ess_tail_min,
        "units": "m, rad; velocities m/s, rad/s",
    }
