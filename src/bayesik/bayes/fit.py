"""Fit posteriors for a batch of poses: one compiled program over (pose, chain).

:func:`fit_posterior` is the entry point. For every pose it

1. takes the ``ls`` fit (estimate, sigma-hat, Laplace covariance), combines it
   with the Gaussian parts of the prior, and standardises the parameters
   ``theta = (q, log sigma) = mu + L z`` so that the posterior of ``z`` is close
   to N(0, I);
2. runs ``n_chains`` chains of the chosen sampler on the exact posterior of
   ``z`` (likelihood from per-plate sufficient statistics, see
   :mod:`bayesik.bayes.likelihood`), vmapped over chains and poses and
   compiled once per model and batch shape;
3. maps the draws back and, for the default sampler, resamples any pose whose
   R-hat or ESS fails, first with an IMH chain four times as long, then, if
   that fails too, with NUTS, recording which it did.

Every pose's random key is ``fold_in(PRNGKey(seed), pose_id)``, so its draws
do not depend on the batch it was fitted in.

JAX runs in 64-bit floats inside :func:`fit_posterior` (``jax.enable_x64``,
scoped to the call: the process's own setting is left as it is). Importing
this module turns on a persistent compilation cache in ``~/.cache/bayesik/jax``
(``BAYESIK_JAX_CACHE`` names another folder, or ``off``), unless JAX already
has one (``JAX_COMPILATION_CACHE_DIR``).
"""

from __future__ import annotations

import functools
import os
import pathlib
import time
from functools import lru_cache
from typing import NamedTuple

import jax

_CACHE = os.environ.get("BAYESIK_JAX_CACHE", str(pathlib.Path.home() / ".cache/bayesik/jax"))
if _CACHE.lower() not in ("", "0", "off", "none") and not jax.config.jax_compilation_cache_dir:
    # compiled samplers persist across runs (set BAYESIK_JAX_CACHE=off to disable)
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from bayesik import kinematics, ls  # noqa: E402
from bayesik.bayes import diagnostics, likelihood  # noqa: E402
from bayesik.bayes._broadcast import along  # noqa: E402
from bayesik.bayes.posterior import ESS_MIN, RHAT_MAX, Posterior  # noqa: E402
from bayesik.bayes.priors import (  # noqa: E402
    NORMAL,
    PRIOR_PARTS,
    STUDENT_T,
    PriorArrays,
    log_prior,
    prior_by_name,
    prior_parts,
)
from bayesik.bayes.samplers import imh, metropolis, nuts  # noqa: E402
from bayesik.ls.result import LSResult  # noqa: E402
from bayesik.observation import ChainObservation, RotationObservation  # noqa: E402

SAMPLER_NAMES = ("default", "imh", "nuts", "metropolis-paper")
ROTATION_PARAMETERS = ("cor", "translation")
"""How a rotation is parameterised: by its CoR ``(rx, ry, dphi)`` (ours) or by the
translation of ``x -> R x + d``, ``(dx, dy, dphi)`` (the 2019/2021 code's)."""
DEFAULT_SAMPLER = "imh"
"""The sampler ``default`` runs (chosen by ESS per second, see benchmarks/)."""

FALLBACK_ESS = ESS_MIN
"""The default sampler resamples a pose whose bulk or tail ESS is below this."""

EXTENDED_IMH = imh.IMHSettings(n_warmup=4 * imh.DEFAULT.n_warmup, thin=4)
"""The first resampling of a pose that failed: the same IMH chain four times as
long, thinned to the same number of draws (cheap: no gradient, no tree)."""

FLAT_PRIOR_DRAWS = 500
"""Draws per chain of the default sampler when the pose prior is flat (uniform
families only, no joint factor). There the likelihood shapes the posterior,
the IMH proposal's log-gamma noise component fits it (acceptance ~0.94,
bulk ESS ~0.84 per draw against ~0.65 with the logistic), and 500 draws per
chain reach bulk ESS >= 1000 in as many poses as 600 did with the logistic
(``benchmarks/bench_proposal.py``). Under other priors the chain keeps ``imh.DEFAULT.n_draws``.
The few flat-prior poses where the logistic stays (dof < 2, or a noise prior
that excludes sigma-hat) draw 500 too, at the logistic's ~0.65 ESS per draw;
the fallback resamples those that fall below :data:`FALLBACK_ESS`."""

