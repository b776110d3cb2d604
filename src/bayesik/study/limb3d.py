"""The 3D lower-limb study (issue 17): LS and B-IK of a 12-degree-of-freedom tree.

:func:`bayesik.simulate.simulate_limb` draws ``n`` gait-like postures of
:func:`bayesik.models.lower_limb` (pelvis free, hip ball, knee hinge, ankle
universal; 14 markers in clusters of 3-4) with sigma ~ U[0.2, 2] mm. Each
frame is estimated from its markers alone, by LS
(:func:`bayesik.ls.tree.fit_tree_ls`) and by B-IK under the vague prior
(:func:`bayesik.bayes.tree.fit_tree_posterior`, default sampler); the truth is
used only to score them afterwards.

Per coordinate (angles in deg, pelvis position in mm): the RMSE of LS and of
the posterior mean, the share of simulations where the posterior mean is
nearer the truth than LS (``bayes_better``), the coverage of B-IK's 95%
central intervals and of LS's Laplace intervals (``q_LS +- 1.96 sd``), and the
efficiency of LS, ``mean((q_LS - q)^2 / CRB)``: its squared error over the
Cramér-Rao bound ``sigma^2 (J^T J)^-1`` at the true pose and sigma (1 for an
efficient estimator).

Files: ``limb3d_estimates.csv`` (one row per simulation and coordinate,
appended chunk by chunk so a killed run keeps what it did),
``limb3d_table.csv`` and ``limb3d_table.md``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from bayesik.bayes.quantiles import draw_quantile

CHUNK = 256
"""Simulations estimated (and written) at a time."""

ESTIMATE_COLUMNS = [
    "sim", "coordinate", "angle", "truth", "sigma_true_m", "ls", "ls_sd", "crb_sd",
    "bayes_mean", "bayes_low", "bayes_high", "rhat", "ess_bulk",
]  # fmt: skip


def estimate(model, markers: np.ndarray, sims: np.ndarray, seed: int) -> dict:
    """LS and B-IK of ``markers`` (n, M, 3); no truth enters."""
    from bayesik.bayes.tree import fit_tree_posterior
    from bayesik.ls.tree import fit_tree_ls

    fit = fit_tree_ls(model, markers)
    posterior = fit_tree_posterior(model, markers, fit=fit, seed=seed, frame_ids=sims)
    low, high = draw_quantile(posterior.draws, [0.025, 0.975], axis=(1, 2))
    return {
        "ls": fit.q,
        "ls_sd": fit.sd,
        "bayes_mean": posterior.draws.mean(axis=(1, 2)),
        "bayes_low": low,
        "bayes_high": high,
        "rhat": posterior.rhat[:, :-1],
        "ess_bulk": posterior.ess_bulk[:, :-1],
    }


def cramer_rao_sd(model, q_true: np.ndarray, sigma_true: np.ndarray) -> np.ndarray:
    """The Cramér-Rao sd of every coordinate, ``sigma sqrt(diag (J^T J)^-1)`` at the truth."""
    from bayesik.kinematics.tree import tree_jacobian

    jacobian = tree_jacobian(q_true, model).reshape(len(q_true), -1, model.n_params)
    information = np.einsum("nmi,nmj->nij", jacobian, jacobian)
    return sigma_true[:, None] * np.sqrt(np.diagonal(np.linalg.inv(information), axis1=1, axis2=2))


def _rows(model, truth, results: dict, crb: np.ndarray) -> pd.DataFrame:
    n, p = truth.q.shape
    frame = {
        "sim": np.repeat(truth.sim, p),
        "coordinate": np.tile(model.param_names, n),
        "angle": np.tile(model.angle_mask, n),
        "truth": truth.q.ravel(),
        "sigma_true_m": np.repeat(truth.sigma_m, p),
        "crb_sd": crb.ravel(),
    }
    frame.update({name: np.asarray(value).ravel() for name, value in results.items()})
    return pd.DataFrame(frame).reindex(columns=ESTIMATE_COLUMNS)


def _error(estimate, truth, angle):
    difference = estimate - truth
    return np.where(angle, (difference + np.pi) % (2 * np.pi) - np.pi, difference)


def limb3d_table(estimates: pd.DataFrame) -> pd.DataFrame:
    """Per coordinate: RMSE of LS and B-IK, share B-IK better, coverages, LS efficiency."""
    e = estimates
    angle = e["angle"].to_numpy(bool)
    unit = np.where(angle, 180.0 / np.pi, 1e3)
    ls_error = _error(e["ls"].to_numpy(), e["truth"].to_numpy(), angle)
    bayes_error = _error(e["bayes_mean"].to_numpy(), e["truth"].to_numpy(), angle)
    low = _error(e["bayes_low"].to_numpy(), e["truth"].to_numpy(), angle)
    high = _error(e["bayes_high"].to_numpy(), e["truth"].to_numpy(), angle)
    work = pd.DataFrame(
        {
            "coordinate": e["coordinate"],
            "unit": np.where(angle, "deg", "mm"),
            "ls_se": (ls_error * unit) ** 2,
            "bayes_se": (bayes_error * unit) ** 2,
            "bayes_better": np.abs(bayes_error) < np.abs(ls_error),
            "bayes_covered": (low <= 0) & (high >= 0),
            "ls_covered": np.abs(ls_error) <= 1.96 * e["ls_sd"].to_numpy(),
            "ls_efficiency": (ls_error / e["crb_sd"].to_numpy()) ** 2,
            "converged": (e["rhat"] <= 1.01) & (e["ess_bulk"] >= 1000),
        }
    )
    grouped = work.groupby(["coordinate", "unit"], sort=False)
    table = grouped.agg(
        n_sims=("ls_se", "size"),
        ls_rmse=("ls_se", lambda v: float(np.sqrt(v.mean()))),
        bayes_rmse=("bayes_se", lambda v: float(np.sqrt(v.mean()))),
        bayes_better=("bayes_better", "mean"),
        bayes_coverage_95=("bayes_covered", "mean"),
        ls_coverage_95=("ls_covered", "mean"),
        ls_error_over_crb=("ls_efficiency", "mean"),
        converged=("converged", "mean"),
    )
    return table.reset_index()


def run_limb3d_study(out_dir, n: int = 1000, seed: int = 0, progress: bool = True) -> dict:
    """Run the study; returns ``{name: path}`` of the files it wrote."""
    from bayesik.io.output import write_text_atomic
    from bayesik.io.tables import write_csv_atomic
    from bayesik.models import lower_limb
    from bayesik.simulate import simulate_limb

    if n < 1:
        raise ValueError(f"n must be positive, got {n}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = lower_limb()
    path = out / "limb3d_estimates.csv"
    path.unlink(missing_ok=True)
    start = time.perf_counter()
    for first in range(0, n, CHUNK):
        sims = np.arange(first, min(n, first + CHUNK))
        truth, markers = simulate_limb(model, sims, seed=seed)
        results = estimate(model, markers, sims, seed)
        crb = cramer_rao_sd(model, truth.q, truth.sigma_m)
        rows = _rows(model, truth, results, crb)
        rows.to_csv(path, mode="a", header=not path.exists(), index=False, float_format="%.10g")
        if progress:
            print(
                f"limb3d study: {sims[-1] + 1}/{n} ({time.perf_counter() - start:.0f} s)",
                flush=True,
            )
    table = limb3d_table(pd.read_csv(path))
    write_csv_atomic(table, out / "limb3d_table.csv")
    markdown = write_text_atomic(out / "limb3d_table.md", format_table(table, n, seed))
    return {"estimates": path, "table": out / "limb3d_table.csv", "markdown": markdown}


def format_table(table: pd.DataFrame, n: int, seed: int) -> str:
    """The table as Markdown."""
    lines = [
        f"# 3D lower limb: {n} simulations (seed {seed})",
        "",
        "12 degrees of freedom (pelvis free, hip ball, knee hinge, ankle universal), 14 "
        "markers, gait-like postures, sigma ~ U[0.2, 2] mm. RMSE in deg (angles) and mm "
        "(pelvis position); `B-IK better`: share of simulations where the posterior mean "
        "is nearer the truth than LS; coverage of the 95% intervals (B-IK: central "
        "posterior; LS: Laplace, +-1.96 sd); `LS err / CRB`: mean squared LS error over the "
        "Cramer-Rao bound at the truth (1: efficient); `converged`: R-hat <= 1.01 and bulk "
        "ESS >= 1000.",
        "",
        "| coordinate | unit | LS RMSE | B-IK RMSE | B-IK better | B-IK coverage | "
        "LS coverage | LS err / CRB | converged |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table.itertuples():
        lines.append(
            f"| {row.coordinate} | {row.unit} | {row.ls_rmse:.3f} | {row.bayes_rmse:.3f} | "
            f"{row.bayes_better:.1%} | {row.bayes_coverage_95:.1%} | {row.ls_coverage_95:.1%} | "
            f"{row.ls_error_over_crb:.3f} | {row.converged:.1%} |"
        )
    return "\n".join(lines) + "\n"
