"""Statistical validity (issue 6): each check seeded, each tolerance stated and derived.

Family-wise judgements: where a test makes K comparisons, each is held at the
Bonferroni level 1 - 0.01 / K, so a correct engine fails the whole test by
chance with probability at most 1% (the seeds are fixed, so a pass repeats).
"""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bayesik.models import MODEL_NAMES
from bayesik.validate import calibration, efficiency, priors_tell, sbc
from bayesik.validate.fits import fit_study
from bayesik.validate.stats import bonferroni_level

N_STUDY = 512  # simulations per model for coverage, priors and SBC: one compiled batch size


# ---------------------------------------------------------------- 1. LS efficiency


@pytest.mark.parametrize("model_name", ["chain1", "chain2", "chain3"])
def test_ls_attains_the_cramer_rao_bound(model_name):
    table = efficiency.ls_efficiency(model_name, n_sims=4000, seed=0)
    assert table["converged"].eq(1.0).all()
    # Tolerance 10% (the issue's). A sample variance of n = 4000 normal errors
    # has relative SE sqrt(2 / (n - 1)) = 2.2%, so 10% is 4.5 SE: a 1e-5 chance
    # per parameter, 1e-4 over the 12 of the three chains. The bias of LS at
    # sigma = 1 mm is O(sigma^2 / lever) ~ 1e-3 SE, invisible.
    assert np.all(np.abs(table["ratio"] - 1) < 0.10), table[["param", "ratio"]]
    # and the estimator is unbiased: each mean error within 4.5 SE of zero
    assert np.all(np.abs(table["bias_z"]) < 4.5)
    # the LS-reported variance sigma_hat^2 (J^T J)^-1 averages to the bound:
    # E[sigma_hat^2] = sigma^2 exactly in the linearised model; the mean of
    # 4000 scaled chi^2_dof / dof (dof >= 5) has relative SE <= sqrt(2/5/4000) = 1%
    assert np.all(np.abs(table["reported_ratio"] - 1) < 0.05)


def test_the_efficiency_check_can_fail():
    # an inefficient estimator must be seen: each plate's own rigid fit (the
    # LS start) ignores what the shank's markers say of the thigh through the
    # knee, so its errors exceed the bound by far more than the tolerance
    from dataclasses import replace

    from bayesik import ls

    def plate_fits(obs):
        return replace(ls.estimate("ls", obs), q=ls.plate_fit_start(obs))

    table = efficiency.ls_efficiency("chain2", n_sims=4000, seed=0, estimator=plate_fits)
    assert np.all(table["ratio"] - 1 > efficiency.TOLERANCE), table[["param", "ratio"]]


# ---------------------------------------------------------------- shared B-IK studies


@pytest.fixture(scope="module")
def study_tables():
    """The coverage and priors-tell tables of every model's study; each study's
    draws are let go once its tables are made (they are large)."""
    tables = {"coverage": [], "priors_tell": []}
    for name in MODEL_NAMES:
        fitted = fit_study(name, N_STUDY, seed=0)
        tables["coverage"].append(calibration.coverage_table(fitted))
        tables["priors_tell"].append(priors_tell.priors_tell_table(fitted))
        del fitted
    return {key: pd.concat(parts, ignore_index=True) for key, parts in tables.items()}


# ---------------------------------------------------------------- 2a. coverage


@pytest.mark.slow
def test_truth_blind_intervals_cover_at_the_nominal_rate(study_tables):
    # each count of covered simulations is Binomial(n = 512, level) for a
    # calibrated interval; the (model, param, level) cells are judged
    # family-wise at 99% (each inside its Bonferroni range), the rule
    # bayesik validate applies too
    table = calibration.judged(study_tables["coverage"])
    cells = table[table["judged"]]
    assert len(cells) == 57
    outside = cells[~cells["inside"]]
    assert outside.empty, outside[["model", "param", "level", "coverage", "low", "high"]]
    # the rotation's sigma is the marker noise sd (its residual's over sqrt(2)), judged
    # against sigma_true like the chains' (it covered 73.7% before, issue 20)
    rotation = cells[(cells["model"] == "rotation") & (cells["param"] == "sigma")]
    assert len(rotation) == 3 and (rotation["target"] == "sigma_true").all()


