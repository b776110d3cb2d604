"""Batched diagnostics agree with ArviZ."""

import warnings

import numpy as np
import pytest

from bayesik.bayes import diagnostics

with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)
    import arviz as az


def ar1_chains(rng, n_chain, n_draw, phi, shift=0.0):
    x = np.zeros((n_chain, n_draw))
    x[:, 0] = rng.standard_normal(n_chain)
    for t in range(1, n_draw):
        x[:, t] = phi * x[:, t - 1] + np.sqrt(1 - phi**2) * rng.standard_normal(n_chain)
    return x + shift * np.arange(n_chain)[:, None]


CASES = [(0.0, 0.0, 1000), (0.5, 0.0, 1000), (0.9, 0.0, 500), (0.3, 0.5, 200), (0.97, 0.0, 301)]


@pytest.mark.parametrize("phi, shift, n_draw", CASES)
def test_matches_arviz(phi, shift, n_draw):
    rng = np.random.default_rng(int(phi * 100) + n_draw)
    chains = ar1_chains(rng, 4, n_draw, phi, shift)
    np.testing.assert_allclose(diagnostics.rhat(chains), az.rhat(chains, method="rank"), rtol=1e-10)
    np.testing.assert_allclose(
        diagnostics.ess_bulk(chains), az.ess(chains, method="bulk"), rtol=1e-10
    )
    np.testing.assert_allclose(
        diagnostics.ess_tail(chains), az.ess(chains, method="tail"), rtol=1e-10
    )


def test_batched_equals_one_at_a_time():
    rng = np.random.default_rng(0)
    batch = np.stack([ar1_chains(rng, 4, 400, phi) for phi in (0.1, 0.6, 0.95)])
    batch = np.stack([batch, batch[::-1] * 2.0])  # shape (2, 3, 4, 400)
    for fn in (diagnostics.rhat, diagnostics.ess_bulk, diagnostics.ess_tail):
        together = fn(batch)
        apart = np.array([[fn(batch[i, j]) for j in range(3)] for i in range(2)])
        np.testing.assert_allclose(together, apart, rtol=1e-12)


def test_stuck_chains_are_flagged():
    rng = np.random.default_rng(1)
    chains = rng.standard_normal((4, 500))
    chains[0] += 5.0  # one chain in another mode
    assert diagnostics.rhat(chains) > 1.5
    assert diagnostics.ess_bulk(chains) < 100


def test_summary_equals_the_separate_diagnostics_and_scipy_ranks():
    from scipy import stats

    rng = np.random.default_rng(3)
    batch = np.stack([ar1_chains(rng, 4, n, 0.5) for n in (400, 400)])
    batch[0, :, ::3] = np.round(batch[0, :, ::3], 1)  # ties, as IMH rejections make
    rhat, bulk, tail = diagnostics.summary(batch)
    np.testing.assert_allclose(rhat, diagnostics.rhat(batch), rtol=1e-12)
    np.testing.assert_allclose(bulk, diagnostics.ess_bulk(batch), rtol=1e-12)
    np.testing.assert_allclose(tail, diagnostics.ess_tail(batch), rtol=1e-12)
    pooled = batch.reshape(2, -1)
    _, ranks = diagnostics._sorted_with_ranks(pooled)
    np.testing.assert_array_equal(ranks, stats.rankdata(pooled, method="average", axis=-1))
    np.testing.assert_allclose(
        diagnostics.rhat(batch[0]), az.rhat(batch[0], method="rank"), rtol=1e-10
    )
