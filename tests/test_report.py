"""Study tables and report: hand-worked Table 1/2, coverage, Fig 6 bins, figures, report.md.

The tidy tables here are made by hand (or from a seeded generator), so these
tests need no estimator and run in a second or two.
"""

import json

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from bayesik.io.tables import read_csv, write_csv_atomic
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.report import figures, summaries, write_report
from bayesik.report.published import table1_published, table2_published
from bayesik.study.configs import CONFIG_NAMES
from bayesik.study.tables import coverage_table, noise_table, scored, table1, table2
from bayesik.study.tidy import ESTIMATE_COLUMNS, POSE_COLUMNS


def estimate_frame(rows: list[dict]) -> pd.DataFrame:
    base = {column: np.nan for column in ESTIMATE_COLUMNS}
    base.update(config="truth-blind", model="chain1", sigma=1e-3, duration_s=1e-3)
    return pd.DataFrame([{**base, **row} for row in rows], columns=list(ESTIMATE_COLUMNS))


def pose_frame(rows: list[dict]) -> pd.DataFrame:
    base = {column: np.nan for column in POSE_COLUMNS}
    base.update(config="truth-blind", model="chain1", sigma=1e-3, converged=True)
    return pd.DataFrame([{**base, **row} for row in rows], columns=list(POSE_COLUMNS))


def rx_rows(ls_errors, bayes_errors):
    rows = []
    for sim, (e_ls, e_bayes) in enumerate(zip(ls_errors, bayes_errors, strict=True)):
        rows.append(dict(sim=sim, param="rx", truth=0.0, method="ls", estimate=e_ls))
        rows.append(dict(sim=sim, param="rx", truth=0.0, method="bayes", estimate=e_bayes))
    return rows


def test_table1_by_hand_ties_are_not_wins_and_flagged_poses_are_counted():
    estimates = estimate_frame(rx_rows([1.0, -2.0, 3.0, 0.5], [0.5, 3.0, -1.0, -0.5]))
    poses = pose_frame(
        [dict(sim=s, method="bayes", converged=c) for s, c in enumerate([True, False, True, True])]
    )
    row = table1(estimates, poses).iloc[0]
    assert (row["reference"], row["param"], row["n"]) == ("ls", "rx", 4)
    assert row["pct_bayes_better"] == 50.0  # sims 0 and 2; sim 3 is a tie
    assert row["n_flagged"] == 1
    assert row["pct_bayes_better_converged"] == pytest.approx(200 / 3)
    assert list(table1(estimates, poses).columns[:6]) == [
        "config",
        "model",
        "reference",
        "param",
        "pct_bayes_better",
        "n",
    ]


def test_table1_scores_angles_on_the_circle():
    rows = [
        dict(sim=0, param="phi1", truth=3.1, method="ls", estimate=-3.1),  # error +0.083
        dict(sim=0, param="phi1", truth=3.1, method="bayes", estimate=3.0),  # error -0.1
    ]
    result = table1(estimate_frame(rows), pose_frame([dict(sim=0, method="bayes")]))
    assert result["pct_bayes_better"].tolist() == [0.0]


def test_table2_is_the_mean_per_pose_duration():
    rows = []
    for sim, duration in enumerate([1.0, 2.0, 6.0]):
        for param in ("rx", "ry"):
            rows.append(dict(sim=sim, param=param, truth=0, method="bayes", estimate=0,
                             duration_s=duration))  # fmt: skip
    poses = pose_frame(
        [dict(sim=s, method="bayes", compile_s=0.5, wall_s=w) for s, w in enumerate([2, 3, 7])]
    )
    result = table2(estimate_frame(rows), poses).iloc[0]
    assert (result["method"], result["mean_duration_s"], result["n"]) == ("bayes", 3.0, 3)
    assert result["total_compile_s"] == 1.5 and result["mean_wall_s"] == 4.0


