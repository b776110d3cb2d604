"""Figures drawn from the tables of :mod:`bayesik.report.summaries` (compute, then draw).

Each ``plot_*`` function takes a table and ``ax=None`` and returns the Axes;
none computes a statistic. The ``fig*`` functions lay panels out like the
paper's figures and return the Figure. Figures are
:class:`matplotlib.figure.Figure` objects made without pyplot, so drawing them
neither chooses nor switches a backend (a notebook's stays as it is).
"""

from __future__ import annotations

import string

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayesik.io.output import save_figure

METHOD_STYLE = {
    "ls": {"label": "LS", "color": "#1f77b4"},
    "ls-bfgs": {"label": "LS (BFGS)", "color": "#17becf"},
    "halvorsen": {"label": "Halvorsen", "color": "#2ca02c"},
    "soderkvist": {"label": "Söderkvist", "color": "#ff7f0e"},
    "bayes": {"label": "B-IK", "color": "#d62728"},
}

PARAM_LABEL = {
    "rx": "$r_x$",
    "ry": "$r_y$",
    "phi1": r"$\phi_1$",
    "phi2": r"$\phi_2$",
    "phi3": r"$\phi_3$",
    "dphi": r"$\Delta\phi$",
}

TRANSLATION_LABEL = {"rx": "$d_x$", "ry": "$d_y$"}
"""What a rotation's ``rx, ry`` hold under a configuration reporting the translation d."""


def param_label(param: str, table: pd.DataFrame | None = None) -> str:
    """The axis label of ``param`` in ``table``'s rows (one config and model).

    A rotation's ``rx, ry`` are the CoR, except under a configuration that has
    ls, ls-bfgs, Söderkvist and B-IK report the translation d of ``x -> R x + d``
    (:attr:`~bayesik.study.configs.StudyConfig.rotation_parameters`); Halvorsen
    still gives the CoR, and the label says so when its rows are in ``table``.
    """
    from bayesik.study.configs import CONFIGS

    label = PARAM_LABEL.get(param, "$\\sigma$" if param == "sigma" else param)
    if table is None or param not in TRANSLATION_LABEL or not len(table):
        return label
    if not {"config", "model", "method"} <= set(table.columns):
        return label
    config = CONFIGS.get(table["config"].iloc[0])
    if table["model"].iloc[0] != "rotation" or config is None:
        return label
    if config.rotation_parameters != "translation":
        return label
    methods = set(table["method"])
    if methods == {"halvorsen"}:
        return label
    translation = TRANSLATION_LABEL[param]
    return f"{translation} (Halvorsen: {label})" if "halvorsen" in methods else translation


MODEL_LABEL = {
    "chain1": "1-link posture",
    "chain2": "2-link posture",
    "chain3": "3-link posture",
    "rotation": "rotation",
}


