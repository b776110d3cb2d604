"""What the figures and the report show, computed as tidy tables (compute, then draw).

Values meant for display are in display units: mm for positions, deg for
angles (column ``unit``), mm for the noise sd.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.report.published import table1_published, table2_published
from bayesik.study.tables import ordered

SIGMA_BIN_CENTRES_MM = tuple(np.round(np.arange(0.2, 1.81, 0.2), 10))
"""Fig 6's noise bins: centred 0.2, 0.4, ..., 1.8 mm."""

SIGMA_BIN_HALF_WIDTH_MM = 0.1


def display_scale(is_angle) -> tuple[np.ndarray, np.ndarray]:
    """Factor from SI to display units, and the unit name, per row (mm or deg)."""
    is_angle = np.asarray(is_angle, dtype=bool)
    return np.where(is_angle, 180 / np.pi, 1e3), np.where(is_angle, "deg", "mm")


def error_histograms(
    scored: pd.DataFrame,
    config: str,
    model: str,
    methods: tuple[str, ...],
    n_bins: int = 41,
    quantile: float = 0.995,
) -> pd.DataFrame:
    """Histogram counts of the errors of ``methods`` for one (config, model).

    The bins of a parameter are shared by its methods and span
    ``+-`` the ``quantile`` of the pooled |errors|; errors beyond are counted
    in the outermost bins (``n_clipped`` says how many).

    Parameters
    ----------
    scored : DataFrame
        :func:`bayesik.study.tables.scored` rows.

    Returns
    -------
    DataFrame
        ``config, model, param, method, unit, bin_left, bin_right, count, n,
        n_clipped`` in display units.
    """
    rows = scored[
        (scored["config"] == config) & (scored["model"] == model) & scored["method"].isin(methods)
    ]
    if rows.empty:
        raise ValueError(f"no estimates of {methods} for {config} {model}")
    scale, unit = display_scale(rows["is_angle"])
    rows = rows.assign(shown=rows["error"] * scale, unit=unit)
    out = []
    for param, group in rows.groupby("param", sort=False):
        limit = float(np.quantile(np.abs(group["shown"].dropna()), quantile)) or 1.0
        edges = np.linspace(-limit, limit, n_bins + 1)
        for method in methods:
            values = group.loc[group["method"] == method, "shown"].dropna().to_numpy()
            counts, _ = np.histogram(np.clip(values, -limit, limit), bins=edges)
            out.append(
                pd.DataFrame(
                    {
                        "config": config,
                        "model": model,
                        "param": param,
                        "method": method,
                        "unit": group["unit"].iloc[0],
                        "bin_left": edges[:-1],
                        "bin_right": edges[1:],
                        "count": counts,
                        "n": len(values),
                        "n_clipped": int(np.sum(np.abs(values) > limit)),
                    }
                )
            )
    return pd.concat(out, ignore_index=True)


def error_vs_sigma(
    scored: pd.DataFrame,
    config: str,
    model: str,
    methods: tuple[str, ...],
    centres_mm=SIGMA_BIN_CENTRES_MM,
    half_width_mm: float = SIGMA_BIN_HALF_WIDTH_MM,
) -> pd.DataFrame:
    """Median and quartiles of |error| in bins of the true noise sd (Fig 6).

    Returns
    -------
    DataFrame
        ``config, model, param, method, unit, sigma_centre_mm, median_abs_error,
        q25_abs_error, q75_abs_error, n`` (errors in display units).
    """
    rows = scored[
        (scored["config"] == config) & (scored["model"] == model) & scored["method"].isin(methods)
    ]
    scale, unit = display_scale(rows["is_angle"])
    rows = rows.assign(
        abs_error=np.abs(rows["error"]) * scale, unit=unit, sigma_mm=rows["sigma"] * 1e3
    )
    out = []
    for centre in centres_mm:
        inside = rows[np.abs(rows["sigma_mm"] - centre) <= half_width_mm]
        for (param, method), group in inside.groupby(["param", "method"], sort=False):
            values = group["abs_error"].dropna()
            out.append(
                {
                    "config": config,
                    "model": model,
                    "param": param,
                    "method": method,
                    "unit": group["unit"].iloc[0],
                    "sigma_centre_mm": centre,
                    "median_abs_error": values.median(),
                    "q25_abs_error": values.quantile(0.25),
                    "q75_abs_error": values.quantile(0.75),
                    "n": len(values),
                }
            )
    return ordered(pd.DataFrame(out))


