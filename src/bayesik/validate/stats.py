"""Small statistical helpers shared by the checks: streams, binomial bounds, Bonferroni.

Every check draws from its own stream of the validation seed,
``SeedSequence(seed, spawn_key=(VALIDATE_STREAM, check, model))``, apart from
the study's streams (one per model, 0-3), so a validation run never reuses a
study's simulations.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

FAMILY_LEVEL = 0.99
"""Family-wise confidence of the pass/fail judgements that combine many cells."""

VALIDATE_STREAM = 6
"""First element of every spawn key drawn here (the issue number: apart from the study's)."""

CHECK_STREAMS = {
    "efficiency": 1,
    "calibration": 2,
    "sbc": 3,
    "reference": 4,
    "rotation": 5,
    "tails": 7,
}


def check_rng(seed: int, check: str, model_index: int = 0) -> np.random.Generator:
    """The random stream of one check and model."""
    key = (VALIDATE_STREAM, CHECK_STREAMS[check], model_index)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def check_seed(seed: int, check: str, model_index: int = 0, purpose: int = 0) -> int:
    """An integer seed (for ``simulate`` streams or B-IK keys) of one check and model.

    Examples
    --------
    >>> check_seed(0, "sbc", 1) == check_seed(0, "sbc", 1) != check_seed(0, "sbc", 2)
    True
    """
    key = (VALIDATE_STREAM, CHECK_STREAMS[check], model_index, purpose)
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1)[0])


def binomial_bounds(n: int, p: float, level: float = 0.99) -> tuple[float, float]:
    """Central ``level`` range of the fraction ``k / n`` for ``k ~ Binomial(n, p)``.

    Returns the fractions ``(low, high)`` such that ``P(k/n < low)`` and
    ``P(k/n > high)`` are each at most ``(1 - level) / 2``.

    Examples
    --------
    >>> binomial_bounds(1000, 0.95)
    (0.931, 0.967)
    """
    tail = (1 - level) / 2
    low = stats.binom.ppf(tail, n, p)
    high = stats.binom.isf(tail, n, p)
    return float(low / n), float(high / n)


def clopper_pearson(k: int, n: int, level: float = 0.99) -> tuple[float, float]:
    """Exact (Clopper-Pearson) ``level`` confidence interval of a binomial proportion."""
    tail = (1 - level) / 2
    low = stats.beta.ppf(tail, k, n - k + 1) if k > 0 else 0.0
    high = stats.beta.isf(tail, k + 1, n - k) if k < n else 1.0
    return float(low), float(high)


def bonferroni_level(level: float, n_tests: int) -> float:
    """Per-test level that keeps a family of ``n_tests`` at ``level`` (Bonferroni).

    Examples
    --------
    >>> round(bonferroni_level(0.99, 10), 6)
    0.999
    """
    return 1 - (1 - level) / max(n_tests, 1)


def two_sided_z(level: float) -> float:
    """The normal quantile ``z`` with ``P(|Z| <= z) = level``.

    Examples
    --------
    >>> round(two_sided_z(0.95), 3)
    1.96
    """
    return float(stats.norm.isf((1 - level) / 2))
