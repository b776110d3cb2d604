"""Batched MCMC diagnostics: rank-normalised split R-hat, bulk and tail ESS.

The formulas are ArviZ's (Vehtari, Gelman, Simpson, Carpenter & Buerkner 2021,
as in ``arviz.rhat(method="rank")`` and ``arviz.ess(method="bulk"|"tail")``),
vectorised over every leading dimension: ArviZ loops in Python over poses and
parameters, which for a 1000-pose study costs minutes; these take a second.
``tests/test_diagnostics.py`` checks them against ArviZ.

Every function takes draws of shape ``(..., n_chains, n_draws)``.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import fft, special

# summary() works on blocks of this many rows (pose x parameter), so that
# every pass over a block stays in the CPU cache (~1 MB per array for 4
# chains x 600 draws), and hands the blocks to up to this many threads:
# NumPy and SciPy release the GIL in sorts, ufuncs, indexing and pocketfft.
# Neither changes a number (tested): every row is computed alone.
BLOCK_ROWS = 16
MAX_THREADS = 8
# summary() sums this many autocovariance lags directly before it falls back
# on the FFT for a series whose Geyer sequence runs longer (same numbers)
FIRST_LAGS = 12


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


def _autocovariance(draws: np.ndarray, workers: int = -1) -> np.ndarray:
    n = draws.shape[-1]
    centred = draws - draws.mean(axis=-1, keepdims=True)
    size = fft.next_fast_len(2 * n)
    spectrum = fft.rfft(centred, n=size, axis=-1, workers=workers)
    return _acov_from_spectrum(spectrum, n, size, workers)


def _acov_from_spectrum(spectrum: np.ndarray, n: int, size: int, workers: int) -> np.ndarray:
    power = spectrum.real**2 + spectrum.imag**2
    return fft.irfft(power, n=size, axis=-1, workers=workers)[..., :n] / n


def _ess(draws: np.ndarray) -> np.ndarray:
    """ESS with Geyer's initial monotone sequence, as ArviZ's ``_ess``."""
    draws = np.asarray(draws, dtype=float)
    return _ess_from_acov(draws, _autocovariance(draws))


def _ess_from_acov(draws: np.ndarray, acov: np.ndarray) -> np.ndarray:
    return _ess_and_cut(draws, acov)[0]


def _ess_and_cut(draws: np.ndarray, acov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ESS from the autocovariances of the first ``acov.shape[-1]`` lags, and where
    Geyer's sequence was cut within them.

    With every lag the ESS is ArviZ's. With fewer, it is the same number
    wherever the cut is found among them (the sequence after the cut is never
    used); elsewhere (``cut`` False) it needs more lags.
    """
    n_chain, n_draw = draws.shape[-2:]
    mean_var = acov[..., 0].mean(axis=-1) * n_draw / (n_draw - 1.0)
    var_plus = mean_var * (n_draw - 1.0) / n_draw
    if n_chain > 1:
        var_plus = var_plus + np.var(draws.mean(axis=-1), axis=-1, ddof=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = 1.0 - (mean_var[..., None] - acov.mean(axis=-2)) / var_plus[..., None]
    rho[..., 0] = 1.0
    n_pairs = min((n_draw - 2) // 2, acov.shape[-1] // 2)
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
    return np.where(np.isnan(rho).any(axis=-1), np.nan, ess), found


def _acov_first_lags(centred: np.ndarray, n_lags: int) -> np.ndarray:
    """Autocovariances at lags ``0 .. n_lags - 1`` of centred series, by direct sums
    (as the FFT gives them, to rounding; cheaper for a few lags)."""
    n = centred.shape[-1]
    acov = np.empty(centred.shape[:-1] + (n_lags,))
    for lag in range(n_lags):
        acov[..., lag] = np.einsum("...t,...t->...", centred[..., : n - lag], centred[..., lag:])
    return acov / n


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


@functools.lru_cache(maxsize=8)
def _z_of_rank_keys(n: int) -> np.ndarray:
    """``_z_from_ranks`` of every possible average rank among ``n`` values.

    A run of ties at sorted positions ``first..last`` (0-based) has average
    rank ``(first + last) / 2 + 1``; entry ``first + last`` of the table holds
    its z-score, computed from the same double as ``_sorted_with_ranks``
    gives, so the look-up equals calling ``special.ndtri`` on every draw.
    """
    ranks = 0.5 * np.arange(2 * n - 1) + 1.0
    table = special.ndtri((ranks - 0.375) / (n + 0.25))
    table.flags.writeable = False
    return table


def _argsort_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort each row of a 2-D block: flat indices into ``values.reshape(-1)``, sorted values."""
    n_row, n = values.shape
    flat_index = np.argsort(values, axis=-1)
    flat_index += np.arange(0, n_row * n, n)[:, None]
    return flat_index, np.take(values.reshape(-1), flat_index)


def _z_from_sorted(flat_index: np.ndarray, ordered: np.ndarray) -> np.ndarray:
    """``_z_from_ranks(_sorted_with_ranks(values)[1])`` from the sort of a 2-D block.

    The same ranks in fewer passes than ``_sorted_with_ranks``: the tie runs
    from the flattened block as there, the z-scores looked up by rank
    instead of one ``ndtri`` per draw, and one scatter back to the draws'
    places (no ``put_along_axis``).
    """
    n = ordered.shape[-1]
    starts = np.empty(ordered.shape, dtype=bool)
    starts[:, 0] = True
    np.not_equal(ordered[:, 1:], ordered[:, :-1], out=starts[:, 1:])
    flat_starts = starts.reshape(-1)
    run = np.cumsum(flat_starts)
    run -= 1
    first = np.flatnonzero(flat_starts)
    last = np.empty_like(first)
    last[:-1] = first[1:] - 1
    last[-1] = flat_starts.size - 1
    key = first + last  # both ends lie in one row: take off twice its offset
    key -= 2 * n * (first // n)
    z = np.empty(ordered.size)
    z[flat_index] = np.take(np.take(_z_of_rank_keys(n), key), run).reshape(ordered.shape)
    return z.reshape(ordered.shape)


def _argsort_folded(
    pooled: np.ndarray, flat_index: np.ndarray, ordered: np.ndarray, median: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``_argsort_rows(abs(pooled - median))`` from the sort of ``pooled`` (rows of even length).

    In sorted order the folded values fall to the median and rise after it:
    the first half reversed and the second half are two sorted runs (a
    rounded subtraction is monotone), which a stable sort merges in linear
    time. The sort found may order ties differently from ``_argsort_rows``,
    which changes no average rank; but NaNs are never ties there (each has
    its own rank, by its place), so rows holding one are sorted as
    ``_argsort_rows`` does.
    """
    n_row, n = ordered.shape
    half = n // 2
    folded = np.abs(ordered - median[:, None])
    runs = np.concatenate([folded[:, half - 1 :: -1], folded[:, half:]], axis=1)
    merged = np.argsort(runs, axis=-1, kind="stable")
    place = np.where(merged < half, half - 1 - merged, merged)  # back to sorted order
    place += np.arange(0, n_row * n, n)[:, None]
    folded_index = np.take(flat_index, place)
    folded_ordered = np.take(folded.reshape(-1), place)
    with_nan = np.isnan(folded_ordered[:, -1])  # NaNs sort last
    if with_nan.any():
        rows = np.flatnonzero(with_nan)
        index, folded_ordered[rows] = _argsort_rows(np.abs(pooled[rows] - median[rows, None]))
        folded_index[rows] = index + ((rows - np.arange(rows.size)) * n)[:, None]
    return folded_index, folded_ordered


def _summary_rows(draws: np.ndarray, prob: tuple[float, ...]):
    """``summary`` of a C-contiguous block of shape (rows, chains, draws)."""
    split = split_chains(draws)
    pooled = split.reshape(split.shape[0], -1)
    flat_index, ordered = _argsort_rows(pooled)
    z_bulk = _z_from_sorted(flat_index, ordered).reshape(split.shape)
    median = _quantile_sorted(ordered, 0.5)
    z_folded = _z_from_sorted(*_argsort_folded(pooled, flat_index, ordered, median))
    rhat_value = np.maximum(_rhat(z_bulk), _rhat(z_folded.reshape(split.shape)))
    # tail ESS uses the quantiles of the unsplit draws; the pooled values are
    # the same whether or not the chains are split when the draw count is even
    full = draws.reshape(draws.shape[0], -1)
    ordered_full = ordered if full.shape[-1] == pooled.shape[-1] else np.sort(full, axis=-1)
    # bulk ESS and every tail ESS in one pass, stacked
    stacked = np.empty((1 + len(prob),) + split.shape)
    stacked[0] = z_bulk
    for i, p in enumerate(prob, start=1):
        quantile = _quantile_sorted(ordered_full, p)
        stacked[i] = split_chains(draws <= quantile[:, None, None])
    # Geyer's sequence is cut within a few lags for these chains: sum those
    # lags directly, and only the series that need more go through the FFT
    centred = stacked - stacked.mean(axis=-1, keepdims=True)
    n_lags = min(FIRST_LAGS, centred.shape[-1])
    ess, cut = _ess_and_cut(stacked, _acov_first_lags(centred, n_lags))
    longer = np.nonzero(~cut)
    if n_lags < centred.shape[-1] and longer[0].size:
        ess[longer] = _ess_from_acov(stacked[longer], _autocovariance(centred[longer], workers=1))
    return rhat_value, ess[0], ess[1:].min(axis=0)


def _summary_rows_compiled(draws: np.ndarray, prob: tuple[float, ...], out: np.ndarray) -> None:
    """``_summary_rows`` into ``out`` (3, rows): NumPy's sort, then one compiled
    pass per row (:mod:`bayesik.bayes._summary_kernel`). A row holding a NaN
    gets NaN (as in ArviZ), one holding an infinity goes through ``_summary_rows``."""
    from bayesik.bayes import _summary_kernel

    n_row, n_chains, n_draws = draws.shape
    pooled = draws.reshape(n_row, -1)
    orders = np.argsort(pooled, axis=-1)
    finite = np.empty(n_row, dtype=bool)
    table = _z_of_rank_keys(pooled.shape[-1])
    _summary_kernel.summary_rows(
        pooled, orders, 2 * n_chains, np.asarray(prob, dtype=float), table, out, finite
    )
    if not finite.all():
        rows = np.flatnonzero(~finite & ~np.isnan(pooled).any(axis=-1))  # infinities
        if rows.size:
            for i, value in enumerate(_summary_rows(draws[rows], prob)):
                out[i, rows] = value


def _tail_probabilities(prob) -> tuple[float, ...]:
    """``prob`` as a tuple, checked: the tail ESS is the least ESS over these quantiles."""
    prob = tuple(float(p) for p in np.atleast_1d(prob))
    if not prob or not all(0 < p < 1 for p in prob):
        raise ValueError(f"prob must hold at least one probability in (0, 1), got {prob}")
    return prob


def _summary(
    draws: np.ndarray,
    prob: tuple[float, ...],
    block_rows: int,
    n_threads: int,
    compiled: bool | None = None,
):
    """``summary`` in blocks of ``block_rows`` rows, on ``n_threads`` threads.

    ``compiled``: use the compiled pass (default where it applies: an even
    number of draws per chain, at least 8), else the NumPy one.
    """
    prob = _tail_probabilities(prob)
    draws = np.asarray(draws, dtype=float)
    lead = draws.shape[:-2]
    n_rows = int(np.prod(lead, dtype=np.int64))
    out = np.empty((3, n_rows))
    block_rows = max(1, int(block_rows))
    # rows as one C-contiguous (rows, chains, draws) array: each block a view
    rows = np.ascontiguousarray(draws).reshape((n_rows,) + draws.shape[-2:])
    n_draws = draws.shape[-1]
    if compiled is None:
        compiled = n_draws % 2 == 0 and n_draws >= 8
    if compiled and (n_draws % 2 or n_draws < 8):
        raise ValueError("the compiled pass needs an even number of draws per chain, at least 8")

    def run_block(start: int) -> None:
        stop = min(start + block_rows, n_rows)
        if compiled:
            _summary_rows_compiled(rows[start:stop], tuple(prob), out[:, start:stop])
            return
        for i, value in enumerate(_summary_rows(rows[start:stop], tuple(prob))):
            out[i, start:stop] = value
        # a row holding a NaN has no diagnostics (as in ArviZ)
        out[:, start:stop][:, np.isnan(rows[start:stop]).any(axis=(-2, -1))] = np.nan

    starts = range(0, n_rows, block_rows)
    n_threads = max(1, min(int(n_threads), len(starts)))
    if n_threads == 1:
        for start in starts:
            run_block(start)
    else:
        with ThreadPoolExecutor(n_threads) as pool:
            for _ in pool.map(run_block, starts):  # re-raises a block's error
                pass
    return tuple(value.reshape(lead) for value in out)


def _default_threads() -> int:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_THREADS))