FLAT_PRIOR_SAMPLERS = ("imh", "imh-extended", "nuts-fallback")
"""The default sampler and its resamplings: they draw as many draws as each other."""

FALLBACK_NUTS = nuts.NUTSSettings(n_warmup=500, n_draws=imh.DEFAULT.n_draws)
"""The last resampling: NUTS, adapted in the standardised coordinates (where
500 warm-up steps suffice) and drawing as many draws as the default sampler."""

PIPELINE_CHUNKS = 4
"""A batch runs in about this many compiled calls (at most ``chunk_size`` poses
each), so that the diagnostics of one overlap the sampling of the next."""

RESAMPLE_BATCH = {"imh-extended": 8, "nuts-fallback": 8}
"""Resampled poses run in batches of exactly this size (padded), so each model
compiles one program per resampler, whatever the number of failed poses. Small,
as a few poses in a thousand fail: each padded slot costs a pose's sampling."""


class Standardisation(NamedTuple):
    """``theta = mu + L z`` per pose: ``mu`` (n, d), ``chol`` (n, d, d); ``ok`` (n,).

    ``anchor`` (n, 2), rotations only: the point about which the sampler's
    translation coordinates are taken (see :func:`to_translation_coordinates`).
    ``coupling`` (n,): how the spread of the pose scales with sigma, ``d log
    sd(q) / d log sigma``: 1 when the likelihood alone sets it, less when a
    Gaussian prior adds precision that does not scale with sigma (the IMH
    proposal copies it). ``shift`` (n, d - 1): ``d z_q / d z_s``, how the
    posterior mean of the pose moves with sigma in standardised units (0 unless
    a Gaussian prior pulls it away from the LS estimate). ``noise_shape`` (n,):
    ``k = dof / 2`` where the marginal of log sigma has the shape of
    ``sigma^-2 ~ Gamma(k)`` (the likelihood alone sets it: coupling 1, its mode
    inside the noise prior; and dof >= 2), which the IMH proposal then copies;
    0 elsewhere.
    """

    mu: np.ndarray
    chol: np.ndarray
    ok: np.ndarray
    anchor: np.ndarray
    coupling: np.ndarray
    shift: np.ndarray
    noise_shape: np.ndarray

    def subset(self, index) -> Standardisation:
        return Standardisation(*(field[index] for field in self))


