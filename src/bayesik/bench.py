"""Side-by-side speed of every LS method and B-IK sampler on the same poses.

:func:`run_bench` simulates ``n`` poses of a model (design code-2021, truth-
blind: LS from data, the ``vague`` prior) and times each method ``repeats``
times on them, reporting the median per-pose time, the compile (JIT) time
spent once, and, for B-IK, the worst R-hat and bulk ESS over all poses and
parameters and the share of poses meeting R-hat <= 1.01 and bulk ESS >= 1000.

Slow references run on the first ``subset`` poses (stated in the ``n``
column): ``ls-bfgs`` (the paper's LS, its time is the baseline of the ratio),
``ls-bfgs-from-truth`` (the same, started at the true pose as the paper's
was: a timing reference only, an oracle no estimate here uses; the column
``ratio_to_ls_bfgs_from_truth`` divides by it), ``bayes-nuts`` and
``bayes-metropolis-paper``.
"""

from __future__ import annotations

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


def _time_ls(method, obs, repeats, **options):
    times = [ls.estimate(method, obs, **options).duration_per_pose_s for _ in range(repeats)]
    return statistics.median(times)


def _time_bayes(sampler, obs, repeats, seed):
    from bayesik.bayes import fit_posterior

    times, compile_s, posterior = [], 0.0, None
    for i in range(repeats + 1):
        start = time.perf_counter()
        posterior = fit_posterior(obs, sampler=sampler, seed=seed)
        wall = time.perf_counter() - start
        if i == 0:
            # the first call compiles (or loads from the on-disk cache)
            compile_s = posterior.compile_s
            continue
        times.append(wall / obs.n_poses)
    ok = (posterior.rhat.max(axis=1) <= 1.01) & (posterior.ess_bulk.min(axis=1) >= 1000)
    return (
        statistics.median(times),
        compile_s,
        float(np.nanmin(posterior.ess_bulk)),
        float(np.nanmax(posterior.rhat)),
        float(ok.mean()),
    )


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
    model = model_by_name(model_name)
    truth, obs = simulate(model, "code-2021", n, seed=seed)
    small = obs.subset(slice(0, min(subset, n)))
    truth_start = from_truth(truth.subset(slice(0, small.n_poses)), OracleStart)
    say = progress or (lambda message: None)
    rows = []
    # (row name, LS method, poses, options): ls-bfgs-from-truth follows ls-bfgs
    ls_runs = []
    for method in ls.METHODS[model.kind]:
        ls_runs.append((method, method, small if method == "ls-bfgs" else obs, {}))
        if method == "ls-bfgs":
            ls_runs.append(("ls-bfgs-from-truth", method, small, {"init": truth_start}))
    for name, method, target, options in ls_runs:
        say(f"{model_name}: {name} on {target.n_poses} poses")
        per_pose = _time_ls(method, target, repeats, **options)
        rows.append(
            BenchRow(
                model_name, name, per_pose, 0.0, np.nan, np.nan, target.n_poses, np.nan, repeats
            )
        )
    for sampler, method, target in (
        ("default", "bayes", obs),
        ("nuts", "bayes-nuts", small),
        ("metropolis-paper", "bayes-metropolis-paper", small),
    ):
        say(f"{model_name}: {method} on {target.n_poses} poses")
        per_pose, compile_s, ess, rhat, share = _time_bayes(sampler, target, repeats, seed)
        rows.append(
            BenchRow(
                model_name, method, per_pose, compile_s, ess, rhat, target.n_poses, share, repeats
            )
        )
    table = pd.DataFrame([vars(row) for row in rows])
    baseline = table.loc[table.method == "ls-bfgs", "per_pose_s"].iloc[0]
    table["ratio_to_ls_bfgs"] = table.per_pose_s / baseline
    from_truth_s = table.loc[table.method == "ls-bfgs-from-truth", "per_pose_s"].iloc[0]
    table["ratio_to_ls_bfgs_from_truth"] = table.per_pose_s / from_truth_s
    return table[BENCH_COLUMNS + EXTRA_COLUMNS]


def format_bench(table: pd.DataFrame) -> str:
    """The table as text: per-pose times, ratios to ``ls-bfgs`` and diagnostics."""
    lines = [
        f"{'model':<9}{'method':<24}{'per pose':>12}{'/ ls-bfgs':>11}{'/ truth st':>11}"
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
        lines.append(
            f"{row.model:<9}{row.method:<24}{per_pose:>12}{row.ratio_to_ls_bfgs:>11.4f}"
            f"{row.ratio_to_ls_bfgs_from_truth:>11.4f}"
            f"{row.compile_s:>8.1f}s{diagnostics}{row.n:>6}"
        )
    return "\n".join(lines)
