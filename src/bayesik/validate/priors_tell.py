"""Check 5: the prior decides whether B-IK beats LS — the corrigendum's finding.

With iid Gaussian noise and known geometry LS is the maximum-likelihood
estimate, and a posterior under vague priors is centred on it: B-IK's error is
smaller than LS's in about half of the simulations (a little under half, as
Monte Carlo noise in the posterior mean only ever adds error). A prior centred
on the *true* pose (``oracle``, the 2019 leak) pulls the estimate towards the
answer and wins most of the time.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.models import model_by_name
from bayesik.report.published import table1_published
from bayesik.study.scoring import errors
from bayesik.validate.fits import FittedStudy
from bayesik.validate.stats import clopper_pearson

PUBLISHED_COLUMN = {"vague": "corrected_2021", "oracle": "published_2019"}
"""The published Table 1 a prior's numbers are set beside."""


def priors_tell_table(fitted: FittedStudy, level: float = 0.99) -> pd.DataFrame:
    """% of simulations in which |B-IK error| < |LS error|, per prior, reference and parameter.

    Returns
    -------
    DataFrame
        One row per (prior, reference, param): ``model, prior, reference, param,
        n, n_better, pct_bayes_better``, its Clopper-Pearson ``level`` interval
        ``pct_low, pct_high``, and ``published_pct`` (the 2019 paper's value
        beside the oracle, the 2021 corrigendum's beside vague).
    """
    model = model_by_name(fitted.model_name)
    truth = fitted.truth
    rows = []
    for prior, posterior in fitted.posteriors.items():
        bayes_error = np.abs(errors(posterior.mean, truth.q, model.angle_mask))
        for reference, result in fitted.ls_results.items():
            ls_error = np.abs(errors(result.q, truth.q, model.angle_mask))
            better = bayes_error < ls_error
            valid = np.isfinite(bayes_error) & np.isfinite(ls_error)
            for j, param in enumerate(model.param_names):
                n, k = int(valid[:, j].sum()), int(better[valid[:, j], j].sum())
                low, high = clopper_pearson(k, n, level)
                rows.append(
                    {
                        "model": fitted.model_name,
                        "prior": prior,
                        "reference": reference,
                        "param": param,
                        "n": n,
                        "n_better": k,
                        "pct_bayes_better": 100 * k / n,
                        "pct_low": 100 * low,
                        "pct_high": 100 * high,
                    }
                )
    table = pd.DataFrame(rows)
    published = table1_published()
    merged = table.merge(published, on=["model", "reference", "param"], how="left")
    column = merged["prior"].map(PUBLISHED_COLUMN)
    values = [
        row[c] if isinstance(c, str) and c in row else np.nan
        for (_, row), c in zip(merged.iterrows(), column, strict=True)
    ]
    return table.assign(published_pct=np.asarray(values, dtype=float))


def plot_priors_tell(table: pd.DataFrame, ax=None):
    """% B-IK better than LS per (model, param), one marker per prior, with 99% intervals.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`priors_tell_table` for one reference (e.g. ``ls``).
    """
    from bayesik.validate.plotting import PARAM_LABEL, axes

    ax = axes(ax)
    keys = list(dict.fromkeys(zip(table["model"], table["param"], strict=True)))
    position = {key: i for i, key in enumerate(keys)}
    colors = {"vague": "#1f77b4", "oracle": "#d62728"}
    for k, (prior, rows) in enumerate(table.groupby("prior", sort=False)):
        x = np.array([position[key] for key in zip(rows["model"], rows["param"], strict=True)])
        x = x + (k - 0.5) * 0.25
        pct = rows["pct_bayes_better"].to_numpy()
        bars = np.vstack([pct - rows["pct_low"], rows["pct_high"] - pct])
        ax.errorbar(
            x,
            pct,
            yerr=bars,
            fmt="o",
            ms=4,
            capsize=2,
            color=colors.get(prior),
            label=f"B-IK, {prior} prior",
        )
        ax.plot(x, rows["published_pct"], "_", ms=9, color=colors.get(prior), alpha=0.6)
    ax.axhline(50, color="0.4", lw=0.8)
    ax.plot([], [], "_", color="0.4", label="published (2019 / 2021)")
    labels = [f"{PARAM_LABEL.get(p, p)}\n{m}" for m, p in keys]
    ax.set_xticks(range(len(keys)), labels, fontsize=7)
    ax.set_ylabel("% simulations |B-IK error| < |LS error|")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="lower right")
    return ax