def standardise(laplace: LSResult, prior: PriorArrays, n_coords: np.ndarray) -> Standardisation:
    """Laplace approximation of the posterior of (q, log sigma) under ``prior``.

    The likelihood's Laplace fit ``N(q_LS, sigma_hat^2 (J^T J)^-1)`` is combined
    with the precision of the prior's normal and t families; ``log sigma`` gets
    the marginal mode and curvature of ``sigma^-(dof - slope) exp(-RSS / 2
    sigma^2)``. It only has to be close: the samplers are exact.
    """
    n, p = laplace.q.shape
    cov = laplace.cov
    ok = np.all(np.isfinite(cov), axis=(-2, -1)) & np.isfinite(laplace.q).all(axis=-1)
    cov = np.where(ok[:, None, None], cov, np.eye(p))
    q_ls = np.where(ok[:, None], laplace.q, 0.0)
    is_t = prior.family == STUDENT_T
    nu = np.where(is_t, prior.c, 1.0)
    weight = np.where(
        prior.family == NORMAL, 1 / prior.b**2, np.where(is_t, (nu + 1) / (nu * prior.b**2), 0.0)
    )
    dof = np.maximum(n_coords - p - prior.log_sigma_slope, 1.0)
    rss = np.where(np.isfinite(laplace.rss) & (laplace.rss > 0), laplace.rss, 1e-12)
    low, high = prior.log_sigma_low, prior.log_sigma_high
    s_margin = 0.01 * (high - low)
    mode_s = 0.5 * np.log(rss / dof)
    mu_s = np.clip(mode_s, low + s_margin, high - s_margin)
    sd_s = 1 / np.sqrt(2 * dof)
    gamma_shaped = mu_s == mode_s
    # a noise prior that excludes the mode (e.g. one built around the true
    # sigma, which sigma-hat misses with few markers): the marginal of log
    # sigma then decays from the bound like exp(-g |s - bound|), g its slope there
    with np.errstate(over="ignore"):
        slope_low = dof - rss * np.exp(-2 * low)
        slope_high = rss * np.exp(-2 * high) - dof
    for bound, slope, inward in ((low, slope_low, 1.0), (high, slope_high, -1.0)):
        cut = np.isfinite(slope) & (slope * sd_s > 1.0)
        scale = np.minimum(1 / np.where(cut, slope, 1.0), 0.25 * (high - low))
        mu_s = np.where(cut, bound + inward * scale, mu_s)
        sd_s = np.where(cut, scale, sd_s)
        gamma_shaped &= ~cut
    # the likelihood's precision at sigma = exp(mu_s), plus the prior's
    with np.errstate(invalid="ignore", divide="ignore"):
        rescale = np.where(ok, laplace.sigma_hat_m**2 * np.exp(-2 * mu_s), 1.0)
    precision_ls = np.linalg.inv(cov) * rescale[:, None, None]
    precision = precision_ls + weight[..., None] * np.eye(p) + prior.joint_precision
    rhs = (
        np.einsum("nij,nj->ni", precision_ls, q_ls)
        + weight * np.where(weight > 0, prior.a, 0)
        + np.einsum("nij,nj->ni", prior.joint_precision, prior.joint_mean)
    )
    mu_q = np.linalg.solve(precision, rhs[..., None])[..., 0]
    # the share of the precision that scales with sigma^-2, and how the mean
    # moves with log sigma: d mu / ds = -2 P^-1 P_ls (q_ls - mu)
    coupling = np.trace(np.linalg.solve(precision, precision_ls), axis1=-2, axis2=-1) / p
    pull = np.einsum("nij,nj->ni", precision_ls, q_ls - mu_q)
    mean_slope = -2 * np.linalg.solve(precision, pull[..., None])[..., 0]
    # start inside every bounded support (a prior may exclude the LS point)
    uniform = (prior.family != NORMAL) & (prior.family != STUDENT_T)
    margin = 0.01 * (prior.b - prior.a)
    mu_q = np.where(uniform, np.clip(mu_q, prior.a + margin, prior.b - margin), mu_q)
    chol_q = np.linalg.cholesky(np.linalg.inv(precision))
    shift = np.linalg.solve(chol_q, mean_slope[..., None])[..., 0] * sd_s[:, None]
    shift = np.where(np.isfinite(shift) & ok[:, None], shift, 0.0)
    mu = np.concatenate([mu_q, mu_s[:, None]], axis=-1)
    chol = np.zeros((n, p + 1, p + 1))
    chol[:, :p, :p] = chol_q
    chol[:, p, p] = sd_s
    anchor = np.zeros((n, 2))  # set for rotations by to_translation_coordinates
    coupling = np.clip(coupling, 0, 1)
    # the gamma component where it fits: the likelihood alone sets the spread,
    # and dof >= 2 (below, the Wilson-Hilferty cube strays from the gamma)
    likelihood_shaped = gamma_shaped & (coupling > 0.99) & ok & (dof >= 2)
    noise_shape = np.where(likelihood_shaped, 0.5 * dof, 0.0)
    return Standardisation(mu, chol, ok & (n_coords > p), anchor, coupling, shift, noise_shape)


def _settings(sampler: str, kind: str):
    if sampler == "imh":
        return imh, imh.IMHSettings()
    if sampler == "imh-extended":
        return imh, EXTENDED_IMH
    if sampler == "nuts":
        return nuts, nuts.NUTSSettings()
    if sampler == "nuts-fallback":
        return nuts, FALLBACK_NUTS
    if sampler == "metropolis-paper":
        budget = metropolis.ROTATION_BUDGET if kind == "rotation" else metropolis.POSTURE_BUDGET
        return metropolis, budget
    raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLER_NAMES)}")


