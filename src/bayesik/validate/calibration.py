"""Check 2a: truth-blind B-IK's credible intervals cover the truth at their nominal rate.

Under the ``vague`` prior (flat in the pose, log-uniform in sigma, both far
wider than the likelihood) a posterior interval of a nearly linear Gaussian
model is the frequentist t interval, so it covers the truth in its nominal
fraction of simulations. The count of covered simulations is then
Binomial(n, level). :func:`judged` gives each cell its central range at a
family-wise level over every cell judged (Bonferroni): the one rule the
report and the tests both apply.

Noise: sigma is the marker noise sd for every model, scored against
``sigma_true``. (The rotation's residual ``after - r - R (before - r) =
e_after - R e_before`` has sd ``sqrt(2) sigma``; B-IK reports it divided by
``sqrt(2)``: :meth:`bayesik.models.RotationModel.noise_frames`.)
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.models import model_by_name
from bayesik.study.scoring import covered
from bayesik.validate.fits import FittedStudy
from bayesik.validate.stats import FAMILY_LEVEL, binomial_bounds, bonferroni_level

LEVELS = (0.5, 0.9, 0.95)

NOT_JUDGED = ()
"""Cells shown for the record only, not judged (none today)."""


def coverage_table(fitted: FittedStudy, prior: str = "vague", levels=LEVELS) -> pd.DataFrame:
    """Coverage of the equal-tailed credible intervals, per parameter and level.

    Parameters
    ----------
    fitted : FittedStudy
    prior : str
        Which of ``fitted.posteriors`` to score.
    levels : sequence of float

    Returns
    -------
    DataFrame
        One row per (param, level): ``model, prior, param, level, n, n_covered,
        coverage`` and, for ``sigma``, ``target`` (what it is scored against).
        :func:`judged` adds the range each coverage must fall in.
    """
    model = model_by_name(fitted.model_name)
    posterior = fitted.posteriors[prior]
    truth = fitted.truth
    rows = []
    for level in levels:
        low, high = posterior.interval(level)
        inside = covered(truth.q, low, high, posterior.mean, model.angle_mask)
        sigma_low, sigma_high = posterior.sigma_interval(level)
        targets = {"sigma": (truth.sigma_m, "sigma_true")}
        columns = [(name, inside[:, j], "") for j, name in enumerate(model.param_names)]
        for name, (value, label) in targets.items():
            hit = ((sigma_low <= value) & (value <= sigma_high)).astype(float)
            columns.append((name, hit, label))
        for name, hit, label in columns:
            n = int(np.isfinite(hit).sum())
            k = int(np.nansum(hit))
            rows.append(
                {
                    "model": fitted.model_name,
                    "prior": prior,
                    "param": name,
                    "level": level,
                    "n": n,
                    "n_covered": k,
                    "coverage": k / n if n else np.nan,
                    "target": label,
                }
            )
    return pd.DataFrame(rows)


def judged(table: pd.DataFrame, family_level: float = FAMILY_LEVEL) -> pd.DataFrame:
    """``table`` with each cell's range and verdict: ``judged``, ``low``, ``high``, ``inside``.

    A calibrated interval's count of covered simulations is Binomial(n,
    level). Every judged cell (all but :data:`NOT_JUDGED`) must fall inside
    its central range at ``1 - (1 - family_level) / cells`` (Bonferroni), so a
    calibrated sampler fails the check with probability at most ``1 -
    family_level``; the cells not judged get the same range, for the record.
    """
    is_judged = ~table["param"].isin(NOT_JUDGED)
    level = bonferroni_level(family_level, int(is_judged.sum()))
    pairs = zip(table["n"], table["level"], strict=True)
    bounds = [binomial_bounds(int(n), p, level) for n, p in pairs]
    low, high = (np.array(b, dtype=float) for b in zip(*bounds, strict=True))
    coverage = table["coverage"].to_numpy()
    return table.assign(
        judged=is_judged.to_numpy(),
        low=low,
        high=high,
        inside=(low <= coverage) & (coverage <= high),
        bound_level=level,
    )


def plot_coverage(table: pd.DataFrame, ax=None):
    """Coverage minus nominal per parameter and level, with each cell's range as bars.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`judged` for one model.
    """
    from bayesik.validate.plotting import MODEL_LABEL, PARAM_LABEL, axes

    ax = axes(ax)
    params = list(dict.fromkeys(table["param"]))
    levels = sorted(set(table["level"]))
    colors = {0.5: "#1f77b4", 0.9: "#ff7f0e", 0.95: "#2ca02c"}
    for k, level in enumerate(levels):
        rows = table[table["level"] == level].set_index("param").loc[params]
        x = np.arange(len(params)) + (k - (len(levels) - 1) / 2) * 0.22
        gap = 100 * (rows["coverage"] - level)
        bounds = 100 * np.vstack([level - rows["low"], rows["high"] - level])
        ax.errorbar(x, np.zeros(len(x)), yerr=bounds, fmt="none", color="0.7", capsize=3, lw=4)
        ax.plot(x, gap, "o", color=colors.get(level), label=f"{level:.0%}")
    ax.axhline(0, color="0.4", lw=0.8)
    labels = [PARAM_LABEL.get(p, p.replace("_unscaled", r" vs $\sigma_{true}$")) for p in params]
    ax.set_xticks(range(len(params)), labels, fontsize=8)
    ax.set_ylabel("coverage − nominal (points)")
    ax.set_title(MODEL_LABEL.get(table["model"].iloc[0], table["model"].iloc[0]), fontsize=9)
    return ax