def summary(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)):
    """R-hat, bulk ESS and tail ESS at once, sharing the sorts they need.

    Equal to :func:`rhat`, :func:`ess_bulk` and :func:`ess_tail` (tested) to
    rounding, in one sort of the pooled draws per row (NumPy's) and then, where
    each chain has an even number of draws (at least 8), one compiled pass per
    row (:mod:`bayesik.bayes._summary_kernel`): the ranks and folded ranks,
    both R-hats and the three ESS, 3-4 times as fast as the NumPy pass
    it replaced (``benchmarks/bench_diagnostics.py``), which is kept for odd
    draw counts: one sort and a linear merge for the folded draws, the bulk
    z-scores shared by R-hat and ESS, the three ESS sharing a pass over their
    first lags (the FFT only for series that need more, see ``FIRST_LAGS``).
    Computed in cache-sized blocks of rows on a few threads (the compiled pass
    holds no GIL): the numbers do not depend on either (tested).

    A row (pose and quantity) holding a NaN gets NaN for all three, as in ArviZ.

    Returns
    -------
    rhat, ess_bulk, ess_tail : ndarray, each of shape ``draws.shape[:-2]``
    """
    return _summary(draws, prob, BLOCK_ROWS, _default_threads())


def ess_tail(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)) -> np.ndarray:
    """Tail effective sample size: the smaller ESS of the 5% and 95% quantile indicators."""
    prob = _tail_probabilities(prob)
    draws = np.asarray(draws, dtype=float)
    pooled = draws.reshape(draws.shape[:-2] + (-1,))
    result = None
    for p in prob:
        quantile = np.quantile(pooled, p, axis=-1)
        indicator = (draws <= quantile[..., None, None]).astype(float)
        ess = _ess(split_chains(indicator))
        result = ess if result is None else np.minimum(result, ess)
    return result