def prior_standardisation(prior: PriorArrays) -> Standardisation:
    """Standardise by the prior's own location and spread (for sampling the prior alone)."""
    uniform = (prior.family != NORMAL) & (prior.family != STUDENT_T)
    centre = np.where(uniform, 0.5 * (prior.a + prior.b), prior.a)
    spread = np.where(uniform, (prior.b - prior.a) / np.sqrt(12), prior.b)
    s_centre = 0.5 * (prior.log_sigma_low + prior.log_sigma_high)
    s_spread = (prior.log_sigma_high - prior.log_sigma_low) / np.sqrt(12)
    mu = np.concatenate([centre, s_centre[:, None]], axis=-1)
    chol = np.zeros(mu.shape + mu.shape[-1:])
    diagonal = np.concatenate([spread, s_spread[:, None]], axis=-1)
    chol[:, np.arange(mu.shape[1]), np.arange(mu.shape[1])] = diagonal
    # no likelihood: the pose's spread does not depend on sigma, nor its mean
    n = len(mu)
    ok = np.ones(n, dtype=bool)
    return Standardisation(
        mu, chol, ok, np.zeros((n, 2)), np.zeros(n), np.zeros(centre.shape), np.zeros(n)
    )


@lru_cache(maxsize=32)
def _program(
    kind: str,
    lengths_m: tuple,
    sampler: str,
    n_chains: int,
    use_likelihood: bool,
    cor_params: bool = False,
    prior_terms: tuple = PRIOR_PARTS,
    n_draws: int | None = None,
):
    """The jitted program for one model shape and sampler: (keys, data) -> (draws, stats).

    ``prior_terms``: the prior's terms the poses use (:func:`~bayesik.bayes.priors.prior_parts`);
    the log density computes only those. ``n_draws``: the draws per chain of
    the default sampler and its resamplings (:data:`FLAT_PRIOR_SAMPLERS`),
    if not their settings' own.

    The draws, (n_poses, p + 1, n_chains, n_draws) (the layout the diagnostics
    read), are of ``theta = mu + L z`` (pose in sampler coordinates, then
    sigma, not its log), the rotation's translation coordinates turned back
    into the CoR when the prior is on it (``cor_params``).

    Rotations are always sampled in translation coordinates ``(u, dphi)``,
    where the likelihood is Gaussian in ``u`` given the angle: the image of the
    origin is ``d = u + (I - R) a`` for the pose's anchor ``a``. With
    ``cor_params`` the prior is on the CoR ``r = a + (I - R)^-1 u`` and the
    target carries the Jacobian ``|dr/du| = 1 / (4 sin^2(dphi / 2))``.
    """
    module, settings = _settings(sampler, kind)
    if sampler in FLAT_PRIOR_SAMPLERS and n_draws is not None:
        settings = settings._replace(n_draws=n_draws)
    lengths = jnp.asarray(lengths_m)

    def log_prior_and_rss(u, log_sigma, stats_row, prior_row, anchor):
        # u (p, ...): components first, further axes are batch axes
        if kind == "chain":
            lp = log_prior(u, log_sigma, prior_row, prior_terms)
            return lp, likelihood.chain_rss(u, stats_row, lengths)
        angle = u[2]
        image = u[:2] + jnp.moveaxis(kinematics.translation_from_cor(anchor, angle, xp=jnp), -1, 0)
        rss = likelihood.rotation_rss_translation(jnp.concatenate([image, u[2:]]), stats_row)
        if not cor_params:
            return log_prior(u, log_sigma, prior_row, prior_terms), rss
        offset = kinematics.cor_from_translation(jnp.moveaxis(u[:2], 0, -1), angle, xp=jnp)
        cor = jnp.moveaxis(anchor + offset, -1, 0)
        log_jacobian = -jnp.log(4 * jnp.sin(0.5 * angle) ** 2)
        lp = log_prior(jnp.concatenate([cor, u[2:]]), log_sigma, prior_row, prior_terms)
        lp = lp + log_jacobian
        return lp, rss

    def one_pose(
        key, stats_row, prior_row, mu, chol, n_coords, anchor, coupling, shift, noise_shape
    ):
        p = mu.shape[-1] - 1

        def to_theta(z):
            # z (p + 1,) or points components first (p + 1, m)
            return along(mu, z) + jnp.tensordot(chol, z, axes=1)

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
            return jnp.concatenate([pose, jnp.exp(theta[p:])])

        keys = jax.random.split(key, n_chains)
        z0 = jnp.zeros(p + 1)
        if module is imh:
            extra = {
                "sd_s": coupling * chol[p, p],
                "shift": shift,
                "noise_shape": noise_shape,
                "batched": True,
            }
            # (p + 1, n_chains, n_draws): gathered from the proposals' parameters
            return jax.vmap(
                lambda k: module.sample_chain(
                    k, logdensity, z0, settings, output_fn=to_params, **extra
                ),
                out_axes=(1, 0),
            )(keys)
        z, chain_stats = jax.vmap(lambda k: module.sample_chain(k, logdensity, z0, settings))(keys)
        return to_params(jnp.moveaxis(z, -1, 0)), chain_stats

    return jax.jit(jax.vmap(one_pose))


