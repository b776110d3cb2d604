"""Side-by-side speed of every LS method and B-IK sampler on the same poses.

:func:`run_bench` simulates ``n`` poses of a model (design code-2021, truth-
blind: LS from data, the ``vague`` prior) and times each method ``repeats``
times on them, reporting the median per-pose time, the compile (JIT) time
spent once, and, for B-IK, the worst R-hat and bulk ESS over all poses and
parameters and the share of poses meeting R-hat <= 1.01 and bulk ESS >= 1000.

The references run on the same ``n`` poses as the default sampler:
``ls-bfgs`` (the paper's LS, its time is the baseline of the ratio) and
``ls-bfgs-from-truth`` (the same, started at the true pose as the paper's
was: a timing reference only, an oracle no estimate here uses; the column
``ratio_to_ls_bfgs_from_truth`` divides by it). The slow samplers,
``bayes-nuts`` and ``bayes-metropolis-paper``, run on the first ``subset``
poses (stated in the ``n`` column).

The repeats are interleaved: after one untimed call of every method (which
compiles), each round times every method once, so that a spell of load on a
noisy machine falls on all of them alike rather than on whichever ran then;
each row reports its median over the rounds.
"""

from __future__ import annotations

import functools
import statistics
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bayesik import ls
from bayesik.models import model_by_name
from bayesik.oracle import OracleStart
from bayesik.simulate import simulate
from bayesik.truth import from_truth

BENCH_COLUMNS = ["model", "method", "per_pose_s", "compile_s", "ess_bulk_min", "rhat_max", "n"]
EXTRA_COLUMNS = ["share_ok", "repeats", "ratio_to_ls_bfgs", "ratio_to_ls_bfgs_from_truth"]


@dataclass(frozen=True)
class BenchRow:
    model: str
    method: str
    per_pose_s: float
    compile_s: float
    ess_bulk_min: float
    rhat_max: float
    n: int
    share_ok: float
    repeats: int


def _ls_timer(method, obs, **options):
    """A timer of one LS call: per-pose seconds and no posterior."""
    return lambda: (ls.estimate(method, obs, **options).duration_per_pose_s, None)


def _bayes_timer(fit, n_poses):
    """A timer of one ``fit()`` (a :class:`Posterior`): per-pose wall seconds and the posterior."""

    def timed():
        start = time.perf_counter()
        posterior = fit()
        return (time.perf_counter() - start) / n_poses, posterior

    return timed


def _interleaved(timers: dict, repeats: int, say) -> dict:
    """Median per-pose time of every timer over ``repeats`` interleaved rounds,
    after one untimed call of each (which compiles, or loads from the on-disk
    cache). Returns name -> (median s, compile s, last posterior or None)."""
    times = {name: [] for name in timers}
    compile_s, posteriors = {}, {}
    for name, timer in timers.items():
        say(f"{name}: first (compiling) call")
        _, posterior = timer()
        compile_s[name] = posterior.compile_s if posterior is not None else 0.0
    for round_ in range(repeats):
        say(f"round {round_ + 1} of {repeats}")
        for name, timer in timers.items():
            per_pose, posteriors[name] = timer()
            times[name].append(per_pose)
    return {
        name: (statistics.median(times[name]), compile_s[name], posteriors[name]) for name in timers
    }


def _bayes_quality(posterior) -> tuple[float, float, float]:
    """Worst bulk ESS, worst R-hat, and the share of poses with R-hat <= 1.01 and
    bulk ESS >= 1000."""
    ok = (posterior.rhat.max(axis=1) <= 1.01) & (posterior.ess_bulk.min(axis=1) >= 1000)
    return float(np.nanmin(posterior.ess_bulk)), float(np.nanmax(posterior.rhat)), float(ok.mean())


