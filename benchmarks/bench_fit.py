"""``bayesik fit`` on a long recording: time and peak memory, chunked and not.

A recording of the paper's 2-link chain (``examples/chain2.toml``) swinging
like a leg at 100 Hz, sigma = 0.5 mm, 2% of marker samples missing at random,
is written as a CSV in millimetres (as a lab would export it). Each
configuration then runs in its own process (peak RSS only grows), reading the
CSV, fitting and writing every output exactly as ``bayesik fit`` does:

- ``ls``: multi-start LS-IK on every frame;
- ``bayes``: the same, plus B-IK (default sampler) on every ``--bayes-every``-th
  frame; the posterior file grows by ~50 kB per sampled frame, which is why
  B-IK runs on a subset here.

Printed per configuration: wall time (read, LS, B-IK, total), peak resident
memory of the process (``ru_maxrss``) and the resident memory right after the
imports (``baseline``). With ``--trace``, also the peak of Python/NumPy
allocations seen by ``tracemalloc`` during the fit (JAX's own buffers are not
traced; tracing slows the run, so times are then not comparable).

Run: ``python benchmarks/bench_fit.py [--frames 100000] [--bayes-every 100] [--trace]``
"""

from __future__ import annotations

import argparse
import json
import pathlib
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np
import pandas as pd

ROOT = pathlib.Path(__file__).parents[1]
MODEL = ROOT / "examples" / "chain2.toml"


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kB


def write_recording(path: pathlib.Path, n_frames: int, seed: int = 0) -> None:
    from bayesik.io import read_model
    from bayesik.kinematics import chain_markers

    model = read_model(MODEL).model
    rng = np.random.default_rng(seed)
    time_s = np.arange(n_frames) / 100.0
    phase = 2 * np.pi * 0.5 * time_s
    q = np.stack(
        [
            0.02 * np.sin(phase),
            0.90 + 0.01 * np.cos(2 * phase),
            np.radians(-90 + 30 * np.sin(phase)),
            np.radians(-35 - 30 * np.sin(phase + 0.8)),
        ],
        axis=-1,
    )
    markers = chain_markers(q, model) + 0.5e-3 * rng.standard_normal((n_frames, 8, 2))
    markers[rng.random((n_frames, 8)) < 0.02] = np.nan
    columns = {"time": time_s}
    for k, name in enumerate(model.marker_names):
        columns[f"{name}_x"] = markers[:, k, 0] * 1e3
        columns[f"{name}_y"] = markers[:, k, 1] * 1e3
    pd.DataFrame(columns).to_csv(path, index=False, float_format="%.3f")


def run_one(csv: str, out: str, chunk: int, bayes_every: int, trace: bool) -> dict:
    """One configuration, in this process; returns its figures."""
    from bayesik import io, recording

    if bayes_every:
        import bayesik.bayes  # noqa: F401  (JAX loaded before the baseline is taken)
    baseline = rss_mb()
    if trace:
        tracemalloc.start()
    start = time.perf_counter()
    loaded = io.load_recording(MODEL, csv, units="mm")
    read_s = time.perf_counter() - start
    options = recording.FitOptions(bayes_every=bayes_every, chunk_frames=chunk, progress=False)
    result = recording.write_fit(loaded, out, options)
    total_s = time.perf_counter() - start
    traced_peak = tracemalloc.get_traced_memory()[1] if trace else float("nan")
    tracemalloc.stop()
    posterior = pathlib.Path(out) / "posterior.nc"
    return {
        "frames": loaded.n_frames,
        "chunk": chunk,
        "bayes_frames": int(np.isfinite(result.table["phi1_mean"]).sum()),
        "read_s": read_s,
        "ls_s": result.timings_s["ls_s"],
        "bayes_s": result.timings_s["bayes_s"] + result.timings_s["write_posterior_s"],
        "total_s": total_s,
        "baseline_mb": baseline,
        "peak_rss_mb": rss_mb(),
        "traced_peak_mb": traced_peak / 2**20,
        "posterior_mb": posterior.stat().st_size / 2**20 if posterior.exists() else 0.0,
        "ok": int((result.table["status"] == "ok").sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--chunk", type=int, default=2000)
    parser.add_argument("--bayes-every", type=int, default=100)
    parser.add_argument("--trace", action="store_true", help="also trace allocations (slower)")
    parser.add_argument(
        "--one",
        nargs=5,
        metavar=("CSV", "OUT", "CHUNK", "BAYES_EVERY", "TRACE"),
        help=argparse.SUPPRESS,
    )
    args = parser.parse_args()
    if args.one:
        csv, out, chunk, every, trace = args.one
        print(json.dumps(run_one(csv, out, int(chunk), int(every), trace == "1")))
        return

    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        small, large = tmp / "small.csv", tmp / "large.csv"
        write_recording(small, args.frames // 10)
        write_recording(large, args.frames)
        configs = [
            ("ls, 1/10 of the frames", small, args.chunk, 0),
            ("ls", large, args.chunk, 0),
            ("ls, one chunk (no chunking)", large, args.frames, 0),
            (f"ls + B-IK every {args.bayes_every}th frame", large, args.chunk, args.bayes_every),
        ]
        print(f"bayesik fit: 2-link chain, CSV in mm, 2% of markers missing; chunk = {args.chunk}")
        header = (
            f"{'configuration':<34}{'frames':>8}{'B-IK':>6}{'read s':>8}{'LS s':>8}"
            f"{'B-IK s':>8}{'total s':>9}{'base MB':>9}{'peak MB':>9}{'traced MB':>10}"
            f"{'post. MB':>9}"
        )
        print(header)
        for label, csv, chunk, every in configs:
            out = tmp / f"out-{chunk}-{every}-{csv.stem}"
            command = [
                sys.executable,
                __file__,
                "--one",
                str(csv),
                str(out),
                str(chunk),
                str(every),
                "1" if args.trace else "0",
            ]
            figures = json.loads(
                subprocess.run(command, check=True, capture_output=True, text=True)
                .stdout.strip()
                .splitlines()[-1]
            )
            print(
                f"{label:<34}{figures['frames']:>8}{figures['bayes_frames']:>6}"
                f"{figures['read_s']:>8.1f}{figures['ls_s']:>8.1f}{figures['bayes_s']:>8.1f}"
                f"{figures['total_s']:>9.1f}{figures['baseline_mb']:>9.0f}"
                f"{figures['peak_rss_mb']:>9.0f}{figures['traced_peak_mb']:>10.0f}"
                f"{figures['posterior_mb']:>9.1f}"
            )
        print("peak MB: the process's peak resident memory; base MB: after imports;")
        print("traced MB: peak of Python/NumPy allocations during the fit (tracemalloc).")


if __name__ == "__main__":
    main()
