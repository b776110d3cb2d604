"""Study summaries computed from the tidy tables: Table 1, Table 2, coverage, noise.

Every function takes the ``estimates`` (and ``poses``) tables of
:mod:`bayesik.study.tidy` and returns a new tidy table; errors and coverage
come from :mod:`bayesik.study.scoring`, the one place estimates meet truth.
Values are in SI units (m, rad, s) unless a column says otherwise.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.study import scoring
from bayesik.study.configs import CONFIG_NAMES

REFERENCE_ORDER = ("halvorsen", "soderkvist", "ls", "ls-bfgs")
"""LS methods in the order Table 1 lists them as references (the paper's first)."""

METHOD_ORDER = REFERENCE_ORDER + ("bayes",)

TABLE1_COLUMNS = ("config", "model", "reference", "param", "pct_bayes_better", "n")
"""The output contract's columns of ``table1.csv``, first; others follow."""
TABLE2_COLUMNS = ("config", "model", "method", "mean_duration_s", "n")
"""The contract's columns of ``table2.csv``, first."""


def is_angle(models: pd.Series, params: pd.Series) -> np.ndarray:
    """True where (model, param) names an angle, from the models' own angle masks."""
    angle = {
        (name, param): bool(flag)
        for name in MODEL_NAMES
        for param, flag in zip(
            model_by_name(name).param_names, model_by_name(name).angle_mask, strict=True
        )
    }
    return np.array([angle[key] for key in zip(models, params, strict=True)], dtype=bool)


def ordered(frame: pd.DataFrame, method_column: str = "method") -> pd.DataFrame:
    """Sort rows by configuration, model, method and parameter in their natural orders."""
    keys = {
        "config": {name: i for i, name in enumerate(CONFIG_NAMES)},
        "model": {name: i for i, name in enumerate(MODEL_NAMES)},
        method_column: {name: i for i, name in enumerate(METHOD_ORDER)},
        "param": {p: i for i, p in enumerate(("rx", "ry", "phi1", "phi2", "phi3", "dphi"))},
    }
    by = [column for column in keys if column in frame.columns]
    frame = frame.sort_values(
        by, key=lambda column: column.map(keys[column.name]).fillna(99), kind="stable"
    )
    return frame.reset_index(drop=True)


def scored(estimates: pd.DataFrame) -> pd.DataFrame:
    """``estimates`` with ``error`` (estimate - truth, angles on the circle) and ``covered``."""
    angle = is_angle(estimates["model"], estimates["param"])
    error = scoring.errors(estimates["estimate"].to_numpy(), estimates["truth"].to_numpy(), angle)
    inside = scoring.covered(
        estimates["truth"].to_numpy(),
        estimates["ci_low"].to_numpy(dtype=float),
        estimates["ci_high"].to_numpy(dtype=float),
        estimates["estimate"].to_numpy(),
        angle,
    )
    return estimates.assign(error=error, covered=inside, is_angle=angle)


def _bayes_flags(poses: pd.DataFrame) -> pd.DataFrame:
    bayes = poses[poses["method"] == "bayes"]
    return bayes[["config", "model", "sim"]].assign(flagged=~bayes["converged"].astype(bool))


def table1(estimates: pd.DataFrame, poses: pd.DataFrame) -> pd.DataFrame:
    """Table 1: % of simulations in which |B-IK error| < |reference LS error|.

    One row per (config, model, reference, param); every LS method in the
    table is a reference. Poses the sampler flagged (not converged) are
    counted, not dropped: ``n_flagged`` says how many, and
    ``pct_bayes_better_converged`` gives the percentage without them.

    Returns
    -------
    DataFrame
        ``config, model, reference, param, pct_bayes_better, n`` (the
        contract's columns), then ``n_flagged, pct_bayes_better_converged``.
    """
    table = scored(estimates)
    keys = ["config", "model", "sim", "param"]
    bayes = table.loc[table["method"] == "bayes", keys + ["error"]]
    references = table.loc[table["method"] != "bayes", keys + ["method", "error"]]
    paired = references.merge(bayes, on=keys, suffixes=("_reference", "_bayes"))
    paired = paired.merge(_bayes_flags(poses), on=["config", "model", "sim"], how="left")
    paired = paired[np.isfinite(paired["error_reference"]) & np.isfinite(paired["error_bayes"])]
    paired = paired.assign(
        better=np.abs(paired["error_bayes"]) < np.abs(paired["error_reference"]),
        flagged=paired["flagged"].fillna(False).astype(bool),
    )

    def summary(group: pd.DataFrame) -> pd.Series:
        kept = group.loc[~group["flagged"], "better"]
        return pd.Series(
            {
                "pct_bayes_better": 100.0 * group["better"].mean(),
                "n": len(group),
                "n_flagged": int(group["flagged"].sum()),
                "pct_bayes_better_converged": 100.0 * kept.mean() if len(kept) else np.nan,
            }
        )

    rows = (
        paired.rename(columns={"method": "reference"})
        .groupby(["config", "model", "reference", "param"], sort=False)[["better", "flagged"]]
        .apply(summary)
        .reset_index()
    )
    rows = rows.astype({"n": int, "n_flagged": int})
    rows = rows[[*TABLE1_COLUMNS, "n_flagged", "pct_bayes_better_converged"]]
    return ordered(rows, method_column="reference")


def per_pose_durations(estimates: pd.DataFrame) -> pd.DataFrame:
    """One ``duration_s`` per (config, model, method, sim)."""
    keys = ["config", "model", "method", "sim"]
    return estimates.groupby(keys, sort=False, as_index=False)["duration_s"].first()


def table2(estimates: pd.DataFrame, poses: pd.DataFrame) -> pd.DataFrame:
    """Table 2: mean duration per pose of each method and model (s).

    Returns
    -------
    DataFrame
        ``config, model, method, mean_duration_s, n`` (the contract's columns),
        then ``total_compile_s`` (B-IK's one-off compile time, not in the mean)
        and ``mean_wall_s`` (the study's own clock around each call, per pose,
        compile included).
    """
    durations = per_pose_durations(estimates)
    rows = durations.groupby(["config", "model", "method"], sort=False, as_index=False).agg(
        mean_duration_s=("duration_s", "mean"), n=("duration_s", "size")
    )
    compile_s = poses.groupby(["config", "model", "method"], sort=False, as_index=False).agg(
        total_compile_s=("compile_s", lambda x: x.sum(min_count=1)),
        mean_wall_s=("wall_s", "mean"),
    )
    rows = rows.merge(compile_s, on=["config", "model", "method"], how="left")
    return ordered(rows[[*TABLE2_COLUMNS, "total_compile_s", "mean_wall_s"]])


def coverage_table(estimates: pd.DataFrame, poses: pd.DataFrame) -> pd.DataFrame:
    """Coverage of the 95% intervals, per (config, model, method, param).

    Pose parameters from ``estimates`` (B-IK credible intervals, ``ls``
    Laplace intervals), and ``sigma`` from ``poses`` (B-IK only). Methods
    without intervals do not appear.

    Returns
    -------
    DataFrame
        ``config, model, method, param, coverage_pct, se_pct, n``; ``se_pct``
        is the binomial standard error of the percentage.
    """
    table = scored(estimates)[["config", "model", "method", "param", "covered"]]
    noise_inside = scoring.covered(
        poses["sigma"].to_numpy(),
        poses["sigma_ci_low"].to_numpy(dtype=float),
        poses["sigma_ci_high"].to_numpy(dtype=float),
        poses["sigma_estimate"].to_numpy(dtype=float),
        False,
    )
    noise = poses[["config", "model", "method"]].assign(param="sigma", covered=noise_inside)
    table = pd.concat([table, noise], ignore_index=True)
    table = table[np.isfinite(table["covered"])]
    rows = table.groupby(["config", "model", "method", "param"], sort=False, as_index=False).agg(
        coverage=("covered", "mean"), n=("covered", "size")
    )
    rows = rows.assign(
        coverage_pct=100 * rows["coverage"],
        se_pct=100 * np.sqrt(rows["coverage"] * (1 - rows["coverage"]) / rows["n"]),
    )
    rows = rows[["config", "model", "method", "param", "coverage_pct", "se_pct", "n"]]
    return ordered(rows)


def noise_table(poses: pd.DataFrame) -> pd.DataFrame:
    """The noise estimate against the true sigma, per (config, model, method).

    Returns
    -------
    DataFrame
        ``config, model, method, n``, the median and quartiles of the ratio
        ``sigma_estimate / sigma``, and ``coverage_pct`` of the 95% interval
        of sigma (NaN for LS, which gives no interval).
    """
    rows = poses[np.isfinite(poses["sigma_estimate"].astype(float))]
    rows = rows.assign(ratio=rows["sigma_estimate"] / rows["sigma"])
    inside = scoring.covered(
        rows["sigma"].to_numpy(),
        rows["sigma_ci_low"].to_numpy(dtype=float),
        rows["sigma_ci_high"].to_numpy(dtype=float),
        rows["sigma_estimate"].to_numpy(dtype=float),
        False,
    )
    rows = rows.assign(covered=inside)
    summary = rows.groupby(["config", "model", "method"], sort=False, as_index=False).agg(
        n=("ratio", "size"),
        median_ratio=("ratio", "median"),
        ratio_q25=("ratio", lambda x: x.quantile(0.25)),
        ratio_q75=("ratio", lambda x: x.quantile(0.75)),
        coverage_pct=("covered", lambda x: 100 * x.mean()),
    )
    return ordered(summary)
