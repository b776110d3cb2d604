"""Batched MCMC diagnostics: rank-normalised split R-hat, bulk and tail ESS.

The formulas are ArviZ's (Vehtari, Gelman, Simpson, Carpenter & Buerkner 2021,
as in ``arviz.rhat(method="rank")`` and ``arviz.ess(method="bulk"|"tail")``),
vectorised over every leading dimension: ArviZ loops in Python over poses and
parameters, which for a 1000-pose study costs minutes; these take a second.
``tests/test_diagnostics.py`` checks them against ArviZ.

Every function takes draws of shape ``(..., n_chains, n_draws)``.
"""

from __future__ import annotations

import numpy as np
from scipy import fft, special


def split_chains(draws: np.ndarray) -> np.ndarray:
    """Halve each chain: (..., C, N) -> (..., 2C, N // 2), dropping a middle draw if N is odd."""
    half = draws.shape[-1] // 2
    return np.concatenate([draws[..., :half], draws[..., -half:]], axis=-2)


def _sorted_with_ranks(pooled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _z_from_ranks(ranks: np.ndarray, shape) -> np.ndarray:
    return special.ndtri((ranks - 0.375) / (ranks.shape[-1] + 0.25)).reshape(shape)


def z_scale(draws: np.ndarray) -> np.ndarray:
    """Rank-normalise over the pooled chains: ``Phi^-1((rank - 3/8) / (S + 1/4))``."""
    shape = draws.shape
    _, ranks = _sorted_with_ranks(draws.reshape(shape[:-2] + (-1,)))
    return _z_from_ranks(ranks, shape)


def _rhat(draws: np.ndarray) -> np.ndarray:
    n = draws.shape[-1]
    between = n * np.var(draws.mean(axis=-1), axis=-1, ddof=1)
    within = np.mean(np.var(draws, axis=-1, ddof=1), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):  # chains that never moved: NaN or inf
        return np.sqrt((between / within + n - 1) / n)


def rhat(draws: np.ndarray) -> np.ndarray:
    """Rank-normalised split R-hat, the larger of its bulk and folded (tail) versions."""
    split = split_chains(np.asarray(draws, dtype=float))
    bulk = _rhat(z_scale(split))
    median = np.median(split.reshape(split.shape[:-2] + (-1,)), axis=-1)
    folded = np.abs(split - median[..., None, None])
    return np.maximum(bulk, _rhat(z_scale(folded)))


def _autocovariance(draws: np.ndarray) -> np.ndarray:
    n = draws.shape[-1]
    centred = draws - draws.mean(axis=-1, keepdims=True)
    size = fft.next_fast_len(2 * n)
    spectrum = fft.rfft(centred, n=size, axis=-1, workers=-1)
    power = spectrum.real**2 + spectrum.imag**2
    return fft.irfft(power, n=size, axis=-1, workers=-1)[..., :n] / n


def _ess(draws: np.ndarray) -> np.ndarray:
    """ESS with Geyer's initial monotone sequence, as ArviZ's ``_ess``."""
    draws = np.asarray(draws, dtype=float)
    n_chain, n_draw = draws.shape[-2:]
    acov = _autocovariance(draws)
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


def ess_bulk(draws: np.ndarray) -> np.ndarray:
    """Bulk effective sample size: ESS of the rank-normalised split chains."""
    return _ess(z_scale(split_chains(np.asarray(draws, dtype=float))))


def _quantile_sorted(ordered: np.ndarray, prob: float) -> np.ndarray:
    """``np.quantile(..., method="linear")`` from values sorted along the last axis."""
    position = (ordered.shape[-1] - 1) * prob
    below = int(np.floor(position))
    above = min(below + 1, ordered.shape[-1] - 1)
    fraction = position - below
    return ordered[..., below] + fraction * (ordered[..., above] - ordered[..., below])


def summary(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)):
    """R-hat, bulk ESS and tail ESS at once, sharing the sorts they need.

    Equal to :func:`rhat`, :func:`ess_bulk` and :func:`ess_tail` (tested), in
    two sorts of the pooled draws instead of five.

    Returns
    -------
    rhat, ess_bulk, ess_tail : ndarray, each of shape ``draws.shape[:-2]``
    """
    draws = np.asarray(draws, dtype=float)
    split = split_chains(draws)
    pooled = split.reshape(split.shape[:-2] + (-1,))
    ordered, ranks = _sorted_with_ranks(pooled)
    z_bulk = _z_from_ranks(ranks, split.shape)
    median = _quantile_sorted(ordered, 0.5)
    _, folded_ranks = _sorted_with_ranks(np.abs(pooled - median[..., None]))
    rhat_value = np.maximum(_rhat(z_bulk), _rhat(_z_from_ranks(folded_ranks, split.shape)))
    bulk = _ess(z_bulk)
    # tail ESS uses the quantiles of the unsplit draws; the pooled values are
    # the same whether or not the chains are split when the draw count is even
    full = draws.reshape(draws.shape[:-2] + (-1,))
    ordered_full = ordered if full.shape[-1] == pooled.shape[-1] else np.sort(full, axis=-1)
    tail = None
    for p in prob:
        quantile = _quantile_sorted(ordered_full, p)
        indicator = (draws <= quantile[..., None, None]).astype(float)
        ess = _ess(split_chains(indicator))
        tail = ess if tail is None else np.minimum(tail, ess)
    return rhat_value, bulk, tail


def ess_tail(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)) -> np.ndarray:
    """Tail effective sample size: the smaller ESS of the 5% and 95% quantile indicators."""
    draws = np.asarray(draws, dtype=float)
    pooled = draws.reshape(draws.shape[:-2] + (-1,))
    result = None
    for p in prob:
        quantile = np.quantile(pooled, p, axis=-1)
        indicator = (draws <= quantile[..., None, None]).astype(float)
        ess = _ess(split_chains(indicator))
        result = ess if result is None else np.minimum(result, ess)
    return result