def to_translation_coordinates(standard: Standardisation) -> Standardisation:
    """Carry a rotation's standardisation from CoR to translation coordinates.

    The coordinates are ``u = (I - R)(r - a)`` and the angle, about the anchor
    ``a`` = the CoR of ``mu``: ``mu`` maps to ``u = 0``, the covariance is
    carried by the Jacobian there (exact for a Laplace covariance at a mode),
    and moving the scene moves ``a`` with it, so the draws repeat to rounding.
    Poses where that is singular keep their CoR-space spread.
    """
    mu, chol = standard.mu, standard.chol
    anchor = mu[:, :2].copy()
    angle = mu[:, 2]
    moved = mu.copy()
    moved[:, :2] = 0.0
    jac = np.broadcast_to(np.eye(mu.shape[1]), chol.shape).copy()
    jac[:, :3, :3] = kinematics.translation_jacobian(np.zeros_like(anchor), angle)
    cov = jac @ chol @ np.swapaxes(jac @ chol, -1, -2)
    usable = standard.ok & np.all(np.isfinite(cov), axis=(-2, -1))
    usable &= np.abs(np.sin(0.5 * angle)) > 1e-6
    cov = np.where(usable[:, None, None], cov, chol @ np.swapaxes(chol, -1, -2))
    chol_u = np.linalg.cholesky(cov)
    jac = np.where(usable[:, None, None], jac, np.eye(mu.shape[1]))
    # the direction z moves in as sigma changes, in the new standardised units
    direction = np.concatenate([standard.shift, np.ones((len(mu), 1))], axis=-1)
    moved_direction = np.linalg.solve(chol_u, (jac @ chol @ direction[..., None]))[..., 0]
    shift = moved_direction[:, :-1] / moved_direction[:, -1:]
    return standard._replace(mu=moved, chol=chol_u, anchor=anchor, shift=shift)


_COMPILED: dict = {}


def _compiled(program, args):
    """The compiled executable of ``program`` for these argument shapes, and its compile time."""
    # keyed on the program itself, not its id: the key keeps it alive, so an id
    # freed by _program's cache can never bring back another program's code
    signature = (program,) + tuple((leaf.shape, leaf.dtype) for leaf in jax.tree.leaves(args))
    if signature in _COMPILED:
        return _COMPILED[signature], 0.0
    start = time.perf_counter()
    executable = program.lower(*args).compile()
    _COMPILED[signature] = executable
    return executable, time.perf_counter() - start