def _time_bayes(fit, n_poses, repeats):
    """Median per-pose wall time of ``fit()`` (a :class:`Posterior`) over ``repeats``
    calls after a first one that compiles, with its diagnostics."""
    ((per_pose, compile_s, posterior),) = _interleaved(
        {"fit": _bayes_timer(fit, n_poses)}, repeats, lambda message: None
    ).values()
    return (per_pose, compile_s, *_bayes_quality(posterior))


def run_bench(
    model_name: str, n: int, repeats: int = 3, subset: int = 100, seed: int = 0, progress=None
) -> pd.DataFrame:
    """Time every method on the same ``n`` simulated poses; one row per method.

    B-IK times are whole-call wall times per pose (LS start, standardisation,
    sampling, diagnostics, and for the default sampler its NUTS fallback),
    compile time excluded and reported apart.
    """
    if repeats < 1 or n < 1 or subset < 1:
        raise ValueError("n, repeats and subset must be positive")
    if model_name == ROTATION3D:
        return _run_bench_rotation3d(n, repeats, subset, seed, progress)
    model = model_by_name(model_name)
    truth, obs = simulate(model, "code-2021", n, seed=seed)
    small = obs.subset(slice(0, min(subset, n)))
    say = progress or (lambda message: None)
    timers, sizes = {}, {}
    for method in ls.METHODS[model.kind]:
        timers[method] = _ls_timer(method, obs)
        if method == "ls-bfgs":
            truth_start = from_truth(truth, OracleStart)
            timers["ls-bfgs-from-truth"] = _ls_timer(method, obs, init=truth_start)
    from bayesik.bayes import fit_posterior

    for sampler, method, target in (
        ("default", "bayes", obs),
        ("nuts", "bayes-nuts", small),
        ("metropolis-paper", "bayes-metropolis-paper", small),
    ):
        fit = functools.partial(fit_posterior, target, sampler=sampler, seed=seed)
        timers[method] = _bayes_timer(fit, target.n_poses)
        sizes[method] = target.n_poses
    timed = _interleaved(timers, repeats, lambda message: say(f"{model_name}: {message}"))
    rows = []
    for method, (per_pose, compile_s, posterior) in timed.items():
        quality = (np.nan,) * 3 if posterior is None else _bayes_quality(posterior)
        rows.append(
            BenchRow(
                model_name,
                method,
                per_pose,
                compile_s,
                quality[0],
                quality[1],
                sizes.get(method, n),
                quality[2],
                repeats,
            )  # fmt: skip
        )
    table = pd.DataFrame([vars(row) for row in rows])
    baseline = table.loc[table.method == "ls-bfgs", "per_pose_s"].iloc[0]
    table["ratio_to_ls_bfgs"] = table.per_pose_s / baseline
    from_truth_s = table.loc[table.method == "ls-bfgs-from-truth", "per_pose_s"].iloc[0]
    table["ratio_to_ls_bfgs_from_truth"] = table.per_pose_s / from_truth_s
    return table[BENCH_COLUMNS + EXTRA_COLUMNS]


ROTATION3D = "rotation3d"
ROTATION3D_SIGMA_M = 0.001


