"""Independence Metropolis-Hastings with a Laplace proposal shaped like the posterior.

In coordinates standardised by the Laplace fit (:func:`bayesik.bayes.fit.standardise`)
the posterior of ``z = (z_q, z_s)`` is close to this: ``z_s`` (log sigma)
roughly standard, and, given sigma, ``z_q ~ N(0, (sigma / sigma_0)^2 I)``
with ``sigma / sigma_0 = exp(sd_s z_s)``. The proposal copies that structure:

    z_s ~ Logistic(0, s_scale), or, for a pose with noise shape k > 0,
          log sigma under sigma^-2 ~ Gamma(k)    (see below)
    z_q | z_s ~ N(0, (q_scale exp(sd_s z_s))^2 I)

mixed with a component ``wide`` times wider (logistic in ``z_s``). Where the
likelihood alone sets the spread (a flat pose prior), the posterior of a
linear model is exactly ``sigma^-2 ~ Gamma(k)``, ``k = dof / 2``, and the
pose Gaussian given sigma: the proposal draws ``sigma^-2`` by Wilson and
Hilferty's cube of a normal, ``k (1 - 1/(9k) + Z / (3 sqrt k))^3``, whose
density is exact (a normal through a monotone map) and whose tails in log
sigma are heavier than the gamma's on both sides for any ``k > 1/3``; a
pose's only departures from the proposal are then the kinematics' curvature
(acceptance and ESS per draw with and without it:
``benchmarks/bench_proposal.py``). Elsewhere (a Gaussian prior on the pose,
a noise prior that excludes the mode) the logistic stays: it is symmetric
and heavier-tailed than any of these.

Where a prior's bound cuts the posterior (``shape.fold``, from
:meth:`~bayesik.bayes.standardise.Standardisation.fold_plane`), the
standardisation is centred on the mode restricted to the box and the proposal
is folded across the bound, a half-space ``n . z <= h`` of ``z``: a draw
beyond it is reflected back, ``z - 2 (n . z - h) n``, so every proposal lies in
the support, and the proposal's density at ``z`` is ``q(z) + q(R z)``, exact
(the reflection is an isometry). For a Gaussian truncated at a bound through
the centre this is the truncated Gaussian itself; inside, the importance
weight is at most that of the unfolded proposal. Where the Gaussian's mean
lies beyond the bound (the mode rests on it), the posterior across the bound
is nearer an exponential than a half normal: the proposal's component along
``n`` is then a Laplace (the quantile of the same normal) of the truncated
normal's mean distance, scaled with sigma as that distance is.

Its marginal in ``z_q`` has the Student-t-like tails of the posterior,
acceptance is high, and each step costs one log-density evaluation, a few
random numbers and no gradient. As the proposal does not depend on the
state, a chain's proposals, random numbers and log densities are computed
all at once, components first, and only the accept/reject recursion is
sequential. The chain is exact (``blackjax.irmh``, tested); where
the Laplace fit is poor, acceptance and ESS drop, the diagnostics say so, and
:func:`bayesik.bayes.fit_posterior` resamples the pose with NUTS.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from bayesik.bayes._broadcast import along
from bayesik.bayes.samplers.base import NO_SHAPE, ProposalShape, identity


class IMHSettings(NamedTuple):
    """``n_warmup`` steps discarded, then ``n_draws * thin`` steps of which every
    ``thin``-th is kept (``n_draws`` per chain); proposal widths.

    With probability ``wide_weight`` a draw comes from a component ``wide``
    times wider, so the proposal's tails stay heavier than the posterior's
    where the Laplace fit is poor (keeping the chain from sticking there).
    """

    n_warmup: int = 20
    n_draws: int = 600
    q_scale: float = 1.0
    s_scale: float = 0.7
    wide_weight: float = 0.05
    wide: float = 2.0
    thin: int = 1
    q_dof: float = 0.0
    """0: the pose component given sigma is normal; > 0: a multivariate Student t
    of this many degrees of freedom (a normal over the root of a chi-square),
    except across a fold's Laplace, which stays as it is."""