def pose_keys(seed: int, pose_ids: np.ndarray) -> jax.Array:
    """One key per pose, ``fold_in(PRNGKey(seed), pose_id)``."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(pose_ids, dtype=jnp.uint32))


def _pad(tree, size: int):
    def pad(x):
        x = np.asarray(x)
        if len(x) == size:
            return x
        return np.concatenate([x, np.repeat(x[-1:], size - len(x), axis=0)])

    return jax.tree.map(pad, tree)


def _run_sampler(
    obs,
    stats,
    prior_rows,
    standard,
    n_coords,
    keys,
    sampler,
    n_chains,
    chunk_size,
    progress,
    use_likelihood=True,
    cor_params=False,
    batch_size=None,
    finish=None,
    n_draws=None,
):
    """Every pose's draws, in chunks of compiled calls; returns ``(draws, stats,
    duration_s, compile_s)``; ``n_draws`` as for :func:`_program`.

    ``finish(theta, index)``, if given, turns a chunk's draws (poses ``index``)
    into what is returned for them. The compiled calls run asynchronously, so
    the next chunk is dispatched first: ``finish`` (e.g. the diagnostics) runs
    on this thread while the sampler runs on the cores it leaves free.
    """
    kind = obs.model.kind
    lengths = tuple(obs.model.lengths_m) if kind == "chain" else ()
    terms = prior_parts(prior_rows)
    program = _program(kind, lengths, sampler, n_chains, use_likelihood, cor_params, terms, n_draws)
    n = obs.n_poses
    # batch sizes are powers of two (padded) or ``batch_size``, so few programs
    # are compiled; a pose's draws do not depend on the batch it runs in
    # (tested). About PIPELINE_CHUNKS chunks, so that ``finish`` overlaps sampling.
    target = -(-n // PIPELINE_CHUNKS) if finish is not None else n
    size = batch_size or min(chunk_size, max(8, 1 << (target - 1).bit_length()))
    draw_parts, stat_parts = [], []
    compile_s = 0.0
    chunks = range(0, n, size)
    if progress:
        from tqdm.auto import tqdm

        chunks = tqdm(chunks, desc=f"B-IK {sampler}", unit="chunk", leave=False)

    def collect(pending) -> None:
        draws, chain_stats, index = pending
        count = index.stop - index.start
        theta = np.asarray(draws)[:count]  # waits for the chunk
        draw_parts.append(theta if finish is None else finish(theta, index))
        stat_parts.append({k: np.asarray(v)[:count] for k, v in chain_stats.items()})

    pending = None
    start = time.perf_counter()
    for lo in chunks:
        index = slice(lo, min(lo + size, n))
        args = _pad(
            (
                np.asarray(keys)[index],
                jax.tree.map(lambda x, i=index: x[i], stats),
                jax.tree.map(lambda x, i=index: x[i], prior_rows),
                standard.mu[index],
                standard.chol[index],
                n_coords[index],
                standard.anchor[index],
                standard.coupling[index],
                standard.shift[index],
                standard.noise_shape[index],
            ),
            size,
        )
        executable, seconds = _compiled(program, args)
        compile_s += seconds
        dispatched = (*executable(*args), index)  # returns at once; the work runs behind
        if pending is not None:
            collect(pending)
        pending = dispatched
    collect(pending)
    duration = time.perf_counter() - start - compile_s
    stats_all = {k: np.concatenate([part[k] for part in stat_parts]) for k in stat_parts[0]}
    return np.concatenate(draw_parts), stats_all, duration, compile_s


def _in_double_precision(function):
    """``function`` run with JAX's 64-bit floats on, for that call (and thread) only."""

    @functools.wraps(function)
    def run(*args, **kwargs):
        with jax.enable_x64(True):
            return function(*args, **kwargs)

    return run


