"""``diagnostics.summary`` (compiled pass) against its NumPy pass and the implementation
the NumPy pass replaced, in one run.

Draws shaped like a study's (1000 poses, 6 parameters, 4 chains, 600 draws,
float64), made like independence-Metropolis chains: i.i.d. normal proposals,
60% of them rejected (the chain repeats its draw, so ranks have many ties),
handed over as ``Posterior`` does (``np.moveaxis`` of (poses, chains, draws,
parameters), not C-contiguous). Prints the median wall time of each over
``--repeats`` runs (alternating), their ratios to the compiled pass and the
largest relative difference of the results.

Run: ``python benchmarks/bench_diagnostics.py [--repeats 3] [--threads N] [--block-rows N]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import fft, special

from bayesik.bayes import diagnostics

# --- BASELINE: diagnostics.summary and its helpers as they were before the
# --- blocked version (git c7a8aac, src/bayesik/bayes/diagnostics.py), copied
# --- verbatim but for the ``baseline`` prefix on their names (and ruff's
# --- line wrapping). Not used by the package.


def baseline_split_chains(draws: np.ndarray) -> np.ndarray:
    """Halve each chain: (..., C, N) -> (..., 2C, N // 2), dropping a middle draw if N is odd."""
    half = draws.shape[-1] // 2
    return np.concatenate([draws[..., :half], draws[..., -half:]], axis=-2)


def _baseline_sorted_with_ranks(pooled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and average ranks (ties share their mean rank, 1-based) along the last axis.

    One argsort and a few linear passes: the same ranks as
    ``scipy.stats.rankdata(method="average")``, several times faster on
    many rows (and IMH chains repeat values, so ties are common).
    """
    order = np.argsort(pooled, axis=-1)  # ties get their mean rank: order among them is moot
    ordered = np.take_along_axis(pooled, order, axis=-1)
    n = pooled.shape[-1]
    # runs of equal values, every row starting a run; flattened so one pass
    # serves all rows
    starts = np.ones(pooled.shape, dtype=bool)
    starts[..., 1:] = ordered[..., 1:] != ordered[..., :-1]
    flat_starts = starts.reshape(-1)
    run = np.cumsum(flat_starts) - 1
    first = np.flatnonzero(flat_starts)
    last = np.append(first[1:], flat_starts.size) - 1
    mean_rank = 0.5 * (first + last) % n + 1.0  # both ends lie in one row
    ranks = np.empty(pooled.shape)
    np.put_along_axis(ranks, order, mean_rank[run].reshape(pooled.shape), axis=-1)
    return ordered, ranks


def _baseline_z_from_ranks(ranks: np.ndarray, shape) -> np.ndarray:
    return special.ndtri((ranks - 0.375) / (ranks.shape[-1] + 0.25)).reshape(shape)


def _baseline_rhat(draws: np.ndarray) -> np.ndarray:
    n = draws.shape[-1]
    between = n * np.var(draws.mean(axis=-1), axis=-1, ddof=1)
    within = np.mean(np.var(draws, axis=-1, ddof=1), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):  # chains that never moved: NaN or inf
        return np.sqrt((between / within + n - 1) / n)


def _baseline_autocovariance(draws: np.ndarray) -> np.ndarray:
    n = draws.shape[-1]
    centred = draws - draws.mean(axis=-1, keepdims=True)
    size = fft.next_fast_len(2 * n)
    spectrum = fft.rfft(centred, n=size, axis=-1, workers=-1)
    power = spectrum.real**2 + spectrum.imag**2
    return fft.irfft(power, n=size, axis=-1, workers=-1)[..., :n] / n


def _baseline_ess(draws: np.ndarray) -> np.ndarray:
    """ESS with Geyer's initial monotone sequence, as ArviZ's ``_ess``."""
    draws = np.asarray(draws, dtype=float)
    n_chain, n_draw = draws.shape[-2:]
    acov = _baseline_autocovariance(draws)
    mean_var = acov[..., 0].mean(axis=-1) * n_draw / (n_draw - 1.0)
    var_plus = mean_var * (n_draw - 1.0) / n_draw
    if n_chain > 1:
        var_plus = var_plus + np.var(draws.mean(axis=-1), axis=-1, ddof=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = 1.0 - (mean_var[..., None] - acov.mean(axis=-2)) / var_plus[..., None]
    rho[..., 0] = 1.0
    n_pairs = (n_draw - 2) // 2
    even, odd = rho[..., 0 : 2 * n_pairs : 2], rho[..., 1 : 2 * n_pairs : 2]
    pair = even + odd
    # Initial positive sequence: keep pairs until the first non-positive one
    # (pair 0 always counts), then add that pair's even lag if positive. When
    # every pair is positive the sequence is cut at the last pair, whose even
    # lag is added as it is (ArviZ's loop bound).
    negative = pair <= 0
    negative[..., 0] = False
    found = negative.any(axis=-1)
    stop = np.where(found, np.argmax(negative, axis=-1), n_pairs - 1)
    kept = np.arange(n_pairs) < stop[..., None]
    # ... made monotone: a running minimum of the pair sums
    monotone = np.minimum.accumulate(np.where(kept, pair, np.inf), axis=-1)
    total = np.where(kept, monotone, 0.0).sum(axis=-1)
    ending_even = np.take_along_axis(even, stop[..., None], axis=-1)[..., 0]
    extra = np.where(found, np.maximum(ending_even, 0.0), ending_even)
    tau = -1.0 + 2.0 * total + extra
    nominal = n_chain * n_draw
    tau = np.maximum(tau, 1.0 / np.log10(nominal))
    ess = nominal / tau
    spread = draws.max(axis=(-2, -1)) - draws.min(axis=(-2, -1))
    ess = np.where(spread < np.finfo(float).resolution, nominal, ess)
    return np.where(np.isnan(rho).any(axis=-1), np.nan, ess)


def _baseline_quantile_sorted(ordered: np.ndarray, prob: float) -> np.ndarray:
    """``np.quantile(..., method="linear")`` from values sorted along the last axis."""
    position = (ordered.shape[-1] - 1) * prob
    below = int(np.floor(position))
    above = min(below + 1, ordered.shape[-1] - 1)
    fraction = position - below
    return ordered[..., below] + fraction * (ordered[..., above] - ordered[..., below])


def baseline_summary(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)):
    """R-hat, bulk ESS and tail ESS at once, sharing the sorts they need.

    Equal to ``rhat``, ``ess_bulk`` and ``ess_tail`` (tested), in
    two sorts of the pooled draws instead of five.

    Returns
    -------
    rhat, ess_bulk, ess_tail : ndarray, each of shape ``draws.shape[:-2]``
    """
    draws = np.asarray(draws, dtype=float)
    split = baseline_split_chains(draws)
    pooled = split.reshape(split.shape[:-2] + (-1,))
    ordered, ranks = _baseline_sorted_with_ranks(pooled)
    z_bulk = _baseline_z_from_ranks(ranks, split.shape)
    median = _baseline_quantile_sorted(ordered, 0.5)
    _, folded_ranks = _baseline_sorted_with_ranks(np.abs(pooled - median[..., None]))
    rhat_value = np.maximum(
        _baseline_rhat(z_bulk), _baseline_rhat(_baseline_z_from_ranks(folded_ranks, split.shape))
    )
    bulk = _baseline_ess(z_bulk)
    # tail ESS uses the quantiles of the unsplit draws; the pooled values are
    # the same whether or not the chains are split when the draw count is even
    full = draws.reshape(draws.shape[:-2] + (-1,))
    ordered_full = ordered if full.shape[-1] == pooled.shape[-1] else np.sort(full, axis=-1)
    tail = None
    for p in prob:
        quantile = _baseline_quantile_sorted(ordered_full, p)
        indicator = (draws <= quantile[..., None, None]).astype(float)
        ess = _baseline_ess(baseline_split_chains(indicator))
        tail = ess if tail is None else np.minimum(tail, ess)
    return rhat_value, bulk, tail


# --- end of BASELINE


def imh_draws(n_pose=1000, n_param=6, n_chain=4, n_draw=600, accept=0.4, seed=0):
    """IMH-like chains: i.i.d. proposals, each rejected one repeats the previous draw."""
    rng = np.random.default_rng(seed)
    proposal = rng.standard_normal((n_pose, n_chain, n_draw, n_param))
    accepted = rng.random((n_pose, n_chain, n_draw, 1)) < accept
    accepted[:, :, 0] = True
    source = np.where(accepted, np.arange(n_draw)[None, None, :, None], 0)
    source = np.maximum.accumulate(source, axis=2)
    draws = np.take_along_axis(proposal, np.broadcast_to(source, proposal.shape), axis=2)
    return np.moveaxis(draws, -1, 1)  # (poses, params, chains, draws), as Posterior passes


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="default: as summary()")
    parser.add_argument("--block-rows", type=int, default=diagnostics.BLOCK_ROWS)
    parser.add_argument("--poses", type=int, default=1000)
    args = parser.parse_args(argv)
    threads = diagnostics._default_threads() if args.threads is None else args.threads
    draws = imh_draws(n_pose=args.poses)
    print(f"draws {draws.shape} float64, block_rows {args.block_rows}, threads {threads}")

    def compiled():
        return diagnostics._summary(draws, (0.05, 0.95), args.block_rows, threads, compiled=True)

    def numpy_pass():
        return diagnostics._summary(draws, (0.05, 0.95), args.block_rows, threads, compiled=False)

    def old():
        return baseline_summary(draws)

    compiled()  # compiles the kernel or loads it from Numba's cache, untimed
    runs = {"old": old, "numpy": numpy_pass, "compiled": compiled}
    times = {name: [] for name in runs}
    results = {}
    for _ in range(args.repeats):
        for name, fn in runs.items():  # alternating, so drifts hit all alike
            start = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - start)
    for name in runs:
        values = ", ".join(f"{t:.3f}" for t in times[name])
        print(f"{name}: median {np.median(times[name]):.3f} s  ({values})")
    for name in ("old", "numpy"):
        ratio = np.median(times[name]) / np.median(times["compiled"])
        print(f"ratio {name}/compiled: {ratio:.2f}x")
    for name in ("old", "numpy"):
        with np.errstate(invalid="ignore", divide="ignore"):
            worst = max(
                float(np.nanmax(np.abs(a / b - 1.0), initial=0.0))
                for a, b in zip(results[name], results["compiled"], strict=True)
            )
        same = all(
            np.array_equal(a, b, equal_nan=True)
            for a, b in zip(results[name], results["compiled"], strict=True)
        )
        print(f"{name} vs compiled: bit-identical {same}, largest relative difference {worst:.1e}")


if __name__ == "__main__":
    main()
