"""The vectorised independence sampler is blackjax.irmh, and samplers hit known targets."""

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesik.bayes.samplers import imh
from bayesik.bayes.samplers.base import ProposalShape

pytestmark = pytest.mark.usefixtures("x64")  # these tests call JAX directly


def irmh_chain(rng_key, logdensity_fn, z0, settings, sd_s=0.0, shift=0.0, noise_shape=0.0):
    """The same chain with ``blackjax.irmh``, step by step: the reference.

    Returns the positions (n_draws, dim) and the acceptance rate.
    """
    dim = z0.shape[-1]
    algorithm = blackjax.irmh(
        logdensity_fn,
        lambda key: imh.proposal_draw(key, dim, sd_s, settings, shift, noise_shape),
        # blackjax passes (from_state, to_state); an independent proposal's
        # density depends on the destination only
        lambda from_state, to_state: imh.proposal_logdensity(
            to_state.position, sd_s, settings, shift, noise_shape
        ),
    )

    def step(state, key):
        state, info = algorithm.step(key, state)
        return state, (state.position, info.is_accepted)

    keys = jax.random.split(rng_key, settings.n_warmup + settings.n_draws * settings.thin)
    _, (positions, accepted) = jax.lax.scan(step, algorithm.init(z0), keys)
    kept = slice(settings.n_warmup, None)
    return positions[kept][:: settings.thin], {"acceptance_rate": jnp.mean(accepted[kept])}


def banana(z):
    # a skewed, heavier-tailed target near N(0, I), as posteriors are
    return -0.5 * jnp.sum(z**2) - 0.3 * z[0] * z[1] ** 2 / (1 + z[1] ** 2) - 0.02 * z[2] ** 4


@pytest.mark.parametrize(
    "thin, noise_shape, q_dof", [(1, 0.0, 0.0), (3, 0.0, 0.0), (1, 1.5, 0.0), (1, 1.5, 5.0)]
)
def test_vectorised_imh_is_the_blackjax_chain(thin, noise_shape, q_dof):
    settings = imh.IMHSettings(n_warmup=20, n_draws=2000 // thin, thin=thin, q_dof=q_dof)
    key = jax.random.PRNGKey(3)
    z0 = jnp.zeros(4)
    # a proposal whose mean moves with z_s, as under a Gaussian prior
    shift = jnp.array([0.3, -0.2, 0.1])
    shape = ProposalShape(0.2, shift, noise_shape)
    ours, our_stats = jax.jit(
        lambda k: imh.sample_chain(k, banana, z0, settings, shape, batched=False, step_keys=True)
    )(key)
    theirs, their_stats = jax.jit(
        lambda k: irmh_chain(k, banana, z0, settings, 0.2, shift, noise_shape)
    )(key)
    # same keys, same proposals, same accept rule: the same chain (a rounding
    # difference in the acceptance ratio could flip a borderline step; none may)
    assert ours.shape == (4, 2000 // thin)
    ours = ours.T
    np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), rtol=0, atol=1e-12)
    assert float(our_stats["acceptance_rate"]) == float(their_stats["acceptance_rate"])


def test_imh_samples_a_standard_normal():
    settings = imh.IMHSettings(n_warmup=20, n_draws=20000)
    draws, stats = jax.jit(
        lambda k: imh.sample_chain(
            k, lambda z: -0.5 * jnp.sum(z**2, axis=0), jnp.zeros(3), settings
        )
    )(jax.random.PRNGKey(0))
    draws = np.asarray(draws).T
    # 20000 draws at ESS/N ~ 0.8: moments within ~4 standard errors
    assert np.all(np.abs(draws.mean(axis=0)) < 4 / np.sqrt(16000))
    assert np.all(np.abs(draws.var(axis=0) - 1) < 4 * np.sqrt(2 / 16000))
    assert float(stats["acceptance_rate"]) > 0.8


def test_imh_output_fn_gives_the_chain_mapped_components_first():
    settings = imh.IMHSettings(n_warmup=0, n_draws=300)
    z0 = jnp.zeros(3)

    def batched(z):  # (3, n) -> (n,): narrower than the proposal, its mode at z0,
        # so the chain sits at z0 for its first steps (the start's output is used)
        return -2.0 * jnp.sum(z**2, axis=0) - 0.02 * z[2] ** 4

    def output_fn(z):  # (3, m) -> (2, m)
        return jnp.stack([jnp.exp(z[0]), z[1] + z[2]])

    key = jax.random.PRNGKey(5)
    shape = ProposalShape(sd_s=0.2)
    plain, _ = imh.sample_chain(key, batched, z0, settings, shape)
    mapped, _ = imh.sample_chain(key, batched, z0, settings, shape, output_fn)
    plain = np.asarray(plain)
    assert plain.shape == (3, 300) and np.all(plain[:, 0] == 0.0)
    assert mapped.shape == (2, 300)
    np.testing.assert_allclose(np.asarray(mapped), np.asarray(output_fn(plain)), rtol=1e-15)


@pytest.mark.parametrize("dof", [3.0, 8.0])
def test_the_t_pose_component_is_scipy_s_multivariate_t(dof):
    from scipy import stats

    z_q = np.random.default_rng(0).normal(size=(3, 7)) * 2.0
    z_s, sd_s, q_scale = 0.4, 0.2, 1.3
    ours = imh._pose_logdensity(jnp.asarray(z_q), z_s, sd_s, q_scale, dof)
    width = q_scale * np.exp(sd_s * z_s)
    t = stats.multivariate_t(loc=np.zeros(3), shape=width**2 * np.eye(3), df=dof)
    # the pose densities leave out the normal's dim / 2 log(2 pi)
    np.testing.assert_allclose(np.asarray(ours), t.logpdf(z_q.T) + 1.5 * np.log(2 * np.pi))


