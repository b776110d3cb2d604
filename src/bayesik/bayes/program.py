"""The compiled program: every pose's chains in one jitted, vmapped call.

:func:`build_program` writes the exact log density of a pose's posterior in
standardised coordinates (likelihood from per-plate sufficient statistics,
:mod:`bayesik.bayes.likelihood`; prior from :mod:`bayesik.bayes.priors`),
runs ``n_chains`` chains of a sampler on it (the interface of
:mod:`bayesik.bayes.samplers.base`) and maps their draws back to the model's
parameters, vmapped once over every pose's chains; it is compiled once per
:class:`ProgramSpec` and batch shape (:func:`compiled`). :func:`configure_compilation_cache`
makes compiled programs persist across runs.
"""

from __future__ import annotations

import functools
import time
from collections import OrderedDict
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bayesik import kinematics
from bayesik.bayes import likelihood, rigid3d, tree
from bayesik.bayes._broadcast import along
from bayesik.bayes.prior_density import PRIOR_PARTS, log_prior
from bayesik.bayes.samplers import imh
from bayesik.bayes.samplers.base import ProposalShape
from bayesik.bayes.settings import settings_for
from bayesik.jax_cache import CACHE_VARIABLE, configure_compilation_cache  # noqa: F401

PILOT_STREAM = 0x9170
"""What a pose's key is folded with for its pilot chains (apart from the chains'
own keys, which split it)."""


class ProgramSpec(NamedTuple):
    """What fixes a compiled program (its cache key).

    ``kind``, ``lengths_m``: the model; ``sampler``: a name for
    :func:`~bayesik.bayes.settings.settings_for`; ``use_likelihood``: False
    samples the prior alone; ``cor_params``: a rotation's prior and draws are
    on its CoR (else on the translation); ``prior_terms``: the prior's terms
    the poses use (:func:`~bayesik.bayes.prior_density.prior_parts`), the only ones
    the log density computes; ``n_draws``: the draws per chain of the default
    sampler and its resamplings, if not their settings' own; ``folded``: some
    pose has a prior's bound to fold the IMH proposal across
    (:meth:`~bayesik.bayes.standardise.Standardisation.fold_plane`), so the
    program takes the bounds as four more arguments (a program without them is
    the one it always was, op for op); ``noise_scale``: the factor from the
    likelihood's sd to the sigma drawn (:func:`bayesik.models.marker_noise_scale`:
    a rotation's residual carries both frames' noise); ``pilot``: draws per
    chain of an independent IMH pilot run beside the chains (0: none), whose
    draws (``stats["pilot_draws"]``) decide the default sampler's routing
    (:mod:`bayesik.bayes.fallback`) without touching the draws kept;
    ``translation_measure``: with ``cor_params``, the prior's CoR box carries the
    weight ``|det(I - R)|`` (flat on the translation), which cancels the
    Jacobian below; ``tree``: a 3D tree's
    :class:`~bayesik.kinematics.tree.TreeModel` (``kind`` ``tree3d``), whose
    kinematics the likelihood evaluates, and ``haar``: its three-angle joints
    carry the Haar factor (:func:`bayesik.bayes.tree.haar_log_density`).
    """

    kind: str
    lengths_m: tuple
    sampler: str
    n_chains: int
    use_likelihood: bool = True
    cor_params: bool = False
    prior_terms: tuple = PRIOR_PARTS
    n_draws: int | None = None
    folded: bool = False
    noise_scale: float = 1.0
    pilot: int = 0
    translation_measure: bool = False
    tree: object = None
    haar: bool = False


class CentroidLine(NamedTuple):
    """A pose's :func:`~bayesik.bayes.likelihood.chain_marker_offset` linearised at its
    mode: the mode's angles, the offset's x and y there and their slopes in the angles."""

    angles: object
    offset: tuple
    slopes: tuple


def centroid_line(mode_angles, stats_row, lengths_m) -> CentroidLine:
    """The :class:`CentroidLine` of one pose (computed once per chain, not per step)."""

    def offset(angles):
        return likelihood.chain_marker_offset(angles, stats_row, lengths_m)

    return CentroidLine(mode_angles, offset(mode_angles), jax.jacfwd(offset)(mode_angles))


def curved_root(theta, line: CentroidLine, stats_row, lengths_m, centroid=1.0):
    """Chain poses ``theta`` (p + 1, ...) whose root is read at the markers' centroid,
    linearised as ``line`` says, turned into the root's own (see :func:`build_program`):
    the root less ``centroid`` times the curvature of
    :func:`~bayesik.bayes.likelihood.chain_marker_offset` about the mode."""
    n_links = lengths_m.shape[0]
    angles = theta[2 : 2 + n_links]
    now = likelihood.chain_marker_offset(angles, stats_row, lengths_m)
    at_mode, slopes, mode_angles = line.offset, line.slopes, line.angles
    # sums written out, as the offsets are: a tensordot there (not fused with the
    # elementwise work around it) doubled the cost of a chain3 log density
    root = [
        theta[k]
        - centroid
        * (
            now[k]
            - at_mode[k]
            - sum(slopes[k][j] * (angles[j] - mode_angles[j]) for j in range(n_links))
        )
        for k in (0, 1)
    ]
    return jnp.concatenate([root[0][None], root[1][None], theta[2:]])