@_in_double_precision
def fit_posterior(
    obs: ChainObservation | RotationObservation,
    prior="vague",
    sampler: str = "default",
    seed: int = 0,
    pose_ids=None,
    centre: LSResult | None = None,
    oracle_noise=None,
    oracle_pose=None,
    n_chains: int = 4,
    chunk_size: int = 1024,
    fallback: bool = True,
    progress: bool = False,
    use_likelihood: bool = True,
    rotation_parameters: str = "cor",
) -> Posterior:
    """B-IK: posterior draws of every pose in ``obs``.

    Parameters
    ----------
    obs : ChainObservation or RotationObservation
    prior : str or prior object
        A name from :data:`bayesik.bayes.priors.PRIOR_NAMES` or an instance
        (e.g. :class:`~bayesik.bayes.priors.Custom`).
    sampler : {"default", "imh", "nuts", "metropolis-paper"}
    seed : int
    pose_ids : array of int, optional
        Identifies each pose's random stream (default ``arange(n)``): pass the
        simulation or frame indices so results do not depend on batching.
    centre : LSResult, optional
        The LS result the prior centres on (default: ``ls`` on ``obs``). If it
        has a Laplace covariance, the sampler is standardised on it too.
    oracle_noise, oracle_pose : optional
        Named oracles for the priors that use the truth (see :mod:`bayesik.oracle`).
    n_chains : int
    chunk_size : int
        Poses per compiled call (memory is proportional to it).
    fallback : bool
        For the default sampler: resample every pose whose R-hat exceeds 1.01
        or whose bulk or tail ESS is below 400 with a four times longer IMH
        chain (``sample_stats["extended"]``), and with NUTS where that fails
        too (``sample_stats["fallback"]``).
    progress : bool
        Show a progress bar on stderr.
    use_likelihood : bool
        False samples the prior alone (a prior check): the markers are then
        used only through what the prior itself uses (e.g. the LS centre).
    rotation_parameters : {"cor", "translation"}
        For a rotation: the parameters the prior is on and the draws are of,
        the CoR ``(rx, ry, dphi)`` or, as in the 2019/2021 code, the translation
        ``(dx, dy, dphi)`` of ``x -> R x + d`` (then ``centre`` and
        ``oracle_pose`` given as CoR are converted). Either way the sampler
        moves in translation coordinates.

    Returns
    -------
    Posterior
    """
    prior = prior_by_name(prior) if isinstance(prior, str) else prior
    name = DEFAULT_SAMPLER if sampler == "default" else sampler
    _settings(name, obs.model.kind)  # validate early
    if n_chains < 2:
        raise ValueError("at least 2 chains are needed for R-hat")
    if rotation_parameters not in ROTATION_PARAMETERS:
        raise ValueError(
            f"unknown rotation_parameters {rotation_parameters!r}; "
            f"choose one of {', '.join(ROTATION_PARAMETERS)}"
        )
    rotation = obs.model.kind == "rotation"
    translation = rotation and rotation_parameters == "translation"
    cor_params = rotation and not translation
    # standardise on the given centre when it carries a Laplace fit (e.g. the
    # best of several LS starts), else on a fresh ``ls`` fit
    has_laplace = (
        centre is not None
        and centre.cov is not None
        and centre.q.shape == (obs.n_poses, obs.model.n_params)
    )
    laplace = centre if has_laplace else ls.estimate("ls", obs)
    centre = laplace if centre is None else centre
    param_names = obs.model.param_names
    if translation:
        laplace, centre = ls.as_translation(laplace), ls.as_translation(centre)
        param_names = ls.TRANSLATION_PARAM_NAMES
        if oracle_pose is not None:
            oracle_pose = oracle_pose.transformed(ls.translation_pose)
    angle_mask = obs.model.angle_mask
    prior_rows = prior.arrays(angle_mask, centre, laplace, oracle_noise, oracle_pose)
    stats = (
        likelihood.chain_plate_stats(obs)
        if obs.model.kind == "chain"
        else likelihood.rotation_plate_stats(obs)
    )
    n_coords = stats.n_coords.astype(float)
    standard = (
        standardise(laplace, prior_rows, n_coords)
        if use_likelihood
        else prior_standardisation(prior_rows)
    )
    if cor_params:
        standard = to_translation_coordinates(standard)
    pose_ids = np.arange(obs.n_poses) if pose_ids is None else np.asarray(pose_ids)
    if pose_ids.shape != (obs.n_poses,):
        raise ValueError(f"pose_ids must have shape ({obs.n_poses},), got {pose_ids.shape}")
    keys = pose_keys(seed, pose_ids)
    p = obs.model.n_params
    found = np.empty((3, obs.n_poses, p + 1))  # R-hat, bulk ESS, tail ESS
    # decided once for the call (first pass and resamplings alike), from the
    # pose prior's families: the same for every pose under every bayesik prior
    flat = use_likelihood and prior_parts(prior_rows) == ("uniform",)
    n_draws = FLAT_PRIOR_DRAWS if flat else None

    def finish(theta, index):
        # a chunk's draws (poses, p + 1, chains, draws) and their diagnostics,
        # computed while the next chunk samples
        unusable = ~standard.ok[index]
        if unusable.any():
            theta = np.array(theta)  # writable
            theta[unusable] = np.nan
        found[:, index] = diagnostics.summary(theta)
        return theta

    draws, chain_stats, duration, compile_s = _run_sampler(
        obs,
        stats,
        prior_rows,
        standard,
        n_coords,
        keys,
        name,
        n_chains,
        chunk_size,
        progress,
        use_likelihood,
        cor_params,
        finish=finish,
        n_draws=n_draws,
    )
    chain_stats["extended"] = np.zeros(obs.n_poses, dtype=bool)
    chain_stats["fallback"] = np.zeros(obs.n_poses, dtype=bool)
    chain_stats["identifiable"] = standard.ok
    posterior = Posterior(
        name,
        prior.name,
        param_names,
        angle_mask,
        np.moveaxis(draws[:, :p], 1, -1),
        draws[:, p],
        duration,
        compile_s,
        chain_stats,
    )
    # the cached diagnostics, as the property would compute them (the same
    # rows: each row's numbers do not depend on the block it is in, tested)
    posterior.__dict__["_diagnostics"] = tuple(found)
    if fallback and use_likelihood and sampler == "default" and name != "nuts":
        inputs = (
            (obs, stats, prior_rows, standard, n_coords, keys, n_chains, chunk_size, progress),
            n_draws,
        )
        posterior = _fall_back(posterior, inputs, cor_params)
    return posterior


