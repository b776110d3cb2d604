"""Batched MCMC diagnostics: rank-normalised split R-hat, bulk and tail ESS.

The formulas are ArviZ's (Vehtari, Gelman, Simpson, Carpenter & Buerkner 2021,
as in ``arviz.rhat(method="rank")`` and ``arviz.ess(method="bulk"|"tail")``),
vectorised over every leading dimension: ArviZ loops in Python over poses and
parameters, which for a 1000-pose study costs minutes.

Two implementations, tested equal:

- :func:`rhat`, :func:`ess_bulk`, :func:`ess_tail`: the reference, plain NumPy
  and SciPy, a direct transcription of the formulas (tested against ArviZ);
- :func:`summary`: all three at once, NumPy's sort of each row and then one
  compiled pass per row (:mod:`bayesik.bayes._summary_kernel`), in
  cache-sized blocks of rows on a few threads (the pass holds no GIL). What
  it gains over the reference is measured in ``benchmarks/bench_diagnostics.py``.

Every function takes draws of shape ``(..., n_chains, n_draws)``. A row (pose
and quantity) holding a NaN gets NaN for all three, as in ArviZ.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import fft, special

BLOCK_ROWS = 16
"""summary() works on blocks of this many rows (pose x quantity), so that every
pass over a block stays in the CPU cache, and hands the blocks to up to
:data:`MAX_THREADS` threads. Neither changes a number (tested): every row is
computed alone."""

MAX_THREADS = 8


# ---------------------------------------------------------------------------
# The reference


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
    """Autocovariances at every lag along the last axis, by FFT (divided by n)."""
    n = draws.shape[-1]
    centred = draws - draws.mean(axis=-1, keepdims=True)
    size = fft.next_fast_len(2 * n)
    spectrum = fft.rfft(centred, n=size, axis=-1)
    power = spectrum.real**2 + spectrum.imag**2
    return fft.irfft(power, n=size, axis=-1)[..., :n] / n


def _ess(draws: np.ndarray) -> np.ndarray:
    """ESS with Geyer's initial monotone sequence, as ArviZ's ``_ess``."""
    draws = np.asarray(draws, dtype=float)
    acov = _autocovariance(draws)
    n_chain, n_draw = draws.shape[-2:]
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


def _tail_probabilities(prob) -> tuple[float, ...]:
    """``prob`` as a tuple, checked: the tail ESS is the least ESS over these quantiles."""
    prob = tuple(float(p) for p in np.atleast_1d(prob))
    if not prob or not all(0 < p < 1 for p in prob):
        raise ValueError(f"prob must hold at least one probability in (0, 1), got {prob}")
    return prob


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


def reference_summary(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)):
    """``rhat, ess_bulk, ess_tail`` by the reference functions, NaN for a row holding
    a NaN (as :func:`summary`)."""
    draws = np.asarray(draws, dtype=float)
    holds_nan = np.isnan(draws).any(axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        values = rhat(draws), ess_bulk(draws), ess_tail(draws, prob)
    return tuple(np.where(holds_nan, np.nan, value) for value in values)


# ---------------------------------------------------------------------------
# The compiled pass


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


def _summary_block(draws: np.ndarray, prob: tuple[float, ...], out: np.ndarray) -> None:
    """``summary`` of a block of rows (rows, chains, draws) into ``out`` (3, rows).

    NumPy's sort, then one compiled pass per row. A row holding a NaN gets NaN
    (as in ArviZ); one holding an infinity goes through the reference.
    """
    from bayesik.bayes import _summary_kernel

    n_row, n_chains, n_draws = draws.shape
    pooled = draws.reshape(n_row, -1)
    orders = np.argsort(pooled, axis=-1)
    finite = np.empty(n_row, dtype=bool)
    table = _z_of_rank_keys(pooled.shape[-1])
    _summary_kernel.summary_rows(
        pooled, orders, 2 * n_chains, np.asarray(prob, dtype=float), table, out, finite
    )
    rows = np.flatnonzero(~finite & ~np.isnan(pooled).any(axis=-1))  # infinities
    if rows.size:
        out[:, rows] = np.stack(reference_summary(draws[rows], prob))


def _summary(draws: np.ndarray, prob, block_rows: int, n_threads: int):
    """``summary`` in blocks of ``block_rows`` rows, on ``n_threads`` threads."""
    prob = _tail_probabilities(prob)
    draws = np.asarray(draws, dtype=float)
    lead = draws.shape[:-2]
    n_draws = draws.shape[-1]
    if n_draws < 8:
        # split, a chain's halves must give Geyer's sequence one pair of lags
        raise ValueError(f"R-hat and ESS need at least 8 draws per chain, got {n_draws}")
    if n_draws % 2:
        # the compiled pass splits chains into equal halves
        return tuple(np.asarray(value) for value in reference_summary(draws, prob))
    n_rows = int(np.prod(lead, dtype=np.int64))
    out = np.empty((3, n_rows))
    block_rows = max(1, int(block_rows))
    # rows as one C-contiguous (rows, chains, draws) array: each block a view
    rows = np.ascontiguousarray(draws).reshape((n_rows,) + draws.shape[-2:])

    def run_block(start: int) -> None:
        stop = min(start + block_rows, n_rows)
        _summary_block(rows[start:stop], prob, out[:, start:stop])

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


THREADS_VARIABLE = "BAYESIK_THREADS"
"""Caps the diagnostics' threads (``bayesik batch`` sets 1 in each worker process)."""


def usable_cores(limit: int) -> int:
    """The cores this process may use, at most ``limit`` and :data:`THREADS_VARIABLE`."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    cap = os.environ.get(THREADS_VARIABLE, "")
    if cap.strip().isdigit() and int(cap) > 0:
        cores = min(cores, int(cap))
    return max(1, min(cores, limit))


def _default_threads() -> int:
    return usable_cores(MAX_THREADS)


def summary(draws: np.ndarray, prob: tuple[float, float] = (0.05, 0.95)):
    """R-hat, bulk ESS and tail ESS at once, sharing the sort they need.

    Equal to :func:`rhat`, :func:`ess_bulk` and :func:`ess_tail` (tested) to
    rounding: one sort of the pooled draws per row (NumPy's), then one
    compiled pass per row (:mod:`bayesik.bayes._summary_kernel`), in blocks of
    rows on a few threads; neither changes a number (tested). Chains with an
    odd number of draws go through the reference functions; fewer than 8 draws
    per chain are refused.

    Returns
    -------
    rhat, ess_bulk, ess_tail : ndarray, each of shape ``draws.shape[:-2]``
    """
    return _summary(draws, prob, BLOCK_ROWS, _default_threads())
