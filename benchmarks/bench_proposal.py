"""The default sampler's proposal: acceptance, ESS per draw and the share of poses that pass.

On ``--n`` simulated poses of each model (code-2021 design, truth-blind: LS from
data, the ``vague`` prior), the default IMH chain runs with no resampling in
three variants, side by side in one run:

- ``gamma, 500``: the default (the gamma noise component where the likelihood
  alone sets the spread, :data:`bayesik.bayes.settings.FLAT_PRIOR_DRAWS` draws, patched here in
  ``bayesik.bayes.fit``, which reads it);
- ``logistic, 500``: the same draws with the logistic noise component only;
- ``logistic, 600``: the proposal and draw count before the gamma component.

Printed per model and variant: median acceptance, the 1% and 50% quantiles over
poses of the least bulk and tail ESS per draw, the share of poses with bulk
ESS >= 1000 and R-hat <= 1.01 on every parameter ("ok", the bench's goal), the
share below the fallback's ESS or R-hat ("resampled"), and the wall time of
the call (medians of ``--repeats``, the first call excluded: it compiles).

Run: ``python benchmarks/bench_proposal.py [--n 1000] [--repeats 3] [--models chain1 ...]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bayesik.bayes import fit
from bayesik.bayes.posterior import ESS_MIN, RHAT_MAX
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import simulate

VARIANTS = {"gamma, 500": (True, 500), "logistic, 500": (False, 500), "logistic, 600": (False, 600)}


def run_variant(obs, gamma: bool, n_draws: int, repeats: int):
    standardise, draws = fit.standardise, fit.FLAT_PRIOR_DRAWS
    if not gamma:  # the logistic everywhere: no pose gets a noise shape

        def logistic_only(*args, **kwargs):
            standard = standardise(*args, **kwargs)
            return standard._replace(noise_shape=np.zeros_like(standard.noise_shape))

        fit.standardise = logistic_only
    fit.FLAT_PRIOR_DRAWS = n_draws
    try:
        times = []
        for i in range(repeats + 1):
            start = time.perf_counter()
            posterior = fit.fit_posterior(obs, seed=0, fallback=False)
            if i:
                times.append(time.perf_counter() - start)
    finally:
        fit.standardise, fit.FLAT_PRIOR_DRAWS = standardise, draws
    return posterior, statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--models", nargs="+", default=list(MODEL_NAMES), choices=MODEL_NAMES)
    args = parser.parse_args()
    print(
        f"{'model':<9}{'variant':<15}{'accept':>8}{'bulk/n 1%':>11}{'50%':>7}"
        f"{'tail/n 1%':>11}{'50%':>7}{'ok':>8}{'resampled':>11}{'wall':>9}"
    )
    for name in args.models:
        truth, obs = simulate(model_by_name(name), "code-2021", args.n, seed=0)
        for variant, (gamma, n_draws) in VARIANTS.items():
            posterior, wall = run_variant(obs, gamma, n_draws, args.repeats)
            n = posterior.draws.shape[1] * posterior.draws.shape[2]
            bulk = posterior.ess_bulk.min(axis=1) / n
            tail = posterior.ess_tail.min(axis=1) / n
            rhat = posterior.rhat.max(axis=1)
            ok = (rhat <= RHAT_MAX) & (posterior.ess_bulk.min(axis=1) >= 1000)
            resampled = ~posterior.converged(RHAT_MAX, ESS_MIN)
            accept = np.median(posterior.sample_stats["acceptance_rate"])
            print(
                f"{name:<9}{variant:<15}{accept:8.3f}"
                f"{np.nanpercentile(bulk, 1):11.3f}{np.nanmedian(bulk):7.3f}"
                f"{np.nanpercentile(tail, 1):11.3f}{np.nanmedian(tail):7.3f}"
                f"{ok.mean():8.1%}{resampled.mean():11.1%}{wall:8.2f}s"
            )


if __name__ == "__main__":
    main()
