"""Shared drawing helpers of the validation figures (the report's labels and figures)."""

from __future__ import annotations

from bayesik.io.output import save_figure
from bayesik.report.figures import METHOD_STYLE, MODEL_LABEL, PARAM_LABEL, subplots
from bayesik.report.figures import axes_or_new as axes

PARAM_LABEL = {**PARAM_LABEL, "sigma": r"$\sigma$"}

__all__ = ["METHOD_STYLE", "MODEL_LABEL", "PARAM_LABEL", "axes", "save", "subplots"]


def save(fig, path) -> None:
    """Save ``fig`` as a PNG atomically (120 dpi, the validation report's)."""
    save_figure(fig, path, dpi=120)
