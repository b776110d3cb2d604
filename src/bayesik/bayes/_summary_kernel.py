"""The per-row work of :func:`bayesik.bayes.diagnostics.summary` in one compiled pass.

Given each row's sort order (NumPy's argsort, the fastest sort at hand), one
Numba loop per row does what the NumPy version does in some thirty array
passes: the tie-averaged ranks and their z-scores, the folded ranks by a
linear merge, split R-hat of both, the tail quantiles' indicators and the
three ESS with Geyer's initial monotone sequence, its lags summed as needed.
It holds no GIL, so blocks of rows run on several threads at once.

The chains are split as contiguous halves of each chain, pooled in the order
``chain 0 first half, chain 0 second half, chain 1 first half, ...`` (a
reshape of the row); R-hat and ESS do not depend on the order of the split
chains, so the numbers are those of the NumPy version to rounding (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# NumPy's float semantics (x / 0 is inf or NaN, as in the NumPy version);
# sums may be reassociated (vectorised), which changes only their rounding
_jit = njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc"})


@_jit
def _centre(z, n_split, half, means, centred):
    """Each split chain's mean into ``means``, and its draws less that mean into
    ``centred`` (series of ``n_split * half`` draws, chains contiguous)."""
    for s in range(n_split):
        m = 0.0
        for i in range(s * half, (s + 1) * half):
            m += z[i]
        m /= half
        means[s] = m
        for i in range(s * half, (s + 1) * half):
            centred[i] = z[i] - m


@_jit
def _variance(values):
    """Sample variance (ddof 1)."""
    mean = 0.0
    for v in values:
        mean += v
    mean /= len(values)
    total = 0.0
    for v in values:
        total += (v - mean) ** 2
    return total / (len(values) - 1)


@_jit
def _rhat(z, n_split, half, means, centred):
    """Split R-hat of series z (``means`` and ``centred`` are scratch)."""
    _centre(z, n_split, half, means, centred)
    within = 0.0
    for s in range(n_split):
        v = 0.0
        for i in range(s * half, (s + 1) * half):
            v += centred[i] ** 2
        within += v / (half - 1)
    within /= n_split
    between = half * _variance(means)
    if within == 0.0:
        return np.nan if between == 0.0 else np.inf
    return math.sqrt((between / within + half - 1) / half)


@_jit
def _acov_block(centred, n_split, half, first, acov):
    """Autocovariances at lags ``first .. first + 3`` (those below ``half``),
    averaged over the split chains, into ``acov``: four lags per pass."""
    a0 = a1 = a2 = a3 = 0.0
    bulk = max(half - first - 3, 0)  # where all four lags are in the chain
    for s in range(n_split):
        base = s * half
        b0 = b1 = b2 = b3 = 0.0
        for i in range(bulk):
            x = centred[base + i]
            j = base + i + first
            b0 += x * centred[j]
            b1 += x * centred[j + 1]
            b2 += x * centred[j + 2]
            b3 += x * centred[j + 3]
        for i in range(bulk, half - first):
            x = centred[base + i]
            j = base + i + first
            b0 += x * centred[j]
            if i + first + 1 < half:
                b1 += x * centred[j + 1]
            if i + first + 2 < half:
                b2 += x * centred[j + 2]
            if i + first + 3 < half:
                b3 += x * centred[j + 3]
        a0 += b0 / half
        a1 += b1 / half
        a2 += b2 / half
        a3 += b3 / half
    for k, value in enumerate((a0, a1, a2, a3)):
        if first + k < half:
            acov[first + k] = value / n_split


@_jit
def _ess(z, centred, means, acov, n_split, half):
    """Geyer's initial monotone sequence ESS of series z, as ``diagnostics._ess``."""
    nominal = n_split * half
    lo, hi = z[0], z[0]
    for i in range(nominal):
        lo = min(lo, z[i])
        hi = max(hi, z[i])
    _centre(z, n_split, half, means, centred)
    _acov_block(centred, n_split, half, 0, acov)
    filled = 4  # lags in acov so far
    mean_var = acov[0] * half / (half - 1.0)
    var_plus = mean_var * (half - 1.0) / half
    if n_split > 1:
        var_plus += _variance(means)
    # Geyer's initial positive sequence, pairs of lags computed as needed: keep
    # pairs (made monotone by a running minimum) up to the first non-positive
    # one, then add that pair's even lag if positive; when none is, the last
    # pair's even lag is added as it is (ArviZ's loop bound)
    n_pairs = (half - 2) // 2
    total = 0.0
    running = np.inf
    found = False
    ending_even = 0.0
    for k in range(n_pairs):
        while filled <= 2 * k + 1:
            _acov_block(centred, n_split, half, filled, acov)
            filled += 4
        even = 1.0 if k == 0 else 1.0 - (mean_var - acov[2 * k]) / var_plus
        odd = 1.0 - (mean_var - acov[2 * k + 1]) / var_plus
        if math.isnan(even) or math.isnan(odd):
            return np.nan
        pair = even + odd
        if k > 0 and pair <= 0:
            found, ending_even = True, even
            break
        if k == n_pairs - 1:
            ending_even = even
            break
        running = min(running, pair)
        total += running
    extra = max(ending_even, 0.0) if found else ending_even
    tau = -1.0 + 2.0 * total + extra
    tau = max(tau, 1.0 / math.log10(nominal))
    if hi - lo < np.finfo(np.float64).resolution:
        return float(nominal)
    return nominal / tau


