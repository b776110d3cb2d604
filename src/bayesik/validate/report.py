"""Run every validation check and write ``validate.md`` with its tables and figures.

:func:`run_validation` computes all tables first, then draws the figures, then
writes every file atomically (``validate.md`` last), so a failed or killed run
leaves no half-written report.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bayesik.io.output import staged_output, write_json_atomic, write_text_atomic
from bayesik.io.tables import markdown_table, write_csv_atomic
from bayesik.models import MODEL_NAMES
from bayesik.validate import (
    calibration,
    efficiency,
    priors_tell,
    reference,
    rotation,
    sbc,
    tails,
)
from bayesik.validate.fits import fit_study
from bayesik.validate.stats import FAMILY_LEVEL, bonferroni_level, two_sided_z

ROUNDING_TOLERANCE = 1e-9
"""Largest change (m or rad) a deterministic estimator may show when the scene moves."""


@dataclass(frozen=True)
class Sizes:
    """How many simulations each check runs."""

    n: int = 1000
    reference_poses: int = 20
    efficiency_sims: int = 4000
    invariance_sims: int = 64
    dphi_sims: int = 2000
    dphi_bayes: int = 128
    reference_chains: int = reference.REFERENCE_CHAINS
    tail_poses: int = 20
    tail_seeds: int = 32
    tail_reference_chains: int = tails.REFERENCE_CHAINS
    stress_poses: int = 200

    @classmethod
    def quick(cls, n: int | None = None) -> Sizes:
        """Small sizes for a smoke run (the judgements are then weak).

        The B-IK batches are kept at 8 poses or fewer where possible (6
        rotation angles x 1 simulation, 8 scenes, 3 reference poses, 4
        reference chains), so they share one compiled program per model. The
        high-noise and stress checks (6a, 6b) are not run: they need their full
        sizes to say anything and take minutes (``tests/test_validate_quadrature.py``
        runs them small).
        """
        return cls(n or 40, 3, 4000, 8, 400, 1, 4, 0, 0, 0, 0)


def compute(sizes: Sizes, seed: int = 0, progress: bool = False, log=print) -> dict:
    """Every check's tables, keyed by name; ``timing`` holds seconds per check."""
    timing, tables = {}, {}

    def timed(name, function):
        log(f"validate: {name} ...")
        start = time.perf_counter()
        value = function()
        timing[name] = time.perf_counter() - start
        return value

    tables["efficiency"] = timed(
        "LS efficiency",
        lambda: efficiency.efficiency_table(n_sims=sizes.efficiency_sims, seed=seed),
    )
    coverage, tell = [], []
    for name in MODEL_NAMES:
        fitted = timed(
            f"B-IK study {name}", lambda m=name: fit_study(m, sizes.n, seed, progress=progress)
        )
        coverage.append(calibration.coverage_table(fitted))
        tell.append(priors_tell.priors_tell_table(fitted))
    tables["coverage"] = calibration.judged(pd.concat(coverage, ignore_index=True), FAMILY_LEVEL)
    tables["priors_tell"] = pd.concat(tell, ignore_index=True)
    ranks = [
        timed(f"SBC {name}", lambda m=name: sbc.sbc_ranks(m, sizes.n, seed, progress=progress))
        for name in MODEL_NAMES
    ]
    tables["sbc_ranks"] = pd.concat(ranks, ignore_index=True)
    tables["sbc_histogram"] = sbc.rank_histogram(tables["sbc_ranks"])
    tables["sbc"] = sbc.uniformity_table(tables["sbc_ranks"])
    tables["reference"] = pd.concat(
        [
            timed(
                f"reference sampler {name}",
                lambda m=name: reference.compare_samplers(
                    m, sizes.reference_poses, seed, reference_chains=sizes.reference_chains
                ),
            )
            for name in MODEL_NAMES
        ],
        ignore_index=True,
    )
    # each comparison over its bound is made again with fresh seeds (it fails
    # the check only if it is over again; see bayesik.validate.reference)
    reruns = [
        reference.confirmed_exceedances(
            rows,
            seed,
            reference_chains=sizes.reference_chains,
            level=FAMILY_LEVEL,
            n_poses=sizes.reference_poses,
        )[1]
        for _, rows in tables["reference"].groupby("model", sort=False)
    ]
    tables["reference_rerun"] = pd.concat(
        [tables["reference"].iloc[:0], *reruns], ignore_index=True
    )
    tables["invariance"] = timed(
        "rotation invariance", lambda: rotation.invariance_table(sizes.invariance_sims, seed)
    )
    tables["dphi"] = timed(
        "CoR error vs rotation angle",
        lambda: rotation.cor_error_vs_dphi(
            n_sims=sizes.dphi_sims, n_bayes=sizes.dphi_bayes, seed=seed
        ),
    )
    if sizes.tail_poses and sizes.stress_poses:
        tables.update(_tail_checks(sizes, seed, timed))
    tables["timing"] = pd.DataFrame({"check": list(timing), "seconds": list(timing.values())})
    return tables


