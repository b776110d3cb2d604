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


# --- summary(): the compiled pass, against the reference functions


def imh_batch(rng, n_pose, n_param=3, n_chain=4, n_draw=200, accept=0.4):
    """Independence-Metropolis-like chains: rejected proposals repeat a draw (many ties)."""
    proposal = rng.standard_normal((n_pose, n_param, n_chain, n_draw))
    accepted = rng.random(proposal.shape) < accept
    accepted[..., 0] = True
    source = np.maximum.accumulate(np.where(accepted, np.arange(n_draw), 0), axis=-1)
    return np.take_along_axis(proposal, source, axis=-1)


def awkward_batch():
    """Ties, NaNs, never-moving and infinite chains, an all-NaN pose: what summary() may meet."""
    rng = np.random.default_rng(7)
    batch = imh_batch(rng, 9)
    batch[1] = np.nan  # a pose fit_posterior could not standardise
    batch[2, 0, 1, 5] = np.nan
    batch[3, 1] = 7.0  # never moved
    batch[4, 2, 0] = 7.0  # one chain never moved
    batch[5, 0, :, :100] = np.inf
    batch[6, 1, 0] = -np.inf
    batch[7, 2] = np.round(batch[7, 2], 1)
    return batch


def assert_same(actual, expected, rtol=1e-12):
    for a, e in zip(actual, expected, strict=True):
        assert a.shape == np.shape(e)
        np.testing.assert_allclose(a, e, rtol=rtol, atol=0, equal_nan=True)


def test_a_row_holding_a_nan_gets_nan_as_in_arviz():
    rng = np.random.default_rng(14)
    chains = ar1_chains(rng, 4, 200, 0.3)
    chains[1, 5] = np.nan
    assert np.isnan(az.rhat(chains, method="rank")) and np.isnan(az.ess(chains, method="bulk"))
    for result in (diagnostics.summary(chains[None]), diagnostics.reference_summary(chains[None])):
        assert np.isnan(np.concatenate(result)).all()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_compiled_pass_equals_the_reference():
    # ties, NaNs, infinities, stuck chains, and AR(1) series whose Geyer
    # sequence runs for many lags (phi 0.97), in blocks that mix them
    rng = np.random.default_rng(13)
    ar1 = np.stack([ar1_chains(rng, 4, 400, phi) for phi in (0.0, 0.5, 0.9, 0.97)])
    batches = [
        awkward_batch(),
        imh_batch(rng, 20, n_draw=600, accept=0.8),
        np.concatenate([ar1[:, None], imh_batch(rng, 4, n_draw=400)[:, :1]], axis=1),
        imh_batch(rng, 3, n_chain=2, n_draw=8),  # the fewest draws it takes
    ]
    for batch in batches:
        assert_same(diagnostics.summary(batch), diagnostics.reference_summary(batch))
    # as Posterior passes them: a moved axis, not C-contiguous
    stored = np.ascontiguousarray(np.moveaxis(imh_batch(rng, 5), 1, -1))
    draws = np.moveaxis(stored, -1, 1)
    assert not draws.flags.c_contiguous
    assert_same(diagnostics.summary(draws), diagnostics.reference_summary(draws))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_odd_draw_counts_go_through_the_reference_and_too_few_are_refused():
    rng = np.random.default_rng(11)
    for batch in (imh_batch(rng, 4, n_draw=201), imh_batch(rng, 2, n_draw=9)):
        np.testing.assert_array_equal(
            np.stack(diagnostics.summary(batch)),
            np.stack(diagnostics.reference_summary(batch)),
        )
    with pytest.raises(ValueError, match="at least 8 draws"):
        diagnostics.summary(imh_batch(rng, 2, n_draw=6))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_summary_does_not_depend_on_block_size_or_threads():
    batch = np.concatenate([awkward_batch(), imh_batch(np.random.default_rng(8), 4)])
    reference = diagnostics._summary(batch, (0.05, 0.95), batch[..., 0, 0].size, 1)
    for block_rows in (1, 7, 16, 1000):  # 7 does not divide the 39 rows
        for n_threads in (1, 2, 3):
            result = diagnostics._summary(batch, (0.05, 0.95), block_rows, n_threads)
            for r, e in zip(result, reference, strict=True):
                np.testing.assert_array_equal(r, e)


def test_summary_shapes():
    rng = np.random.default_rng(9)
    chains = imh_batch(rng, 1)[0, 0]
    for value, expected in zip(
        diagnostics.summary(chains), diagnostics.summary(chains[None]), strict=True
    ):
        assert np.shape(value) == ()
        np.testing.assert_array_equal(value, expected[0])
    for value in diagnostics.summary(np.zeros((0, 6, 4, 100))):
        assert value.shape == (0, 6)


@pytest.mark.parametrize("prob", [(), (0.05, 1.5), (0.0, 0.95), (float("nan"),)])
def test_tail_probabilities_outside_0_1_or_none_are_refused(prob):
    draws = np.random.default_rng(0).normal(size=(2, 4, 100))
    with pytest.raises(ValueError, match="prob must hold"):
        diagnostics.summary(draws, prob)
    with pytest.raises(ValueError, match="prob must hold"):
        diagnostics.ess_tail(draws, prob)