def _run_bench_rotation3d(n, repeats, subset, seed, progress) -> pd.DataFrame:
    """The 3D rotation about the origin (Serrien et al.'s design, sigma 1 mm): the
    three LS methods, B-IK under both priors (default sampler) and NUTS on the
    first ``subset`` poses. The ratio columns are to ``nlls`` (``ratio_to_nlls``);
    the planar ones, to the paper's BFGS, are NaN here (it has no 3D version)."""
    from bayesik.bayes.rigid3d import fit_rigid3d_posterior
    from bayesik.ls import rigid3d as ls3d
    from bayesik.models import Rigid3DModel
    from bayesik.observation import Rigid3DObservation
    from bayesik.study.rotation3d import simulate as simulate3d

    say = progress or (lambda message: None)
    before, after, _ = simulate3d(n, ROTATION3D_SIGMA_M, seed, sigma_index=1)
    origin = np.zeros(3)
    rows = []
    for name, fit in (("svd", ls3d.svd_fit), ("quaternion", ls3d.quaternion_fit),
                      ("nlls", ls3d.gauss_newton_fit)):  # fmt: skip
        say(f"{ROTATION3D}: {name} on {n} poses")
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fit(before, after, about=origin)
            times.append((time.perf_counter() - start) / n)
        rows.append(BenchRow(ROTATION3D, name, statistics.median(times), 0.0, np.nan, np.nan,
                             n, np.nan, repeats))  # fmt: skip
    k = min(subset, n)
    for method, prior, sampler, poses in (
        ("bayes", "vague", "default", n),
        ("bayes-serrien", "serrien", "default", n),
        ("bayes-nuts", "vague", "nuts", k),
    ):
        say(f"{ROTATION3D}: {method} on {poses} poses")
        obs = Rigid3DObservation(Rigid3DModel(4, about_m=origin), before[:poses], after[:poses])

        def fit(obs=obs, prior=prior, sampler=sampler):
            return fit_rigid3d_posterior(obs, prior=prior, sampler=sampler, seed=seed).posterior

        timed = _time_bayes(fit, poses, repeats)
        rows.append(BenchRow(ROTATION3D, method, timed[0], *timed[1:4], poses, timed[4], repeats))
    table = pd.DataFrame([vars(row) for row in rows])
    table["ratio_to_ls_bfgs"] = np.nan
    table["ratio_to_ls_bfgs_from_truth"] = np.nan
    nlls = table.loc[table.method == "nlls", "per_pose_s"].iloc[0]
    table["ratio_to_nlls"] = table.per_pose_s / nlls
    return table[BENCH_COLUMNS + EXTRA_COLUMNS + ["ratio_to_nlls"]]


def format_bench(table: pd.DataFrame) -> str:
    """The table as text: per-pose times, ratios to ``ls-bfgs`` (to ``nlls`` in 3D)
    and diagnostics."""
    in_3d = "ratio_to_nlls" in table.columns
    ratios = ("/ nlls", "") if in_3d else ("/ ls-bfgs", "/ truth st")
    lines = [
        f"{'model':<11}{'method':<24}{'per pose':>12}{ratios[0]:>11}{ratios[1]:>11}"
        f"{'compile':>9}"
        f"{'ESS min':>9}{'R-hat max':>10}{'ok':>7}{'n':>6}"
    ]
    for row in table.itertuples():
        per_pose = (
            f"{row.per_pose_s * 1e6:9.1f} us"
            if row.per_pose_s < 1e-2
            else f"{row.per_pose_s * 1e3:9.1f} ms"
        )
        diagnostics = (
            ""
            if np.isnan(row.rhat_max)
            else f"{row.ess_bulk_min:9.0f}{row.rhat_max:10.4f}{row.share_ok:7.1%}"
        )
        if not diagnostics:
            diagnostics = f"{'':9}{'':10}{'':7}"
        if in_3d:
            ratio = f"{row.ratio_to_nlls:>11.4g}{'':>11}"
        else:
            ratio = f"{row.ratio_to_ls_bfgs:>11.4f}{row.ratio_to_ls_bfgs_from_truth:>11.4f}"
        lines.append(
            f"{row.model:<11}{row.method:<24}{per_pose:>12}{ratio}"
            f"{row.compile_s:>8.1f}s{diagnostics}{row.n:>6}"
        )
    return "\n".join(lines)


TRAJECTORY = "trajectory"
TRAJECTORY_RATE_HZ = 200.0
TRAJECTORY_SIGMA_M = 0.002
TRAJECTORY_COLUMNS = [
    "model",
    "method",
    "total_s",
    "per_frame_s",
    "first_run_s",
    "ratio_to_kalman",
    "rmse_mean_mrad_mm",
    "rhat_max",
    "ess_bulk_min",
    "ess_tail_min",
    "pareto_k",
    "sampler",
    "n",
    "repeats",
]


