"""How well the default sampler's IMH proposal fits, by the Pareto k-hat of its
importance ratios, under the paper's design and at high noise (issue 20).

For each model, ``--n`` simulated poses of the code-2021 design (sigma ~ U[0.2,
2] mm) and of the same design at sigma = 10 mm, truth-blind (LS from data, the
``vague`` prior), run the default sampler's first pass (no resampling) and then
the whole default sampler. Printed per design and model:

- the first pass's k-hat (``sample_stats["pareto_k"]``, pooled over the 4
  chains): median, 90% quantile, largest, and the shares over 0.5 and over
  :data:`bayesik.bayes.settings.PARETO_K_MAX`;
- the share of poses the first pass's R-hat/ESS checks pass, and the share that
  pass them *and* have k-hat over the bound: before issue 20 these kept their
  IMH draws; now they go to NUTS;
- with the fallback: the share NUTS drew, and the wall time per pose of the
  whole call (median of ``--repeats``, compile excluded by a first call).

Run: ``python benchmarks/bench_proposal_tails.py [--n 1000] [--repeats 1]``
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from bayesik.bayes import fit_posterior
from bayesik.bayes.settings import PARETO_K_MAX
from bayesik.models import MODEL_NAMES, model_by_name
from bayesik.simulate import DESIGNS, simulate


def designs():
    base = DESIGNS["code-2021"]
    return {
        "code-2021": base,
        "sigma 10 mm": dataclasses.replace(base, sigma_range_m=(0.01, 0.01)),
    }


def timed(call, repeats: int):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = call()
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--models", nargs="+", default=list(MODEL_NAMES))
    args = parser.parse_args()
    print(
        f"{'design':12s} {'model':9s} {'k med':>6s} {'k p90':>6s} {'k max':>6s} {'>0.5':>6s} "
        f"{'>' + str(PARETO_K_MAX):>6s} {'passed':>7s} {'passed&k':>9s} {'NUTS':>6s} "
        f"{'ms/pose':>8s}"
    )
    for label, design in designs().items():
        for name in args.models:
            _, obs = simulate(model_by_name(name), design, args.n, seed=5)
            fit_posterior(obs.subset(np.arange(8)), seed=1)  # compiles both programs
            first = fit_posterior(obs, seed=1, fallback=False)
            k = np.asarray(first.sample_stats["pareto_k"])
            passed = first.converged()
            whole, seconds = timed(lambda obs=obs: fit_posterior(obs, seed=1), args.repeats)
            nuts = np.asarray(whole.sample_stats["fallback"], dtype=bool)
            print(
                f"{label:12s} {name:9s} {np.median(k):6.3f} {np.quantile(k, 0.9):6.3f} "
                f"{k.max():6.3f} {np.mean(k > 0.5):6.3f} {np.mean(k > PARETO_K_MAX):6.3f} "
                f"{passed.mean():7.3f} {np.mean(passed & (k > PARETO_K_MAX)):9.3f} "
                f"{nuts.mean():6.3f} {seconds / args.n * 1e3:8.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
