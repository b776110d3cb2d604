"""The vectorised independence sampler is blackjax.irmh, and samplers hit known targets."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesik.bayes.samplers import imh

pytestmark = pytest.mark.usefixtures("x64")  # these tests call JAX directly


def banana(z):
    # a skewed, heavier-tailed target near N(0, I), as posteriors are
    return -0.5 * jnp.sum(z**2) - 0.3 * z[0] * z[1] ** 2 / (1 + z[1] ** 2) - 0.02 * z[2] ** 4


@pytest.mark.parametrize("thin", [1, 3])
def test_vectorised_imh_is_the_blackjax_chain(thin):
    settings = imh.IMHSettings(n_warmup=20, n_draws=2000 // thin, thin=thin)
    key = jax.random.PRNGKey(3)
    z0 = jnp.zeros(4)
    # a proposal whose mean moves with z_s, as under a Gaussian prior
    shift = jnp.array([0.3, -0.2, 0.1])
    ours, our_stats = jax.jit(
        lambda k: imh.sample_chain(k, banana, z0, settings, 0.2, shift, step_keys=True)
    )(key)
    theirs, their_stats = jax.jit(
        lambda k: imh.sample_chain_blackjax(k, banana, z0, settings, 0.2, shift)
    )(key)
    # same keys, same proposals, same accept rule: the same chain (a rounding
    # difference in the acceptance ratio could flip a borderline step; none may)
    assert ours.shape == (2000 // thin, 4)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), rtol=0, atol=1e-12)
    assert float(our_stats["acceptance_rate"]) == float(their_stats["acceptance_rate"])


def test_imh_samples_a_standard_normal():
    settings = imh.IMHSettings(n_warmup=20, n_draws=20000)
    draws, stats = jax.jit(
        lambda k: imh.sample_chain(k, lambda z: -0.5 * jnp.sum(z**2), jnp.zeros(3), settings, 0.0)
    )(jax.random.PRNGKey(0))
    draws = np.asarray(draws)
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
    plain, _ = imh.sample_chain(key, batched, z0, settings, 0.2, batched=True)
    mapped, _ = imh.sample_chain(key, batched, z0, settings, 0.2, batched=True, output_fn=output_fn)
    plain = np.asarray(plain)
    assert np.all(plain[0] == 0.0)
    assert mapped.shape == (2, 300)
    np.testing.assert_allclose(np.asarray(mapped), np.asarray(output_fn(plain.T)), rtol=1e-15)