def _tail_checks(sizes: Sizes, seed: int, timed) -> dict:
    """Checks 6a and 6b: the tails at 10 mm noise and the rotation's stress design."""
    tables, cells = {}, []
    for name in MODEL_NAMES:
        rows, routing = timed(
            f"tails at 10 mm {name}",
            lambda m=name: tails.tail_table(
                m,
                sizes.tail_poses,
                sizes.tail_seeds,
                seed,
                reference_chains=sizes.tail_reference_chains,
            ),
        )
        cells.append(rows.assign(extended=routing["extended"], nuts=routing["nuts"]))
    tables["tails"] = pd.concat(cells, ignore_index=True)
    tables["tails_summary"] = tails.tail_summary(tables["tails"])
    tables["stress"] = timed(
        "rotation stress design", lambda: tails.stress_coverage(sizes.stress_poses, seed)
    )
    return tables


# ---------------------------------------------------------------- judgements


def _cell_names(rows: pd.DataFrame) -> list[str]:
    return [
        f"{m} {p} {100 * level:.0f}%"
        for m, p, level in zip(rows["model"], rows["param"], rows["level"], strict=True)
    ]


def _fixed_poses_text() -> str:
    return ", ".join(
        f"{name} angles {np.degrees(q[2:]).round(0).tolist()} deg"
        for name, q in efficiency.FIXED_POSES.items()
    )


