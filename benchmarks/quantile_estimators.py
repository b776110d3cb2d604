"""How far a quantile estimator alone moves a 95% interval, from independent draws
(issue 20): the floor under the default sampler's width error.

For normal and Student-t targets (the high-noise posteriors are t-like), draw
``--draws`` independent values ``--replicates`` times and print, per
estimator (NumPy's ``linear``, Hyndman & Fan type 7, its default;
``median_unbiased``, type 8, the toolkit's; ``normal_unbiased``, type 9), the
95% interval's width over the exact one, minus 1, in percent: mean (its SE)
and median over replicates.

No MCMC is involved: what a sampler's width error shows beyond these is its
own (its draws' autocorrelation, which grows the estimator's outward bias
like 1 / ESS rather than 1 / N, or tails it does not reach).

Run: ``python benchmarks/quantile_estimators.py [--draws 2000] [--replicates 20000]``
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

METHODS = ("linear", "median_unbiased", "normal_unbiased")
DOF = (np.inf, 30, 10, 5, 3)
BLOCK = 1000


def width_errors(dist, n_draws: int, n_replicates: int, rng) -> dict:
    """``{method: relative width errors (n_replicates,)}`` for one target."""
    exact = dist.ppf(0.975) - dist.ppf(0.025)
    errors = {method: [] for method in METHODS}
    for lo in range(0, n_replicates, BLOCK):
        x = dist.rvs(size=(min(BLOCK, n_replicates - lo), n_draws), random_state=rng)
        for method in METHODS:
            q = np.quantile(x, (0.025, 0.975), axis=1, method=method)
            errors[method].append((q[1] - q[0]) / exact - 1)
    return {method: np.concatenate(e) for method, e in errors.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=2000, help="draws per replicate (4 x 500)")
    parser.add_argument("--replicates", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"95% width error (%), {args.draws} independent draws, {args.replicates} replicates")
    print(f"{'target':>8} " + " ".join(f"{m:>26}" for m in METHODS))
    for dof in DOF:
        dist = stats.norm() if np.isinf(dof) else stats.t(dof)
        errors = width_errors(dist, args.draws, args.replicates, rng)
        cells = []
        for method in METHODS:
            e = 100 * errors[method]
            se = e.std() / np.sqrt(e.size)
            cells.append(f"{e.mean():+.3f} ({se:.3f}) med {np.median(e):+.3f}")
        name = "normal" if np.isinf(dof) else f"t{dof:g}"
        print(f"{name:>8} " + " ".join(f"{c:>26}" for c in cells))


if __name__ == "__main__":
    main()