def table1_compared(table1: pd.DataFrame) -> pd.DataFrame:
    """Our Table 1 with the published 2019 and corrected 2021 values beside it."""
    return table1.merge(table1_published(), on=["model", "reference", "param"], how="left")


def table2_compared(table2: pd.DataFrame) -> pd.DataFrame:
    """Our Table 2 with the paper's mean durations beside it (s per pose)."""
    return table2.merge(table2_published(), on=["model", "method"], how="left")


def table1_wide(compared: pd.DataFrame, configs: tuple[str, ...]) -> pd.DataFrame:
    """Table 1 as the report shows it: one row per (model, reference, param), ours per
    configuration beside the published values (%)."""
    keys = ["model", "reference", "param"]
    wide = compared.pivot_table(index=keys, columns="config", values="pct_bayes_better", sort=False)
    wide = wide.reindex(columns=[c for c in configs if c in wide.columns]).reset_index()
    published = compared.drop_duplicates(keys)[keys + ["published_2019", "corrected_2021"]]
    wide = wide.merge(published, on=keys, how="left")
    wide.columns.name = None
    wide = ordered(wide.rename(columns={"reference": "method"})).rename(
        columns={"method": "reference"}
    )
    return wide.rename(columns={"published_2019": "paper 2019", "corrected_2021": "corrected 2021"})


def table2_wide(compared: pd.DataFrame, configs: tuple[str, ...]) -> pd.DataFrame:
    """Table 2 as the report shows it: mean duration per pose (ms), per configuration and paper."""
    keys = ["model", "method"]
    wide = compared.pivot_table(index=keys, columns="config", values="mean_duration_s", sort=False)
    wide = wide.reindex(columns=[c for c in configs if c in wide.columns]) * 1e3
    wide = wide.reset_index()
    paper = compared.drop_duplicates(keys)[keys + ["paper_mean_duration_s"]]
    wide = wide.merge(paper, on=keys, how="left")
    wide["paper_mean_duration_s"] *= 1e3
    wide = wide.rename(
        columns={c: f"{c} (ms)" for c in configs} | {"paper_mean_duration_s": "paper 2019 (ms)"}
    )
    wide.columns.name = None
    return ordered(wide)


def flagged_counts(poses: pd.DataFrame) -> pd.DataFrame:
    """Per (config, model): B-IK poses, and how many the sampler flagged (not converged)."""
    bayes = poses[poses["method"] == "bayes"]
    counts = bayes.groupby(["config", "model"], sort=False, as_index=False).agg(
        n=("converged", "size"), flagged=("converged", lambda x: int((~x.astype(bool)).sum()))
    )
    return ordered(counts)


def noise_points(poses: pd.DataFrame, config: str) -> pd.DataFrame:
    """True noise sd and its estimates (mm), one row per (model, sim, method), for a scatter."""
    rows = poses[(poses["config"] == config) & np.isfinite(poses["sigma_estimate"].astype(float))]
    return rows.assign(
        sigma_mm=rows["sigma"] * 1e3,
        sigma_estimate_mm=rows["sigma_estimate"] * 1e3,
    )[["config", "model", "sim", "method", "sigma_mm", "sigma_estimate_mm"]]


def coverage_wide(coverage: pd.DataFrame) -> pd.DataFrame:
    """Coverage (%) as the report shows it: one row per (config, model, method), one column
    per parameter, and the number of simulations."""
    keys = ["config", "model", "method"]
    wide = coverage.pivot_table(index=keys, columns="param", values="coverage_pct", sort=False)
    order = [p for p in ("rx", "ry", "phi1", "phi2", "phi3", "dphi", "sigma") if p in wide.columns]
    wide = wide.reindex(columns=order).reset_index()
    n = coverage.groupby(keys, sort=False, as_index=False)["n"].max()
    wide = wide.merge(n, on=keys, how="left")
    wide.columns.name = None
    return ordered(wide)