def judge(tables: dict) -> pd.DataFrame:
    """One row per check: ``check, tolerance, result, passed`` (the report's summary)."""
    rows = []
    eff = tables["efficiency"]
    worst = (eff["ratio"] - 1).abs().max()
    rows.append(
        (
            "1. LS efficiency",
            f"|empirical var / Cramér–Rao − 1| ≤ {efficiency.TOLERANCE:.0%}, every chain parameter",
            f"largest gap {worst:.1%} (n = {eff['n'].iloc[0]} per model, "
            f"SE {eff['ratio_se'].iloc[0]:.1%})",
            bool(worst <= efficiency.TOLERANCE),
        )
    )
    cov = tables["coverage"]
    judged = cov[cov["judged"]]
    outside = judged[~judged["inside"]]
    rows.append(
        (
            "2a. coverage (vague prior)",
            f"every coverage inside its binomial range (family-wise {FAMILY_LEVEL:.0%}: "
            f"each cell at {judged['bound_level'].iloc[0]:.5f}, Bonferroni over {len(judged)})",
            f"{len(outside)} of {len(judged)} cells outside"
            + (f": {', '.join(_cell_names(outside))}" if len(outside) else ""),
            bool(len(outside) == 0),
        )
    )
    uni = tables["sbc"]
    threshold = (1 - FAMILY_LEVEL) / len(uni)
    failing = uni[uni["p_value"] < threshold]
    rows.append(
        (
            "2b. SBC rank uniformity",
            f"chi-square p ≥ {threshold:.2g} (family-wise 99%, Bonferroni over {len(uni)})",
            f"smallest p {uni['p_value'].min():.3g}; failing: "
            + (", ".join(failing["model"] + " " + failing["param"]) or "none"),
            bool(len(failing) == 0),
        )
    )
    ref = tables["reference"]
    ref_judged = ref[ref["judged"]]
    z_max = {
        m: two_sided_z(bonferroni_level(FAMILY_LEVEL, len(g)))
        for m, g in ref_judged.groupby("model")
    }
    first, over = reference.disagreements(ref, tables.get("reference_rerun"), FAMILY_LEVEL)
    rows.append(
        (
            "3. default sampler vs long NUTS",
            "|z| ≤ z_max (family-wise 99% per model: "
            + ", ".join(f"{m} {z:.2f}" for m, z in z_max.items())
            + ") on means and 2.5–97.5% quantiles; one over it is made again "
            "with fresh seeds and fails if over again",
            f"max |z| {ref_judged['z'].abs().max():.2f}, "
            f"RMS z {np.sqrt((ref_judged['z'] ** 2).mean()):.2f}; "
            f"{len(first)} over, {len(over)} over again",
            bool(len(over) == 0),
        )
    )
    inv = tables["invariance"]
    ls_rows = inv[inv["method"] != "bayes"]
    bayes_rows = inv[inv["method"] == "bayes"]
    exact_bayes = bayes_rows[bayes_rows["transform"] == "translate"]
    n_z = int(bayes_rows["n"].sum()) if len(bayes_rows) else 1
    z_inv = two_sided_z(bonferroni_level(FAMILY_LEVEL, n_z))
    rows.append(
        (
            "4a. rotation invariance",
            f"LS methods change ≤ {ROUNDING_TOLERANCE:g} (m, rad); B-IK translated, poses not "
            f"resampled by NUTS, too; B-IK |z| ≤ {z_inv:.2f}",
            f"LS largest change {ls_rows['max_abs_change'].max():.2g}; B-IK translated (IMH "
            f"poses) {exact_bayes['max_abs_change_not_fallback'].max():.2g}; B-IK max |z| "
            f"{bayes_rows['max_z'].max():.2f}",
            bool(
                (ls_rows["max_abs_change"] <= ROUNDING_TOLERANCE).all()
                and (exact_bayes["max_abs_change_not_fallback"] <= ROUNDING_TOLERANCE).all()
                and (bayes_rows["max_z"] <= z_inv).all()
            ),
        )
    )
    dphi = tables["dphi"]
    decreasing = all(
        np.all(np.diff(g.sort_values("dphi_deg")["rms_cor_error_m"]) < 0)
        for _, g in dphi.groupby("method")
    )
    efficient = dphi[dphi["method"].isin(["ls", "soderkvist"]) & (dphi["dphi_deg"] >= 10)]
    gap = (efficient["ratio"] - 1).abs().max()
    rows.append(
        (
            "4b. CoR error vs Δφ",
            "RMS CoR error falls as Δφ grows (every method); ls and Söderkvist within 10% of "
            "first-order theory for Δφ ≥ 10°",
            f"monotone: {'yes' if decreasing else 'no'}; largest gap to theory {gap:.1%}",
            bool(decreasing and gap <= 0.10),
        )
    )
    tell = tables["priors_tell"]
    tell_ls = tell[tell["reference"] == "ls"]
    oracle = tell_ls[tell_ls["prior"] == "oracle"]
    vague = tell_ls[tell_ls["prior"] == "vague"]
    vague_off = vague[(vague["pct_low"] > 50) | (vague["pct_high"] < 50)]
    rows.append(
        (
            "5. priors tell",
            "oracle: lower 99% bound of % B-IK better > 50 for every parameter; vague: 50% inside "
            "the 99% interval",
            f"oracle {oracle['pct_bayes_better'].min():.1f}–"
            f"{oracle['pct_bayes_better'].max():.1f}%; "
            f"vague {vague['pct_bayes_better'].min():.1f}–{vague['pct_bayes_better'].max():.1f}%"
            f" ({len(vague_off)} cells away from 50%)",
            bool((oracle["pct_low"] > 50).all() and len(vague_off) == 0),
        )
    )
    if "tails_summary" in tables:
        rows += _judge_tails(tables)
    return pd.DataFrame(rows, columns=["check", "tolerance", "result", "passed"])