@pytest.mark.parametrize("k", [0.5, 1.5, 8.0])
def test_the_gamma_component_density_is_that_of_its_draws(k):
    # z_s = -3 sqrt(k) log(a), a = 1 - 1/(9k) + Z / (3 sqrt(k)): P(z_s <= t) = 1 - Phi(Z(t))
    from scipy import integrate, stats

    root = 3 * np.sqrt(k)

    def density(z):
        return float(np.exp(imh._gamma_logdensity(jnp.asarray(z), k)))

    def cdf(t):
        return stats.norm.sf((np.exp(-t / root) - 1 + 1 / (9 * k)) * root)

    mass = integrate.quad(density, -np.inf, np.inf, epsabs=1e-12)[0]
    assert mass == pytest.approx(cdf(np.inf), abs=1e-9)  # a <= 0 carries the rest
    for t in (-3.0, -1.0, 0.0, 0.5, 2.0, 6.0):
        assert integrate.quad(density, -np.inf, t, epsabs=1e-12)[0] == pytest.approx(
            cdf(t), abs=1e-9
        )
    # the draws, from uniforms, follow the same law
    uniform = np.random.default_rng(1).uniform(size=200_000)
    draws = np.asarray(imh._log_sigma_from_uniform(jnp.asarray(uniform), k, 0.7))
    valid = draws[np.isfinite(draws)]
    assert 1 - len(valid) / len(draws) == pytest.approx(1 - cdf(np.inf), abs=3e-3)
    assert stats.kstest(valid, lambda t: cdf(t) / cdf(np.inf)).pvalue > 1e-3


def test_the_gamma_component_is_near_the_gamma_and_heavier_in_both_tails():
    # exactly: sigma^-2 ~ Gamma(k) gives z_s = sqrt(k) log(k / G), G ~ Gamma(k, 1)
    from scipy import integrate, special

    def exact_log(z, k):
        log_g = np.log(k) - z / np.sqrt(k)
        return k * log_g - np.exp(log_g) - special.gammaln(k) - 0.5 * np.log(k)

    def ours_log(z, k):
        return float(imh._gamma_logdensity(jnp.asarray(z), k))

    def total_variation(k):
        gap = integrate.quad(
            lambda z: abs(np.exp(ours_log(z, k)) - np.exp(exact_log(z, k))), -30, 30, limit=200
        )[0]
        return 0.5 * gap

    distances = [total_variation(k) for k in (1.0, 2.5, 8.0, 32.0)]
    # Wilson and Hilferty's cube of a normal is asymptotically exact in k: the
    # distance shrinks as k grows; at the smallest k fit_posterior uses it for
    # (1: dof 2) it must stay small, or the component would not fit the
    # posterior's noise better than the logistic it replaces
    assert all(b < a for a, b in zip(distances, distances[1:], strict=False)), distances
    assert distances[0] < 0.05 and distances[-1] < 0.01, distances
    for k in (1.0, 2.5, 8.0):
        for z in (-12.0, 12.0):  # far tails: the proposal's density is the larger
            assert ours_log(z * np.sqrt(k), k) > exact_log(z * np.sqrt(k), k)


@pytest.mark.parametrize(
    "draw",
    [
        lambda rng, n: rng.normal(size=n),  # light tails: k < 0.5
        lambda rng, n: np.log(np.abs(rng.standard_t(2, size=n))),  # about 0.5
        lambda rng, n: 0.9 * rng.exponential(size=n),  # a Pareto tail of shape 0.9
        lambda rng, n: np.log(rng.uniform(size=n)),  # bounded ratios: k < 0
    ],
)
def test_pareto_k_hat_is_arvizs(draw):
    import arviz

    rng = np.random.default_rng(4)
    n_chains, n_steps = 4, 520
    log_weights = draw(rng, n_chains * n_steps)
    _, expected = arviz.psislw(log_weights.copy(), normalize=False)
    # as the program has them: each chain's, pooled
    pooled = jnp.asarray(log_weights.reshape(n_chains, n_steps))
    found = float(imh.pareto_k_hat(pooled, n_chains * n_steps))
    np.testing.assert_allclose(found, float(expected), rtol=1e-10)


def test_an_imh_chain_reports_the_tails_of_its_importance_ratios():
    # a proposal (standard normal) lighter-tailed than the target (t, 3 dof): k-hat
    # over 0.5; a target lighter than the proposal: k-hat below 0
    def k_hat(logdensity):
        settings = imh.IMHSettings(n_warmup=0, n_draws=4000, wide_weight=1e-12)
        _, stats = imh.sample_chain(jax.random.PRNGKey(1), logdensity, jnp.zeros(2), settings)
        n = settings.n_draws
        return float(imh.pareto_k_hat(stats[imh.TAIL_STAT], n))

    heavy = k_hat(lambda z: -2.0 * jnp.log1p(jnp.sum(z**2, axis=0) / 3))
    light = k_hat(lambda z: -jnp.sum(z**2, axis=0))
    assert heavy > 0.5 and light < 0.0, (heavy, light)