def _log_sigma_from_uniform(uniform, noise_shape, s_scale):
    """``z_s`` of the main component from its uniform: logistic, or where ``noise_shape``
    k > 0, log sigma under the Wilson-Hilferty form of ``sigma^-2 ~ Gamma(k)``."""
    logistic = s_scale * jnp.log(uniform / (1 - uniform))
    k = jnp.where(noise_shape > 0, noise_shape, 1.0)
    root = 3 * jnp.sqrt(k)
    cube_root = 1 - 1 / (9 * k) + jax.scipy.special.ndtri(uniform) / root
    # cube_root <= 0 has no sigma: NaN, rejected (probability 4.9% at k = 1/2, the
    # least k fit_posterior uses it with, 0.4% at k = 1, 3e-6 at k = 2.5)
    gamma = -root * jnp.log(jnp.where(cube_root > 0, cube_root, jnp.nan))
    return jnp.where(noise_shape > 0, gamma, logistic)


def _reflected(z, fold):
    """``z`` (dim, ...) reflected across the plane ``n . z = h`` of ``fold = (n, h, ...)``."""
    normal, offset = fold[:2]
    excess = jnp.tensordot(normal, z, axes=1) - offset
    return z - 2 * excess * along(normal, z)


def _folded(z, fold):
    """``z`` beyond the bound of ``fold`` reflected back inside; the rest as they are."""
    normal, offset = fold[:2]
    return jnp.where(jnp.tensordot(normal, z, axes=1) > offset, _reflected(z, fold), z)


def proposal_from_noise(
    normals,
    uniforms,
    sd_s,
    settings: IMHSettings,
    shift=0.0,
    noise_shape=0.0,
    fold=None,
    mixing=None,
):
    """Proposals from their randomness: ``normals`` (dim - 1, ...) standard normal,
    ``uniforms`` (2, ...) on (0, 1); returns (dim, ...), components first.
    ``fold``: ``(normal, offset, scale, power)``, a bound to fold the proposal
    across (None: none; see :func:`sample_chain`). ``mixing`` (...):
    ``sqrt(nu / chi2_nu)`` of each proposal where ``settings.q_dof = nu > 0``."""
    wide = uniforms[1] < settings.wide_weight
    widen = jnp.where(wide, settings.wide, 1.0)
    z_s = jnp.where(
        wide,
        settings.wide * settings.s_scale * jnp.log(uniforms[0] / (1 - uniforms[0])),
        _log_sigma_from_uniform(uniforms[0], noise_shape, settings.s_scale),
    )
    width = widen * settings.q_scale * jnp.exp(sd_s * z_s)
    if settings.q_dof > 0:
        width = width * (mixing if fold is None else jnp.where(fold[2] > 0, 1.0, mixing))
    z_q = along(shift, normals) * z_s + width * normals
    if fold is not None:
        # across the bound, a Laplace of the same normal (its quantile)
        normal, _, scale, power = fold
        t = jnp.tensordot(normal[:-1], normals, axes=1)
        laplace = -jnp.sign(t) * (jnp.log(2.0) + jax.scipy.special.log_ndtr(-jnp.abs(t)))
        across = widen * scale * jnp.exp(power * sd_s * z_s) * laplace
        z_q = z_q + jnp.where(scale > 0, across - width * t, 0.0) * along(normal[:-1], z_q)
    z = jnp.concatenate([z_q, z_s[None]], axis=0)
    return z if fold is None else _folded(z, fold)


def _uniform(key, shape):
    return jax.random.uniform(key, shape, minval=1e-12, maxval=1 - 1e-12)


def _mixing(rng_key, settings: IMHSettings, shape):
    """``sqrt(nu / chi2_nu)`` (shape), the t's scale, where ``settings.q_dof = nu > 0``;
    None where the pose component is normal."""
    if settings.q_dof <= 0:
        return None
    chi2 = 2 * jax.random.gamma(rng_key, settings.q_dof / 2, shape)
    return jnp.sqrt(settings.q_dof / chi2)


