"""Priors: densities integrate to one, state what they use, and sample to their moments."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from bayesik import ls
from bayesik.bayes import Custom, Normal, StudentT, Uniform, fit_posterior, prior_by_name
from bayesik.bayes.prior_density import log_prior
from bayesik.bayes.priors import PriorArrays
from bayesik.models import paper_chain
from bayesik.oracle import OracleNoise, OraclePose
from bayesik.simulate import simulate
from bayesik.truth import from_truth

pytestmark = pytest.mark.usefixtures("x64")  # these tests call JAX directly


def one_param_row(family, a, b, c=0.0):
    return PriorArrays(
        jnp.array([family]),
        jnp.array([a]),
        jnp.array([b]),
        jnp.array([c]),
        jnp.array(-1.0),
        jnp.array(1.0),
        jnp.array(0.0),
        jnp.zeros(1),
        jnp.zeros((1, 1)),
    )


@pytest.mark.parametrize("family, a, b, c", [(0, -0.3, 0.5, 0), (1, 0.2, 0.1, 0), (2, 0.0, 0.2, 3)])
def test_each_family_integrates_to_one(family, a, b, c):
    row = one_param_row(family, a, b, c)
    density = jax.jit(lambda x: jnp.exp(log_prior(jnp.array([x]), 0.0, row)))
    total, _ = integrate.quad(lambda x: float(density(x)), -30, 30, points=[a, b], limit=200)
    assert total == pytest.approx(1.0, abs=1e-5)


def test_uniform_precision_noise_prior_is_flat_in_precision():
    truth, obs = simulate(paper_chain(1), "code-2021", 1, seed=0)
    centre = ls.estimate("ls", obs)
    row = prior_by_name("paper-uniform").arrays(
        obs.model.angle_mask, centre, centre, from_truth(truth, OracleNoise)
    )
    sigma = truth.sigma_m[0]
    assert np.exp(row.log_sigma_low[0]) == pytest.approx(sigma / np.sqrt(10))
    assert np.exp(row.log_sigma_high[0]) == pytest.approx(sigma * np.sqrt(10))
    # p(tau) = p(s) |ds/dtau| with s = log sigma, tau = exp(-2 s): constant in tau
    s = np.linspace(row.log_sigma_low[0] + 0.01, row.log_sigma_high[0] - 0.01, 7)
    p_tau = np.exp(row.log_sigma_slope[0] * s) / (2 * np.exp(-2 * s))
    np.testing.assert_allclose(p_tau, p_tau[0], rtol=1e-12)


def test_priors_that_need_the_truth_say_so():
    truth, obs = simulate(paper_chain(1), "code-2021", 2, seed=0)
    centre = ls.estimate("ls", obs)
    mask = obs.model.angle_mask
    with pytest.raises(ValueError, match="OracleNoise"):
        prior_by_name("paper-uniform").arrays(mask, centre, centre)
    with pytest.raises(ValueError, match="OraclePose"):
        prior_by_name("oracle").arrays(mask, centre, centre, from_truth(truth, OracleNoise))
    with pytest.raises(ValueError, match="unknown prior"):
        prior_by_name("flat")


def test_what_each_prior_says_it_takes_from_the_truth():
    # checked against behaviour in test_fit.py (a different truth changes the
    # draws exactly when something is said here); this pins the words
    assert prior_by_name("vague").truth_uses() == ()
    assert Custom({"phi2": Uniform(-2.0, 0.1)}).truth_uses() == ()
    assert prior_by_name("ls-normal").truth_uses() == ()
    (noise,) = prior_by_name("ls-normal").truth_uses(oracle_noise=True)
    assert "true precision" in noise and "[0.1, 10]" in noise
    # the paper's text centres r on the origin, which is the design's true joint position
    uses = prior_by_name("paper-uniform").truth_uses(oracle_noise=True)
    assert len(uses) == 2 and "origin" in uses[0] and "true precision" in uses[1]
    assert len(prior_by_name("oracle").truth_uses(oracle_noise=True, oracle_pose=True)) == 2
    with pytest.raises(ValueError, match="needs an OraclePose"):
        prior_by_name("oracle").truth_uses(oracle_noise=True)
    with pytest.raises(ValueError, match="takes no OracleNoise"):
        prior_by_name("vague").truth_uses(oracle_noise=True)


def test_a_custom_prior_with_no_entries_is_refused():
    # it would silently be the vague prior under another name
    with pytest.raises(ValueError, match="at least one entry"):
        Custom()
    with pytest.raises(ValueError, match="built with its entries"):
        prior_by_name("custom")
    assert Custom(sigma_range_m=(1e-4, 1e-2)).sigma_range_m == (1e-4, 1e-2)


def test_oracle_prior_is_centred_on_the_truth():
    truth, obs = simulate(paper_chain(2), "code-2021", 3, seed=0)
    centre = ls.estimate("ls", obs)
    row = prior_by_name("oracle").arrays(
        obs.model.angle_mask,
        centre,
        centre,
        from_truth(truth, OracleNoise),
        from_truth(truth, OraclePose),
    )
    np.testing.assert_allclose(row.joint_mean, truth.q, atol=1e-12)
    np.testing.assert_allclose(row.joint_precision, np.linalg.inv(centre.cov), rtol=1e-10)
    # it halves the LS error: the posterior mean sits about halfway to the truth
    post = fit_posterior(
        obs,
        prior="oracle",
        sampler="imh",
        seed=0,
        oracle_noise=from_truth(truth, OracleNoise),
        oracle_pose=from_truth(truth, OraclePose),
    )
    halfway = 0.5 * (centre.q + truth.q)
    se = post.sd / np.sqrt(post.ess_bulk[:, :-1])
    # within 5 MC errors plus the slack of sigma's posterior (sd_LS uses sigma-hat)
    assert np.all(np.abs(post.mean - halfway) < 5 * se + 0.15 * np.abs(centre.q - truth.q))


def test_custom_prior_moves_angle_ranges_to_the_ls_branch():
    truth, obs = simulate(paper_chain(2), "code-2021", 1, seed=0)
    centre = ls.estimate("ls", obs)
    phi2 = centre.q[0, 3]
    prior = Custom(
        {
            "phi2": Uniform(phi2 - 0.5 + 2 * np.pi, phi2 + 0.5 + 2 * np.pi),
            "rx": Normal(0.0, 0.01),
            "ry": StudentT(0.0, 0.01, 4),
        }
    )
    row = prior.arrays(obs.model.angle_mask, centre, centre)
    assert row.a[0, 3] == pytest.approx(phi2 - 0.5) and row.b[0, 3] == pytest.approx(phi2 + 0.5)
    assert list(row.family[0]) == [1, 2, 0, 0]
    with pytest.raises(ValueError, match="unknown parameters"):
        Custom({"phi9": Normal(0, 1)}).arrays(obs.model.angle_mask, centre, centre)


def test_sampling_each_prior_alone_reproduces_its_moments():
    # NUTS on the prior alone; tolerances are 5 Monte Carlo standard errors
    # (sd / sqrt(ESS)) of each moment, pooled over a few poses.
    truth, obs = simulate(paper_chain(1), "code-2021", 3, seed=4)
    centre = ls.estimate("ls", obs)
    noise = from_truth(truth, OracleNoise)
    cases = {
        "vague": dict(),
        "ls-normal": dict(oracle_noise=noise),
        "paper-uniform": dict(oracle_noise=noise),
        "custom": dict(),
    }
    custom = Custom({"rx": Normal(0.01, 0.02), "phi1": StudentT(0.3, 0.1, 5)})
    for name, oracles in cases.items():
        prior = custom if name == "custom" else prior_by_name(name)
        row = prior.arrays(obs.model.angle_mask, centre, centre, **oracles)
        post = fit_posterior(
            obs, prior=prior, sampler="nuts", seed=1, use_likelihood=False, **oracles
        )
        uniform = row.family == 0
        t = row.family == 2
        mean = np.where(uniform, 0.5 * (row.a + row.b), row.a)
        sd = np.where(
            uniform,
            (row.b - row.a) / np.sqrt(12),
            np.where(
                t, row.b * np.sqrt(np.where(t, row.c, 3) / (np.where(t, row.c, 3) - 2)), row.b
            ),
        )
        draws = post.draws.reshape(3, -1, 3)
        se = sd / np.sqrt(post.ess_bulk[:, :3])
        assert np.all(np.abs(draws.mean(axis=1) - mean) < 5 * se), name
        assert np.all(np.abs(draws.std(axis=1) / sd - 1) < 0.1), name


PRIOR_CASES = [
    "vague",
    "paper-uniform",
    "ls-normal",
    "oracle",
    Custom({"phi1": StudentT(0.3, 0.2, 4.0), "rx": Normal(0.0, 0.05)}),
]


@pytest.mark.parametrize("prior", PRIOR_CASES, ids=lambda p: p if isinstance(p, str) else "custom")
def test_leaving_out_the_unused_prior_terms_changes_no_value(prior):
    from bayesik.bayes.prior_density import PRIOR_PARTS, prior_parts

    truth, obs = simulate(paper_chain(2), "code-2021", 3, seed=2)
    centre = ls.estimate("ls", obs)
    prior = prior_by_name(prior) if isinstance(prior, str) else prior
    rows = prior.arrays(
        obs.model.angle_mask,
        centre,
        centre,
        from_truth(truth, OracleNoise),
        from_truth(truth, OraclePose),
    )
    parts = prior_parts(rows)
    assert set(parts) < set(PRIOR_PARTS)  # every case leaves something out
    rng = np.random.default_rng(3)
    for i in range(3):
        row = jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), rows)
        # points around the centre, some outside a uniform's support
        q = centre.q[i][:, None] + rng.normal(scale=0.2, size=(4, 500))
        log_sigma = rng.uniform(-9, -4, size=500)
        whole = log_prior(jnp.asarray(q), jnp.asarray(log_sigma), row)
        kept = log_prior(jnp.asarray(q), jnp.asarray(log_sigma), row, parts)
        np.testing.assert_array_equal(np.asarray(kept), np.asarray(whole))
        assert np.isfinite(np.asarray(whole)).any()
    with pytest.raises(ValueError, match="family"):
        log_prior(jnp.asarray(q), jnp.asarray(log_sigma), row, ("joint",))


def test_the_vague_prior_of_a_rotation_is_flat_on_its_translation():
    from bayesik.bayes.priors import MAX_HALF_WIDTH_M, TURN_RESOLVED_SD, Vague, turn_resolved
    from bayesik.models import RotationModel

    model = RotationModel()
    _, obs = simulate(model, "code-2021", 6, seed=3)
    laplace = ls.estimate("ls", obs)
    rows = Vague().arrays(model.angle_mask, laplace, laplace)
    assert rows.translation_measure.shape == (6,) and rows.translation_measure.all()
    # the paper's turns (30-60 deg at <= 2 mm) are resolved: the usual box
    assert turn_resolved(laplace).all()
    np.testing.assert_array_equal(
        rows.b[:, :2] - rows.a[:, :2], 2 * Vague().half_widths(laplace)[:, :2]
    )
    # a turn within 6 sd of zero leaves the CoR undetermined: the widest box
    unresolved = dataclasses.replace(laplace, q=laplace.q.copy())
    unresolved.q[0, 2] = 0.5 * TURN_RESOLVED_SD * laplace.sd[0, 2]
    wide = Vague().arrays(model.angle_mask, unresolved, unresolved)
    np.testing.assert_allclose(wide.b[0, :2] - wide.a[0, :2], 2 * MAX_HALF_WIDTH_M)
    np.testing.assert_array_equal(wide.b[1:], rows.b[1:])
    # flat on the CoR when asked, when the user puts a prior on it, and for chains
    assert Vague(rotation_measure="cor").arrays(model.angle_mask, laplace, laplace)[-1] is None
    on_cor = Custom({"rx": Normal(0.0, 0.01)}).arrays(model.angle_mask, laplace, laplace)
    assert on_cor.translation_measure is None
    on_angle = Custom({"dphi": Normal(0.7, 0.1)}).arrays(model.angle_mask, laplace, laplace)
    assert on_angle.translation_measure.all()
    chain = paper_chain(1)
    _, chain_obs = simulate(chain, "code-2021", 2, seed=3)
    chain_fit = ls.estimate("ls", chain_obs)
    assert Vague().arrays(chain.angle_mask, chain_fit, chain_fit).translation_measure is None
    with pytest.raises(ValueError, match="rotation_measure"):
        Vague(rotation_measure="haar")
    assert "flat on its translation" in Vague().statement()


def test_flat_on_the_translation_the_posterior_does_not_depend_on_the_box(monkeypatch):
    # the reason for the measure: where the turn is not resolved from zero
    # (5 deg at 10 mm), flat on the CoR, a wider box moves the turn's posterior
    # towards zero; flat on the translation it changes nothing once the box
    # holds the CoRs the data allow (exact quadrature, a coarse grid)
    from bayesik.bayes.priors import Vague
    from bayesik.models import RotationModel
    from bayesik.validate import quadrature, tails

    monkeypatch.setattr(quadrature, "ANGLE_NODES", 801)
    monkeypatch.setattr(quadrature, "LOG_SIGMA_NODES", 121)
    model = RotationModel()
    _, obs = simulate(model, tails.STRESS, 1, seed=4)
    laplace = ls.estimate("ls", obs)
    turn = {}
    for measure in ("translation", "cor"):
        rows = Vague(rotation_measure=measure).arrays(model.angle_mask, laplace, laplace)
        for box in (100.0, 1000.0):
            a, b = rows.a.copy(), rows.b.copy()
            a[:, :2], b[:, :2] = laplace.q[:, :2] - box, laplace.q[:, :2] + box
            (exact,) = quadrature.exact_marginals(obs, rows._replace(a=a, b=b), (0.025, 0.5, 0.975))
            turn[measure, box] = exact.quantiles[:, 2]
    sd = (turn["translation", 1000.0][2] - turn["translation", 1000.0][0]) / 3.92
    np.testing.assert_allclose(
        turn["translation", 100.0], turn["translation", 1000.0], atol=0.05 * sd
    )
    # flat on the CoR, the turn sits in a spike at zero that narrows with the box
    width = {box: turn["cor", box][2] - turn["cor", box][0] for box in (100.0, 1000.0)}
    assert width[100.0] < 0.1 * 3.92 * sd and width[100.0] > 5 * width[1000.0]
