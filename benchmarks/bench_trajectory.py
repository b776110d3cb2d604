"""A whole trajectory: per-frame LS, LS + Butterworth, the Kalman smoother, the
trajectory posterior's Laplace fit and its exact draws, in one run.

The same as ``bayesik bench --model trajectory`` (:func:`bayesik.bench.run_bench_trajectory`),
with the rate, noise and draws open: the paper's 3-link chain moving like a
leg in gait (1 Hz stride, a 2 Hz harmonic), simulated here (the estimators
see only the markers). Printed per method: the median wall time over
``--repeats`` runs after a first (compiling) one, the time per frame, its
ratio to the Kalman smoother's, the RMSE against the simulated truth, and for
the draws their R-hat, bulk and tail ESS over every coordinate and velocity at
every frame, the Pareto k-hat and which sampler drew.

Run: ``python benchmarks/bench_trajectory.py [--frames 1000] [--rate 200] [--draws 1000]``
"""

from __future__ import annotations

import argparse

from bayesik.bench import format_bench_trajectory, run_bench_trajectory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--sigma-mm", type=float, default=2.0)
    parser.add_argument("--draws", type=int, default=1000, help="per chain, 4 chains")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    table = run_bench_trajectory(
        args.frames,
        repeats=args.repeats,
        seed=args.seed,
        n_draws=args.draws,
        rate_hz=args.rate,
        sigma_m=args.sigma_mm / 1e3,
        progress=print,
    )
    print(format_bench_trajectory(table, rate_hz=args.rate, sigma_m=args.sigma_mm / 1e3))


if __name__ == "__main__":
    main()
