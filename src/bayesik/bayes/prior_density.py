"""The log density of every prior of :mod:`bayesik.bayes.priors`, in JAX.

One function, :func:`log_prior`, serves them all from their
:class:`~bayesik.bayes.priors.PriorArrays`; :func:`prior_parts` finds which of
its terms a batch of poses uses, so a compiled density computes only those.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax.scipy import special as jspecial

from bayesik.bayes._broadcast import along
from bayesik.bayes.priors import NORMAL, STUDENT_T, PriorArrays

PRIOR_PARTS = ("normal", "t", "uniform", "joint")
"""The terms :func:`log_prior` can hold: the three families and the joint factor."""


def prior_parts(rows: PriorArrays) -> tuple[str, ...]:
    """The terms of :data:`PRIOR_PARTS` that any pose of ``rows`` (NumPy) uses.

    A compiled log density may then leave the others out (``log_prior(...,
    parts)``): they would only be computed to be discarded.
    """
    family = np.asarray(rows.family)
    used = {
        "normal": np.any(family == NORMAL),
        "t": np.any(family == STUDENT_T),
        "uniform": np.any((family != NORMAL) & (family != STUDENT_T)),
        "joint": np.any(np.asarray(rows.joint_precision) != 0),
    }
    return tuple(part for part in PRIOR_PARTS if used[part])


def log_prior(q, log_sigma, row: PriorArrays, parts: tuple[str, ...] = PRIOR_PARTS):
    """Log prior density of poses ``q`` (p, ...) and ``log_sigma`` (...) of one pose's row.

    ``row`` fields come without the pose axis; further axes of ``q`` are batch
    axes (e.g. every proposal of a chain). Exact for the pose families; the
    noise part is up to a constant. ``-inf`` outside a uniform's support.
    Every branch is computed with parameters that are safe for it, so
    gradients stay finite (no NaN leaks through ``where``).

    A rotation's :attr:`~bayesik.bayes.priors.PriorArrays.translation_measure`
    weight is not here: the sampler's program carries it (it cancels the
    Jacobian of its translation coordinates), and so this is the density of
    a prior flat on the CoR.

    ``parts``: the terms of :data:`PRIOR_PARTS` to compute, at least those
    :func:`prior_parts` finds in the rows (a static argument under ``jit``);
    leaving out the unused ones changes no value (tested).
    """

    is_normal = row.family == NORMAL
    is_t = row.family == STUDENT_T
    is_uniform = ~(is_normal | is_t)
    scale = jnp.where(is_uniform, 1.0, row.b)
    z = (q - along(jnp.where(is_uniform, 0.0, row.a), q)) / along(scale, q)
    nu = jnp.where(is_t, row.c, 1.0)
    # each family's density, its constants per parameter (not per point); the
    # last family present is the default of the selection below
    terms = []
    if "normal" in parts:
        normal_const = -jnp.log(scale) - 0.5 * jnp.log(2 * jnp.pi)
        terms.append((is_normal, along(normal_const, q) - 0.5 * z**2))
    if "t" in parts:
        t_const = (
            jspecial.gammaln((nu + 1) / 2)
            - jspecial.gammaln(nu / 2)
            - 0.5 * jnp.log(nu * jnp.pi)
            - jnp.log(scale)
        )
        student = along(t_const, q) - along((nu + 1) / 2, q) * jnp.log1p(z**2 / along(nu, q))
        terms.append((is_t, student))
    if "uniform" in parts:
        low = jnp.where(is_uniform, row.a, 0.0)
        high = jnp.where(is_uniform, row.b, 1.0)
        inside = (q >= along(low, q)) & (q <= along(high, q))
        terms.append((is_uniform, jnp.where(inside, along(-jnp.log(high - low), q), -jnp.inf)))
    if not terms:
        raise ValueError(f"parts must name a family of {PRIOR_PARTS[:3]}, got {parts}")
    per_param = terms[-1][1]
    for is_family, density in reversed(terms[:-1]):
        per_param = jnp.where(along(is_family, q), density, per_param)
    in_range = (log_sigma >= row.log_sigma_low) & (log_sigma <= row.log_sigma_high)
    noise = jnp.where(in_range, row.log_sigma_slope * log_sigma, -jnp.inf)
    total = jnp.sum(per_param, axis=0) + noise
    if "joint" in parts:
        offset = q - along(row.joint_mean, q)
        total = total - 0.5 * jnp.einsum("i...,ij,j...->...", offset, row.joint_precision, offset)
    return total