@functools.lru_cache(maxsize=32)
def build_program(spec: ProgramSpec):
    """The jitted program of ``spec``: (keys, data) -> (draws, stats).

    The draws, (n_poses, p + 1, n_chains, n_draws) (the layout the diagnostics
    read), are of ``theta = mu + L z`` (pose in sampler coordinates, then
    sigma, not its log), the rotation's translation coordinates turned back
    into the CoR when the prior is on it (``cor_params``).

    Rotations are always sampled in translation coordinates ``(u, dphi)``,
    where the likelihood is Gaussian in ``u`` given the angle: the image of the
    origin is ``d = u + (I - R) a`` for the pose's anchor ``a``. With
    ``cor_params`` the prior is on the CoR ``r = a + (I - R)^-1 u`` and the
    target carries the Jacobian ``|dr/du| = 1 / (4 sin^2(dphi / 2))``, unless the
    prior carries its inverse (``translation_measure``): then the prior is flat
    in ``u`` on the image of the CoR's box.

    Chains are sampled, likewise, with the root at the markers' centroid
    ``c = r + f(phi)`` (``f``: :func:`~bayesik.bayes.likelihood.chain_marker_offset`)
    where the pose's ``centroid`` is 1: the root position enters every marker
    alike, so given the angles the likelihood is Gaussian in ``c`` about the
    measured centroid, whatever the angles, where in ``r`` its centre sweeps an
    arc as they turn (a banana, far into the tails at high noise). The
    standardisation is not changed: ``theta = mu + L z`` is read as
    ``(c - f(phi_mu) - f'(phi_mu) (phi - phi_mu), phi)``, whose map to
    ``(r, phi)`` subtracts the curvature of ``f`` from the root: triangular with
    unit diagonal, so the density needs no Jacobian, and the identity to first
    order at the mode. At sigma = 10 mm this raised the IMH's acceptance on
    chain1 from 0.75 to 0.93 and its bulk ESS of the pose from 150-1250 to
    1400-1970 of 2000 (``benchmarks/tails_by_route.py``).
    """
    kind, _, sampler, n_chains, use_likelihood, cor_params, prior_terms, n_draws, folded = spec[:9]
    noise_scale = spec.noise_scale
    module, settings = settings_for(sampler, kind, n_draws)
    lengths = jnp.asarray(spec.lengths_m)

    def log_prior_and_rss(u, log_sigma, stats_row, prior_row, anchor):
        # u (p, ...): components first, further axes are batch axes
        if kind == "chain":
            lp = log_prior(u, log_sigma, prior_row, prior_terms)
            return lp, likelihood.chain_rss(u, stats_row, lengths)
        if kind == "rigid3d":  # w about r_hat, Haar (times a matrix Fisher) on it, then t
            lp = log_prior(u, log_sigma, prior_row, prior_terms) + rigid3d.haar_log_density(u[:3])
            lp = lp + rigid3d.fisher_log_density(u[:3], stats_row.fisher)  # 0 under Haar
            lp = lp - stats_row.noise_rate * jnp.exp(-2 * log_sigma)  # a Gamma precision's rate
            return lp, rigid3d.rigid3d_rss(u, stats_row)
        if kind == "tree3d":
            lp = log_prior(u, log_sigma, prior_row, prior_terms)
            if spec.haar:
                lp = lp + tree.haar_log_density(u, spec.tree)
            return lp, tree.tree_rss(u, stats_row, spec.tree)
        angle = u[2]
        image = u[:2] + jnp.moveaxis(kinematics.translation_from_cor(anchor, angle, xp=jnp), -1, 0)
        rss = likelihood.rotation_rss_translation(jnp.concatenate([image, u[2:]]), stats_row)
        if not cor_params:
            return log_prior(u, log_sigma, prior_row, prior_terms), rss
        offset = kinematics.cor_from_translation(jnp.moveaxis(u[:2], 0, -1), angle, xp=jnp)
        cor = jnp.moveaxis(anchor + offset, -1, 0)
        lp = log_prior(jnp.concatenate([cor, u[2:]]), log_sigma, prior_row, prior_terms)
        if not spec.translation_measure:
            lp = lp - jnp.log(4 * jnp.sin(0.5 * angle) ** 2)  # log |dr/du|
        return lp, rss

    def one_chain(
        chain_key,
        pilot_key,
        stats_row,
        prior_row,
        mu,
        chol,
        n_coords,
        anchor,
        coupling,
        shift,
        noise_shape,
        centroid,
        *fold,
    ):
        # fold: the pose's bound (normal, offset, scale, power) when ``folded``, else nothing
        p = mu.shape[-1] - 1
        line = centroid_line(mu[2:p], stats_row, lengths) if kind == "chain" else None

        def to_theta(z):
            # z (p + 1,) or points components first (p + 1, m)
            theta = along(mu, z) + jnp.tensordot(chol, z, axes=1)
            if kind != "chain":
                return theta
            return curved_root(theta, line, stats_row, lengths, centroid)

        def logdensity(z):
            # z (p + 1,) or, for IMH, every proposal at once (p + 1, n_steps)
            theta = to_theta(z)
            lp, rss = log_prior_and_rss(theta[:p], theta[p], stats_row, prior_row, anchor)
            if not use_likelihood:
                return lp
            return lp + likelihood.gaussian_loglik(rss, theta[p], n_coords)

        def to_params(z):
            # points (p + 1, ...) -> the parameters and sigma, components first
            theta = to_theta(z)
            pose = theta[:p]
            if cor_params:  # the CoR a + (I - R)^-1 u
                offset = kinematics.cor_from_translation(
                    jnp.moveaxis(pose[:2], 0, -1), pose[2], xp=jnp
                )
                cor = jnp.moveaxis(anchor + offset, -1, 0)
                pose = jnp.concatenate([cor, pose[2:]])
            sigma = jnp.exp(theta[p:]) if noise_scale == 1.0 else noise_scale * jnp.exp(theta[p:])
            return jnp.concatenate([pose, sigma])

        z0 = jnp.zeros(p + 1)
        shape = ProposalShape(coupling * chol[p, p], shift, noise_shape, fold or None)
        # the pilot: the same chains, shorter, on a stream of their own, their
        # densities computed with the chains' own; they decide where the pose is
        # drawn, and their draws are never kept
        more = {"pilot_key": pilot_key, "pilot_draws": spec.pilot} if spec.pilot else {}
        return module.sample_chain(chain_key, logdensity, z0, settings, shape, to_params, **more)

    def chain_keys(key):
        keys = jax.random.split(key, n_chains)
        return keys, jax.random.split(jax.random.fold_in(key, PILOT_STREAM), n_chains)

    def pooled(draws, stats):
        # one pose's chains: draws (n_chains, p + 1, n_draws), stats chains first
        draws = jnp.moveaxis(draws, 0, 1)  # (p + 1, n_chains, n_draws)
        if imh.TAIL_STAT in stats:  # pooled over the chains: the proposal's fit
            stats = dict(stats)
            n_steps = settings.n_warmup + settings.n_draws * settings.thin
            stats["pareto_k"] = imh.pareto_k_hat(stats.pop(imh.TAIL_STAT), n_chains * n_steps)
        if spec.pilot:  # (n_chains, p + 1, pilot) -> (p + 1, n_chains, pilot)
            stats["pilot_draws"] = jnp.moveaxis(stats["pilot_draws"], 0, 1)
        return draws, stats

    def program(keys, *pose_args):
        # one vmap over every (pose, chain): a vmap of the chains inside a vmap of
        # the poses batches the samplers' nested loops twice, and took 1.6-1.8
        # times as long to trace
        n_poses = keys.shape[0]
        keys, pilot_keys = jax.vmap(chain_keys)(keys)  # (n_poses, n_chains, 2) each
        flat = jax.tree.map(lambda leaf: jnp.repeat(leaf, n_chains, axis=0), pose_args)
        chains = jax.vmap(one_chain)(
            keys.reshape(n_poses * n_chains, -1), pilot_keys.reshape(n_poses * n_chains, -1), *flat
        )
        by_pose = jax.tree.map(
            lambda leaf: leaf.reshape(n_poses, n_chains, *leaf.shape[1:]), chains
        )
        return jax.vmap(pooled)(*by_pose)

    return jax.jit(program)


