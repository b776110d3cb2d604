"""What an exact sampler would score on check 6a's chain1 width test (issue 20).

Check 6a compares the mean 95% width of the default sampler's draws (type 8
quantiles of 4 x 500) with the exact posterior's. Even independent draws from
the exact posterior miss it: a tail quantile's estimate is pulled outward by
the quantile function's curvature (by Jensen's inequality), the more so the
heavier the tail and the fewer the draws. This computes that floor on check
6a's own chain1 poses, from their exact marginals (quadrature): for each pose
and parameter, the mean over ``--replicates`` of the type-8 width of ``n``
independent draws (the order statistics drawn as Beta variates and mapped
through the exact quantile function), against the exact width, for n = 2000,
1000 and 500; and the seed-to-seed sd of that width, to set beside the
sampler's (``benchmarks/tails_by_route.py``: an sd near this one means draws
nearly independent in the tails).

The angle and sigma only: the positions' exact quantiles take a root-finding
per level, too slow for the fine grid of levels this needs.

Run: ``python benchmarks/width_floor.py [--poses 60]`` (about 15 s).
"""

from __future__ import annotations

import argparse

import numpy as np

from bayesik import ls
from bayesik.bayes.priors import Vague
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import simulate
from bayesik.validate import quadrature, tails
from bayesik.validate.stats import check_seed

COLUMNS = (2, 3)
"""chain1's angle and sigma, of (rx, ry, phi1, sigma)."""


def exact_tails(n_poses: int, seed: int = 0):
    """Check 6a's chain1 poses' exact quantiles (n, levels, 4) at ``levels``, fine in
    both tails (the positions' columns are not computed: NaN)."""
    model = model_by_name("chain1")
    index = MODEL_NAMES.index("chain1")
    _, obs = simulate(model, tails.HIGH_NOISE, n_poses, seed=check_seed(seed, "tails", index))
    laplace = ls.estimate("ls", obs)
    prior = Vague().arrays(model.angle_mask, laplace, laplace)
    low = np.arange(0.005, 0.0551, 0.001)
    levels = np.sort(np.concatenate([low, 1 - low, [0.025, 0.975]]))
    compute = quadrature._position_quantiles
    quadrature._position_quantiles = lambda *args: np.full(len(levels), np.nan)
    try:
        exact = quadrature.exact_marginals(obs, prior, levels)
    finally:
        quadrature._position_quantiles = compute
    return levels, np.stack([e.quantiles for e in exact])


def type8_widths(levels, quantiles, n: int, replicates: int, rng) -> np.ndarray:
    """Type-8 95% widths of ``n`` independent draws, (replicates,), from one marginal
    given by its ``quantiles`` at ``levels``."""
    ends = []
    for p in (0.025, 0.975):
        h = (n + 1 / 3) * p + 1 / 3
        j = int(np.floor(h))
        lower = rng.beta(j, n + 1 - j, replicates)  # the j-th of n uniforms
        upper = lower + (1 - lower) * rng.beta(1, n - j, replicates)  # and the next
        at_lower = np.interp(lower, levels, quantiles)
        ends.append(at_lower + (h - j) * (np.interp(upper, levels, quantiles) - at_lower))
    return ends[1] - ends[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=60)
    parser.add_argument("--replicates", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    levels, quantiles = exact_tails(args.poses, args.seed)
    rng = np.random.default_rng(args.seed)
    print(f"chain1 at 10 mm, {args.poses} poses of check 6a: independent draws, type 8")
    print("n draws  param  mean width error %  seed-to-seed sd % (median over poses)")
    for n in (2000, 1000, 500):
        for k, name in zip(COLUMNS, ("phi1", "sigma"), strict=True):
            error, spread = [], []
            for i in range(args.poses):
                exact = np.interp(0.975, levels, quantiles[i, :, k]) - np.interp(
                    0.025, levels, quantiles[i, :, k]
                )
                widths = type8_widths(levels, quantiles[i, :, k], n, args.replicates, rng)
                error.append(widths.mean() / exact - 1)
                spread.append(widths.std() / exact)
            print(
                f"{n:7d}  {name:5s}  {100 * np.mean(error):+18.3f}  {100 * np.median(spread):10.2f}"
            )


if __name__ == "__main__":
    main()
