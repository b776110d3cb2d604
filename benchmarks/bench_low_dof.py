"""Frames with missing markers: what B-IK's resamplings cost (issue 15, B).

For each model, ``--n`` simulated frames (code-2021 design) fitted as ``bayesik
fit`` fits a recording (multi-start LS, then one ``fit_posterior`` call over the
identifiable frames, with its fallback): with every marker, with ~20% of the
frames missing one marker, and with ~10% missing two. A 4-marker body (chain1,
the rotation) missing two markers keeps one residual degree of freedom.

Printed per case: the residual dof of the frames, how many failed the first
pass (and were drawn again by the longer IMH chain), how many by NUTS, how many
still fail,
and the wall time of the call split into compiling (each resampler builds its
own program: NUTS's lowering alone takes seconds, even with a warm persistent
cache) and sampling. Each case starts with no compiled program in memory, as a new
``bayesik fit`` process does: with a fresh ``BAYESIK_JAX_CACHE`` folder the
first case to need a program compiles it cold, later ones load it from the
persistent cache (lowering is paid again); run it a second time with the same
folder for warm numbers throughout.

Run: ``BAYESIK_JAX_CACHE=$(mktemp -d) python benchmarks/bench_low_dof.py [--n 151]``
(again with the same folder for warm).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesik import ls
from bayesik.bayes import fallback, fit, program
from bayesik.models import model_by_name
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.simulate import simulate

VARIANTS = {"all markers": (0.0, 0), "20% miss 1": (0.2, 1), "10% miss 2": (0.1, 2)}


def with_missing(obs, share: float, k: int, seed: int):
    rng = np.random.default_rng(seed)
    rotation = isinstance(obs, RotationObservation)
    markers = np.array(obs.markers_after_m if rotation else obs.markers_m)
    frames = rng.choice(obs.n_poses, int(share * obs.n_poses), replace=False)
    for f in frames:
        markers[f, rng.choice(markers.shape[1], k, replace=False)] = np.nan
    if rotation:
        return RotationObservation(obs.model, obs.markers_before_m, markers)
    return ChainObservation(obs.model, markers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=151)
    parser.add_argument("--models", nargs="+", default=["chain1", "rotation", "chain2"])
    args = parser.parse_args()
    steps = []

    def traced(run_sampler):
        def run(spec, rows, *a, **k):
            out = run_sampler(spec, rows, *a, **k)
            steps.append((spec.sampler, rows.n_poses, out[3], out[2]))
            return out

        return run

    fit.run_sampler = traced(fit.run_sampler)
    fallback.run_sampler = traced(fallback.run_sampler)
    print(
        f"{'model':9s} {'frames':12s} {'dof':>8s} {'ext':>4s} {'nuts':>4s} "
        f"{'left':>4s} {'wall s':>7s}  compile s / sample s per step"
    )
    for name in args.models:
        _, clean = simulate(model_by_name(name), "code-2021", args.n, seed=1)
        for variant, (share, k) in VARIANTS.items():
            obs = with_missing(clean, share, k, seed=2)
            fitted = ls.fit_multistart(obs)
            dof_all = fitted.n_coords - obs.model.n_params
            keep = np.flatnonzero(~ls.is_singular(fitted.jtj) & (dof_all > 0))
            result = fitted.result
            centre = ls.LSResult(
                result.method, result.q[keep], result.param_names, result.rss[keep],
                result.sigma_hat_m[keep], result.cov[keep], result.converged[keep],
                result.n_iter[keep], result.duration_s,
            )  # fmt: skip
            sub = obs.subset(keep)
            program.clear_compiled()  # as a new `bayesik fit` process: none in memory
            steps.clear()
            start = time.perf_counter()
            post = fit.fit_posterior(sub, seed=0, pose_ids=keep, centre=centre)
            wall = time.perf_counter() - start
            dof = sorted({int(d) for d in fitted.n_coords[keep] - obs.model.n_params})
            stats = post.sample_stats
            split = ", ".join(f"{s} {c:.1f}/{t:.1f}" for s, _, c, t in steps)
            print(
                f"{name:9s} {variant:12s} {str(dof):>8s} "
                f"{int(stats['extended'].sum()):4d} {int(stats['fallback'].sum()):4d} "
                f"{int((~post.converged()).sum()):4d} {wall:7.2f}  {split}",
                flush=True,
            )


if __name__ == "__main__":
    main()