def _judge_tails(tables: dict) -> list:
    rows = []
    summary = tables["tails_summary"]
    worst_width = summary.loc[summary["width_error"].abs().idxmax()]
    worst_bias = summary.loc[summary["bias_sd"].abs().idxmax()]
    mcse_off = (summary["mcse_ratio"] - 1).abs()
    worst_mcse = summary.loc[mcse_off.idxmax()]
    rows.append(
        (
            "6a. tails at σ = 10 mm",
            f"95% width error within ±{tails.WIDTH_TOLERANCE:.1%}, every quantile's mean bias "
            f"within ±{tails.BIAS_TOLERANCE_SD:g} sd (the reference's 95% width / 3.92), "
            "reported MCSE within "
            f"±{tails.MCSE_TOLERANCE:.0%} of the spread over seeds (median), every model",
            f"width error up to {worst_width['width_error']:+.2%} ({worst_width['model']}, SE "
            f"{worst_width['width_error_se']:.2%}); bias up to {worst_bias['bias_sd']:+.3f} sd "
            f"({worst_bias['model']} q{worst_bias['quantile']:g}); MCSE ratio "
            f"{worst_mcse['mcse_ratio']:.2f} ({worst_mcse['model']} q{worst_mcse['quantile']:g})",
            bool(
                (summary["width_error"].abs() <= tails.WIDTH_TOLERANCE).all()
                and (summary["bias_sd"].abs() <= tails.BIAS_TOLERANCE_SD).all()
                and (mcse_off <= tails.MCSE_TOLERANCE).all()
            ),
        )
    )
    stress = tables["stress"]
    len_stress = int(stress["poses"].iloc[0])
    floor = tails.coverage_floor(len_stress)
    rows.append(
        (
            "6b. rotation stress design",
            f"the sampler's 95% interval and the exact posterior's agree on whether they hold "
            f"the truth in ≥ {tails.STRESS_AGREEMENT:.0%} of poses, every parameter; the "
            f"exact posterior covers ≥ {floor:.1%} (95% less 3 binomial SE over "
            f"{len_stress} poses: a test of the vague prior, not of the sampler)",
            "coverage sampler / exact: "
            + ", ".join(
                f"{r.param} {r.coverage_sampler:.1%} / {r.coverage_exact:.1%}"
                for r in stress.itertuples()
            )
            + f"; agreement ≥ {stress['verdicts_agree'].min():.1%}",
            bool(
                (stress["verdicts_agree"] >= tails.STRESS_AGREEMENT).all()
                and (stress["coverage_exact"] >= floor).all()
            ),
        )
    )
    return rows


# ---------------------------------------------------------------- drawing


def draw_figures(tables: dict) -> dict:
    """Every figure of the report, by file stem, from the tables alone."""
    from bayesik.validate.plotting import MODEL_LABEL, subplots

    figures = {}
    fig, ax = subplots(figsize=(9, 3.6))
    efficiency.plot_efficiency(tables["efficiency"], ax=ax)
    ax.set_title("1. LS error variance over the Cramér–Rao bound, fixed pose, σ = 1 mm", fontsize=9)
    figures["efficiency"] = fig

    coverage = tables["coverage"]
    fig, axes = subplots(1, len(MODEL_NAMES), figsize=(13, 3.4), sharey=True)
    for ax, (_, rows) in zip(axes, coverage.groupby("model", sort=False), strict=True):
        calibration.plot_coverage(rows, ax=ax)
    axes[-1].legend(title="level", fontsize=7, title_fontsize=7)
    fig.suptitle(
        "2a. Coverage of truth-blind B-IK intervals (grey: each cell's family-wise range)",
        fontsize=10,
    )
    fig.tight_layout()
    figures["coverage"] = fig

    histogram = tables["sbc_histogram"]
    n_cols = max(histogram.groupby("model")["param"].nunique())
    fig, axes = subplots(
        len(MODEL_NAMES), n_cols, figsize=(2.2 * n_cols, 1.9 * len(MODEL_NAMES)), squeeze=False
    )
    for i, name in enumerate(MODEL_NAMES):
        rows = histogram[histogram["model"] == name]
        params = list(dict.fromkeys(rows["param"]))
        for j in range(n_cols):
            ax = axes[i, j]
            if j >= len(params):
                ax.set_axis_off()
                continue
            sbc.plot_rank_histogram(rows[rows["param"] == params[j]], ax=ax)
            if j == 0:
                ax.set_ylabel(MODEL_LABEL[name], fontsize=8)
    fig.suptitle("2b. SBC rank histograms (grey: 99% range of a bin under uniformity)", fontsize=10)
    fig.tight_layout()
    figures["sbc"] = fig

    ref = tables["reference"]
    fig, axes = subplots(1, len(MODEL_NAMES), figsize=(13, 3.2), sharey=True)
    for ax, (_, rows) in zip(axes, ref.groupby("model", sort=False), strict=True):
        z_max = two_sided_z(bonferroni_level(FAMILY_LEVEL, int(rows["judged"].sum())))
        reference.plot_z(rows, z_max, ax=ax)
    fig.suptitle(
        "3. Default sampler vs long NUTS runs: z per summary (sd grey, not judged)", fontsize=10
    )
    fig.tight_layout()
    figures["reference"] = fig

    fig, ax = subplots(figsize=(6.5, 4.2))
    rotation.plot_cor_error_vs_dphi(tables["dphi"], ax=ax)
    ax.set_title("4b. CoR error against the rotation angle (σ = 1 mm)", fontsize=9)
    figures["dphi"] = fig

    tell = tables["priors_tell"]
    fig, ax = subplots(figsize=(11, 3.8))
    priors_tell.plot_priors_tell(tell[tell["reference"] == "ls"], ax=ax)
    ax.set_title("5. % of simulations where B-IK beats LS: oracle prior vs vague prior", fontsize=9)
    figures["priors_tell"] = fig
    return figures