COMPILED_KEPT = 64
"""Compiled executables kept (least recently used dropped): a long session that
meets many batch shapes does not hold every program it ever compiled."""

_COMPILED: OrderedDict = OrderedDict()


def compiled(program, args):
    """The compiled executable of ``program`` for these argument shapes, and its compile time."""
    # keyed on the program itself, not its id: the key keeps it alive, so an id
    # freed by build_program's cache can never bring back another program's code
    signature = (program,) + tuple((leaf.shape, leaf.dtype) for leaf in jax.tree.leaves(args))
    if signature in _COMPILED:
        _COMPILED.move_to_end(signature)
        return _COMPILED[signature], 0.0
    start = time.perf_counter()
    executable = program.lower(*args).compile()
    _COMPILED[signature] = executable
    while len(_COMPILED) > COMPILED_KEPT:
        _COMPILED.popitem(last=False)
    return executable, time.perf_counter() - start


def clear_compiled() -> None:
    """Forget every compiled program (they are rebuilt, or loaded from the persistent
    cache, when next needed)."""
    _COMPILED.clear()
    build_program.cache_clear()


def pose_keys(seed: int, pose_ids: np.ndarray) -> jax.Array:
    """One key per pose, ``fold_in(PRNGKey(seed), pose_id)``."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(pose_ids, dtype=jnp.uint32))
