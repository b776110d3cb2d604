"""``diagnostics.summary`` (compiled pass) against the reference functions and ArviZ, in one run.

Draws shaped like a study's (1000 poses, 6 parameters, 4 chains, 600 draws,
float64), made like independence-Metropolis chains: i.i.d. normal proposals,
60% of them rejected (the chain repeats its draw, so ranks have many ties),
handed over as ``Posterior`` does (``np.moveaxis`` of (poses, chains, draws,
parameters), not C-contiguous). Prints the median wall time of
``summary`` and of ``reference_summary`` (plain NumPy and SciPy:
``rhat``, ``ess_bulk``, ``ess_tail``) over ``--repeats`` runs (alternating),
their ratio and the largest relative difference of the results; and ArviZ's
time per row on ``--arviz-rows`` rows, scaled to the whole batch.

Run: ``python benchmarks/bench_diagnostics.py [--repeats 3] [--threads N] [--block-rows N]``
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from bayesik.bayes import diagnostics


def imh_draws(n_pose=1000, n_param=6, n_chain=4, n_draw=600, accept=0.4, seed=0):
    """IMH-like chains: i.i.d. proposals, each rejected one repeats the previous draw."""
    rng = np.random.default_rng(seed)
    proposal = rng.standard_normal((n_pose, n_chain, n_draw, n_param))
    accepted = rng.random((n_pose, n_chain, n_draw, 1)) < accept
    accepted[:, :, 0] = True
    source = np.where(accepted, np.arange(n_draw)[None, None, :, None], 0)
    source = np.maximum.accumulate(source, axis=2)
    draws = np.take_along_axis(proposal, np.broadcast_to(source, proposal.shape), axis=2)
    return np.moveaxis(draws, -1, 1)  # (poses, params, chains, draws), as Posterior passes


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="default: as summary()")
    parser.add_argument("--block-rows", type=int, default=diagnostics.BLOCK_ROWS)
    parser.add_argument("--poses", type=int, default=1000)
    parser.add_argument("--arviz-rows", type=int, default=60)
    args = parser.parse_args(argv)
    threads = diagnostics._default_threads() if args.threads is None else args.threads
    draws = imh_draws(n_pose=args.poses)
    print(f"draws {draws.shape} float64, block_rows {args.block_rows}, threads {threads}")

    def compiled():
        return diagnostics._summary(draws, (0.05, 0.95), args.block_rows, threads)

    def reference():
        return diagnostics.reference_summary(draws)

    compiled()  # compiles the kernel or loads it from Numba's cache, untimed
    runs = {"reference": reference, "compiled": compiled}
    times = {name: [] for name in runs}
    results = {}
    for _ in range(args.repeats):
        for name, fn in runs.items():  # alternating, so drifts hit all alike
            start = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - start)
    for name in runs:
        values = ", ".join(f"{t:.3f}" for t in times[name])
        print(f"{name}: median {np.median(times[name]):.3f} s  ({values})")
    ratio = np.median(times["reference"]) / np.median(times["compiled"])
    print(f"ratio reference/compiled: {ratio:.2f}x")
    with np.errstate(invalid="ignore", divide="ignore"):
        worst = max(
            float(np.nanmax(np.abs(a / b - 1.0), initial=0.0))
            for a, b in zip(results["reference"], results["compiled"], strict=True)
        )
    print(f"reference vs compiled: largest relative difference {worst:.1e}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az
    rows = draws.reshape(-1, *draws.shape[-2:])[: args.arviz_rows]
    start = time.perf_counter()
    for row in rows:
        az.rhat(row, method="rank"), az.ess(row, method="bulk"), az.ess(row, method="tail")
    per_row = (time.perf_counter() - start) / len(rows)
    total = per_row * np.prod(draws.shape[:2])
    print(
        f"arviz: {per_row * 1e3:.2f} ms per row, {total:.1f} s for the batch (scaled), "
        f"{total / np.median(times['compiled']):.0f}x the compiled pass"
    )


if __name__ == "__main__":
    main()
