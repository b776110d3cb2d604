"""The text of ``report.md``: tables embedded, figures linked, and a reading of the numbers.

Every number in the text is read from the tables passed in; the sentences
that judge them (within 5 points, about even, ...) are chosen by comparing
those numbers, never written in advance.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesik.io.tables import markdown_table
from bayesik.report.summaries import coverage_wide, table1_wide, table2_wide
from bayesik.study.configs import config_by_name


def _cells(table1: pd.DataFrame, config: str, references: dict[str, tuple[str, ...]]):
    """Table 1 rows of ``config`` whose reference is one of ``references[model kind]``."""
    rows = table1[table1["config"] == config]
    kind = np.where(rows["model"] == "rotation", "rotation", "chain")
    keep = [ref in references[k] for ref, k in zip(rows["reference"], kind, strict=True)]
    return rows[keep]


def _span(values: pd.Series) -> str:
    return f"{values.min():.1f}–{values.max():.1f}%"


def _configuration_section(configs) -> list[str]:
    lines = ["## What each configuration takes from the truth", ""]
    for name in configs:
        config = config_by_name(name)
        valid = (
            "valid for real data" if config.valid_for_real_data else "**not** valid for real data"
        )
        lines.append(
            f"- **{name}** (B-IK prior `{config.prior}`, LS started from the "
            f"{'true pose' if config.ls_start == 'truth' else 'data (plate fit / Söderkvist)'}, "
            f"B-IK centred on `{config.centre_chain}` for chains and `{config.centre_rotation}` "
            f"for the rotation; {valid}):"
        )
        if config.truth_uses:
            lines += [f"  - {use}" for use in config.truth_uses]
        else:
            lines.append("  - nothing: no estimator receives anything built from the truth.")
    return lines + [""]


def _checks(table1: pd.DataFrame, configs, n: int) -> list[str]:
    """Sentences comparing our Table 1 with the published values and the expected ranges."""
    lines = []
    se = 100 * np.sqrt(0.25 / n)
    lines.append(
        f"With n = {n} simulations per model, a percentage near 50% has a binomial standard "
        f"error of about {se:.1f} points."
    )
    if "corrigendum-2021" in configs:
        config = config_by_name("corrigendum-2021")
        rows = _cells(
            table1,
            "corrigendum-2021",
            {"chain": (config.centre_chain,), "rotation": ("halvorsen", "soderkvist")},
        ).dropna(subset=["corrected_2021"])
        difference = rows["pct_bayes_better"] - rows["corrected_2021"]
        worst = rows.loc[difference.abs().idxmax()]
        outside = int((difference.abs() > 5).sum())
        verdict = (
            f"all {len(rows)} cells lie within 5 points of the corrected values"
            if outside == 0
            else f"{outside} of {len(rows)} cells differ from the corrected values by more "
            "than 5 points"
        )
        lines.append(
            "- **corrigendum-2021 vs the corrected 2021 Table 1** "
            f"(reference `{config.centre_chain}` for chains): {verdict}; the largest difference is "
            f"{difference.loc[worst.name]:+.1f} points ({worst['model']} vs {worst['reference']}, "
            f"{worst['param']}: ours {worst['pct_bayes_better']:.1f}%, corrected "
            f"{worst['corrected_2021']:.1f}%)."
        )
    if "truth-blind" in configs:
        rows = _cells(table1, "truth-blind", {"chain": ("ls",), "rotation": ()})
        inside = rows["pct_bayes_better"].between(45, 55).all()
        lines.append(
            f"- **truth-blind postures** (reference `ls`): B-IK is the better estimate in "
            f"{_span(rows['pct_bayes_better'])} of simulations per cell; "
            + ("every cell is within 45–55%." if inside else "not every cell is within 45–55%.")
        )
    if "published-2019" in configs:
        config = config_by_name("published-2019")
        rows = _cells(table1, "published-2019", {"chain": (config.centre_chain,), "rotation": ()})
        above = (rows["pct_bayes_better"] >= 90).all()
        lines.append(
            f"- **published-2019 postures** (reference `{config.centre_chain}`): "
            f"{_span(rows['pct_bayes_better'])}; "
            + (
                "every cell is at or above 90%, as in the 2019 paper's 92.7–97.1%."
                if above
                else "not every cell reaches 90% (the 2019 paper printed 92.7–97.1%)."
            )
        )
    return lines


def _near_half(values: pd.Series, n: int) -> bool:
    """Every percentage within 3 binomial standard errors of 50% (n simulations each)."""
    return bool((np.abs(values - 50) <= 3 * 100 * np.sqrt(0.25 / n)).all())


def _reading(table1: pd.DataFrame, configs, n: int) -> list[str]:
    """A short reading of Table 1, its judgements chosen by the numbers."""
    lines = ["### Reading", ""]
    if "truth-blind" in configs:
        postures = _cells(table1, "truth-blind", {"chain": ("ls",), "rotation": ()})
        soderkvist = _cells(table1, "truth-blind", {"chain": (), "rotation": ("soderkvist",)})
        halvorsen = _cells(table1, "truth-blind", {"chain": (), "rotation": ("halvorsen",)})
        even = _near_half(postures["pct_bayes_better"], n)
        lines.append(
            "When nothing leaks (truth-blind), B-IK's posterior mean beats LS in "
            f"{_span(postures['pct_bayes_better'])} of postures"
            + (
                ", a coin toss (every cell within 3 binomial standard errors of 50%). That is "
                "what theory predicts: with iid Gaussian noise and a known geometry LS is the "
                "maximum-likelihood estimate, a posterior under vague "
                "priors is centred on it, and the two estimates differ by far less than "
                "either's error, so which one is closer to the truth is chance."
                if even
                else "; that is not the coin toss that theory predicts for a posterior "
                "centred on the maximum-likelihood estimate, and deserves a look at the "
                "sampler diagnostics below."
            )
        )
        if len(soderkvist) and len(halvorsen):
            above = bool((halvorsen["pct_bayes_better"] > 50 + 3 * 100 * np.sqrt(0.25 / n)).all())
            lines.append(
                "For the rotation, B-IK beats Söderkvist in "
                f"{_span(soderkvist['pct_bayes_better'])} and Halvorsen in "
                f"{_span(halvorsen['pct_bayes_better'])} of simulations per parameter."
                + (
                    " Söderkvist's SVD fit is the least-squares fit of the B-IK rotation model "
                    "(the sum of squares our rotation `ls` minimises), while Halvorsen's "
                    "perpendicular bisectors are a different, noisier estimator; an estimate "
                    "near the least-squares fit therefore beats Halvorsen more often than not "
                    "without any help from the truth."
                    if above
                    else ""
                )
            )
        lines.append("")
    if "corrigendum-2021" in configs:
        config = config_by_name("corrigendum-2021")
        postures = _cells(
            table1, "corrigendum-2021", {"chain": (config.centre_chain,), "rotation": ()}
        )
        halvorsen = _cells(table1, "corrigendum-2021", {"chain": (), "rotation": ("halvorsen",)})
        soderkvist = _cells(table1, "corrigendum-2021", {"chain": (), "rotation": ("soderkvist",)})
        even = _near_half(postures["pct_bayes_better"], n)
        lines.append(
            "The corrigendum-2021 configuration keeps the corrected code's remaining truth uses "
            "(LS started at the true pose; noise prior scaled by the true σ) and its normal pose "
            "prior around the LS estimate. B-IK beats LS in "
            f"{_span(postures['pct_bayes_better'])} of postures"
            + (
                ": these truth uses do not pull the posterior mean away from the LS estimate, "
                "and the Corrigendum's ~50% is reproduced."
                if even
                else ", away from the Corrigendum's ~50%."
            )
        )
        if len(halvorsen) and len(soderkvist):
            lines.append(
                "For the rotation it follows the authors' code and their Table 1 run (Δφ = 30° "
                "in every simulation): ls, Söderkvist and B-IK estimate the translation d of "
                "x ↦ R x + d, with the prior d ~ N(d_Söderkvist, 1 mm), Δφ ~ N(Söderkvist, "
                "π/40), and d is scored against the true CoR, which is right only because the "
                "true CoR is the origin. B-IK then beats Halvorsen in "
                f"{_span(halvorsen['pct_bayes_better'])} and Söderkvist in "
                f"{_span(soderkvist['pct_bayes_better'])} of simulations. Against Söderkvist "
                "that is a tie: both sit on the same estimate of d. Against Halvorsen the "
                "margin has two parts: B-IK sits on the least-squares fit, which is more "
                "efficient than Halvorsen's bisectors (the truth-blind rows, which score the "
                "CoR for every method, show this part alone), and d is better determined than "
                "the CoR that Halvorsen is scored on."
            )
        lines.append("")
    if "published-2019" in configs:
        rows = _cells(
            table1,
            "published-2019",
            {"chain": ("ls-bfgs",), "rotation": ("halvorsen", "soderkvist")},
        )
        lines.append(
            "The published-2019 configuration makes the 2019 bug explicit: the B-IK pose prior is "
            "centred on the true pose (an `OraclePose`, as the authors' `get_pose` returned the "
            "true pose where the LS estimate was meant). B-IK then 'wins' in "
            f"{_span(rows['pct_bayes_better'])} of simulations per cell. That is the leak, not "
            "a better estimator: a prior centred on the answer pulls the estimate towards it, and "
            "no laboratory has the answer. These numbers are not valid for real data."
        )
        lines.append("")
    return lines


def _coverage_reading(coverage: pd.DataFrame, configs) -> list[str]:
    """Per configuration: the range of B-IK and LS coverage, and the cells well below 95%."""
    lines = []
    for config in configs:
        rows = coverage[coverage["config"] == config]
        bayes = rows[(rows["method"] == "bayes") & (rows["param"] != "sigma")]
        sigma = rows[(rows["method"] == "bayes") & (rows["param"] == "sigma")]
        laplace = rows[rows["method"] == "ls"]
        # the binomial standard error of a 95% coverage estimated from n simulations
        nominal_se = 100 * np.sqrt(0.95 * 0.05 / rows["n"])
        low = rows[rows["coverage_pct"] < 95 - 3 * nominal_se]
        parts = []
        if len(bayes):
            parts.append(f"B-IK pose intervals cover {_span(bayes['coverage_pct'])}")
        if len(sigma):
            parts.append(f"its σ intervals {_span(sigma['coverage_pct'])}")
        if len(laplace):
            parts.append(f"`ls` Laplace intervals {_span(laplace['coverage_pct'])}")
        below = ", ".join(
            f"{r.method} {r.model} {r.param} {r.coverage_pct:.1f}%" for r in low.itertuples()
        )
        lines.append(
            f"- **{config}**: "
            + "; ".join(parts)
            + (
                f". More than 3 standard errors below 95%: {below}."
                if below
                else ". No cell is more than 3 standard errors below 95%."
            )
        )
    return lines


def _noise_reading(noise: pd.DataFrame, configs) -> list[str]:
    """The median ratio of estimated to true sigma per model, for the truth-blind study."""
    config = "truth-blind" if "truth-blind" in configs else configs[0]
    rows = noise[noise["config"] == config]
    parts = []
    for method, label in (("bayes", "B-IK posterior mean"), ("ls", "`ls` σ̂")):
        chosen = rows[rows["method"] == method]
        if len(chosen):
            ratios = ", ".join(f"{r.model} {r.median_ratio:.2f}" for r in chosen.itertuples())
            parts.append(f"{label}: {ratios}")
    if not parts:
        return []
    return [
        f"Median ratio of the estimated to the true σ in {config}: " + "; ".join(parts) + ". "
        "σ is the marker noise SD for every model: the rotation's residuals carry the noise "
        "of both frames (SD √2 σ per coordinate), and its σ̂ and posterior are divided by √2.",
        "",
    ]


def report_markdown(
    record: dict,
    configs,
    tables: dict[str, pd.DataFrame],
    flagged: pd.DataFrame,
    figure_files: dict[str, dict],
) -> str:
    """The Markdown text of ``report.md``."""
    n, seed = record["n"], record["seed"]
    table1 = tables["table1"]
    lines = [
        "# bayesik: Bayesian vs least-squares IK, reproduced",
        "",
        "Reproduction of Pataky, Vanrenterghem & Robinson (2019), *J Biomech* 82:324–329, with "
        "its 2021 Corrigendum, by `bayesik` "
        f"{record.get('package_version', '')}: {n} simulations per model, seed {seed}, "
        f"configurations {', '.join(configs)}. Every number below is read from the files beside "
        "this report (`estimates.csv`, `poses.csv`, `table*.csv`, `coverage.csv`, `noise.csv`).",
        "",
    ]
    lines += _configuration_section(configs)

    lines += [
        "## Table 1: % of simulations in which |B-IK error| < |LS error|",
        "",
        "Ours per configuration, beside the published 2019 values and the corrected 2021 values. "
        "For the chains the paper's LS was BFGS (`ls-bfgs`); our `ls` (batched damped Newton) "
        "reaches the same minimum. Rotation rows with reference `ls`/`ls-bfgs` are our "
        "least-squares fit of the B-IK model itself.",
        "",
        markdown_table(table1_wide(table1, tuple(configs)), "{:.1f}"),
        "",
    ]
    lines += _checks(table1, configs, n) + [""]
    lines += _reading(table1, configs, n)

    lines += ["## Sampler flags", ""]
    total_flagged = int(flagged["flagged"].sum())
    lines.append(
        "Poses whose B-IK draws fail R-hat ≤ 1.01 or bulk/tail ESS ≥ 400 are flagged "
        "(`poses.csv`: `converged` is False). They are kept in every table, never dropped "
        "silently; `table1.csv` also gives `n_flagged` and the percentage without them "
        f"(`pct_bayes_better_converged`). Flagged in total: {total_flagged} of "
        f"{int(flagged['n'].sum())} B-IK poses."
    )
    lines += ["", markdown_table(flagged), ""]

    lines += [
        "## Table 2: mean duration per pose",
        "",
        "Ours (this machine) beside the paper's. A batch's wall time, as each estimator "
        "reports it, is divided by its size (the contract's `duration_s`); B-IK's one-off "
        "compile time is not in the mean (`table2.csv`: `total_compile_s`), and "
        "`table2.csv`'s `mean_wall_s` is the study's own clock around each call, compile "
        "included. `ls-bfgs` is the paper's per-pose scipy BFGS; `ls` is this toolkit's "
        "batched LS.",
        "",
        markdown_table(table2_wide(tables["table2"], tuple(configs)), "{:.4g}"),
        "",
    ]

    lines += ["## Figures", ""]
    captions = {
        "fig5": "Fig 5: error histograms, 1-link posture (a–c) and rotation (d–f), LS vs B-IK",
        "fig6": "Fig 6: rotation median |error| (IQR bars) vs marker noise SD, bins 0.2…1.8 mm "
        "± 0.1 mm",
        "figE1": "Appendix E: 2-link posture error histograms",
        "figE2": "Appendix E: 3-link posture error histograms",
    }
    lines.append(
        "Histograms share their bins across methods; errors beyond the 99.5th percentile of "
        "|error| are counted in the outermost bins."
    )
    lines.append("")
    for name, caption in captions.items():
        for config in configs:
            path = figure_files.get(config, {}).get(name)
            if path is not None:
                lines += [f"**{caption}; {config}.**", "", f"![{name} {config}]({path})", ""]

    lines += [
        "## Coverage of the 95% intervals (neither paper reports this)",
        "",
        "The share of simulations whose 95% interval holds the true value: B-IK's equal-tailed "
        "credible intervals and `ls`'s Laplace intervals (estimate ± 1.96 SE), per parameter, "
        "and B-IK's interval for the noise SD σ. A well-calibrated interval covers about 95%; "
        "with n simulations a coverage has a binomial standard error of about "
        "√(0.95 · 0.05 / n).",
        "",
        "![coverage](coverage.png)",
        "",
        markdown_table(coverage_wide(tables["coverage"]), "{:.1f}"),
        "",
        *_coverage_reading(tables["coverage"], configs),
        "",
        "## Posterior noise estimate vs the true σ (neither paper reports this)",
        "",
        "The ratio of the estimated to the true marker noise SD (B-IK: posterior mean; `ls`: "
        "σ̂ = √(RSS/dof)), and how often B-IK's 95% interval of σ holds the true σ. In "
        "corrigendum-2021 and published-2019 the noise prior is built from the true σ, so only "
        "truth-blind tests the estimate honestly.",
        "",
        "![noise](noise.png)",
        "",
        markdown_table(tables["noise"], "{:.3g}"),
        "",
        *_noise_reading(tables["noise"], configs),
        "## Files",
        "",
        "- `estimates.csv`: one row per (config, model, sim, param, method), SI units (the "
        "contract's columns).",
        "- `poses.csv`: one row per (config, model, sim, method): noise estimate and interval, "
        "convergence, compile time share.",
        "- `table1.csv`, `table2.csv`, `coverage.csv`, `noise.csv` (+ `.md`).",
        "- `config.json`: every study's configuration, design, seed and sizes; "
        "`studies/<config>/<model>/` holds each study's own files.",
        "",
    ]
    return "\n".join(lines)
