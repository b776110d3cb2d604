"""One helper for the components-first arrays of the samplers and densities."""

from __future__ import annotations

import jax.numpy as jnp


def along(value, like):
    """``value`` (k,) or scalar, shaped to broadcast against ``like`` (k, ...).

    The densities take points components first, with any further (batch) axes
    after the first: a per-component value then needs trailing unit axes.
    """
    value = jnp.asarray(value)
    return value.reshape(value.shape + (1,) * (jnp.ndim(like) - 1)) if value.ndim else value