def simulate_gait_trajectory(n_frames: int, rate_hz: float, sigma_m: float, seed: int):
    """The paper's 3-link chain moving like a leg in gait (a 1 Hz stride with a 2 Hz
    harmonic) for ``n_frames`` at ``rate_hz``, its markers with noise ``sigma_m``.

    Returns ``(q_true, obs)``: the truth (T, 5) for scoring only, and the
    :class:`~bayesik.observation.ChainObservation` the estimators see.
    """
    from bayesik.kinematics import chain_markers
    from bayesik.models import paper_chain
    from bayesik.observation import ChainObservation

    t = np.arange(n_frames) / rate_hz
    stride = 2 * np.pi * t
    q = np.stack(
        [
            0.05 * np.sin(stride),
            0.02 * np.cos(2 * stride),
            -1.4 + 0.35 * np.sin(stride),
            -0.6 + 0.5 * np.sin(stride + 1.0) + 0.1 * np.sin(2 * stride),
            0.3 + 0.25 * np.cos(stride + 0.5),
        ],
        axis=1,
    )
    model = paper_chain(3)
    rng = np.random.default_rng(seed)
    markers = chain_markers(q, model) + sigma_m * rng.normal(size=(n_frames, model.n_markers, 2))
    return q, ChainObservation(model, markers)


def _timed(function, repeats: int):
    """``function()``'s result, its first (compiling) wall time, and the median of
    ``repeats`` more."""
    start = time.perf_counter()
    result = function()
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return result, first, statistics.median(times)


def run_bench_trajectory(
    n_frames: int = 1000,
    repeats: int = 3,
    seed: int = 0,
    n_draws: int = 1000,
    progress=None,
    rate_hz: float = TRAJECTORY_RATE_HZ,
    sigma_m: float = TRAJECTORY_SIGMA_M,
) -> pd.DataFrame:
    """A whole trajectory (:func:`simulate_gait_trajectory`) by every method, one row each.

    Methods: per-frame LS; LS + a 4th-order zero-lag Butterworth at 6 Hz; the
    extended Kalman/RTS smoother (at the trajectory fit's hyperparameters,
    the ones it would need to be told); the trajectory's Laplace fit
    (type-II ML); its exact draws (4 chains of ``n_draws``); and the full
    posterior, fit and draws together, the figure issue 18 sets at 10 s for
    1000 frames. Times are the median of ``repeats`` runs after a first,
    compiling one (``first_run_s``); ``ratio_to_kalman`` divides by the
    smoother's; ``rmse_mean_mrad_mm`` is the RMSE against the simulated truth
    averaged over the coordinates (mm and mrad alike).
    """
    from bayesik.kinematics import chain_jacobian
    from bayesik.ls import fit_chain_ls
    from bayesik.trajectory import fit_trajectory
    from bayesik.trajectory.baselines import kalman_smoother, lowpass_ls
    from bayesik.trajectory.sample import sample_trajectory

    if repeats < 1 or n_frames < 20 or n_draws < 8:
        raise ValueError("repeats must be positive, n_frames at least 20, n_draws at least 8")
    say = progress or (lambda message: None)
    q_true, obs = simulate_gait_trajectory(n_frames, rate_hz, sigma_m, seed)
    model = obs.model

    def rmse(q):
        return float(1e3 * np.mean(np.sqrt(np.nanmean((q - q_true) ** 2, axis=0))))

    def per_frame_ls():
        q = fit_chain_ls(obs).q.copy()
        q[:, model.angle_mask] = np.unwrap(q[:, model.angle_mask], axis=0)
        return q

    say(f"{TRAJECTORY}: per-frame LS on {n_frames} frames")
    q_ls, ls_first, ls_s = _timed(per_frame_ls, repeats)
    low, _, low_s = _timed(lambda: lowpass_ls(q_ls, rate_hz, angle_mask=model.angle_mask), repeats)
    say(f"{TRAJECTORY}: the trajectory's Laplace fit")
    fit, fit_first, fit_s = _timed(lambda: fit_trajectory(obs, rate_hz), repeats)
    say(f"{TRAJECTORY}: the Kalman/RTS smoother")
    kalman, kalman_first, kalman_s = _timed(
        lambda: kalman_smoother(
            lambda q: chain_jacobian(q, model),
            obs.markers_m,
            rate_hz,
            fit.density,
            fit.sigma_m,
            first_q=q_ls[0],
        ),
        repeats,
    )
    say(f"{TRAJECTORY}: 4 x {n_draws} draws")
    posterior, draws_first, draws_s = _timed(
        lambda: sample_trajectory(fit, seed=seed, n_chains=4, n_draws=n_draws), repeats
    )
    mean = posterior.q.mean(axis=(0, 1))
    diagnostics = {
        "rhat_max": posterior.rhat_max,
        "ess_bulk_min": posterior.ess_bulk_min,
        "ess_tail_min": posterior.ess_tail_min,
        "pareto_k": posterior.pareto_k,
        "sampler": posterior.sampler,
    }
    rows = [
        ("per-frame LS", ls_s, ls_first, rmse(q_ls), {}),
        ("LS + Butterworth 6 Hz", ls_s + low_s, ls_first, rmse(low), {}),
        ("Kalman/RTS smoother", kalman_s, kalman_first, rmse(kalman.q), {}),
        ("trajectory Laplace fit", fit_s, fit_first, rmse(fit.q), {}),
        ("trajectory draws", draws_s, draws_first, rmse(mean), diagnostics),
        ("trajectory posterior (fit + draws)", fit_s + draws_s, fit_first + draws_first,
         rmse(mean), diagnostics),
    ]  # fmt: skip
    table = pd.DataFrame(
        [
            {
                "model": "chain3",
                "method": name,
                "total_s": seconds,
                "per_frame_s": seconds / n_frames,
                "first_run_s": first,
                "rmse_mean_mrad_mm": error,
                **extra,
                "n": n_frames,
                "repeats": repeats,
            }
            for name, seconds, first, error, extra in rows
        ]
    )
    table["ratio_to_kalman"] = table.total_s / kalman_s
    return table.reindex(columns=TRAJECTORY_COLUMNS)


