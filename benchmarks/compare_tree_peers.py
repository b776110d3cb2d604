"""bayesik's LS IK of a 3D tree against biorbd's and OpenSim's, on a real recording.

The right lower limb of OpenSim's subject01 (tests/data/opensim-core, Apache 2.0):
calibrated from its static trial (examples/lab/lower_limb_template.toml), then
its walk (151 frames at 60 Hz) fitted by bayesik's LS, biorbd's IK (the same
tree written as a .bioMod) and OpenSim's InverseKinematicsSolver (the same tree
as an opensim.Model), each where installed. Printed per peer: the time per
frame, the share of frames where it found bayesik's minimum (RSS within 1e-6),
and the largest and median coordinate difference there.

Run: ``python benchmarks/compare_tree_peers.py [--accuracy 1e-5]``
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
import time

import numpy as np

from bayesik.bench_tree import _agreement, _biorbd_ik
from bayesik.calibration_tree import write_calibrated_tree
from bayesik.io.biomod import read_biomod
from bayesik.io.mapping import lab_data
from bayesik.io.marker_table import read_marker_table
from bayesik.ls.tree import fit_tree_ls

ROOT = pathlib.Path(__file__).parents[1]
DATA = ROOT / "tests" / "data" / "opensim-core"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--accuracy", type=float, default=1e-5, help="OpenSim's (default 1e-5)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / "limb.bioMod"
        write_calibrated_tree(
            ROOT / "examples" / "lab" / "lower_limb_template.toml",
            DATA / "subject01_static.trc",
            path,
        )
        model = read_biomod(path)
    walk = read_marker_table(DATA / "subject01_walk1.trc")
    markers = lab_data(walk, model).markers_m
    n = len(markers)
    fit_tree_ls(model, markers)  # compile
    start = time.perf_counter()
    fit = fit_tree_ls(model, markers)
    ours = time.perf_counter() - start
    print(f"subject01 walk, {n} frames, {model.n_params} degrees of freedom")
    print(f"  bayesik LS: {1e3 * ours / n:.3f} ms per frame, median sigma-hat "
          f"{1e3 * np.median(fit.sigma_hat_m):.2f} mm")  # fmt: skip
    peers = {"biorbd": lambda: _biorbd_ik(model, markers)[0]}

    def opensim():
        from bayesik.io.osim import opensim_ik

        return opensim_ik(model, markers, walk.rate_hz or 60.0, accuracy=args.accuracy)

    peers["opensim"] = opensim
    for name, solve in peers.items():
        try:
            __import__(name)
        except ImportError:
            print(f"  {name}: not installed")
            continue
        start = time.perf_counter()
        q = solve()
        seconds = time.perf_counter() - start
        found = _agreement(model, q, markers, fit.q, fit.rss)
        dq = np.abs(q - fit.q)
        print(
            f"  {name}: {1e3 * seconds / n:.3f} ms per frame ({seconds / ours:.1f} x bayesik's), "
            f"same minimum in {found['same_minimum']:.1%} of frames, max |dq| there "
            f"{found['max_dq_rad']:.2e} rad, median {np.median(dq.max(axis=1)):.2e}"
        )


if __name__ == "__main__":
    main()
