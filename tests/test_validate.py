"""Statistical validity (issue 6): each check seeded, each tolerance stated and derived.

Family-wise judgements: where a test makes K comparisons, each is held at the
Bonferroni level 1 - 0.01 / K, so a correct engine fails the whole test by
chance with probability at most 1% (the seeds are fixed, so a pass repeats).
"""

import importlib.util

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bayesik.cli import main
from bayesik.models import MODEL_NAMES
from bayesik.validate import calibration, efficiency, priors_tell, reference, rotation, sbc
from bayesik.validate.fits import fit_study
from bayesik.validate.stats import bonferroni_level, two_sided_z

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
    # the rotation's sigma is the residual sd sqrt(2) sigma_true, not sigma_true:
    # against sigma_true its 95% interval must miss far more than 5% (a check
    # that the scoring can fail)
    unscaled = table[(table["param"] == "sigma_unscaled") & (table["level"] == 0.95)]
    assert not unscaled["judged"].iloc[0]
    assert unscaled["coverage"].iloc[0] < unscaled["low"].iloc[0]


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
    table = reference.compare_samplers(model_name, n_poses=20, seed=0)
    assert table.drop_duplicates("pose")["reference_converged"].all()
    judged = table[table["judged"]]
    # z = difference / combined Monte Carlo SE is ~N(0, 1) for each of the
    # 20 poses x (p + 1) x 6 summaries; family-wise 99% (Bonferroni): |z| below
    # ~4.3 for 480-720 comparisons. The z's tails are heavier than a normal's
    # (see bayesik.validate.reference), so a comparison over the bound is made
    # again with fresh seeds, and fails only if it is over again
    over, rerun = reference.confirmed_exceedances(table, seed=0)
    assert over.empty, over.to_dict("records")
    # and the standard errors are honest: the RMS of the z-scores is ~1
    # (below 1.5: the SE of an RMS of >= 480 correlated z's is ~0.1)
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


# ---------------------------------------------------------------- 4. rotation geometry


def test_rotation_ls_estimators_are_invariant_to_moving_the_scene():
    table = rotation.invariance_table(n_sims=64, seed=0, methods=rotation.LS_METHODS)
    # Exact up to rounding: the scene spans ~1.5 m, double precision resolves
    # 2e-16 m there; the CoR solve amplifies by its condition number
    # (1 / (2 sin(dphi / 2))^2 <= 4 at dphi >= 30 deg) and Halvorsen's normal
    # equations square it again: < 1e-12 m (or rad) with a wide margin
    assert (table["max_abs_change"] < 1e-12).all(), table
    assert (table["max_abs_error_change"] < 1e-12).all()


@pytest.mark.slow
def test_bik_is_invariant_to_moving_the_scene():
    table = rotation.invariance_table(n_sims=16, seed=0, methods=("bayes",))
    translated = table[table["transform"] == "translate"]
    # Same seed, translated scene: the independence sampler's draws repeat to
    # rounding (the prior box and the standardisation move with the LS estimate)
    assert (translated["max_abs_change_not_fallback"] < 1e-12).all()
    assert (translated["n_not_fallback"] > 0).all()
    # everything else agrees within Monte Carlo error: 16 poses x 3 parameters
    # x 3 transforms, family-wise 99%
    z_max = two_sided_z(bonferroni_level(0.99, 16 * 3 * 3))
    assert (table["max_z"] <= z_max).all(), table


def test_cor_error_grows_as_the_rotation_shrinks():
    table = rotation.cor_error_vs_dphi(n_sims=2000, seed=0, methods=rotation.LS_METHODS)
    for method, rows in table.groupby("method"):
        rms = rows.sort_values("dphi_deg")["rms_cor_error_m"].to_numpy()
        # strictly decreasing in dphi: consecutive angles differ by >= 24% in
        # theory, 15 SE of the RMS with n = 2000 (SE of an RMS: <= 1.6%)
        assert np.all(np.diff(rms) < 0), method
    efficient = table[table["method"].isin(["ls", "soderkvist"]) & (table["dphi_deg"] >= 10)]
    # ls and Soderkvist are the ML estimate (the same objective, reparametrised):
    # within 10% (6 SE) of the first-order RMS sqrt(tr 2 sigma^2 (J^T J)^-1_rr);
    # below 10 deg the dphi error (~1.4%/deg of dphi) makes first order too optimistic
    assert np.all(np.abs(efficient["ratio"] - 1) < 0.10), efficient
    ls_rows = table[table["method"] == "ls"]["rms_cor_error_m"].to_numpy()
    soderkvist_rows = table[table["method"] == "soderkvist"]["rms_cor_error_m"].to_numpy()
    np.testing.assert_allclose(ls_rows, soderkvist_rows, rtol=1e-6)
    # Halvorsen is not efficient: never below the bound (beyond 5 SE)
    halvorsen = table[table["method"] == "halvorsen"]
    assert np.all(halvorsen["ratio"] > 1 - 5 * halvorsen["rms_se_m"] / halvorsen["theory_rms_m"])


# ---------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "argv",
    [
        ["validate"],
        ["validate", "--out", "{out}", "--n", "0"],
        ["validate", "--out", "{out}", "--n", "x"],
        ["validate", "--out", "{out}", "--seed", "one"],
        ["validate", "--out", "{file}/deeper"],
    ],
)
def test_validate_bad_arguments_exit_2_with_one_line(argv, tmp_path, capsys):
    plain_file = tmp_path / "a-file"
    plain_file.write_text("x")
    argv = [a.format(out=tmp_path / "out", file=plain_file) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_validate_quick_writes_the_report(tmp_path, capsys):
    out = tmp_path / "validation"
    assert main(["validate", "--out", str(out), "--quick", "--n", "8", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    figures = {"efficiency", "coverage", "sbc", "reference", "dphi", "priors_tell"}
    assert {f"{f}.png" for f in figures} <= names
    assert {"validate.md", "config.json", "verdicts.csv", "efficiency.csv"} <= names
    assert not [n for n in names if n.startswith(".")]  # no temporaries left
    text = (out / "validate.md").read_text()
    for figure in figures:
        assert f"({figure}.png)" in text
    assert "## 1. LS is efficient" in text and "## 5. Priors tell" in text
    assert "| check |" in capsys.readouterr().out