# ---------------------------------------------------------------- writing


def _md(frame: pd.DataFrame, columns=None, float_format: str = "{:.4g}") -> str:
    frame = frame if columns is None else frame[list(columns)]
    return markdown_table(frame, float_format)


def report_markdown(tables: dict, verdicts: pd.DataFrame, config: dict) -> str:
    """The text of ``validate.md``: summary of verdicts, then one section per check."""
    mode = " (quick mode: small sizes, weak judgements)" if config["quick"] else ""
    lines = [
        "# bayesik validate",
        "",
        f"Seed {config['seed']}, n = {config['sizes']['n']} simulations per model{mode}. "
        f"Command: `{config['command']}`.",
        "",
        "## Summary",
        "",
        _md(verdicts.assign(passed=verdicts["passed"].map({True: "pass", False: "FAIL"}))),
        "",
    ]
    eff = tables["efficiency"].assign(
        crb_sd=lambda t: np.sqrt(t["crb_var"]), empirical_sd=lambda t: np.sqrt(t["empirical_var"])
    )
    lines += [
        "## 1. LS is efficient",
        "",
        f"At a fixed pose ({_fixed_poses_text()}, "
        "r at the origin) and σ = 1 mm, the variance of `ls` errors over the Cramér–Rao bound "
        "σ²(JᵀJ)⁻¹. `ratio_se` is √(2/(n−1)), the relative SE of a sample variance; "
        "`reported_ratio` is the mean LS-reported variance σ̂²(JᵀJ)⁻¹ over the bound. "
        "Tolerance: ±10%.",
        "",
        _md(
            eff,
            [
                "model",
                "param",
                "n",
                "crb_sd",
                "empirical_sd",
                "ratio",
                "ratio_se",
                "bias_z",
                "reported_ratio",
            ],
        ),
        "",
        "![LS efficiency](efficiency.png)",
        "",
    ]
    cov = tables["coverage"]
    wide = cov.pivot_table(index=["model", "param"], columns="level", values="coverage", sort=False)
    wide.columns = [f"{100 * c:.0f}%" for c in wide.columns]
    wide = wide.reset_index()
    bounds = ", ".join(
        f"{100 * level:.0f}%: [{g['low'].iloc[0]:.3f}, {g['high'].iloc[0]:.3f}]"
        for level, g in cov.groupby("level")
    )
    lines += [
        "## 2a. Calibration: coverage of truth-blind B-IK",
        "",
        f"Design code-2021, vague prior, default sampler; binomial ranges (family-wise "
        f"{FAMILY_LEVEL:.0%}, Bonferroni over the judged cells) for n = "
        f"{cov['n'].iloc[0]}: {bounds}. σ is the marker noise sd, scored against σ_true "
        "(for the rotation, the sd of after − R·before over √2: both frames are noisy).",
        "",
        _md(wide, float_format="{:.3f}"),
        "",
        "![coverage](coverage.png)",
        "",
    ]
    uni = tables["sbc"]
    priors_text = "; ".join(
        f"{name}: " + ", ".join(f"{p} {spec}" for p, spec in sbc.sbc_prior(name).params.items())
        for name in MODEL_NAMES
    )
    lines += [
        "## 2b. Simulation-based calibration",
        "",
        f"Truths drawn from a proper prior, markers from the likelihood, posterior under the same "
        "prior, sampled by the default sampler's first stage (independence Metropolis–Hastings) "
        "without its NUTS fallback, which under these prior-shaped posteriors costs minutes per "
        "model instead of seconds (`n_not_converged`: poses that miss the R-hat/ESS thresholds "
        "and would be resampled). "
        f"Rank of each truth among {sbc.N_RANK_DRAWS} thinned draws, "
        f"{sbc.N_BINS} bins, chi-square test of uniformity. σ log-uniform over "
        f"{sbc.SIGMA_RANGE_M[0] * 1e3:g}–{sbc.SIGMA_RANGE_M[1] * 1e3:g} mm. Priors (SI units): "
        f"{priors_text}.",
        "",
        _md(uni),
        "",
        "![SBC](sbc.png)",
        "",
    ]
    ref = tables["reference"]
    summary = []
    for _, rows in ref.groupby("model", sort=False):
        judged = rows[rows["judged"]]
        z_max = two_sided_z(bonferroni_level(FAMILY_LEVEL, len(judged)))
        summary.append(reference.agreement_summary(rows, z_max))
    summary = pd.concat(summary, ignore_index=True)
    flags = (
        ref.drop_duplicates(["model", "pose"])
        .groupby("model", sort=False)[["converged", "reference_converged", "fallback"]]
        .sum()
        .reset_index()
    )
    lines += [
        "## 3. Reference sampler",
        "",
        f"{config['sizes']['reference_poses']} poses per model (code-2021). z = (default − NUTS) "
        "/ √(MCSE² + MCSE²): the mean's MCSE from ArviZ, a quantile's from ArviZ's quantile ESS "
        "and the slope of the quantile function over ±3 SE of p "
        "(`bayesik.validate.reference.quantile_mcse`); "
        f"NUTS: {config['sizes']['reference_chains']} chains "
        "× (1000 warm-up + 1000 draws). "
        "Standard deviations are shown but not judged (heavy-tailed posteriors: an sd's MCSE is "
        "unreliable; the quantiles carry the spread).",
        "",
        _md(summary, float_format="{:.3g}"),
        "",
        "Poses converged (R-hat ≤ 1.01, ESS ≥ 400) and fallbacks to NUTS, per model:",
        "",
        _md(flags),
        "",
        "![reference](reference.png)",
        "",
    ]
    inv = tables["invariance"]
    dphi = tables["dphi"]
    lines += [
        "## 4. Rotation geometry",
        "",
        "Whole scene moved by x → R(α)x + t; estimates moved back and compared with the "
        "original ones (`max_abs_change`, m or rad), and |error| changes. B-IK uses the same "
        "seed; `max_z` is its change over the Monte Carlo SE.",
        "",
        _md(
            inv,
            [
                "method",
                "transform",
                "param",
                "n",
                "max_abs_change",
                "max_abs_error",
                "max_abs_error_change",
                "max_z",
            ],
            "{:.3g}",
        ),
        "",
        "CoR error against Δφ (σ = 1 mm, CoR at the origin, plate as in the design). Theory: "
        "first-order RMS √tr(2σ²[(JᵀJ)⁻¹]_rr), the 2 for noise in both frames.",
        "",
        _md(
            dphi,
            [
                "method",
                "dphi_deg",
                "n",
                "rms_cor_error_m",
                "rms_se_m",
                "median_cor_error_m",
                "theory_rms_m",
                "ratio",
            ],
            "{:.4g}",
        ),
        "",
        "![CoR error vs dphi](dphi.png)",
        "",
    ]
    tell = tables["priors_tell"]
    lines += [
        "## 5. Priors tell",
        "",
        "% of simulations (code-2021) where |B-IK error| < |LS error|, with Clopper–Pearson 99% "
        "intervals; `published_pct`: the 2019 paper (beside oracle) and the 2021 corrigendum "
        "(beside vague).",
        "",
        _md(
            tell,
            [
                "model",
                "prior",
                "reference",
                "param",
                "n",
                "pct_bayes_better",
                "pct_low",
                "pct_high",
                "published_pct",
            ],
            "{:.1f}",
        ),
        "",
        "![priors tell](priors_tell.png)",
        "",
    ]
    lines += _tails_markdown(tables, config)
    lines += [
        "## Timing",
        "",
        _md(tables["timing"], float_format="{:.1f}"),
        "",
    ]
    return "\n".join(lines)