# ---------------------------------------------------------------- 5. priors tell


@pytest.mark.slow
def test_the_oracle_prior_beats_ls_and_the_vague_prior_does_not(study_tables):
    table = study_tables["priors_tell"]
    table = table[table["reference"] == "ls"]
    n_cells = len(table) // 2  # 19 parameters, per prior
    level = bonferroni_level(0.99, n_cells)
    for row in table.itertuples():
        low, high = (100 * x for x in _clopper_pearson(row.n_better, row.n, level))
        if row.prior == "oracle":
            # "most simulations": the whole family-wise interval above 50%
            assert low > 50, (row.model, row.param, row.pct_bayes_better)
        else:
            # vague: B-IK's posterior mean sits on the LS estimate, so 50% must
            # be a plausible rate (family-wise 99% Clopper-Pearson interval)
            assert low <= 50 <= high, (row.model, row.param, row.pct_bayes_better)


def _clopper_pearson(k, n, level):
    tail = (1 - level) / 2
    low = stats.beta.ppf(tail, k, n - k + 1) if k > 0 else 0.0
    high = stats.beta.isf(tail, k + 1, n - k) if k < n else 1.0
    return low, high


# ---------------------------------------------------------------- 2b. SBC


@pytest.mark.slow
def test_sbc_ranks_are_uniform():
    ranks = __import__("pandas").concat(
        [sbc.sbc_ranks(name, N_STUDY, seed=0) for name in MODEL_NAMES], ignore_index=True
    )
    table = sbc.uniformity_table(ranks)
    assert len(table) == 19  # 15 pose parameters and 4 sigmas
    # chi-square test of 20 bins (expected 25.6 ranks each, enough for the
    # chi-square approximation); family-wise 99% over the 19 parameters
    assert table["p_value"].min() >= 0.01 / len(table), table[["model", "param", "p_value"]]


def test_sampling_starts_inside_a_bounded_prior():
    from bayesik import ls
    from bayesik.bayes import Custom, Normal, fit_posterior
    from bayesik.kinematics import chain_markers
    from bayesik.models import paper_chain
    from bayesik.observation import ChainObservation

    model = paper_chain(1)
    rng = np.random.default_rng(0)
    markers = chain_markers(np.array([[0.0, 0.0, 0.5]]), model)
    obs = ChainObservation(model, markers + 1e-3 * rng.standard_normal((1, 4, 2)))
    sigma_hat = ls.estimate("ls", obs).sigma_hat_m[0]
    # a proper prior whose sigma range lies above sigma-hat (a known noise floor)
    support = (1.5 * sigma_hat, 3 * sigma_hat)
    prior = Custom(
        {"rx": Normal(0, 0.01), "ry": Normal(0, 0.01), "phi1": Normal(0.5, 0.1)},
        sigma_range_m=support,
    )
    post = fit_posterior(obs, prior=prior, sampler="nuts", seed=0)
    sigma = post.sigma_draws[0]
    # every draw inside the prior's support, and the chains move
    assert np.all((sigma >= support[0]) & (sigma <= support[1]))
    assert post.converged()[0]


def test_sbc_can_fail_when_the_prior_is_not_the_one_fitted():
    # ranks of truths drawn from a prior twice as wide as the fitted one pile up
    # at the ends: the same test must reject uniformity
    rng = np.random.default_rng(0)
    n, n_draws = 512, sbc.N_RANK_DRAWS
    truth = 2 * rng.standard_normal(n)
    posterior = rng.standard_normal((n, n_draws))
    ranks = __import__("pandas").DataFrame(
        {
            "model": "toy",
            "param": "x",
            "rank": np.sum(posterior < truth[:, None], axis=1),
            "n_draws": n_draws,
            "fallback": False,
            "converged": True,
        }
    )
    assert sbc.uniformity_table(ranks)["p_value"].iloc[0] < 1e-6
