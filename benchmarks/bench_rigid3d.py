"""3D cluster LS (bayesik.ls.rigid3d) on Serrien et al.'s design, against scipy per pose.

Serrien, Aliaj & Pataky's simulation: four markers at (+-s, 0, d), (0, +-s, d)
with s ~ U(75, 150) mm, d ~ U(100, 400) mm, a rotation about the origin by a
Haar-uniform rotation, N(0, sigma^2) noise on both frames, the noisy first
frame taken as the local positions. For each sigma, ``--n`` poses:

- the median per-pose time of our batched ``svd``, ``quaternion`` and
  ``nlls`` (Gauss-Newton to machine precision, about the origin) over
  ``--repeats`` runs, beside two baselines in the same run: scipy's
  ``Rotation.align_vectors`` called per pose, and ``scipy.optimize.least_squares``
  per pose on a rotation vector (a per-pose NLLS as pybik runs it), with
  their ratios to ours;
- the median angular error (deg) of each;
- what stopping Gauss-Newton at a 0.1 deg step (pybik's NLLS rule) from the
  identity costs: iterations saved and the extra error against the converged
  fit;
- B-IK (``fit_rigid3d_posterior``, vague prior, 4 chains, the default sampler
  with its fallback): the per-pose wall time of a second call (compiled
  programs loaded), the share of poses with bulk and tail ESS >= 1000 and
  R-hat <= 1.01 on every parameter, and the median error of the posterior
  mean rotation.

Run: ``python benchmarks/bench_rigid3d.py [--n 1000] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from bayesik.bayes.rigid3d import fit_rigid3d_posterior
from bayesik.kinematics import so3
from bayesik.ls import rigid3d
from bayesik.models import Rigid3DModel
from bayesik.observation import Rigid3DObservation


def serrien(n: int, sigma: float, seed: int):
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.075, 0.150, n)[:, None]
    d = rng.uniform(0.100, 0.400, n)[:, None]
    zero = np.zeros_like(s)
    local = np.stack(
        [np.concatenate([x, y, d], 1) for x, y in ((s, zero), (-s, zero), (zero, s), (zero, -s))],
        axis=1,
    )
    rotation = Rotation.random(n, random_state=rng).as_matrix()
    after = np.einsum("nij,nkj->nki", rotation, local)
    before = local + sigma * rng.standard_normal(local.shape)
    after = after + sigma * rng.standard_normal(after.shape)
    return before, after, rotation


def scipy_kabsch(before, after):
    return np.stack(
        [Rotation.align_vectors(a, b)[0].as_matrix() for a, b in zip(after, before, strict=True)]
    )


def scipy_nlls(before, after):
    def residual(w, b, a):
        return (a - Rotation.from_rotvec(w).apply(b)).ravel()

    found = [
        least_squares(residual, np.zeros(3), args=(b, a), method="lm", xtol=1e-15, ftol=1e-15).x
        for b, a in zip(before, after, strict=True)
    ]
    return Rotation.from_rotvec(np.array(found)).as_matrix()


def median_time(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def error_deg(found, rotation):
    return np.degrees(so3.angular_distance(found, rotation))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    origin = np.zeros(3)
    print(f"{args.n} poses per sigma, median of {args.repeats} runs; time per pose")
    for sigma in (0.0002, 0.001, 0.002):
        before, after, rotation = serrien(args.n, sigma, seed=int(sigma * 1e5))
        fits = {"svd": rigid3d.svd_fit, "quaternion": rigid3d.quaternion_fit}
        fits["nlls"] = rigid3d.gauss_newton_fit
        ours = {
            name: functools.partial(
                lambda f, b, a: f(b, a, about=origin).rotation, fit, before, after
            )
            for name, fit in fits.items()
        }
        baselines = {
            "scipy align_vectors": functools.partial(scipy_kabsch, before, after),
            "scipy least_squares": functools.partial(scipy_nlls, before, after),
        }
        print(f"\nsigma {sigma * 1e3:g} mm")
        timed = {}
        for name, function in {**ours, **baselines}.items():
            repeats = args.repeats if name in ours else max(1, args.repeats // 2)
            seconds, found = median_time(function, repeats)
            timed[name] = seconds
            print(
                f"  {name:20s} {seconds / args.n * 1e6:9.2f} us/pose   "
                f"median error {np.median(error_deg(found, rotation)):.4f} deg"
            )
        print(
            f"  scipy align_vectors / our svd {timed['scipy align_vectors'] / timed['svd']:.0f}x; "
            f"scipy least_squares / our nlls {timed['scipy least_squares'] / timed['nlls']:.0f}x"
        )
        # pybik's stopping rule: a 0.1 deg step, from the identity
        converged = rigid3d.gauss_newton_fit(before, after, about=origin, start_rotation=np.eye(3))
        tolerance = rigid3d.STEP_TOLERANCE
        try:
            rigid3d.STEP_TOLERANCE = np.radians(0.1)
            early = rigid3d.gauss_newton_fit(before, after, about=origin, start_rotation=np.eye(3))
        finally:
            rigid3d.STEP_TOLERANCE = tolerance
        extra = error_deg(early.rotation, converged.rotation)
        print(
            f"  GN from the identity: {np.median(converged.n_iter):.0f} iterations to machine "
            f"precision (max {converged.n_iter.max()}), {np.median(early.n_iter):.0f} to a "
            f"0.1 deg step; the early stop is off the optimum by median {np.median(extra):.2e} "
            f"deg, max {extra.max():.2e} deg"
        )
        obs = Rigid3DObservation(Rigid3DModel(4, about_m=origin), before, after)
        fit_rigid3d_posterior(obs, seed=1)  # compiles (or loads) the programs
        start = time.perf_counter()
        posterior = fit_rigid3d_posterior(obs, seed=1)
        seconds = time.perf_counter() - start
        rhat, bulk, tail = posterior.posterior.diagnostics
        good = np.all((rhat <= 1.01) & (bulk >= 1000) & (tail >= 1000), axis=1)
        stats = posterior.posterior.sample_stats
        print(
            f"  B-IK {seconds / args.n * 1e3:.3f} ms/pose ({seconds / timed['nlls']:.0f}x our "
            f"nlls); ESS >= 1000 and R-hat <= 1.01 in {good.mean():.1%} of poses "
            f"(min bulk {bulk.min():.0f}, tail {tail.min():.0f}, max R-hat {rhat.max():.4f}); "
            f"resampled {stats['extended'].sum()}, by NUTS {stats['fallback'].sum()}; median "
            f"error {np.median(error_deg(posterior.mean_rotation(), rotation)):.4f} deg"
        )


if __name__ == "__main__":
    main()