def _tails_markdown(tables: dict, config: dict) -> list[str]:
    if "tails_summary" not in tables:
        return [
            "## 6. Tails at high noise; the rotation's stress design",
            "",
            "Not run in quick mode (they need their full sizes; `bayesik validate` without "
            "`--quick` runs them).",
            "",
        ]
    summary = tables["tails_summary"]
    routing = tables["tails"].drop_duplicates("model")[["model", "extended", "nuts"]]
    stress = tables["stress"]
    return [
        "## 6a. Tails at high noise",
        "",
        f"Design code-2021 with σ = {tails.HIGH_NOISE_M * 1e3:g} mm: "
        f"{config['sizes']['tail_poses']} poses per model, each fitted with "
        f"{config['sizes']['tail_seeds']} seeds by the default sampler. References: the exact "
        "posterior by quadrature for chain1 and the rotation (`bayesik.validate.quadrature`), "
        f"NUTS ({config['sizes']['tail_reference_chains']} chains × 1000 draws) for chain2 and "
        "chain3. `bias_sd`: mean over poses, parameters and seeds of (sampler − reference) in "
        "the reference's 95% width / 3.92 (its sd where normal; the rotation's CoR has tails "
        "out to its box where the turn is not resolved from zero); "
        "`width_error`: the 95% interval's width over the reference's, − 1; "
        "`mcse_ratio`: median of the reported MCSE over the spread across seeds.",
        "",
        _md(summary, float_format="{:.4f}"),
        "",
        "Fraction of the fits the fallback drew again (longer IMH, NUTS):",
        "",
        _md(routing, float_format="{:.3f}"),
        "",
        "## 6b. Rotation stress design",
        "",
        f"{config['sizes']['stress_poses']} rotations of 5° about a CoR at (0.3, −0.2) m, "
        f"σ = {tails.HIGH_NOISE_M * 1e3:g} mm, vague prior: coverage of the 95% intervals of "
        "the default sampler and of the exact posterior under the same prior, and how often "
        "the two agree on holding the truth. Where they agree, coverage lost is the prior's.",
        "",
        _md(stress, float_format="{:.3f}"),
        "",
    ]


