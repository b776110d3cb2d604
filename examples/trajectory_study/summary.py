"""The trajectory study's table in brief: per design, each method's RMSE and 95%
coverage averaged over the chain's three angles (deg, deg/s), for the pose and its
angular velocity.

Run: ``python examples/trajectory_study/summary.py [DIR]`` (DIR: a study's output
folder, holding ``trajectory_table.csv``; default: this folder).
"""

from __future__ import annotations

import sys
from pathlib import Path

from bayesik.io.tables import read_csv


def _cell(series, form: str) -> str:
    """The mean of ``series`` in ``form``; a dash where the method gives none."""
    return "—" if series.isna().all() else format(series.mean(), form)


def summary(table) -> str:
    """Markdown: one block per design, one row per method."""
    angles = table[table["coordinate"].str.startswith("phi")]
    lines = []
    for design, block in angles.groupby("design", sort=False):
        n = int(block["n_sims"].min())
        lines += [
            f"{design} ({n} simulations; mean over phi1-phi3)",
            "",
            "| method | RMSE (deg) | coverage | width (deg) "
            "| velocity RMSE (deg/s) | velocity coverage |",
            "|---|---|---|---|---|---|",
        ]
        for method, rows in block.groupby("method", sort=False):
            pose = rows[rows["quantity"] == "pose"]
            velocity = rows[rows["quantity"] == "velocity"]

            lines.append(
                f"| {method} | {_cell(pose['rmse'], '.3f')} | {_cell(pose['coverage_95'], '.1%')} "
                f"| {_cell(pose['width_95'], '.2f')} | {_cell(velocity['rmse'], '.1f')} "
                f"| {_cell(velocity['coverage_95'], '.1%')} |"
            )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent
    print(summary(read_csv(folder / "trajectory_table.csv")), end="")