def test_coverage_handles_intervals_across_pi_and_the_noise_interval():
    rows = [
        # covers -3.1 once moved to the estimate's branch (3.183)
        dict(
            sim=0, param="phi1", truth=-3.1, method="bayes", estimate=3.1, ci_low=3.0, ci_high=3.3
        ),  # fmt: skip
        dict(
            sim=1, param="phi1", truth=0.0, method="bayes", estimate=0.2, ci_low=0.1, ci_high=0.3
        ),  # fmt: skip
        dict(sim=0, param="phi1", truth=-3.1, method="ls-bfgs", estimate=3.1),  # no interval
    ]
    poses = pose_frame(
        [
            dict(
                sim=0,
                method="bayes",
                sigma=1e-3,
                sigma_estimate=1e-3,
                sigma_ci_low=0.9e-3,
                sigma_ci_high=1.2e-3,
            ),  # fmt: skip
            dict(
                sim=1,
                method="bayes",
                sigma=1e-3,
                sigma_estimate=2e-3,
                sigma_ci_low=1.5e-3,
                sigma_ci_high=2.5e-3,
            ),  # fmt: skip
        ]
    )
    result = coverage_table(estimate_frame(rows), poses)
    assert set(result["method"]) == {"bayes"}
    by_param = result.set_index("param")
    assert by_param.loc["phi1", "coverage_pct"] == 50.0 and by_param.loc["phi1", "n"] == 2
    assert by_param.loc["sigma", "coverage_pct"] == 50.0
    assert by_param.loc["phi1", "se_pct"] == pytest.approx(100 * np.sqrt(0.25 / 2))
    noise = noise_table(poses).iloc[0]
    assert noise["median_ratio"] == 1.5 and noise["coverage_pct"] == 50.0


def test_fig6_bins_are_centred_0_2_to_1_8_mm_and_drop_what_falls_outside():
    assert summaries.SIGMA_BIN_CENTRES_MM == (0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8)
    rows = []
    for sim, (sigma_mm, error) in enumerate([(0.25, 1e-3), (0.29, 3e-3), (0.35, 2e-3), (1.95, 9)]):
        rows.append(dict(sim=sim, sigma=sigma_mm * 1e-3, param="rx", truth=0.0,
                         method="bayes", estimate=error))  # fmt: skip
    scored_rows = scored(estimate_frame(rows).assign(model="rotation"))
    bins = summaries.error_vs_sigma(scored_rows, "truth-blind", "rotation", ("bayes",))
    assert bins["sigma_centre_mm"].tolist() == [0.2, 0.4]
    first = bins.iloc[0]
    assert (first["median_abs_error"], first["n"], first["unit"]) == (2.0, 2, "mm")
    assert bins.iloc[1]["median_abs_error"] == 2.0


def test_histograms_share_bins_keep_every_error_and_use_display_units():
    rng = np.random.default_rng(0)
    rows = []
    for sim in range(200):
        for method, scale in (("ls", 1e-3), ("bayes", 0.5e-3)):
            rows.append(dict(sim=sim, param="rx", truth=0.0, method=method,
                             estimate=scale * rng.standard_normal()))  # fmt: skip
            rows.append(dict(sim=sim, param="phi1", truth=0.0, method=method,
                             estimate=0.01 * rng.standard_normal()))  # fmt: skip
    table = summaries.error_histograms(scored(estimate_frame(rows)), "truth-blind", "chain1",
                                       ("ls", "bayes"))  # fmt: skip
    for (_, _), group in table.groupby(["param", "method"]):
        assert group["count"].sum() == 200
    rx = table[table["param"] == "rx"]
    assert set(rx["unit"]) == {"mm"} and set(table.loc[table["param"] == "phi1", "unit"]) == {"deg"}
    edges = rx.groupby("method")["bin_left"].apply(tuple)
    assert edges["ls"] == edges["bayes"]
    assert rx["bin_right"].max() < 5  # mm, not m
    assert rx.groupby("method")["n_clipped"].first().sum() >= 1


