"""Draw a reproduction's tables and figures from its tidy files, then write report.md."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from bayesik.io.output import write_text_atomic
from bayesik.io.tables import read_csv, write_table
from bayesik.report import figures, summaries
from bayesik.report.document import report_markdown
from bayesik.study.configs import CONFIG_NAMES, config_by_name
from bayesik.study.tables import coverage_table, noise_table, scored, table1, table2

FIGURE_NAMES = ("fig5", "fig6", "figE1", "figE2")


def primary_config(configs) -> str:
    """The configuration the contract's figure names show: truth-blind when it ran."""
    return "truth-blind" if "truth-blind" in configs else list(configs)[0]


def figure_path(out: Path, name: str, config: str, primary: str) -> Path:
    """``fig5.png`` for the primary configuration, ``figures/fig5-<config>.png`` for the others."""
    if config == primary:
        return out / f"{name}.png"
    return out / "figures" / f"{name}-{config}.png"


def _posture_methods(config: str) -> tuple[str, str]:
    return (config_by_name(config).centre_method("chain"), "bayes")


ROTATION_METHODS = ("halvorsen", "soderkvist", "bayes")


def draw_config_figures(scored_rows: pd.DataFrame, config: str, paths: dict[str, Path]) -> None:
    """Fig 5, Fig 6 and the Appendix E figures of one configuration."""
    label = f"{config} configuration"
    chain_methods = _posture_methods(config)
    present = set(scored_rows.loc[scored_rows["config"] == config, "model"])

    def histograms(model, methods):
        table = summaries.error_histograms(scored_rows, config, model, methods)
        return [rows for _, rows in table.groupby("param", sort=False)]

    if {"chain1", "rotation"} <= present:
        panels = histograms("chain1", chain_methods) + histograms("rotation", ROTATION_METHODS)
        fig = figures.fig_histograms(
            panels, f"Errors: 1-link posture (a–c), rotation (d–f); {label}"
        )
        figures.save(fig, paths["fig5"])
    if "rotation" in present:
        table = summaries.error_vs_sigma(scored_rows, config, "rotation", ROTATION_METHODS)
        panels = [rows for _, rows in table.groupby("param", sort=False)]
        fig = figures.fig_error_vs_sigma(
            panels, f"Rotation errors vs marker noise: all methods (a–c), B-IK alone (d–f); {label}"
        )
        figures.save(fig, paths["fig6"])
    for name, model in (("figE1", "chain2"), ("figE2", "chain3")):
        if model in present:
            fig = figures.fig_histograms(
                histograms(model, chain_methods),
                f"Errors: {figures.MODEL_LABEL[model]}; {label}",
            )
            figures.save(fig, paths[name])


def write_report(out_dir: Path | str) -> dict[str, Path]:
    """Tables, figures and ``report.md`` of the reproduction in ``out_dir``.

    Reads ``estimates.csv``, ``poses.csv`` and ``config.json`` there (as
    :func:`bayesik.study.reproduce.run_reproduction` writes them) and writes
    ``table1.csv``/``.md`` (ours beside the published values),
    ``table2.csv``/``.md`` (ours beside the paper's), ``coverage.csv``/``.md``,
    ``noise.csv``/``.md``, ``fig5.png``, ``fig6.png``, ``figE1.png``,
    ``figE2.png`` (the primary configuration; the others in ``figures/``),
    ``coverage.png``, ``noise.png`` and ``report.md``.
    """
    out = Path(out_dir)
    record = json.loads((out / "config.json").read_text())
    estimates = read_csv(out / "estimates.csv")
    poses = read_csv(out / "poses.csv")
    configs = [c for c in CONFIG_NAMES if c in set(estimates["config"])]
    primary = primary_config(configs)

    tables = {
        "table1": summaries.table1_compared(table1(estimates, poses)),
        "table2": summaries.table2_compared(table2(estimates, poses)),
        "coverage": coverage_table(estimates, poses),
        "noise": noise_table(poses),
    }
    written = {name: write_table(t, out / f"{name}.csv") for name, t in tables.items()}

    scored_rows = scored(estimates)
    if len(configs) > 1:
        (out / "figures").mkdir(exist_ok=True)
    figure_files = {}
    for config in configs:
        paths = {name: figure_path(out, name, config, primary) for name in FIGURE_NAMES}
        draw_config_figures(scored_rows, config, paths)
        figure_files[config] = {name: p for name, p in paths.items() if p.exists()}
    written.update({name: figure_files[primary][name] for name in figure_files[primary]})

    coverage = {
        key: rows for key, rows in tables["coverage"].groupby(["config", "model"], sort=False)
    }
    fig = figures.fig_grid(coverage, figures.plot_coverage, "Coverage of the 95% intervals")
    figures.save(fig, out / "coverage.png")
    noise = {c: summaries.noise_points(poses, c) for c in configs}
    fig = figures.fig_per_config(
        noise, figures.plot_noise_estimates, "Marker noise: estimate vs truth (all models)"
    )
    figures.save(fig, out / "noise.png")
    written["coverage_png"], written["noise_png"] = out / "coverage.png", out / "noise.png"

    text = report_markdown(
        record,
        configs=configs,
        tables=tables,
        flagged=summaries.flagged_counts(poses),
        figure_files={
            c: {k: p.relative_to(out) for k, p in f.items()} for c, f in figure_files.items()
        },
    )
    if (out / "table3d.md").exists():  # the 3D study, when reproduce ran it
        text += rotation3d_section((out / "table3d.md").read_text())
        written["fig3d"] = out / "fig3d.png"
    if (out / "limb3d_table.md").exists():  # the 3D lower limb, when reproduce ran it
        text += limb3d_section((out / "limb3d_table.md").read_text())
    written["report"] = write_text_atomic(out / "report.md", text)
    return written


def rotation3d_section(table_markdown: str) -> str:
    """The report's section on the 3D study (:mod:`bayesik.study.rotation3d`)."""
    return "\n".join(
        [
            "",
            "## 3D rotations: the design of Serrien, Aliaj & Pataky (2020)",
            "",
            "A rotation about the origin of four markers, noise on both frames, 1000 "
            "simulations per noise level by default (`errors3d.csv`, `table3d.csv`). "
            "`serrien-2020` takes the noisy first frame as the exact local positions, as they "
            "did; `truth-blind` models it as noisy (the local positions latent), which under "
            "the log-uniform noise prior leaves the posterior of the rotation unchanged. "
            "Coverage: the share of simulations whose true rotation lies inside B-IK's 95% "
            "credible cone about its posterior mean.",
            "",
            table_markdown.rstrip("\n"),
            "",
            "![3D rotation errors and B-IK coverage](fig3d.png)",
            "",
        ]
    )


def limb3d_section(table_markdown: str) -> str:
    """The report's section on the 3D lower-limb study (:mod:`bayesik.study.limb3d`)."""
    body = table_markdown.split("\n", 2)[2]  # its own title goes: the section has one
    return "\n".join(
        [
            "",
            "## A 3D lower limb: LS and B-IK of a 12-degree-of-freedom tree",
            "",
            "Truth-blind: each posture estimated from its markers alone (`limb3d_estimates.csv`, "
            "`limb3d_table.csv`).",
            body.rstrip("\n"),
            "",
        ]
    )