def proposal_draw(
    rng_key, dim: int, sd_s, settings: IMHSettings, shift=0.0, noise_shape=0.0, fold=None
):
    key_u, key_n = jax.random.split(rng_key)
    normals, uniforms = jax.random.normal(key_n, (dim - 1,)), _uniform(key_u, (2,))
    mixing = _mixing(jax.random.fold_in(rng_key, 1), settings, ())
    return proposal_from_noise(normals, uniforms, sd_s, settings, shift, noise_shape, fold, mixing)


def _logistic_logdensity(z_s, s_scale):
    x = z_s / s_scale
    return -x - 2 * jnp.log1p(jnp.exp(-x)) - jnp.log(s_scale)


def _gamma_logdensity(z_s, noise_shape):
    # z_s = -3 sqrt(k) log(a), a = 1 - 1/(9k) + Z / (3 sqrt(k)), Z standard normal
    k = jnp.where(noise_shape > 0, noise_shape, 1.0)
    root = 3 * jnp.sqrt(k)
    cube_root = jnp.exp(-z_s / root)
    normal = (cube_root - 1 + 1 / (9 * k)) * root
    return -0.5 * normal**2 - 0.5 * jnp.log(2 * jnp.pi) - z_s / root


def _pose_logdensity(z_q, z_s, sd_s, q_scale, dof=0.0):
    """The pose component's log density given ``z_s``, less ``dim / 2 log(2 pi)``:
    normal, or where ``dof > 0`` the multivariate t."""
    dim = z_q.shape[0]
    log_width = jnp.log(q_scale) + sd_s * z_s
    radius2 = jnp.sum(z_q**2, axis=0) * jnp.exp(-2 * log_width)
    if dof <= 0:
        return -dim * log_width - 0.5 * radius2
    log_norm = (
        jax.scipy.special.gammaln((dof + dim) / 2)
        - jax.scipy.special.gammaln(dof / 2)
        - 0.5 * dim * jnp.log(dof / 2)
    )
    return log_norm - dim * log_width - 0.5 * (dof + dim) * jnp.log1p(radius2 / dof)


def _pose_density_of(z_q, z_s, sd_s, q_scale, settings: IMHSettings, fold):
    """:func:`_pose_logdensity` of ``settings``'s family: the t's, normal across a
    fold's Laplace."""
    t = _pose_logdensity(z_q, z_s, sd_s, q_scale, settings.q_dof)
    if settings.q_dof <= 0 or fold is None:
        return t
    return jnp.where(fold[2] > 0, _pose_logdensity(z_q, z_s, sd_s, q_scale), t)


def _across_correction(z_q, z_s, sd_s, widen, settings: IMHSettings, fold):
    """What the Laplace across a fold's bound changes in a component's log density:
    its density of ``t = n . z_q`` less the normal's (0 where the fold has no scale)."""
    normal, _, scale, power = fold
    t = jnp.tensordot(normal[:-1], z_q, axes=1)
    log_width = jnp.log(widen * settings.q_scale) + sd_s * z_s
    gaussian = -0.5 * jnp.log(2 * jnp.pi) - log_width - 0.5 * t**2 * jnp.exp(-2 * log_width)
    log_scale = jnp.log(widen * jnp.where(scale > 0, scale, 1.0)) + power * sd_s * z_s
    laplace = -jnp.log(2.0) - log_scale - jnp.abs(t) * jnp.exp(-log_scale)
    return jnp.where(scale > 0, laplace - gaussian, 0.0)


def proposal_logdensity(z, sd_s, settings: IMHSettings, shift=0.0, noise_shape=0.0, fold=None):
    """Log density of the proposal mixture at ``z`` (dim, ...), up to a constant.

    With ``fold``, at ``z`` inside the bound: ``q(z) + q(R z)``, ``R`` the
    reflection across it (where the fold's normal is 0, no bound: ``q(z)``)."""
    unfolded = _unfolded_logdensity(z, sd_s, settings, shift, noise_shape, fold)
    if fold is None:
        return unfolded
    mirrored = _unfolded_logdensity(_reflected(z, fold), sd_s, settings, shift, noise_shape, fold)
    return jnp.where(jnp.any(fold[0] != 0), jnp.logaddexp(unfolded, mirrored), unfolded)


def _unfolded_logdensity(z, sd_s, settings: IMHSettings, shift=0.0, noise_shape=0.0, fold=None):
    z_s = z[-1]
    z_q = z[:-1] - along(shift, z[:-1]) * z_s
    main_s = jnp.where(
        noise_shape > 0,
        _gamma_logdensity(z_s, noise_shape),
        _logistic_logdensity(z_s, settings.s_scale),
    )
    main = main_s + _pose_density_of(z_q, z_s, sd_s, settings.q_scale, settings, fold)
    wide = _logistic_logdensity(z_s, settings.wide * settings.s_scale) + _pose_density_of(
        z_q, z_s, sd_s, settings.wide * settings.q_scale, settings, fold
    )
    if fold is not None:
        main = main + _across_correction(z_q, z_s, sd_s, 1.0, settings, fold)
        wide = wide + _across_correction(z_q, z_s, sd_s, settings.wide, settings, fold)
    return jnp.logaddexp(
        jnp.log1p(-settings.wide_weight) + main, jnp.log(settings.wide_weight) + wide
    )


DEFAULT = IMHSettings()

TAIL_STAT = "log_weights"
"""The statistic a chain returns its log importance ratios under (every step's; -inf
for a zero ratio). The program pools them over the pose's chains into ``pareto_k``
and drops them."""


def tail_size(n: int) -> int:
    """The Pareto tail of ``n`` ratios, as PSIS takes it: ``ceil(min(n / 5, 3 sqrt n))``."""
    return int(math.ceil(min(n / 5.0, 3.0 * math.sqrt(n))))


def _gpd_shape(tail):
    """The generalised Pareto shape k of ``tail`` (m,), sorted ascending, positive: the
    empirical Bayes estimate of Zhang & Stephens (2009) with the weakly informative
    prior of Vehtari et al. (2024), as ``arviz.psislw`` computes it."""
    n = tail.shape[0]
    m_est = 30 + int(n**0.5)
    b = 1 - jnp.sqrt(m_est / (jnp.arange(1, m_est + 1, dtype=tail.dtype) - 0.5))
    b = b / (3 * tail[int(n / 4 + 0.5) - 1]) + 1 / tail[-1]
    k = jnp.mean(jnp.log1p(-b[:, None] * tail), axis=1)
    length = n * (jnp.log(-(b / k)) - k - 1)
    weights = 1 / jnp.sum(jnp.exp(length - length[:, None]), axis=1)
    weights = jnp.where(weights >= 10 * jnp.finfo(tail.dtype).eps, weights, 0.0)
    b_post = jnp.sum(b * weights) / jnp.sum(weights)
    k_post = jnp.mean(jnp.log1p(-b_post * tail))
    return (n * k_post + 10 * 0.5) / (n + 10)


def pareto_k_hat(log_weights, n_total: int):
    """Pareto k-hat of ``n_total`` importance ratios from their log values (any shape
    and order; -inf for a zero ratio), as
    ``arviz.psislw`` estimates it (tested against it). Below 0.5 the ratios have a
    variance; over 0.7 (Vehtari et al. 2024, for these sample sizes) the proposal's
    tails are too light for the target and an independence chain mixes badly
    there, whatever its R-hat. inf with fewer than 5 positive ratios in the tail."""
    m = tail_size(n_total)
    x = jax.lax.top_k(log_weights.ravel(), m + 1)[0]  # descending
    x = x - x[0]
    cutoff = jnp.maximum(x[m], jnp.log(jnp.finfo(x.dtype).tiny))
    tail = jnp.exp(x[:m][::-1]) - jnp.exp(cutoff)
    enough = jnp.sum(x[:m] > cutoff) > 4
    safe = jnp.where(tail > 0, tail, jnp.finfo(x.dtype).tiny)
    return jnp.where(enough & jnp.all(tail > 0), _gpd_shape(safe), jnp.inf)


def _step_randomness(
    rng_key, dim: int, sd_s, settings: IMHSettings, shift=0.0, noise_shape=0.0, fold=None
):
    """The proposal and acceptance uniform of one step, drawn as ``blackjax.irmh`` draws them."""
    key_proposal, key_accept = jax.random.split(rng_key)
    proposal = proposal_draw(key_proposal, dim, sd_s, settings, shift, noise_shape, fold)
    return proposal, jax.random.uniform(key_accept)


def _chain_randomness(
    rng_key,
    n_steps: int,
    dim: int,
    sd_s,
    settings: IMHSettings,
    shift=0.0,
    noise_shape=0.0,
    fold=None,
):
    """Every step's proposal (dim, n_steps) and acceptance uniform, in three bulk draws.

    The logistic's uniform is drawn in double precision (its tails come from
    the uniform's smallest values); the normals, the mixture's choice and the
    acceptance uniform in single precision, then widened: half the random
    words, which are most of the chain's cost (threefry). Their grid (2^-24)
    moves an acceptance probability or a normal quantile by at most ~6e-8, and
    cuts the normals' tails at ~5.7 sd (a mass of ~1e-8), far below the
    Monte Carlo error of any summary.
    """
    key_n, key_u, key_s = jax.random.split(rng_key, 3)
    single = jax.random.uniform(key_u, (2, n_steps), dtype=jnp.float32).astype(float)
    single = single + 2.0**-25  # on (0, 1): the midpoints of the grid
    normals = jax.random.normal(key_n, (dim - 1, n_steps), dtype=jnp.float32).astype(float)
    uniforms = jnp.stack([_uniform(key_s, (n_steps,)), single[0]])
    mixing = _mixing(jax.random.fold_in(rng_key, 1), settings, (n_steps,))
    proposals = proposal_from_noise(
        normals, uniforms, sd_s, settings, shift, noise_shape, fold, mixing
    )
    return proposals, single[1]


def sample_chain(
    rng_key,
    logdensity_fn,
    z0,
    settings: IMHSettings = DEFAULT,
    shape: ProposalShape = NO_SHAPE,
    output_fn=identity,
    *,
    batched: bool = True,
    step_keys: bool = False,
    pilot_key=None,
    pilot_draws: int = 0,
):
    """One chain (the interface of :mod:`bayesik.bayes.samplers.base`).

    ``shape`` gives the proposal its sd of log sigma, ``sd_s`` (see the
    module doc), the slope of the pose's mean in ``z_s``, ``shift`` (the
    proposal's mean is ``shift z_s``), ``noise_shape``, the k of the gamma
    component in ``z_s`` (0: the logistic), and optionally ``fold``, a bound to
    fold the proposal across: ``(normal, offset, scale, power)``, the half-space
    ``normal . z <= offset`` and, where ``scale > 0``, a Laplace across it in
    place of the normal, of scale ``scale exp(power sd_s z_s)`` (see the
    module doc and :meth:`~bayesik.bayes.standardise.Standardisation.fold_plane`).

    Because an independence proposal does not depend on the state, every
    step's proposal and its importance weight ``log pi(z) - log q(z)`` are
    computed at once, vectorised, and only the accept/reject recursion on
    those scalars runs sequentially.

    ``batched``: ``logdensity_fn`` takes every proposal at once, components
    first (dim, n_steps) -> (n_steps,), so each operation runs over all steps
    (several times faster than vmapping a function of one point); False
    vmaps it over single points. The randomness is drawn in bulk; with
    ``step_keys`` it is drawn step by step as ``blackjax.irmh`` draws it, and
    the chain is the one ``blackjax.irmh`` produces with the same keys
    (``tests/test_samplers.py``).

    With ``pilot_draws`` > 0, a second chain of ``n_warmup + pilot_draws``
    steps (unthinned) runs from the same start on the randomness of
    ``pilot_key``, its proposals' densities computed in the same call as the
    chain's: its draws come back as ``stats["pilot_draws"]`` (k, pilot_draws)
    (the default sampler's pilot, :mod:`bayesik.bayes.fallback`).

    Returns ``output_fn`` of the chain's positions, components first (k,
    n_draws): computed once per proposal, then gathered, with no transposes.
    """
    sd_s, shift, noise_shape = shape.sd_s, shape.shift, shape.noise_shape
    fold = None if shape.fold is None else tuple(shape.fold)
    dim = z0.shape[-1]
    n_steps = settings.n_warmup + settings.n_draws * settings.thin
    if step_keys:
        keys = jax.random.split(rng_key, n_steps)
        proposals, uniforms = jax.vmap(
            lambda k: _step_randomness(k, dim, sd_s, settings, shift, noise_shape, fold)
        )(keys)
        proposals = proposals.T
    else:
        proposals, uniforms = _chain_randomness(
            rng_key, n_steps, dim, sd_s, settings, shift, noise_shape, fold
        )
    every = proposals
    if pilot_draws:
        if step_keys:
            raise ValueError("a pilot chain draws its randomness in bulk only")
        pilot_steps = settings.n_warmup + pilot_draws
        pilot_proposals, pilot_uniforms = _chain_randomness(
            pilot_key, pilot_steps, dim, sd_s, settings, shift, noise_shape, fold
        )
        every = jnp.concatenate([proposals, pilot_proposals], axis=1)
    density = logdensity_fn(every) if batched else jax.vmap(logdensity_fn, 1)(every)
    log_q = proposal_logdensity(every, sd_s, settings, shift, noise_shape, fold)
    every_weight = density - log_q
    log_weight = every_weight[:n_steps]
    start_q = proposal_logdensity(z0, sd_s, settings, shift, noise_shape, fold)
    start_weight = logdensity_fn(z0) - start_q
    index, accepted = _accept_reject(log_weight, uniforms, start_weight)
    kept = index[settings.n_warmup :: settings.thin]
    stats = {
        "acceptance_rate": jnp.mean(accepted[settings.n_warmup :]),
        # the log importance ratios of the chain's proposals (i.i.d. from the
        # proposal): the program pools them over the chains into a Pareto k-hat
        TAIL_STAT: jnp.where(jnp.isnan(log_weight), -jnp.inf, log_weight),
    }
    # before the first acceptance the chain sits at z0
    values, start = output_fn(proposals), output_fn(z0[:, None])
    if pilot_draws:
        pilot_index, _ = _accept_reject(every_weight[n_steps:], pilot_uniforms, start_weight)
        pilot_kept = pilot_index[settings.n_warmup :]
        stats["pilot_draws"] = _held(output_fn(pilot_proposals), pilot_kept, start)
    return _held(values, kept, start), stats


def _held(values, kept, start):
    """The chain's positions: ``values`` (k, n) at the proposals ``kept`` held, and
    ``start`` (k, 1) where none was accepted yet (-1)."""
    return jnp.where(kept >= 0, jnp.take(values, jnp.maximum(kept, 0), axis=1), start)


def _accept_reject(log_weight, uniforms, start_weight):
    """The independence chain's accept/reject recursion over its proposals' log
    importance ratios: each step's index of the proposal held (-1: the start) and
    whether it accepted."""

    def step(carry, inputs):
        index, weight = carry
        new_weight, uniform, t = inputs
        # blackjax's rule: accept with probability min(1, exp(log ratio))
        ratio = jnp.where(jnp.isnan(new_weight - weight), -jnp.inf, new_weight - weight)
        accept = uniform < jnp.minimum(jnp.exp(ratio), 1.0)
        index = jnp.where(accept, t, index)
        weight = jnp.where(accept, new_weight, weight)
        return (index, weight), (index, accept)

    steps = jnp.arange(log_weight.shape[0])
    _, (index, accepted) = jax.lax.scan(
        step, (jnp.array(-1), start_weight), (log_weight, uniforms, steps)
    )
    return index, accepted