def subplots(nrows: int = 1, ncols: int = 1, figsize=None, **options):
    """A new Figure and its grid of Axes, as ``pyplot.subplots`` but without pyplot."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **options)


def axes_or_new(ax):
    """``ax``, or the Axes of a new Figure when it is None."""
    if ax is None:
        _, ax = subplots()
    return ax


def panel_letter(ax, index: int) -> None:
    """Write ``(a)``, ``(b)``, ... in the top-left corner of ``ax``."""
    ax.text(
        0.03,
        0.95,
        f"({string.ascii_lowercase[index]})",
        transform=ax.transAxes,
        va="top",
        ha="left",
        fontweight="bold",
    )


def plot_error_histogram(table: pd.DataFrame, ax=None):
    """Overlaid error histograms of one parameter, one step line per method.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`~bayesik.report.summaries.error_histograms` for one
        (config, model, param).
    """
    ax = axes_or_new(ax)
    for method, rows in table.groupby("method", sort=False):
        style = METHOD_STYLE.get(method, {"label": method})
        edges = np.append(rows["bin_left"].to_numpy(), rows["bin_right"].to_numpy()[-1])
        ax.stairs(rows["count"].to_numpy(), edges, fill=True, alpha=0.25, color=style.get("color"))
        ax.stairs(
            rows["count"].to_numpy(), edges, label=style["label"], color=style.get("color"), lw=1.5
        )
    param, unit = table["param"].iloc[0], table["unit"].iloc[0]
    ax.set_xlabel(f"{param_label(param, table)} error ({unit})")
    ax.set_ylabel("simulations")
    ax.axvline(0, color="0.5", lw=0.8, ls=":")
    return ax


def plot_error_vs_sigma(table: pd.DataFrame, ax=None, offset_mm: float = 0.02):
    """Median |error| with interquartile bars against the true noise sd, per method.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`~bayesik.report.summaries.error_vs_sigma` for one
        (config, model, param).
    offset_mm : float
        Horizontal offset between methods so that their bars do not overlap.
    """
    ax = axes_or_new(ax)
    methods = list(dict.fromkeys(table["method"]))
    for k, method in enumerate(methods):
        rows = table[table["method"] == method]
        style = METHOD_STYLE.get(method, {"label": method})
        x = rows["sigma_centre_mm"] + (k - (len(methods) - 1) / 2) * offset_mm
        median = rows["median_abs_error"]
        bars = np.vstack([median - rows["q25_abs_error"], rows["q75_abs_error"] - median])
        ax.errorbar(
            x,
            median,
            yerr=bars,
            fmt="o-",
            ms=4,
            capsize=2,
            label=style["label"],
            color=style.get("color"),
        )
    param, unit = table["param"].iloc[0], table["unit"].iloc[0]
    ax.set_xticks(sorted(set(table["sigma_centre_mm"])))
    ax.set_xlabel("marker noise SD $\\sigma$ (mm)")
    ax.set_ylabel(f"|{param_label(param, table)} error| ({unit})")
    ax.set_ylim(bottom=0)
    return ax


def plot_coverage(table: pd.DataFrame, ax=None, level_pct: float = 95.0):
    """Coverage of the intervals per parameter, one marker per method, with 95% binomial bars.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`~bayesik.study.tables.coverage_table` for one
        (config, model).
    """
    ax = axes_or_new(ax)
    params = list(dict.fromkeys(table["param"]))
    position = {param: i for i, param in enumerate(params)}
    methods = list(dict.fromkeys(table["method"]))
    for k, method in enumerate(methods):
        rows = table[table["method"] == method]
        style = METHOD_STYLE.get(method, {"label": method})
        x = rows["param"].map(position).to_numpy() + (k - (len(methods) - 1) / 2) * 0.2
        ax.errorbar(
            x,
            rows["coverage_pct"],
            yerr=1.96 * rows["se_pct"],
            fmt="o",
            ms=5,
            capsize=2,
            label=style["label"],
            color=style.get("color"),
        )
    ax.axhline(level_pct, color="0.4", lw=1, ls="--", label=f"nominal {level_pct:g}%")
    ax.set_xticks(range(len(params)))
    ax.set_xticklabels([param_label(p, table[table["param"] == p]) for p in params])
    ax.set_xlim(-0.5, len(params) - 0.5)
    ax.set_xlabel("parameter")
    ax.set_ylabel("coverage of the 95% interval (%)")
    return ax


def plot_noise_estimates(table: pd.DataFrame, ax=None):
    """Estimated against true marker noise sd (mm), one point per pose and method.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`~bayesik.report.summaries.noise_points`.
    """
    ax = axes_or_new(ax)
    for method, rows in table.groupby("method", sort=False):
        style = METHOD_STYLE.get(method, {"label": method})
        label = "B-IK posterior mean" if method == "bayes" else f"{style['label']} $\\hat\\sigma$"
        ax.scatter(
            rows["sigma_mm"],
            rows["sigma_estimate_mm"],
            s=4,
            alpha=0.35,
            color=style.get("color"),
            label=label,
            rasterized=True,
        )
    top = float(np.nanmax([table["sigma_mm"].max(), table["sigma_estimate_mm"].max()]))
    ax.plot([0, top], [0, top], color="0.2", lw=1, ls="--", label="estimate = truth")
    ax.set_xlabel("true marker noise SD $\\sigma$ (mm)")
    ax.set_ylabel("estimated marker noise SD (mm)")
    return ax


def fig_histograms(tables: list[pd.DataFrame], title: str, ncols: int = 3):
    """Error histograms, one panel per table (per parameter), lettered a, b, ...

    Parameters
    ----------
    tables : list of DataFrame
        One :func:`~bayesik.report.summaries.error_histograms` table per panel.
    """
    nrows = int(np.ceil(len(tables) / ncols))
    fig, axes = subplots(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows + 0.6), squeeze=False)
    for index, (ax, table) in enumerate(zip(axes.flat, tables, strict=False)):
        plot_error_histogram(table, ax=ax)
        ax.set_title(f"{MODEL_LABEL.get(table['model'].iloc[0], '')}", fontsize="medium")
        panel_letter(ax, index)
        ax.legend(fontsize="small", loc="upper right", frameon=False)
    for ax in axes.flat[len(tables) :]:
        ax.set_visible(False)
    fig.suptitle(title, y=0.995)
    fig.tight_layout()
    return fig


def fig_error_vs_sigma(tables: list[pd.DataFrame], title: str):
    """Fig 6: (a-c) every method, (d-f) B-IK alone on its own scale.

    Parameters
    ----------
    tables : list of DataFrame
        One :func:`~bayesik.report.summaries.error_vs_sigma` table per parameter.
    """
    fig, axes = subplots(2, len(tables), figsize=(4.2 * len(tables), 7.2), squeeze=False)
    for j, table in enumerate(tables):
        plot_error_vs_sigma(table, ax=axes[0, j])
        plot_error_vs_sigma(table[table["method"] == "bayes"], ax=axes[1, j])
        axes[0, j].legend(
            fontsize="small", loc="upper left", frameon=False, bbox_to_anchor=(0.1, 1)
        )
        axes[1, j].legend(
            fontsize="small", loc="upper left", frameon=False, bbox_to_anchor=(0.1, 1)
        )
        panel_letter(axes[0, j], j)
        panel_letter(axes[1, j], len(tables) + j)
    fig.suptitle(title, y=0.995)
    fig.tight_layout()
    return fig


def fig_per_config(tables: dict[str, pd.DataFrame], plot, title: str, sharey: bool = True):
    """One panel per configuration, drawn by ``plot(table, ax=...)``, lettered a, b, ..."""
    fig, axes = subplots(
        1, len(tables), figsize=(5.2 * len(tables), 4.6), squeeze=False, sharey=sharey
    )
    for index, (ax, (config, table)) in enumerate(zip(axes.flat, tables.items(), strict=True)):
        plot(table, ax=ax)
        ax.set_title(config, fontsize="medium")
        panel_letter(ax, index)
        ax.legend(fontsize="small", loc="lower right", frameon=False)
    fig.suptitle(title, y=0.995)
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Save ``fig`` as a PNG atomically (130 dpi, the report's)."""
    save_figure(fig, path, dpi=130)


def fig_grid(tables: dict[tuple[str, str], pd.DataFrame], plot, title: str):
    """Panels in a grid, rows by configuration and columns by model, lettered row by row.

    Parameters
    ----------
    tables : dict of (config, model) to DataFrame
        The table each panel draws with ``plot(table, ax=...)``.
    """
    rows = list(dict.fromkeys(config for config, _ in tables))
    columns = list(dict.fromkeys(model for _, model in tables))
    fig, axes = subplots(
        len(rows),
        len(columns),
        figsize=(3.6 * len(columns), 3.2 * len(rows) + 0.6),
        squeeze=False,
        sharey=True,
    )
    for i, config in enumerate(rows):
        for j, model in enumerate(columns):
            ax = axes[i, j]
            table = tables.get((config, model))
            if table is None or table.empty:
                ax.set_visible(False)
                continue
            plot(table, ax=ax)
            ax.set_title(f"{config}: {MODEL_LABEL.get(model, model)}", fontsize="small")
            panel_letter(ax, i * len(columns) + j)
            if j > 0:
                ax.set_ylabel("")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=len(labels), frameon=False)
    fig.suptitle(title, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig
