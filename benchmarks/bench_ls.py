"""LS-IK on 1000 simulated 3-link poses: ``ls`` against the paper's ``ls-bfgs``.

Poses over the full circle with sigma ~ U[0.1, 2] mm (the paper-2019 design).
``ls`` starts from the per-plate fit; ``ls-bfgs`` starts at the truth, as the
paper's did, so it is the strongest reference for the optimum. Prints:

- whether ``ls`` reached the global optimum for every pose: its RSS is at most
  that of BFGS-from-truth, within 1e-9 relative;
- per-pose times (median of repeats) and their ratio, measured in this run.

Run: ``python benchmarks/bench_ls.py [--n 1000] [--links 3] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from bayesik import ls
from bayesik.models import paper_chain
from bayesik.oracle import OracleStart
from bayesik.simulate import simulate
from bayesik.truth import from_truth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--links", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--bfgs-repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2019)
    args = parser.parse_args()

    truth, obs = simulate(paper_chain(args.links), "paper-2019", args.n, seed=args.seed)
    start = from_truth(truth, OracleStart)
    fast_times, bfgs_times = [], []
    for _ in range(args.repeats):
        fast = ls.fit_chain_ls(obs)
        fast_times.append(fast.duration_per_pose_s)
    for _ in range(args.bfgs_repeats):
        paper = ls.fit_chain_bfgs(obs, init=start)
        bfgs_times.append(paper.duration_per_pose_s)

    relative = (fast.rss - paper.rss) / paper.rss
    at_optimum = relative <= 1e-9
    fast_s, bfgs_s = statistics.median(fast_times), statistics.median(bfgs_times)
    print(f"{args.links}-link chain, {args.n} poses, angles U[0, 360) deg, sigma U[0.1, 2] mm")
    print(f"ls converged:                  {fast.converged.sum()}/{args.n}")
    print(
        f"ls at the global optimum:      {at_optimum.sum()}/{args.n} "
        f"(max (RSS_ls - RSS_bfgs)/RSS_bfgs = {relative.max():.2e})"
    )
    print(
        f"ls iterations:                 median {np.median(fast.n_iter):.0f}, "
        f"max {fast.n_iter.max()}"
    )
    print(f"ls per pose (median of {args.repeats}):     {fast_s * 1e6:9.1f} us")
    print(f"ls-bfgs per pose (median of {args.bfgs_repeats}): {bfgs_s * 1e6:9.1f} us")
    print(f"speed-up ls-bfgs / ls:         {bfgs_s / fast_s:9.1f} x")


if __name__ == "__main__":
    main()
