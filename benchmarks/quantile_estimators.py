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

With ``--imh``, the same width error from a stationary independence chain
(4 chains x 500 draws, each started at a draw of the target, as the default
sampler's are near its mode) on a normal and a Student-t (8 dof) target, for
normal proposals of several scales and Student-t proposals: how a proposal's
tails alone move the interval, with no model in the way.

Run: ``python benchmarks/quantile_estimators.py [--draws 2000] [--replicates 20000] [--imh]``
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


IMH_CHAINS, IMH_DRAWS = 4, 500
PROPOSALS = (
    ("normal x0.8", stats.norm(scale=0.8)),
    ("normal x1.0", stats.norm()),
    ("normal x1.15", stats.norm(scale=1.15)),
    ("normal x1.3", stats.norm(scale=1.3)),
    ("t8", stats.t(8)),
    ("t4 x1.1", stats.t(4, scale=1.1)),
)


def imh_width_errors(target, proposal, n_replicates: int, rng) -> tuple:
    """Relative 95% width errors of ``n_replicates`` runs of :data:`IMH_CHAINS`
    stationary independence chains of :data:`IMH_DRAWS` draws (type 8, pooled),
    and the mean acceptance rate."""
    exact = target.ppf(0.975) - target.ppf(0.025)
    shape = (n_replicates, IMH_CHAINS)
    x = target.rvs(size=shape, random_state=rng)
    log_w = target.logpdf(x) - proposal.logpdf(x)
    draws = np.empty((*shape, IMH_DRAWS))
    accepted = 0
    for i in range(IMH_DRAWS):
        y = proposal.rvs(size=shape, random_state=rng)
        log_w_y = target.logpdf(y) - proposal.logpdf(y)
        accept = np.log(rng.uniform(size=shape)) < log_w_y - log_w
        x, log_w = np.where(accept, y, x), np.where(accept, log_w_y, log_w)
        accepted += accept.mean()
        draws[..., i] = x
    q = np.quantile(draws.reshape(n_replicates, -1), (0.025, 0.975), axis=1, method=METHODS[1])
    return (q[1] - q[0]) / exact - 1, accepted / IMH_DRAWS


def imh_table(n_replicates: int, rng) -> None:
    """Print :func:`imh_width_errors` for each target and proposal."""
    print(
        f"95% width error (%), stationary IMH {IMH_CHAINS} x {IMH_DRAWS}, type 8, "
        f"{n_replicates} replicates"
    )
    print(f"{'target':>8} {'proposal':>13} {'accept':>7} {'mean (SE)':>16} {'median':>8}")
    for name, target in (("normal", stats.norm()), ("t8", stats.t(8))):
        for label, proposal in PROPOSALS:
            errors, acceptance = imh_width_errors(target, proposal, n_replicates, rng)
            e = 100 * errors
            se = e.std() / np.sqrt(e.size)
            print(
                f"{name:>8} {label:>13} {acceptance:7.3f} "
                f"{e.mean():+8.3f} ({se:.3f}) {np.median(e):+8.3f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=2000, help="draws per replicate (4 x 500)")
    parser.add_argument("--replicates", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--imh", action="store_true", help="independence chains' widths too")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    if args.imh:
        imh_table(args.replicates // 5, rng)
        return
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