def _fall_back(posterior: Posterior, inputs: tuple, cor_params: bool) -> Posterior:
    """Resample the poses whose diagnostics fail: first with IMH four times as long
    (``sample_stats["extended"]``), then what still fails with NUTS (``"fallback"``).

    ``inputs`` are the sampler's, ``((obs, stats, prior_rows, standard, n_coords,
    keys, n_chains, chunk_size, progress), n_draws)``.
    """
    standard = inputs[0][3]
    for sampler, flag in (("imh-extended", "extended"), ("nuts-fallback", "fallback")):
        failed = ~posterior.converged(RHAT_MAX, FALLBACK_ESS) & standard.ok
        if failed.any():
            posterior = _resample(posterior, failed, sampler, inputs, cor_params)
            posterior.sample_stats[flag] = failed
    return posterior


def _resample(posterior, failed, sampler, inputs, cor_params) -> Posterior:
    """``posterior`` with the poses ``failed`` drawn again by ``sampler``."""
    (obs, stats, prior_rows, standard, n_coords, keys, n_chains, chunk_size, progress), n_draws = (
        inputs
    )
    index = np.flatnonzero(failed)
    sub = jax.tree.map(lambda x: np.asarray(x)[index], (stats, prior_rows))
    sub_standard = standard.subset(index)
    theta, new_stats, duration, compile_s = _run_sampler(
        obs.subset(index),
        sub[0],
        sub[1],
        sub_standard,
        n_coords[index],
        np.asarray(keys)[index],
        sampler,
        n_chains,
        chunk_size,
        progress,
        True,
        cor_params,
        RESAMPLE_BATCH[sampler],
        n_draws=n_draws,
    )
    p = obs.model.n_params
    n_draws = posterior.draws.shape[2]
    if theta.shape[-1] < n_draws:
        raise RuntimeError(f"the {sampler} resampling drew fewer draws than the default sampler")
    rows = theta[..., -n_draws:]  # (poses, p + 1, chains, draws)
    # every pose's draws in the same layout, components first
    full = np.concatenate(
        [np.moveaxis(posterior.draws, -1, 1), posterior.sigma_draws[:, None]], axis=1
    )
    full[index] = rows
    stats_out = dict(posterior.sample_stats)
    for key, value in new_stats.items():
        merged = np.zeros((obs.n_poses,) + value.shape[1:])
        if key in posterior.sample_stats:
            merged[:] = posterior.sample_stats[key]
        merged[index] = value
        stats_out[key] = merged
    result = Posterior(
        posterior.sampler,
        posterior.prior,
        posterior.param_names,
        posterior.angle_mask,
        np.moveaxis(full[:, :p], 1, -1),
        full[:, p],
        posterior.duration_s + duration,
        posterior.compile_s + compile_s,
        stats_out,
    )
    # the diagnostics of the poses kept are known already: recompute only the
    # replaced ones (the cached property is filled in, as it would fill itself)
    replaced = diagnostics.summary(rows)
    kept = tuple(np.array(value) for value in posterior._diagnostics)
    for whole, part in zip(kept, replaced, strict=True):
        whole[index] = part
    result.__dict__["_diagnostics"] = kept
    return result
