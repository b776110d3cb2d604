"""Random-walk Metropolis with the paper's budgets (its PyMC2 Metropolis, batched).

Postures: 100,000 iterations, burn-in 10,000, thinning 5; rotation: 10,000,
5,000 and 3 (the paper's text). Proposals are normal in the Laplace-
standardised coordinates with the optimal scale 2.38 / sqrt(dim).
"""

from __future__ import annotations

from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp

from bayesik.bayes.samplers.base import NO_SHAPE, ProposalShape, identity


class MetropolisSettings(NamedTuple):
    n_iter: int = 100_000
    n_burn: int = 10_000
    thin: int = 5


POSTURE_BUDGET = MetropolisSettings(100_000, 10_000, 5)
ROTATION_BUDGET = MetropolisSettings(10_000, 5_000, 3)


def sample_chain(
    rng_key,
    logdensity_fn,
    z0,
    settings: MetropolisSettings = POSTURE_BUDGET,
    shape: ProposalShape = NO_SHAPE,
    output_fn=identity,
):
    """One chain (the interface of :mod:`bayesik.bayes.samplers.base`); ``shape`` is
    not used: the proposal is the same normal for every pose."""
    dim = z0.shape[-1]
    algorithm = blackjax.additive_step_random_walk.normal_random_walk(
        logdensity_fn, jnp.full(dim, 2.38 / jnp.sqrt(dim))
    )
    n_kept = (settings.n_iter - settings.n_burn) // settings.thin

    def one(state, key):
        state, info = algorithm.step(key, state)
        return state, info.is_accepted

    def burn(state, key):
        return one(state, key)[0], None

    def thinned(state, key):
        state, accepted = jax.lax.scan(one, state, jax.random.split(key, settings.thin))
        return state, (state.position, jnp.mean(accepted))

    key_burn, key_keep = jax.random.split(rng_key)
    state = algorithm.init(z0)
    state, _ = jax.lax.scan(burn, state, jax.random.split(key_burn, settings.n_burn))
    _, (positions, acceptance) = jax.lax.scan(thinned, state, jax.random.split(key_keep, n_kept))
    return output_fn(positions.T), {"acceptance_rate": jnp.mean(acceptance)}
