"""The quantiles reported of posterior draws: median-unbiased (Hyndman & Fan 1996,
type 8; NumPy's ``method="median_unbiased"``).

NumPy's default (``"linear"``, type 7) places the ``p`` quantile of ``n`` draws at
order statistic ``(n - 1) p + 1``, whose expected probability is pulled towards
the median by about ``(2p - 1) / (n + 1)``: from 2000 independent normal draws
(the default sampler's 4 x 500) its 95% interval is 0.22% too narrow on
average (SE 0.007%), from 4000 0.12%; type 8's is 0.04% and 0.02% too wide
(10^5 replicates; ``tests/test_quantiles.py`` checks the sign and size).
The diagnostics' quantiles (tail ESS) stay ArviZ's (linear).
"""

from __future__ import annotations

import numpy as np

METHOD = "median_unbiased"


def draw_quantile(draws, q, axis=None):
    """``np.quantile(draws, q, axis)`` with the median-unbiased estimator."""
    return np.quantile(draws, q, axis=axis, method=METHOD)
