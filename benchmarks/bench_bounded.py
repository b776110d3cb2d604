"""The default sampler where a bounded uniform prior cuts the posterior (issue 15, A).

Cases (``--n`` poses each, seeded):

- ``knee-over``: the paper's 2-link chain (``examples/chain2.toml``), the knee
  hyperextended, true phi2 in [0.2, 3] deg, sigma in [0.5, 2] mm, under
  ``Custom({"phi2": Uniform(-140 deg, 0 deg)})``: the LS knee angle mostly
  beyond the bound;
- ``knee-far``: the same with phi2 in [3, 8] deg (the LS 3-10 sd beyond);
- ``knee-inside``: phi2 in [-3, -0.2] deg (the LS inside, near the bound);
- ``knee-flexed``: phi2 in [-143, -138] deg against the lower bound;
- ``rotation-cor``, ``rotation-translation``: the paper's plate turned by 20-22
  deg about (0.05, -0.02) m, sigma 1 mm, ``dphi`` uniform on [0, 20] deg, the
  prior on the CoR or on the translation.

Printed per case: the share of poses converged (R-hat <= 1.01, bulk and tail
ESS >= 400) after the first pass (no fallback) and after the fallback, how many
poses each resampler drew, the median acceptance, and wall times (the first
call of each program shape excluded: it compiles). Then a check that the
posterior is right: a 1-link chain with phi1 beyond a bound of its prior, the
posterior CDF at the quadrature's 5, 25, 50, 75 and 95% quantiles of phi1 and
sigma, in Monte Carlo standard errors ``sqrt(q (1 - q) / ESS)`` (the largest of
``--n`` poses).

Run: ``python benchmarks/bench_bounded.py [--n 64] [--seed 0]``
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np
from scipy import special

from bayesik import ls
from bayesik.bayes import Custom, Uniform, fit_posterior
from bayesik.io import read_model
from bayesik.kinematics import chain_markers, rotate_about
from bayesik.models import RotationModel, paper_chain
from bayesik.observation import ChainObservation, RotationObservation

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
KNEE = {"phi2": Uniform(np.radians(-140), np.radians(0))}
KNEE_CASES = {
    "knee-over": (0.2, 3.0),
    "knee-far": (3.0, 8.0),
    "knee-inside": (-3.0, -0.2),
    "knee-flexed": (-143.0, -138.0),
}


def knee(n: int, phi2_deg: tuple[float, float], seed: int) -> ChainObservation:
    model = read_model(EXAMPLES / "chain2.toml").model
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-0.02, 0.02, n),
            0.9 + rng.uniform(-0.01, 0.01, n),
            np.radians(rng.uniform(-100, -80, n)),
            np.radians(rng.uniform(*phi2_deg, n)),
        ]
    )
    sigma = rng.uniform(0.5e-3, 2e-3, n)
    markers = chain_markers(q, model) + sigma[:, None, None] * rng.standard_normal((n, 8, 2))
    return ChainObservation(model, markers)


def turn(n: int, seed: int) -> RotationObservation:
    model = RotationModel()
    rng = np.random.default_rng(seed)
    before = np.broadcast_to(rotate_about(model.plate_m, np.zeros(2), np.radians(30.0)), (n, 4, 2))
    after = rotate_about(before, np.array([[0.05, -0.02]]), np.radians(rng.uniform(20, 22, n)))
    noisy = [x + 1e-3 * rng.standard_normal(x.shape) for x in (before, after)]
    return RotationObservation(model, *noisy)


def run_case(name: str, obs, prior, **options) -> None:
    fit_posterior(obs, prior=prior, seed=1, fallback=False, **options)  # compile
    start = time.perf_counter()
    first = fit_posterior(obs, prior=prior, seed=0, fallback=False, **options)
    first_s = time.perf_counter() - start
    fit_posterior(obs, prior=prior, seed=1, **options)  # compile the resamplers
    start = time.perf_counter()
    full = fit_posterior(obs, prior=prior, seed=0, **options)
    full_s = time.perf_counter() - start
    stats = full.sample_stats
    print(
        f"{name:22s} {first.converged().mean():9.2f} {full.converged().mean():9.2f} "
        f"{int(stats['extended'].sum()):8d} {int(stats['fallback'].sum()):5d} "
        f"{np.median(first.sample_stats['acceptance_rate']):6.3f} {first_s:8.2f} {full_s:8.2f}",
        flush=True,
    )


def one_link_quadrature(obs: ChainObservation, low: float, high: float, sigma_hat: float):
    """The marginal CDFs of phi1 and sigma, on grids, for a 1-link chain under a flat
    prior on r, phi1 uniform on [low, high] and sigma log-uniform on [0.1, 10] sigma-hat.

    Given the angle the markers are linear in r: integrating r leaves
    ``sigma^-(n - 2) exp(-RSS(phi) / 2 sigma^2)`` with RSS(phi) the residual of the
    best r, integrated over log sigma by the incomplete gamma function.
    """
    local, y = obs.model.plates_m[0], obs.markers_m[0]
    n = y.size
    phi = np.linspace(low, high, 20001)
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    lc, yc = local - local.mean(0), y - y.mean(0)
    rotated = np.stack([c * lc[:, 0] - s * lc[:, 1], s * lc[:, 0] + c * lc[:, 1]], axis=-1)
    rss = np.sum((yc[None] - rotated) ** 2, axis=(-2, -1))
    m = (n - 2) / 2
    lo, hi = np.log(0.1 * sigma_hat), np.log(10 * sigma_hat)
    upper = special.gammainc(m, rss * np.exp(-2 * lo) / 2)
    mass = upper - special.gammainc(m, rss * np.exp(-2 * hi) / 2)
    log_p = -m * np.log(rss) + np.log(np.maximum(mass, 1e-300))
    p = np.exp(log_p - log_p.max())
    log_sigma = np.linspace(lo, hi, 4001)
    coarse = rss[::10]
    log_w = -(n - 2) * log_sigma[:, None] - 0.5 * coarse[None] * np.exp(-2 * log_sigma[:, None])
    p_sigma = np.exp(special.logsumexp(log_w, axis=1) - special.logsumexp(log_w))
    return (phi, np.cumsum(p) / p.sum()), (np.exp(log_sigma), np.cumsum(p_sigma) / p_sigma.sum())


def quadrature_check(n: int, seed: int) -> None:
    model = paper_chain(1)
    rng = np.random.default_rng(seed)
    bound = np.radians(-90.0)
    prior = Custom({"phi1": Uniform(np.radians(-120.0), bound)})
    worst = 0.0
    levels = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    for i in range(n):
        q = np.array([[0.0, 0.0, bound + np.radians(rng.uniform(0.2, 3.0))]])
        noise = 1e-3 * rng.standard_normal((1, 4, 2))
        obs = ChainObservation(model, chain_markers(q, model) + noise)
        post = fit_posterior(obs, prior=prior, seed=i)
        sigma_hat = ls.estimate("ls", obs).sigma_hat_m[0]
        (phi, cdf_phi), (sigma, cdf_sigma) = one_link_quadrature(
            obs, np.radians(-120.0), bound, sigma_hat
        )
        for draws, (x, cdf), column in (
            (post.draws[0, ..., 2].ravel(), (phi, cdf_phi), 2),
            (post.sigma_draws[0].ravel(), (sigma, cdf_sigma), 3),
        ):
            quantiles = np.interp(levels, cdf, x)
            found = np.array([np.mean(draws <= x_q) for x_q in quantiles])
            ess = min(post.ess_bulk[0, column], post.ess_tail[0, column])
            se = np.sqrt(levels * (1 - levels) / ess)
            worst = max(worst, np.max(np.abs(found - levels) / se))
    print(f"1-link quadrature, {n} poses: largest |CDF error| {worst:.2f} Monte Carlo se")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'case':22s} {'conv-1st':>9s} {'conv-all':>9s} {'extended':>8s} {'nuts':>5s} "
          f"{'acc':>6s} {'1st s':>8s} {'all s':>8s}")  # fmt: skip
    for name, phi2 in KNEE_CASES.items():
        run_case(name, knee(args.n, phi2, args.seed), Custom(KNEE))
    dphi = Custom({"dphi": Uniform(0.0, np.radians(20.0))})
    obs = turn(args.n, args.seed)
    run_case("rotation-cor", obs, dphi)
    run_case("rotation-translation", obs, dphi, rotation_parameters="translation")
    quadrature_check(min(args.n, 16), args.seed)


if __name__ == "__main__":
    main()
