"""The worked example: OpenSim's subject01 walk, calibrated, fitted, and set beside OpenSim's IK.

Runs, with the data shipped in tests/data/opensim-core (Apache-2.0, see its
README):

1. ``bayesik calibrate`` of ``leg_template.toml`` on ``subject01_static.trc``;
2. ``bayesik fit`` of the calibrated model on ``subject01_walk1.trc``;
3. a figure, ``compare_with_opensim.png``, of the fit's knee, ankle and thigh
   angles (posterior mean and 95% band, and LS) beside OpenSim's own IK of
   the same walk (``subject01_walk_IK.mot``: its planar gait10dof18musc
   model), each OpenSim curve moved by its mean difference from ours (the
   two models zero their joints differently), with the RMS difference after
   that offset printed and drawn.

Run: ``python examples/lab/compare_with_opensim.py [--out DIR]`` (default
``examples/lab/out``; replaced if it exists).
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import subprocess
import sys

import numpy as np
from matplotlib.figure import Figure

from bayesik.io.opensim import read_storage

HERE = pathlib.Path(__file__).parent
DATA = HERE.parents[1] / "tests" / "data" / "opensim-core"
PAIRS = (  # ours, OpenSim's, what it is
    ("knee_angle", "knee_angle_r", "knee"),
    ("ankle_angle", "ankle_angle_r", "ankle"),
    ("thigh_angle", "hip_flexion_r", "thigh (OpenSim: hip flexion + pelvis tilt)"),
)


def bayesik(*args: str) -> None:
    command = [sys.executable, "-m", "bayesik.cli", *args]
    print("$ bayesik " + " ".join(args))
    subprocess.run(command, check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE / "out"))
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    model = out / "leg.toml"
    bayesik(
        "calibrate",
        "--template",
        str(HERE / "leg_template.toml"),
        "--static",
        str(DATA / "subject01_static.trc"),
        "--out",
        str(model),
    )
    fit = out / "walk"
    bayesik("fit", "--model", str(model), "--markers", str(DATA / "subject01_walk1.trc"),
            "--out", str(fit), "--quiet")  # fmt: skip
    _, mean = read_storage(fit / "ik.mot")
    _, ls = read_storage(fit / "ik_ls.mot")
    _, spread = read_storage(fit / "ik_sd.sto")
    _, opensim = read_storage(DATA / "subject01_walk_IK.mot")
    if not np.allclose(mean["time"], opensim["time"], atol=1e-3):
        raise SystemExit("the two files do not share their frames")
    figure = Figure(figsize=(8, 8.5))
    axes = figure.subplots(len(PAIRS), 1, sharex=True)
    time = mean["time"].to_numpy()
    for ax, (ours, theirs, label) in zip(axes, PAIRS, strict=True):
        reference = opensim[theirs].to_numpy()
        if theirs == "hip_flexion_r":
            reference = reference + opensim["pelvis_tilt"].to_numpy()
        centre = mean[ours].to_numpy()
        offset = np.nanmean(centre - reference)
        rms = np.sqrt(np.nanmean((centre - reference - offset) ** 2))
        rms_ls = np.sqrt(np.nanmean((ls[ours] - reference - np.nanmean(ls[ours] - reference)) ** 2))
        low, high = spread[f"{ours}_ci_low"], spread[f"{ours}_ci_high"]
        ax.fill_between(time, low, high, color="tab:blue", alpha=0.3, lw=0, label="B-IK 95%")
        ax.plot(time, centre, color="tab:blue", lw=1.2, label="B-IK posterior mean")
        ax.plot(time, ls[ours], color="k", lw=0.7, ls="--", label="LS-IK")
        ax.plot(time, reference + offset, color="tab:red", lw=1.2, label="OpenSim IK + offset")
        ax.set_ylabel(f"{label} (deg)")
        note = f"RMS after offset {rms:.2f} deg (LS {rms_ls:.2f}); offset {offset:.1f} deg"
        ax.text(0.01, 0.04, note, transform=ax.transAxes, fontsize=8)
        print(
            f"{label}: RMS difference after a {offset:+.2f} deg offset: {rms:.2f} deg "
            f"(posterior mean), {rms_ls:.2f} deg (LS)"
        )
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    figure.suptitle("OpenSim subject01 walk, right leg: bayesik (sagittal 3-link) and OpenSim IK")
    figure.tight_layout()
    figure.savefig(out / "compare_with_opensim.png", dpi=120)
    shutil.copy(out / "compare_with_opensim.png", HERE / "compare_with_opensim.png")
    print(f"wrote {out / 'compare_with_opensim.png'}")


if __name__ == "__main__":
    main()