def format_bench_trajectory(
    table: pd.DataFrame, rate_hz: float = TRAJECTORY_RATE_HZ, sigma_m: float = TRAJECTORY_SIGMA_M
) -> str:
    """The trajectory bench as text (``rate_hz``, ``sigma_m``: as it was run)."""
    lines = [
        f"{'method':<36}{'total':>10}{'per frame':>12}{'/ Kalman':>10}{'first run':>11}"
        f"{'RMSE':>8}{'R-hat max':>11}{'ESS bulk':>10}{'ESS tail':>10}{'k-hat':>7}  sampler"
    ]
    for row in table.itertuples():
        diagnostics = (
            f"{'':11}{'':10}{'':10}{'':7}"
            if pd.isna(row.rhat_max)
            else f"{row.rhat_max:11.4f}{row.ess_bulk_min:10.0f}{row.ess_tail_min:10.0f}"
            f"{row.pareto_k:7.3f}  {row.sampler}"
        )
        lines.append(
            f"{row.method:<36}{row.total_s:9.3f}s{row.per_frame_s * 1e3:9.3f} ms"
            f"{row.ratio_to_kalman:10.2f}{row.first_run_s:10.2f}s{row.rmse_mean_mrad_mm:8.2f}"
            f"{diagnostics}"
        )
    n = int(table.n.iloc[0])
    lines.append(
        f"chain3, {n} frames at {rate_hz:g} Hz, sigma {sigma_m * 1e3:g} mm; "
        "RMSE: mean over coordinates (mm, mrad) against the simulated truth"
    )
    return "\n".join(lines)
