"""Shared drawing helpers of the validation figures (Agg backend, the report's labels)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from bayesik.report.figures import METHOD_STYLE, MODEL_LABEL, PARAM_LABEL  # noqa: E402, F401

PARAM_LABEL = {**PARAM_LABEL, "sigma": r"$\sigma$"}


def axes(ax):
    """``ax``, or the axes of a new figure when it is None."""
    if ax is None:
        _, ax = plt.subplots()
    return ax


def save(fig, path) -> None:
    """Save ``fig`` as a PNG atomically, then close it."""
    from bayesik.study.files import write_bytes_atomic

    write_bytes_atomic(path, lambda name: fig.savefig(name, dpi=120, format="png"))
    plt.close(fig)
