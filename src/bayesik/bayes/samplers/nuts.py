"""BlackJAX NUTS with window adaptation: the reference sampler."""

from __future__ import annotations

from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
from blackjax.adaptation.base import get_filter_adapt_info_fn

from bayesik.bayes.samplers.base import NO_SHAPE, ProposalShape, identity


class NUTSSettings(NamedTuple):
    n_warmup: int = 1000
    n_draws: int = 1000
    target_acceptance_rate: float = 0.8


DEFAULT = NUTSSettings()


def sample_chain(
    rng_key,
    logdensity_fn,
    z0,
    settings: NUTSSettings = DEFAULT,
    shape: ProposalShape = NO_SHAPE,
    output_fn=identity,
):
    """One chain (the interface of :mod:`bayesik.bayes.samplers.base`); ``shape`` is
    not used: the step size and mass matrix are adapted."""
    key_warmup, key_sample = jax.random.split(rng_key)
    warmup = blackjax.window_adaptation(
        blackjax.nuts,
        logdensity_fn,
        target_acceptance_rate=settings.target_acceptance_rate,
        adaptation_info_fn=get_filter_adapt_info_fn(),
    )
    (state, parameters), _ = warmup.run(key_warmup, z0, num_steps=settings.n_warmup)
    kernel = blackjax.nuts(logdensity_fn, **parameters)

    def step(state, key):
        state, info = kernel.step(key, state)
        return state, (
            state.position,
            info.acceptance_rate,
            info.is_divergent,
            info.num_integration_steps,
        )

    keys = jax.random.split(key_sample, settings.n_draws)
    _, (positions, acceptance, divergent, steps) = jax.lax.scan(step, state, keys)
    return output_fn(positions.T), {
        "acceptance_rate": jnp.mean(acceptance),
        "n_divergent": jnp.sum(divergent),
        "mean_tree_size": jnp.mean(steps),
        "step_size": parameters["step_size"],
    }
