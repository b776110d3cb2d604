"""Every LS method on simulated poses: their median errors and per-pose times."""

from __future__ import annotations

import numpy as np

from bayesik import ls
from bayesik.models import model_by_name
from bayesik.simulate import simulate
from bayesik.study.scoring import errors


def demo_rows(model_name: str, n: int, seed: int = 0) -> list[dict]:
    """One row per LS method on ``n`` poses of ``model_name`` (design code-2021).

    Each row holds ``method``, the median |error| of every parameter in
    display units (mm for positions, deg for angles) and ``per_pose_s``.
    """
    model = model_by_name(model_name)
    truth, obs = simulate(model, "code-2021", n, seed=seed)
    rows = []
    for method in ls.METHODS[model.kind]:
        result = ls.estimate(method, obs)
        error = np.median(np.abs(errors(result.q, truth.q, model.angle_mask)), axis=0)
        shown = np.where(model.angle_mask, np.degrees(error), error * 1e3)
        rows.append(
            {
                "method": method,
                **dict(zip(model.param_names, shown, strict=True)),
                "per_pose_s": result.duration_per_pose_s,
            }
        )
    return rows


def format_demo(model_name: str, n: int, seed: int, rows: list[dict]) -> str:
    """The demo's printed table."""
    names = model_by_name(model_name).param_names
    lines = [
        f"{model_name}: {n} simulated poses (design code-2021, seed {seed})",
        "median |error| per parameter (mm for positions, deg for angles):",
        f"{'method':<12}" + "".join(f"{name:>10}" for name in names) + f"{'per pose':>12}",
    ]
    for row in rows:
        lines.append(
            f"{row['method']:<12}"
            + "".join(f"{row[name]:>10.4f}" for name in names)
            + f"{row['per_pose_s'] * 1e3:>10.4f}ms"
        )
    return "\n".join(lines)