def test_published_values_are_keyed_by_our_names():
    published = table1_published().set_index(["model", "reference", "param"])
    assert published.loc[("chain1", "ls", "rx"), "published_2019"] == 96.2
    assert published.loc[("chain1", "ls-bfgs", "rx"), "corrected_2021"] == 48.5
    assert published.loc[("rotation", "soderkvist", "dphi"), "published_2019"] == 93.0
    assert published.loc[("rotation", "halvorsen", "ry"), "corrected_2021"] == 90.5
    assert ("chain1", "ls", "phi2") not in published.index
    paper = table2_published().set_index(["model", "method"])["paper_mean_duration_s"]
    assert paper[("chain3", "bayes")] == 2987.0 and paper[("rotation", "soderkvist")] == 0.2e-3


def test_plot_functions_take_a_table_and_return_their_axes():
    table = pd.DataFrame(
        {
            "param": "rx",
            "method": ["ls"] * 3 + ["bayes"] * 3,
            "unit": "mm",
            "bin_left": [-1.0, 0.0, 1.0] * 2,
            "bin_right": [0.0, 1.0, 2.0] * 2,
            "count": [1, 5, 2, 0, 8, 0],
        }
    )
    fig, ax = plt.subplots()
    assert figures.plot_error_histogram(table, ax=ax) is ax
    assert ax.get_xlabel() == "$r_x$ error (mm)"
    assert ax.get_legend_handles_labels()[1] == ["LS", "B-IK"]
    plt.close(fig)
    assert figures.plot_error_histogram(table).figure is not None
    plt.close("all")


@pytest.mark.parametrize(
    "config, model, methods, label",
    [
        ("truth-blind", "rotation", ["ls", "bayes"], "$r_x$ error (mm)"),
        ("published-2019", "chain1", ["ls", "bayes"], "$r_x$ error (mm)"),
        ("published-2019", "rotation", ["soderkvist", "bayes"], "$d_x$ error (mm)"),
        (
            "corrigendum-2021",
            "rotation",
            ["halvorsen", "bayes"],
            "$d_x$ (Halvorsen: $r_x$) error (mm)",
        ),
        ("corrigendum-2021", "rotation", ["halvorsen"], "$r_x$ error (mm)"),
    ],
)
def test_labels_say_d_where_a_rotation_reports_the_translation(config, model, methods, label):
    table = pd.DataFrame(
        {
            "config": config,
            "model": model,
            "param": "rx",
            "method": np.repeat(methods, 2),
            "unit": "mm",
            "bin_left": [-1.0, 0.0] * len(methods),
            "bin_right": [0.0, 1.0] * len(methods),
            "count": [1, 5] * len(methods),
        }
    )
    fig, ax = plt.subplots()
    figures.plot_error_histogram(table, ax=ax)
    assert ax.get_xlabel() == label
    plt.close(fig)


