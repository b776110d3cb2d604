"""Held-out-marker calibration on a real walk: per-frame B-IK against the trajectory.

The walk and model of ``trajectory_walk.py`` (OpenSim's subject01, Apache-2.0,
tests/data/opensim-core). Each of the leg's 10 markers in turn is blanked in
every frame, the pose is inferred from the other nine (per frame by B-IK, and
as one trajectory), and the marker is predicted from the posterior with its
noise (:func:`bayesik.recording.heldout.heldout_marker_coverage`). Printed:
each marker's 95% predictive coverage and median width, by method, and the
medians; written to ``heldout_walk.csv`` in ``--out``. About 5 minutes on
2 cores.

Run: ``python examples/lab/heldout_walk.py [--out DIR]`` (default ``examples/lab/out``)
"""

from __future__ import annotations

import time

import pandas as pd
from walk import load_walk

from bayesik.recording.heldout import heldout_marker_coverage


def main() -> None:
    out, recording, obs = load_walk(__doc__.splitlines()[0])
    start = time.perf_counter()
    table = heldout_marker_coverage(obs, recording.data.rate_hz, seed=0)
    print(f"{time.perf_counter() - start:.0f} s")
    pd.set_option("display.width", 200)
    print(table.to_string(index=False))
    print(table.groupby("method")[["coverage", "width_mm"]].agg(["median", "min", "max"]))
    table.to_csv(out / "heldout_walk.csv", index=False)


if __name__ == "__main__":
    main()
