"""Check 3: the default sampler against long NUTS runs (and PyMC), and its MCSE.

Family-wise judgements: where a test makes K comparisons, each is held at the
Bonferroni level 1 - 0.01 / K, so a correct engine fails the whole test by
chance with probability at most 1% (the seeds are fixed, so a pass repeats).
"""

import importlib.util

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bayesik.validate import reference
from bayesik.validate.stats import bonferroni_level, two_sided_z

# ---------------------------------------------------------------- 3. reference sampler


def test_quantile_standard_errors_are_calibrated_on_independent_draws():
    # 2000 independent samples of the size a posterior has (4 chains x 600) from
    # a t5 and a lognormal: z = (sample quantile - true quantile) / its SE must
    # be ~N(0, 1) in the tails too. Under N(0, 1), P(|z| > 4) is 6e-5; ArviZ's
    # mcse(method="quantile") gives 0.0015-0.004 on such draws (its slope over
    # ~21 order statistics is noisy), which is what this SE is built to avoid.
    rng = np.random.default_rng(0)
    n = 2000
    draws = stats.t(5).rvs(size=(n, 4, 600, 1), random_state=rng)
    sigma = stats.lognorm(0.5).rvs(size=(n, 4, 600), random_state=rng)
    out = reference.summaries(draws, sigma)
    z = []
    for p in reference.QUANTILES:
        value, mcse = out[f"q{p}"]
        truth = np.array([stats.t(5).ppf(p), stats.lognorm(0.5).ppf(p)])
        z.append((value - truth) / mcse)
    z = np.concatenate(z).ravel()  # 20 000 z's
    # the RMS of 20 000 z's has SE ~0.005 if calibrated; what is asked of an
    # MCSE: at most 10% conservative, at most 5% optimistic
    assert 0.9 < np.sqrt(np.mean(z**2)) < 1.05
    # The SE comes from the quantile function's slope over +-3 SE of p, i.e.
    # from the k = 6 sqrt(p (1 - p) N) draws there (N = 2400): its relative
    # error is ~1 / sqrt(2 k), so z is t-like with ~2k degrees of freedom. The
    # count beyond 4 is then Poisson with this mean; allow its 99.9% quantile.
    n_draws = 4 * 600
    nu = [2 * 6 * np.sqrt(p * (1 - p) * n_draws) for p in reference.QUANTILES]
    expected = sum(2 * n * 2 * stats.t(v).sf(4.0) for v in nu)  # two variables
    assert np.sum(np.abs(z) > 4) <= stats.poisson(expected).ppf(0.999), expected


@pytest.mark.slow
@pytest.mark.parametrize("model_name", ["chain1", "chain2", "chain3", "rotation"])
def test_default_sampler_agrees_with_long_nuts(model_name):
    # 16 poses: one batch of 16 for both samplers (20 ran as 32, padded)
    table = reference.compare_samplers(model_name, n_poses=16, seed=0)
    assert table.drop_duplicates("pose")["reference_converged"].all()
    judged = table[table["judged"]]
    # z = difference / combined Monte Carlo SE is ~N(0, 1) for each of the
    # 16 poses x (p + 1) x 6 summaries; family-wise 99% (Bonferroni): |z| below
    # ~4.3 for 384-576 comparisons. The z's tails are heavier than a normal's
    # (see bayesik.validate.reference), so a comparison over the bound is made
    # again with fresh seeds, and fails only if it is over again
    over, rerun = reference.confirmed_exceedances(table, seed=0)
    assert over.empty, over.to_dict("records")
    # and the standard errors are honest: the RMS of the z-scores is ~1
    # (below 1.5: the SE of an RMS of >= 384 correlated z's is ~0.1)
    assert np.sqrt(np.mean(judged["z"] ** 2)) < 1.5


def test_the_reference_check_confirms_a_biased_sampler_and_not_a_fluke(monkeypatch):
    # a sampler whose rx draws sit 0.5 posterior sd too high: over the bound
    # in the first run and again in the rerun (an honest one: the long-NUTS test)
    import dataclasses

    honest = reference.fit_posterior

    def biased(obs, sampler="default", **options):
        posterior = honest(obs, sampler=sampler, **options)
        if sampler != "default":
            return posterior
        draws = posterior.draws.copy()
        draws[..., 0] += 0.5 * posterior.draws[..., 0].std(axis=(1, 2))[:, None, None]
        return dataclasses.replace(posterior, draws=draws)

    monkeypatch.setattr(reference, "fit_posterior", biased)
    table = reference.compare_samplers("chain1", n_poses=4, seed=3, reference_chains=4)
    first = reference.exceedances(table)
    over, rerun = reference.confirmed_exceedances(table, seed=3, reference_chains=4)
    assert len(over) > 0 and set(over["param"]) == {"rx"}
    # the rerun is of the first run's exceedances, on their poses only, fresh seeds
    assert set(rerun["pose"]) == set(first["pose"]) and (rerun["replicate"] == 1).all()
    assert not np.allclose(rerun["value"].to_numpy(), first["value"].to_numpy())


def test_an_exceedance_stands_unless_its_rerun_is_within_bounds():
    # 480 judged comparisons of one model, one of them at z = 10
    table = pd.DataFrame(
        {"model": "chain1", "pose": np.arange(480), "param": "rx", "stat": "mean", "judged": True}
    ).assign(z=np.r_[10.0, np.zeros(479)])
    first, over = reference.disagreements(table)  # never rerun: it stands
    assert list(first["pose"]) == [0] and list(over["pose"]) == [0]
    for z_again, disagrees in ((2.0, False), (3.0, True)):  # one rerun: bound ~2.58
        rerun = table.iloc[:1].assign(z=z_again, replicate=1)
        assert len(reference.disagreements(table, rerun)[1]) == disagrees


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("pymc") is None,
    reason="PyMC is not installed (optional: pip install 'bayesik[pymc]')",
)
def test_default_sampler_agrees_with_pymc():
    from bayesik.validate.pymc_reference import compare_with_pymc

    table = compare_with_pymc("chain1", n_poses=3, seed=0)
    z_max = two_sided_z(bonferroni_level(0.99, len(table)))
    assert table["z"].abs().max() <= z_max, table