@_jit
def _z_by_rank(ordered, order, table, first, out):
    """``out[order[k]]`` = the z-score of the average rank of ``ordered[k]``
    (values in sorted order; ties share their mean rank).

    Branch-free: each position's first and last tie, by a forward and a
    backward running select, then the look-up of their sum in ``table``.
    """
    n = len(order)
    first[0] = 0
    for k in range(1, n):
        first[k] = first[k - 1] if ordered[k] == ordered[k - 1] else k
    last = n - 1
    out[order[n - 1]] = table[first[n - 1] + last]
    for k in range(n - 2, -1, -1):
        last = last if ordered[k] == ordered[k + 1] else k
        out[order[k]] = table[first[k] + last]


@_jit
def _quantile(ordered, prob):
    """``np.quantile(method="linear")`` of values in sorted order."""
    position = (len(ordered) - 1) * prob
    below = int(math.floor(position))
    above = min(below + 1, len(ordered) - 1)
    low = ordered[below]
    return low + (position - below) * (ordered[above] - low)


@_jit
def summary_rows(pooled, orders, n_split, probs, table, out, finite):
    """Rows ``pooled`` (rows, n), each its chains' draws end to end, sorted by
    ``orders``; ``n_split`` split chains of ``n // n_split`` draws each.

    Fills ``out`` (3, rows) with R-hat, bulk ESS and the smallest tail ESS
    of ``probs``, and ``finite`` (rows,): False for a row holding a NaN or an
    infinity, left for the caller to compute.
    """
    n_rows, n = pooled.shape
    half = n // n_split
    z_bulk = np.empty(n)
    z_folded = np.empty(n)
    folded_order = np.empty(n, dtype=np.int64)
    folded = np.empty(n)
    ordered = np.empty(n)
    first = np.empty(n, dtype=np.int64)
    series = np.empty(n)
    centred = np.empty(n)
    acov = np.empty(half)
    means = np.empty(n_split)
    mid = n // 2
    for r in range(n_rows):
        values = pooled[r]
        order = orders[r]
        if not (math.isfinite(values[order[0]]) and math.isfinite(values[order[n - 1]])):
            # a NaN (sorted last) or an infinity: left to the caller
            out[0, r] = np.nan
            out[1, r] = np.nan
            out[2, r] = np.nan
            finite[r] = False
            continue
        finite[r] = True
        for k in range(n):
            ordered[k] = values[order[k]]
        _z_by_rank(ordered, order, table, first, z_bulk)
        # the median as np.median (and so ArviZ's folding) takes it, the mean of
        # the middle two (n is even); the linear quantile, low + (high - low) / 2,
        # can differ from it in the last bit and break a tie of folded draws
        median = 0.5 * (ordered[mid - 1] + ordered[mid])
        # the folded values |x - median| in the sorted order fall to the
        # median and rise after it: merge those two sorted runs
        a, b = mid - 1, mid
        for k in range(n):
            fa = abs(ordered[max(a, 0)] - median) if a >= 0 else np.inf
            fb = abs(ordered[min(b, n - 1)] - median) if b < n else np.inf
            take_a = fa <= fb  # selects, not branches: the merge is unpredictable
            folded[k] = fa if take_a else fb
            folded_order[k] = order[max(a, 0)] if take_a else order[min(b, n - 1)]
            a -= take_a
            b += 1 - take_a
        _z_by_rank(folded, folded_order, table, first, z_folded)
        out[0, r] = max(
            _rhat(z_bulk, n_split, half, means, centred),
            _rhat(z_folded, n_split, half, means, centred),
        )
        out[1, r] = _ess(z_bulk, centred, means, acov, n_split, half)
        tail = np.inf
        for p in probs:
            q = _quantile(ordered, p)
            for i in range(n):
                series[i] = 1.0 if values[i] <= q else 0.0
            ess = _ess(series, centred, means, acov, n_split, half)
            tail = ess if math.isnan(ess) or ess < tail else tail
        out[2, r] = tail
