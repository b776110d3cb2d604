"""The figures of a fitted recording: ``estimates.png``, parameters against frame or
time, and for a trajectory fit ``velocities.png``."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayesik.kinematics import branch_shift
from bayesik.recording.status import FLAGS


def _display(column: np.ndarray, is_angle: bool) -> np.ndarray:
    return np.degrees(column) if is_angle else column * 1e3


def _tick_frames(ax, x, where, label: str) -> None:
    """A red tick under every frame ``where`` holds, visible even where estimates are NaN."""
    if where.any():
        ax.plot(
            x[where],
            np.zeros(where.sum()),
            "|",
            color="tab:red",
            ms=8,
            transform=ax.get_xaxis_transform(),
            label=label,
        )


def plot_estimates(table: pd.DataFrame, param_names, angle_mask, axes=None):
    """Parameters vs frame: LS, posterior mean and its 95% credible band (mm, deg).

    Without B-IK results (LS only) the band is the LS estimate +- 1.96 Laplace sd.

    Parameters
    ----------
    table : pandas.DataFrame
        ``estimates.csv`` content.
    param_names : sequence of str
    angle_mask : ndarray of bool
    axes : sequence of matplotlib Axes, optional
        One per parameter plus one for sigma (default: a new Figure's, drawn
        without pyplot, so no backend is chosen or switched).

    Returns
    -------
    list of matplotlib Axes
    """
    n_panels = len(param_names) + 1
    if axes is None:
        figure = Figure(figsize=(9, 1.9 * n_panels + 0.6))
        axes = figure.subplots(n_panels, 1, sharex=True)
    x = table["time"].to_numpy() if "time" in table else table["frame"].to_numpy()
    marked = [flag.name for flag in FLAGS.values() if flag.in_figure]
    flagged = table["status"].str.contains("|".join(marked)).to_numpy()
    bayes = any(np.isfinite(table[f"{name}_mean"]).any() for name in param_names)
    band_label = "95% credible" if bayes else "LS +- 1.96 sd (Laplace)"
    for ax, name, is_angle in zip(axes, param_names, angle_mask, strict=False):
        ls_values = table[f"{name}_ls"].to_numpy()
        if bayes:
            columns = [table[f"{name}_{s}"].to_numpy() for s in ("mean", "ci_low", "ci_high")]
        else:
            half = 1.96 * table[f"{name}_ls_sd"].to_numpy()
            columns = [ls_values, ls_values - half, ls_values + half]
        if is_angle:
            # Draw angles on one continuous branch, following the LS estimates.
            reference = ls_values.copy()
            finite = np.isfinite(reference)
            reference[finite] = np.unwrap(reference[finite])
            shift = branch_shift(columns[0], reference)
            shift = np.where(np.isfinite(shift), shift, 0.0)
            ls_values, columns = reference, [c + shift for c in columns]
        centre, low, high = (_display(c, is_angle) for c in columns)
        ax.fill_between(x, low, high, color="tab:blue", alpha=0.3, lw=0, label=band_label)
        if bayes:
            ax.plot(x, centre, color="tab:blue", lw=1.0, label="posterior mean")
        ax.plot(x, _display(ls_values, is_angle), color="k", lw=0.6, ls="--", label="LS")
        _tick_frames(ax, x, flagged, "flagged (see status)")
        unit = "deg" if is_angle else "mm"
        ax.set_ylabel(f"{name} ({unit})")
        widths = high - low
        if np.isfinite(widths).any():
            ax.text(
                0.01,
                0.04,
                f"median band width {np.nanmedian(widths):.3g} {unit}",
                transform=ax.transAxes,
                fontsize=7,
                color="tab:blue",
            )
    ax = axes[len(param_names)]
    if bayes:
        ax.fill_between(
            x,
            table["sigma_ci_low"] * 1e3,
            table["sigma_ci_high"] * 1e3,
            color="tab:green",
            alpha=0.3,
            lw=0,
        )
        ax.plot(x, table["sigma_mean"] * 1e3, color="tab:green", lw=1.0, label="posterior mean")
    ax.plot(x, table["sigma_ls"] * 1e3, color="k", lw=0.6, ls="--", label="LS sigma-hat")
    ax.set_ylabel("sigma (mm)")
    ax.set_xlabel("time" if "time" in table else "frame")
    axes[0].legend(loc="upper right", fontsize=7, ncol=4)
    return list(axes)


def plot_velocities(table: pd.DataFrame, param_names, angle_mask, axes=None):
    """Velocities vs frame: posterior mean and 95% credible band (deg/s, mm/s), the
    frames the prior bridged marked (a trajectory fit's ``<param>_vel_*`` columns).

    Returns
    -------
    list of matplotlib Axes
    """
    if axes is None:
        figure = Figure(figsize=(9, 1.9 * len(param_names) + 0.6))
        axes = np.atleast_1d(figure.subplots(len(param_names), 1, sharex=True))
    x = table["time"].to_numpy() if "time" in table else table["frame"].to_numpy()
    bridged = table["status"].str.contains("bridged").to_numpy()
    for ax, name, is_angle in zip(axes, param_names, angle_mask, strict=False):
        centre, low, high = (
            _display(table[f"{name}_vel_{s}"].to_numpy(), is_angle)
            for s in ("mean", "ci_low", "ci_high")
        )
        ax.fill_between(x, low, high, color="tab:purple", alpha=0.3, lw=0, label="95% credible")
        ax.plot(x, centre, color="tab:purple", lw=1.0, label="posterior mean")
        _tick_frames(ax, x, bridged, "bridged by the prior")
        ax.set_ylabel(f"d{name}/dt ({'deg/s' if is_angle else 'mm/s'})")
    axes[-1].set_xlabel("time" if "time" in table else "frame")
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    return list(axes)
