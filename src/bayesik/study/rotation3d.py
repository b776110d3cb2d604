"""The 3D rotation study of Serrien, Aliaj & Pataky (2020): LS and B-IK on SO(3).

Their design (``script_SimulationExperiment.py`` of their ``pybik``): for each
noise sd in :data:`SIGMAS_M`, ``n`` simulations of four markers at ``(+-s, 0,
d)``, ``(0, +-s, d)`` with ``s ~ U(75, 150)`` mm and ``d ~ U(100, 400)`` mm,
rotated about the origin by ``theta ~ U(0, pi)`` about an axis uniform on the
sphere, with N(0, sigma^2) noise on every coordinate of both frames. The error
of an estimate is the angle of ``R_hat R^T`` (deg).

Configurations:

- ``serrien-2020``, as they ran it: the noisy first frame is taken as the
  local positions (exact), the rotation is about the known origin. Methods
  ``svd``, ``quaternion``, ``nlls`` (:mod:`bayesik.ls.rigid3d`), ``bayes``
  (their noise prior, Gamma(1/3, 1/3) on the precision in mm^-2, with Haar on the
  rotation) and ``bayes-vague`` (sigma log-uniform).
- ``truth-blind``: the first frame is noisy too, the true local positions
  latent. With a flat prior on them they integrate out exactly: each marker
  gives ``y1 ~ N(R y0, 2 sigma^2 I)``, the first model with ``sigma' = sqrt(2)
  sigma`` (the marginal is tested by Monte Carlo). Under the scale-invariant
  (log-uniform) noise prior, whose bounds scale with sigma-hat, the posterior
  of ``R`` is then exactly ``bayes-vague``'s (the same program on the same
  numbers); only sigma's changes, by ``1 / sqrt(2)``. Methods ``svd``,
  ``quaternion``, ``nlls`` and ``bayes`` (that posterior); when both
  configurations run, its rows are ``serrien-2020``'s (``bayes-vague`` as
  ``bayes``), not computed twice (equal to a run of its own, tested).

Both take the centre of rotation (the origin) as known, as the design does.

Each simulation has its own random stream (``default_rng([seed, sigma
index, sim])``), so results do not depend on the chunking. The estimators see
the noisy frames only.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from bayesik.kinematics import so3
from bayesik.ls import rigid3d as ls3d
from bayesik.study.runner import sampler_seed

CONFIGS = ("serrien-2020", "truth-blind")
STREAM = 100
"""B-IK's seed streams: ``sampler_seed(seed, STREAM + sigma index)``, apart from the
planar studies' (their model indices) and from every other seed's."""
SIGMAS_M = (0.0002, 0.001, 0.002)
MODEL = "rotation3d"
ERRORS_COLUMNS = ("config", "model", "sim", "sigma", "method", "angle_error_deg", "duration_s")
"""The columns of ``errors3d.csv`` (sigma in metres)."""

METHODS = {
    "serrien-2020": ("svd", "quaternion", "nlls", "bayes", "bayes-vague"),
    "truth-blind": ("svd", "quaternion", "nlls", "bayes"),
}
TIE_DEG = 1e-9
"""Errors closer than this (deg) are a tie in ``pct_better_than_nlls``."""

PUBLISHED_PER_POSE_S = {"ls": 1.9e-3, "variational": 1e-2, "mcmc": (27.0, 47.0)}
"""Serrien et al.'s per-pose times (PyMC2 Metropolis for MCMC), as issue 16 quotes them."""


def simulate(n: int, sigma_m: float, seed: int, sigma_index: int):
    """``(before, after, rotation)``: noisy frames (n, 4, 3) and true rotations (n, 3, 3)."""
    before = np.empty((n, 4, 3))
    after = np.empty((n, 4, 3))
    rotation = np.empty((n, 3, 3))
    for sim in range(n):
        rng = np.random.default_rng([seed, sigma_index, sim])
        s, d = rng.uniform(0.075, 0.150), rng.uniform(0.100, 0.400)
        local = np.array([[s, 0, d], [-s, 0, d], [0, s, d], [0, -s, d]])
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        rotation[sim] = so3.exp(rng.uniform(0, np.pi) * axis)
        noise = sigma_m * rng.standard_normal((2, 4, 3))
        before[sim] = local + noise[0]
        after[sim] = local @ rotation[sim].T + noise[1]
    return before, after, rotation


def _error_deg(found, rotation):
    return np.degrees(so3.angular_distance(found, rotation))


def run_config(config: str, n: int, seed: int, progress: bool = False):
    """Every method on every simulation of ``config``: (errors frame, coverage rows)."""
    from bayesik.bayes.rigid3d import fit_rigid3d_posterior
    from bayesik.models import Rigid3DModel
    from bayesik.observation import Rigid3DObservation

    if config not in CONFIGS:
        raise ValueError(f"unknown configuration {config!r} for {MODEL}; choose one of {CONFIGS}")
    origin = np.zeros(3)
    frames, coverage = [], []
    for index, sigma in enumerate(SIGMAS_M):
        before, after, rotation = simulate(n, sigma, seed, index)
        found, seconds = {}, {}
        for name, fit in (
            ("svd", ls3d.svd_fit),
            ("quaternion", ls3d.quaternion_fit),
            ("nlls", ls3d.gauss_newton_fit),
        ):
            start = time.perf_counter()
            found[name] = fit(before, after, about=origin).rotation
            seconds[name] = time.perf_counter() - start
        obs = Rigid3DObservation(Rigid3DModel(4, about_m=origin), before, after)
        priors = {"bayes": "serrien", "bayes-vague": "vague"}
        if config == "truth-blind":
            priors = {"bayes": "vague"}  # the marginal model's posterior of R (module note)
        for name, prior in priors.items():
            start = time.perf_counter()
            posterior = fit_rigid3d_posterior(
                obs, prior=prior, seed=sampler_seed(seed, STREAM + index), progress=progress
            )
            # per-pose time without compiling (paid once per process and batch shape)
            seconds[name] = time.perf_counter() - start - posterior.posterior.compile_s
            found[name] = posterior.mean_rotation()
            cone_deg = np.degrees(posterior.cone_radius(0.95))
            coverage.append(
                {
                    "config": config,
                    "sigma": sigma,
                    "method": name,
                    "coverage_95": np.mean(_error_deg(found[name], rotation) <= cone_deg),
                    "converged": posterior.posterior.converged().mean(),
                    "median_cone_deg": np.median(cone_deg),
                }
            )
        for name, estimate in found.items():
            frames.append(
                pd.DataFrame(
                    {
                        "config": config,
                        "model": MODEL,
                        "sim": np.arange(n),
                        "sigma": sigma,
                        "method": name,
                        "angle_error_deg": _error_deg(estimate, rotation),
                        "duration_s": seconds[name] / n,
                    }
                )
            )
    return pd.concat(frames, ignore_index=True), pd.DataFrame(coverage)


def truth_blind_from(errors: pd.DataFrame, coverage: pd.DataFrame):
    """The ``truth-blind`` rows from ``serrien-2020``'s: the LS methods' and
    ``bayes-vague``'s (as ``bayes``), the same estimates on the same numbers."""
    keep = {"svd": "svd", "quaternion": "quaternion", "nlls": "nlls", "bayes-vague": "bayes"}

    def renamed(frame):
        frame = frame[frame["method"].isin(keep)].copy()
        frame["method"] = frame["method"].map(keep)
        frame["config"] = "truth-blind"
        return frame.reset_index(drop=True)

    return renamed(errors), renamed(coverage)


def summary_table(errors: pd.DataFrame, coverage: pd.DataFrame) -> pd.DataFrame:
    """Per configuration, sigma and method: median and mean error, per-pose time, the
    share of simulations where the method beats ``nlls``, and B-IK's coverage."""
    grouped = errors.groupby(["config", "sigma", "method"], sort=False)
    table = grouped.agg(
        n=("sim", "size"),
        median_error_deg=("angle_error_deg", "median"),
        mean_error_deg=("angle_error_deg", "mean"),
        duration_per_pose_s=("duration_s", "mean"),
    ).reset_index()
    nlls = errors[errors["method"] == "nlls"].set_index(["config", "sigma", "sim"])
    better = []
    for row in table.itertuples():
        mine = errors[(errors["config"] == row.config) & (errors["sigma"] == row.sigma)]
        mine = mine[mine["method"] == row.method].set_index(["config", "sigma", "sim"])
        # better by more than rounding: the LS methods agree with nlls to ~1e-12 deg
        margin = nlls.loc[mine.index, "angle_error_deg"] - mine["angle_error_deg"]
        better.append(100 * np.mean(margin > TIE_DEG))
    table["pct_better_than_nlls"] = better
    return table.merge(coverage, on=["config", "sigma", "method"], how="left")


def _markdown(table: pd.DataFrame) -> str:
    shown = table.assign(
        sigma_mm=table["sigma"] * 1e3, per_pose_ms=table["duration_per_pose_s"] * 1e3
    )
    columns = [
        "config", "sigma_mm", "method", "n", "median_error_deg", "mean_error_deg",
        "pct_better_than_nlls", "coverage_95", "median_cone_deg", "per_pose_ms",
    ]  # fmt: skip
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]

    def cell(value):
        if isinstance(value, float):
            return f"{value:.4g}" if np.isfinite(value) else ""
        return str(value)

    for row in shown[columns].itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    low, high = PUBLISHED_PER_POSE_S["mcmc"]
    lines.append("")
    lines.append(
        f"Serrien et al.'s per-pose times: LS {PUBLISHED_PER_POSE_S['ls'] * 1e3:g} ms, "
        f"variational Bayes {PUBLISHED_PER_POSE_S['variational'] * 1e3:g} ms, "
        f"MCMC {low:g}-{high:g} s."
    )
    return "\n".join(lines) + "\n"


def error_figure(errors: pd.DataFrame, table: pd.DataFrame):
    """Left: median error (and quartiles) against sigma by configuration and method,
    dodged sideways so that equal estimators stay visible. Right: the coverage of
    B-IK's 95% credible cone against sigma, with the 95% band of a calibrated
    interval over ``n`` simulations."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2))
    ax, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    groups = list(errors.groupby(["config", "method"], sort=False))
    for number, ((config, method), rows) in enumerate(groups):
        q = rows.groupby("sigma")["angle_error_deg"].quantile([0.25, 0.5, 0.75]).unstack()
        dodge = 1.0 + 0.025 * (number - (len(groups) - 1) / 2)
        sigma_mm = q.index.to_numpy() * 1e3 * dodge
        style = "-" if config == "serrien-2020" else ":"
        spread = [q[0.5] - q[0.25], q[0.75] - q[0.5]]
        label = f"{method} ({config})"
        ax.errorbar(
            sigma_mm, q[0.5], yerr=spread, ls=style, marker="o", ms=3, capsize=2, label=label
        )
    ticks = [sigma * 1e3 for sigma in SIGMAS_M]
    for axis in (ax, right):
        axis.set_xscale("log")
        axis.set_xticks(ticks, labels=[f"{tick:g}" for tick in ticks])
        axis.minorticks_off()
    ax.set_yscale("log")
    ax.set_xlabel("noise sd (mm)")
    ax.set_ylabel("rotation error (deg): median, quartiles")
    ax.set_title("3D rotation about the origin (Serrien et al. design)", fontsize=10)
    ax.legend(fontsize=6.5, ncol=2)
    bayes = table[table["coverage_95"].notna()]
    for (config, method), rows in bayes.groupby(["config", "method"], sort=False):
        style = "-" if config == "serrien-2020" else ":"
        right.plot(rows["sigma"] * 1e3, rows["coverage_95"], ls=style, marker="o", ms=3,
                   label=f"{method} ({config})")  # fmt: skip
    n = int(bayes["n"].max()) if len(bayes) else 1
    half = 1.96 * np.sqrt(0.95 * 0.05 / n)
    right.axhspan(0.95 - half, 0.95 + half, color="0.85", lw=0, label=f"calibrated, n = {n}")
    right.axhline(0.95, color="k", lw=0.6)
    right.set_xlabel("noise sd (mm)")
    right.set_ylabel("true rotation inside the 95% cone")
    right.set_title("B-IK coverage", fontsize=10)
    right.legend(fontsize=6.5)
    fig.tight_layout()
    return fig


FILE_NAMES = {
    "errors": "errors3d.csv",
    "table": "table3d.csv",
    "markdown": "table3d.md",
    "figure": "fig3d.png",
    "config": "config3d.json",
}
"""What the 3D study writes, by key."""


def write_rotation3d_files(
    folder, configs=CONFIGS, n: int = 1000, seed: int = 0, progress: bool = False
) -> dict[str, Path]:
    """Run the study for ``configs`` and write :data:`FILE_NAMES` into ``folder``
    (an existing folder; each file atomically). ``bayesik reproduce`` writes them
    beside the planar files."""
    from bayesik.io.output import save_figure, write_json_atomic, write_text_atomic
    from bayesik.io.tables import write_csv_atomic

    results = {}
    for config in configs:
        if config == "truth-blind" and "serrien-2020" in results:
            results[config] = truth_blind_from(*results["serrien-2020"])
        else:
            results[config] = run_config(config, n, seed, progress)
    results = list(results.values())
    errors = pd.concat([r[0] for r in results], ignore_index=True)[list(ERRORS_COLUMNS)]
    table = summary_table(errors, pd.concat([r[1] for r in results], ignore_index=True))
    folder = Path(folder)
    paths = {key: folder / name for key, name in FILE_NAMES.items()}
    write_csv_atomic(errors, paths["errors"])
    write_csv_atomic(table, paths["table"])
    write_text_atomic(paths["markdown"], _markdown(table))
    save_figure(error_figure(errors, table), paths["figure"])
    settings = {
        "model": MODEL,
        "configs": list(configs),
        "n": n,
        "seed": seed,
        "sigmas_m": list(SIGMAS_M),
        "methods": {config: METHODS[config] for config in configs},
    }
    write_json_atomic(settings, paths["config"])
    return paths


def run_rotation3d_study(
    out_dir,
    configs=CONFIGS,
    n: int = 1000,
    seed: int = 0,
    progress: bool = False,
    overwrite: bool = False,
) -> dict[str, Path]:
    """:func:`write_rotation3d_files` into ``out_dir``, all at once: the folder holds
    the old set or the new one (one that holds files is refused unless ``overwrite``)."""
    from bayesik.io.output import staged_output

    out = Path(out_dir).expanduser().absolute()
    with staged_output(out, overwrite=overwrite) as staging:
        write_rotation3d_files(staging, configs, n, seed, progress)
    return {key: out / name for key, name in FILE_NAMES.items()}