def _quiet(*_) -> None:
    return None


TABLE_FILES = (
    "efficiency",
    "coverage",
    "sbc",
    "sbc_ranks",
    "reference",
    "reference_rerun",
    "invariance",
    "dphi",
    "priors_tell",
    "tails",
    "tails_summary",
    "stress",
)


def run_validation(
    out,
    n: int | None = None,
    seed: int = 0,
    quick: bool = False,
    progress: bool = True,
    command: str = "bayesik validate",
    log=print,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Run every check and write ``validate.md``, its figures (PNG) and tables (CSV) to ``out``.

    Parameters
    ----------
    out : path
        Output folder (created if needed).
    n : int, optional
        Simulations per model for calibration, SBC and the priors check
        (default 1000, or 40 with ``quick``).
    seed : int
    quick : bool
        Small sizes everywhere (a smoke run; the judgements are then weak).
    progress : bool
        Progress messages and bars.
    overwrite : bool
        Replace ``out`` if it holds files (otherwise such a folder is refused); the
        new set replaces the old whole, once it is complete.

    Returns
    -------
    dict of str to Path
        Every file written, ``report`` being ``validate.md``.
    """
    final = Path(out).expanduser().absolute()
    with staged_output(final, overwrite=overwrite) as out:
        sizes = Sizes.quick(n) if quick else Sizes(n=n or 1000)
        tables = compute(sizes, seed, progress=progress, log=log if progress else _quiet)
        verdicts = judge(tables)
        config = {"command": command, "seed": seed, "quick": quick, "sizes": asdict(sizes)}
        figures = draw_figures(tables)
        written = {}
        from bayesik.validate.plotting import save

        for stem, fig in figures.items():
            written[stem] = out / f"{stem}.png"
            save(fig, written[stem])
        for stem in (stem for stem in TABLE_FILES if stem in tables):
            written[f"{stem}.csv"] = write_csv_atomic(tables[stem], out / f"{stem}.csv")
        written["verdicts.csv"] = write_csv_atomic(verdicts, out / "verdicts.csv")
        written["config"] = write_json_atomic(config, out / "config.json")
        written["report"] = write_text_atomic(
            out / "validate.md", report_markdown(tables, verdicts, config)
        )
    return {name: final / path.name for name, path in written.items()}