def synthetic_reproduction(out, n=60, seed=0, leak=True):
    """Tidy files shaped like a reproduction's: LS errors ~ N(0, sigma), B-IK close to LS,
    and (``leak``) the published-2019 B-IK close to the truth."""
    rng = np.random.default_rng(seed)
    estimate_parts, pose_parts = [], []
    for config in CONFIG_NAMES:
        for model_name in MODEL_NAMES:
            model = model_by_name(model_name)
            methods = (
                ("halvorsen", "soderkvist", "ls", "ls-bfgs", "bayes")
                if model.kind == "rotation"
                else ("ls", "ls-bfgs", "bayes")
            )
            sigma = rng.uniform(0.2e-3, 2e-3, n)
            truth = rng.uniform(-1, 1, (n, model.n_params))
            ls_error = sigma[:, None] * rng.standard_normal((n, model.n_params))
            for method in methods:
                error = ls_error + 0.05 * sigma[:, None] * rng.standard_normal(ls_error.shape)
                if method == "halvorsen":
                    error = 3 * ls_error
                if method == "bayes" and config == "published-2019" and leak:
                    error = 0.1 * ls_error
                estimate = truth + error
                sd = sigma[:, None] * np.ones(model.n_params)
                has_ci = method in ("ls", "bayes")
                frame = pd.DataFrame(
                    {
                        "config": config,
                        "model": model_name,
                        "sim": np.repeat(np.arange(n), model.n_params),
                        "sigma": np.repeat(sigma, model.n_params),
                        "param": np.tile(model.param_names, n),
                        "truth": truth.ravel(),
                        "method": method,
                        "estimate": estimate.ravel(),
                        "ci_low": (estimate - 1.96 * sd).ravel() if has_ci else np.nan,
                        "ci_high": (estimate + 1.96 * sd).ravel() if has_ci else np.nan,
                        "duration_s": 1e-3,
                        "rhat": 1.0 if method == "bayes" else np.nan,
                        "ess_bulk": 1000.0 if method == "bayes" else np.nan,
                    }
                )
                estimate_parts.append(frame)
                pose_parts.append(
                    pd.DataFrame(
                        {
                            "config": config,
                            "model": model_name,
                            "sim": np.arange(n),
                            "method": method,
                            "sigma": sigma,
                            "sigma_estimate": sigma * rng.uniform(0.8, 1.2, n),
                            "sigma_ci_low": sigma * 0.7 if method == "bayes" else np.nan,
                            "sigma_ci_high": sigma * 1.3 if method == "bayes" else np.nan,
                            "converged": True,
                            "compile_s": 0.01 if method == "bayes" else np.nan,
                            "wall_s": 2e-3,
                        }
                    )
                )
    write_csv_atomic(pd.concat(estimate_parts, ignore_index=True), out / "estimates.csv")
    write_csv_atomic(pd.concat(pose_parts, ignore_index=True), out / "poses.csv")
    (out / "config.json").write_text(json.dumps({"n": n, "seed": seed, "package_version": "x"}))


@pytest.mark.slow
@pytest.mark.parametrize("leak", [True, False])
def test_write_report_makes_every_file_and_reads_the_numbers(tmp_path, leak, monkeypatch):
    synthetic_reproduction(tmp_path, leak=leak)
    if not leak:  # the figures are the same code either way: drawn once (~10 s), in the other
        import bayesik.report.build as build

        def placeholders(scored_rows, config, paths):
            for path in paths.values():
                path.write_bytes(b"not drawn")

        monkeypatch.setattr(build, "draw_config_figures", placeholders)
    written = write_report(tmp_path)
    for name in ("fig5.png", "fig6.png", "figE1.png", "figE2.png", "coverage.png", "noise.png",
                 "table1.csv", "table1.md", "table2.csv", "table2.md", "report.md"):  # fmt: skip
        assert (tmp_path / name).stat().st_size > 0, name
    assert written["report"] == tmp_path / "report.md"
    report = (tmp_path / "report.md").read_text()
    for image in [
        line.split("](")[1][:-1] for line in report.splitlines() if line.startswith("![")
    ]:
        assert (tmp_path / image).exists(), image
    for config in CONFIG_NAMES:
        assert f"**{config}**" in report
    assert "nothing: no estimator receives anything built from the truth" in report
    table1_out = read_csv(tmp_path / "table1.csv")
    assert list(table1_out.columns[:6]) == [
        "config", "model", "reference", "param", "pct_bayes_better", "n"
    ]  # fmt: skip
    assert {"published_2019", "corrected_2021"} <= set(table1_out.columns)
    if leak:
        assert "every cell is at or above 90%" in report
    else:
        assert "not every cell reaches 90%" in report
    assert not list(tmp_path.glob("**/.*.tmp*"))
