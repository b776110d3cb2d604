"""``bayesik batch``: a session run serially and on local Dask clusters of 1 and 2 workers.

The session: ``--trials`` simulated trials of the paper's 2-link chain
(``examples/chain2.toml``) swinging like a leg at 100 Hz, each with its own
amplitude, noise seed and ``--frames`` frames, written as CSVs in mm; plus
the real example's trial (OpenSim's subject01 walk, its model calibrated from
the static trial by the manifest's ``static,template`` columns). B-IK on every
``--bayes-every``-th frame.

Printed: per engine the session's wall time, throughput (frames/s), each
worker's peak resident memory (the largest ``ru_maxrss`` its tasks reported),
whether every trial's ``estimates.csv`` is identical to the serial run's, and
the scaling from 1 to 2 workers; then a paper estimate of a cohort
(``--cohort-frames``, default 24 million, the AddBiomechanics data set's
size) on N workers from the measured per-frame cost.

Run: ``python benchmarks/bench_batch.py [--trials 50] [--frames 500] [--bayes-every 1]``
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np
import pandas as pd

ROOT = pathlib.Path(__file__).parents[1]
MODEL = ROOT / "examples" / "chain2.toml"
LAB = ROOT / "tests" / "data" / "opensim-core"
TEMPLATE = ROOT / "examples" / "lab" / "leg_template.toml"


def write_trial(path: pathlib.Path, n_frames: int, seed: int) -> None:
    from bayesik.io import read_model
    from bayesik.kinematics import chain_markers

    model = read_model(MODEL).model
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / 100.0
    phase = 2 * np.pi * rng.uniform(0.8, 1.2) * t
    swing = rng.uniform(20, 35)
    q = np.stack(
        [
            0.02 * np.sin(phase),
            0.90 + 0.01 * np.cos(2 * phase),
            np.radians(-90 + swing * np.sin(phase)),
            np.radians(-35 - 30 * np.sin(phase + 0.8)),
        ],
        axis=1,
    )
    markers = chain_markers(q, model) + 0.5e-3 * rng.standard_normal((n_frames, model.n_markers, 2))
    columns = {"time": t}
    for k, name in enumerate(model.marker_names):
        columns[f"{name}_x"] = markers[:, k, 0] * 1e3
        columns[f"{name}_y"] = markers[:, k, 1] * 1e3
    pd.DataFrame(columns).to_csv(path, index=False, float_format="%.4f")


def write_session(folder: pathlib.Path, n_trials: int, n_frames: int) -> pathlib.Path:
    shutil.copy(MODEL, folder / "chain2.toml")
    rows = ["trial,markers,model,static,template,units"]
    for i in range(n_trials):
        write_trial(folder / f"sim{i:03d}.csv", n_frames, seed=i)
        rows.append(f"sim{i:03d},sim{i:03d}.csv,chain2.toml,,,mm")
    rows.append(f"walk,{LAB / 'subject01_walk1.trc'},,{LAB / 'subject01_static.trc'},{TEMPLATE},")
    manifest = folder / "manifest.csv"
    manifest.write_text("\n".join(rows) + "\n")
    return manifest


def run(manifest, out, workers, bayes_every):
    from bayesik.batch import SessionOptions, read_manifest, run_session

    options = SessionOptions(bayes_every=bayes_every)
    start = time.perf_counter()
    result = run_session(read_manifest(manifest), out, options, workers=workers)
    return result, time.perf_counter() - start


def identical(a: pathlib.Path, b: pathlib.Path, trials) -> bool:
    for trial in trials:
        x = pd.read_csv(a / "trials" / trial / "estimates.csv")
        y = pd.read_csv(b / "trials" / trial / "estimates.csv")
        if not x.equals(y):
            return False
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--bayes-every", type=int, default=1)
    parser.add_argument("--cohort-frames", type=float, default=24e6)
    parser.add_argument("--keep", help="keep the session folders here")
    args = parser.parse_args(argv)
    work = pathlib.Path(args.keep or tempfile.mkdtemp(prefix="bench-batch-"))
    work.mkdir(parents=True, exist_ok=True)
    manifest = write_session(work, args.trials, args.frames)
    engines = {"serial": 0, "1 worker": 1, "2 workers": 2}
    results = {}
    for name, workers in engines.items():
        out = work / name.replace(" ", "-")
        shutil.rmtree(out, ignore_errors=True)
        result, wall = run(manifest, out, workers, args.bayes_every)
        results[name] = (result, wall, out)
        print(f"{name}: {wall:.1f} s", file=sys.stderr)
    serial_table = results["serial"][0].table
    trials = list(serial_table.loc[serial_table["status"] == "ok", "trial"])
    n_frames = int(serial_table["frames"].astype(float).sum())
    print(f"session: {len(serial_table)} trials, {n_frames} frames, B-IK every {args.bayes_every}")
    print(f"{'engine':<10} {'wall s':>8} {'frames/s':>9} {'peak MB per worker':<28} same as serial")
    for name, (result, wall, out) in results.items():
        table = result.table
        peaks = table.groupby("worker")["peak_memory_mb"].max()
        peak_text = ", ".join(f"{w}: {v:.0f}" for w, v in peaks.items())
        same = "-" if name == "serial" else str(identical(results["serial"][2], out, trials))
        print(f"{name:<10} {wall:8.1f} {n_frames / wall:9.1f} {peak_text:<28} {same}")
    one, two = results["1 worker"][1], results["2 workers"][1]
    print(f"scaling 1 -> 2 workers: {one / two:.2f}x")
    per_frame = two * 2 / n_frames  # worker-seconds per frame
    print(
        f"measured cost {per_frame * 1e3:.2f} worker-ms per frame (2-worker run, compile and "
        "start-up included)"
    )
    for workers in (2, 64, 512):
        hours = args.cohort_frames * per_frame / workers / 3600
        print(f"  {args.cohort_frames:.3g} frames on {workers} workers: {hours:.1f} h")
    print("session table (2 workers):")
    print(results["2 workers"][0].table.drop(columns=["folder"]).to_string(max_rows=12))
    return 0


if __name__ == "__main__":
    sys.exit(main())
