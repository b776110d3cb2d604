"""Exact draws of a whole trajectory: an independence chain on its Laplace approximation,
NUTS where that chain does not mix.

The proposal is the Gaussian of :class:`~.laplace.TrajectoryLaplace` (mean
the mode, precision the Gauss–Newton curvature there), drawn in one backward
pass over the frames for all draws at once (:func:`.banded.draw`); each
chain accepts or keeps by the ratio of the exact posterior to the proposal
(Metropolis independence sampler), so the draws are of the exact posterior of
the trajectory given the hyperparameters, which stay at their type-II ML
values. The proposal's fit is judged by the Pareto k-hat of the importance
ratios and by the acceptance rate; R-hat and ESS of every coordinate at every
frame by :func:`bayesik.bayes.diagnostics.summary`. Where they fail
(:attr:`TrajectoryPosterior.ok`) but the proposal fits, the default sampler
runs the chains :data:`EXTENDED_THIN` times as long, thinned; where that fails
too, or the proposal does not fit, it draws again by NUTS
(BlackJAX, step size and a diagonal mass matrix adapted over
:data:`NUTS_WARMUP` steps) in the coordinates the Laplace factor whitens:
``state = mode + L^-T u``, a constant Jacobian, so ``u`` is near standard
normal wherever the Laplace approximation is near right.

Every draw has its own key (chain, then draw) and is computed in a block of
:data:`BLOCK_DRAWS` proposals of the same compiled program, so a draw's bits
do not depend on how many are asked for (the first ``n`` draws of a longer
run are those of a run of ``n``).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from bayesik.bayes.diagnostics import summary
from bayesik.bayes.posterior import ESS_MIN, RHAT_MAX
from bayesik.bayes.quantiles import draw_quantile
from bayesik.bayes.samplers.imh import pareto_k_hat
from bayesik.trajectory import banded
from bayesik.trajectory.fit import ChainObserve, SegmentwiseObserve, TrajectoryFit
from bayesik.trajectory.laplace import LOG_2PI, Spec, neg_log_posterior
from bayesik.trajectory.threads import map_x64

BLOCK_DRAWS = 50
"""Proposals drawn and weighed at once (the last block padded): memory per
block is ``BLOCK_DRAWS`` trajectories of states."""

PARETO_K_MAX = 0.5
"""The independence chain's draws are kept where the Pareto k-hat of its
importance ratios is at most this (the ratios then have a finite variance):
stricter than the per-frame sampler's 0.7, because over a whole trajectory
(hundreds of dimensions and more) a proposal a little too light-tailed in
every frame adds up. Measured: a 1-link chain, 8 frames at sigma = 30 mm, 4 x
5000 IMH draws had k-hat 0.66, R-hat 1.006 and tail ESS 408, yet its 97.5%
quantiles sat up to 0.54 posterior sd from importance sampling's (NUTS's:
0.17); at 10 mm (k-hat 0.39) it agreed with long NUTS within 0.10 sd."""

SAMPLERS = ("default", "imh", "nuts")

EXTENDED_THIN = 4
"""Where the first independence chains fit (k-hat within :data:`PARETO_K_MAX`)
but fall short of R-hat or ESS, the default sampler runs them this many times
as long, keeping every this-many-th state, before it turns to NUTS."""
NUTS_WARMUP = 500


@dataclass(frozen=True, eq=False)
class TrajectoryPosterior:
    """Draws of a trajectory's posterior.

    Attributes
    ----------
    q : ndarray, shape (n_chains, n_draws, T, d)
        Poses (m, rad; angles unwrapped).
    velocity : ndarray, shape (n_chains, n_draws, T, d)
        Their time derivatives (m/s, rad/s).
    sampler : str
        ``"imh"``, ``"imh-extended"`` (:data:`EXTENDED_THIN` times as long,
        thinned) or ``"nuts"``: which drew them.
    acceptance : ndarray, shape (n_chains,)
        The independence chains' acceptance rate, or NUTS's mean acceptance.
    pareto_k : float
        Of the importance ratios of every IMH proposal, pooled (NaN for NUTS).
    divergences : int
        NUTS's divergent transitions (0 for IMH).
    rhat_max, ess_bulk_min, ess_tail_min : float
        Over every coordinate and velocity at every frame.
    imh_diagnostics : dict or None
        Where the default sampler drew again: the last IMH pass's
        ``pareto_k``, ``rhat_max``, ``ess_bulk_min``, ``ess_tail_min`` (why it
        was not kept).
    fit : TrajectoryFit
    duration_s : float
    per_frame : dict
        ``rhat``, ``ess_bulk`` and ``ess_tail``, each (T, 2 d): every
        coordinate, then every velocity, at every frame.
    """

    q: np.ndarray
    velocity: np.ndarray
    sampler: str
    acceptance: np.ndarray
    pareto_k: float
    divergences: int
    rhat_max: float
    ess_bulk_min: float
    ess_tail_min: float
    imh_diagnostics: dict | None
    fit: TrajectoryFit
    duration_s: float
    per_frame: dict = dataclasses.field(default_factory=dict)

    def diagnostics(self) -> dict:
        """``pareto_k``, ``rhat_max``, ``ess_bulk_min`` and ``ess_tail_min``."""
        return {
            "pareto_k": self.pareto_k,
            "rhat_max": self.rhat_max,
            "ess_bulk_min": self.ess_bulk_min,
            "ess_tail_min": self.ess_tail_min,
        }

    @property
    def proposal_fits(self) -> bool:
        """The Pareto k-hat is at most :data:`PARETO_K_MAX` (always True for NUTS,
        which has no proposal to fit)."""
        return self.sampler == "nuts" or bool(self.pareto_k <= PARETO_K_MAX)

    @property
    def ok(self) -> bool:
        """R-hat at most 1.01 and bulk and tail ESS at least 400 for every coordinate and
        velocity at every frame, the proposal fitting (IMH) and no divergence (NUTS)."""
        return (
            self.proposal_fits
            and self.divergences == 0
            and self.rhat_max <= RHAT_MAX
            and min(self.ess_bulk_min, self.ess_tail_min) >= ESS_MIN
        )

    def interval(self, what: str = "q", prob: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Equal-tailed interval of ``q`` or ``velocity``, each (T, d)."""
        draws = getattr(self, what).reshape((-1,) + self.q.shape[2:])
        tail = (1 - prob) / 2
        low, high = draw_quantile(draws, [tail, 1 - tail], axis=0)
        return low, high


@functools.partial(jax.jit, static_argnums=(0,))
def _propose(spec: Spec, keys, mean, operators, log_det, hyper, markers, mask):
    """Proposals from ``keys`` (n,): states (n, T, D), their log importance ratios and
    the acceptance uniforms (n,), all from each draw's own key; then the states again
    as (T, D, n), the layout the diagnostics read (transposed here in cache-sized
    tiles, where on the host it cost more than the proposals' density)."""
    shape = mean.shape
    split = jax.vmap(jax.random.split)(keys)
    # single-precision normals, then widened (twice as fast; the density below is
    # that of the widened values): as the per-frame IMH draws its normals
    z = jax.vmap(lambda key: jax.random.normal(key, shape, dtype=jnp.float32))(split[:, 0])
    z = z.astype(mean.dtype)  # (n, T, D)
    uniform = jax.vmap(jax.random.uniform)(split[:, 1])
    states = banded.draw_with(operators, mean, jnp.moveaxis(z, 0, -1))
    size = shape[0] * shape[1]
    log_proposal = -0.5 * jnp.sum(z**2, axis=(1, 2)) + 0.5 * log_det - 0.5 * size * LOG_2PI
    log_target = -jax.vmap(lambda s: neg_log_posterior(spec, s, hyper, markers, mask))(states)
    return states, log_target - log_proposal, uniform, jnp.moveaxis(states, 0, -1)


@functools.partial(jax.jit, static_argnums=(3,))
def _draw_keys(key, chain, first, count: int):
    """The keys of draws ``first .. first + count - 1`` of ``chain`` (compiled: op by op
    the two folds cost some 8 ms a block)."""
    chain_key = jax.random.fold_in(key, chain)
    return jax.vmap(lambda i: jax.random.fold_in(chain_key, i))(first + jnp.arange(count))


def _diagnostics(q, velocity, rows=None) -> tuple[float, float, float, dict]:
    """The worst R-hat, bulk and tail ESS over every coordinate and velocity at every
    frame, and each of them per frame, (T, 2 d).

    ``rows``, if given, holds ``q`` and ``velocity`` already as the diagnostics read
    them, (T, 2 d, C, N) C-contiguous (:func:`_imh` fills it as it draws): the two
    copies that make it here (a concatenation and a transposition of the
    draws) cost more than the proposals' density."""
    n_chains, n_draws, n_frames = q.shape[:3]
    if rows is None:
        rows = np.concatenate([q, velocity], axis=-1).transpose(2, 3, 0, 1)  # (T, 2d, C, N)
    rhat, ess_bulk, ess_tail = summary(rows.reshape(-1, n_chains, n_draws))
    per_frame = {
        name: np.asarray(value).reshape(n_frames, -1)
        for name, value in (("rhat", rhat), ("ess_bulk", ess_bulk), ("ess_tail", ess_tail))
    }
    worst = float(np.nanmax(rhat)), float(np.nanmin(ess_bulk)), float(np.nanmin(ess_tail))
    return (*worst, per_frame)


def _laplace_arrays(laplace):
    markers, mask = laplace.problem.arrays()
    return (
        jnp.asarray(laplace.state),
        jnp.asarray(laplace.factors),
        jnp.asarray(laplace.unders),
        jnp.asarray(laplace.hyper),
        markers,
        mask,
    )


def _held(log_uniforms, ratios, current_ratio: float | None) -> tuple[np.ndarray, float]:
    """The independence chain over one block of proposals: for each step, the index of
    the proposal it holds after that step (-1: the state it held before the block),
    and the log ratio held at the end. A step accepts where ``log u < r - r_held``;
    a chain's first step (``current_ratio`` None) accepts always."""
    held = np.empty(len(ratios), dtype=np.int64)
    index = -1
    for i, (log_u, ratio) in enumerate(zip(log_uniforms.tolist(), ratios.tolist(), strict=True)):
        if current_ratio is None or log_u < ratio - current_ratio:
            index, current_ratio = i, ratio
        held[i] = index
    return held, current_ratio


def _imh(laplace, key, n_chains: int, n_draws: int, thin: int = 1):
    """Independence chains of ``n_draws * thin`` steps, every ``thin``-th state kept.

    Returns ``q``, ``velocity`` (C, N, T, d), the acceptance rates, the Pareto
    k-hat and ``rows``: the same draws as :func:`_diagnostics` reads them,
    (T, 2 d, C, N). The chains run side by side (:func:`.threads.map_x64`), and
    in each the next block's proposals are computed while this one's are
    accepted and copied out.
    """
    spec = laplace.spec
    d = spec.n_coords
    dt = spec.dt_s
    n_frames = laplace.state.shape[0]
    n_steps = n_draws * thin
    q = np.empty((n_chains, n_draws, n_frames, d))
    velocity = np.empty_like(q)
    rows = np.empty((n_frames, 2 * d, n_chains, n_draws))
    accepted = np.zeros(n_chains)
    all_log_ratios = np.empty((n_chains, n_steps))
    mean, factors, unders, *data = _laplace_arrays(laplace)
    operators = banded.draw_operators(factors, unders)
    arrays = (mean, operators, banded.log_det(factors), *data)
    if isinstance(spec.observe, ChainObserve):  # the same markers, faster over many poses
        spec = dataclasses.replace(spec, observe=SegmentwiseObserve(spec.observe.model))
    firsts = range(0, n_steps, BLOCK_DRAWS)

    def dispatch(chain, first):  # asynchronous: JAX computes while the host works
        return _propose(spec, _draw_keys(key, chain, first, BLOCK_DRAWS), *arrays)

    def run_chain(chain):
        pending = dispatch(chain, 0)
        current, current_ratio = None, None
        for first in firsts:
            result = pending
            if first + BLOCK_DRAWS < n_steps:
                pending = dispatch(chain, first + BLOCK_DRAWS)
            count = min(BLOCK_DRAWS, n_steps - first)
            states, ratios, uniforms = (np.asarray(a)[:count] for a in result[:3])
            columns = np.asarray(result[3])[..., :count]  # (T, D, count)
            all_log_ratios[chain, first : first + count] = ratios
            held, current_ratio = _held(np.log(uniforms), ratios, current_ratio)
            # acceptances: the steps holding their own proposal (the first is the start)
            accepted[chain] += np.count_nonzero(held == np.arange(count)) - (current is None)
            # the kept steps, and the draws they fill
            steps = np.arange(first, first + count)
            kept = (steps + 1) % thin == 0
            if kept.any():
                index = held[kept]
                carried = index < 0  # steps still holding the state from before the block
                low = steps[kept][0] // thin
                high = low + len(index)
                source = states[np.maximum(index, 0)]
                source_columns = columns[:, :, np.maximum(index, 0)]
                if carried.any():
                    source[carried] = current
                    source_columns[:, :, carried] = current[:, :, None]
                q[chain, low:high] = source[:, :, :d]
                velocity[chain, low:high] = source[:, :, d : 2 * d] / dt
                rows[:, :d, chain, low:high] = source_columns[:, :d]
                rows[:, d:, chain, low:high] = source_columns[:, d : 2 * d] / dt
            if held[-1] >= 0:
                current = states[held[-1]].copy()

    map_x64(run_chain, range(n_chains))  # each chain fills its own slices
    k_hat = float(pareto_k_hat(jnp.asarray(all_log_ratios), all_log_ratios.size))
    return q, velocity, accepted / max(n_steps - 1, 1), k_hat, rows


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def _nuts_chain(
    spec: Spec, key, n_draws: int, n_warmup: int, mean, factors, unders, hyper, markers, mask
):
    import blackjax

    shape = mean.shape
    d = spec.n_coords

    def state_of(u):
        return banded.draw(factors, unders, mean, u.reshape(shape)[..., None])[0]

    def log_density(u):
        return -neg_log_posterior(spec, state_of(u), hyper, markers, mask)

    key_start, key_warm, key_draw = jax.random.split(key, 3)
    start = jax.random.normal(key_start, (mean.size,))  # a draw of the Laplace, whitened
    warm = blackjax.window_adaptation(blackjax.nuts, log_density)
    (state, parameters), _ = warm.run(key_warm, start, num_steps=n_warmup)
    kernel = blackjax.nuts(log_density, **parameters).step

    def one(state, step_key):
        state, info = kernel(step_key, state)
        x = state_of(state.position)
        return state, (
            x[:, :d],
            x[:, d : 2 * d] / spec.dt_s,
            info.is_divergent,
            info.acceptance_rate,
        )

    _, out = jax.lax.scan(one, state, jax.random.split(key_draw, n_draws))
    return out


def _nuts(laplace, key, n_chains: int, n_draws: int, n_warmup: int = NUTS_WARMUP):
    arrays = _laplace_arrays(laplace)
    outs = [
        _nuts_chain(laplace.spec, jax.random.fold_in(key, chain), n_draws, n_warmup, *arrays)
        for chain in range(n_chains)
    ]
    q, velocity, divergent, acceptance = (
        np.stack([np.asarray(o[k]) for o in outs]) for k in range(4)
    )
    return q, velocity, acceptance.mean(axis=1), int(divergent.sum())


def sample_trajectory(
    fit: TrajectoryFit,
    seed: int = 0,
    n_chains: int = 4,
    n_draws: int = 1000,
    sampler: str = "default",
) -> TrajectoryPosterior:
    """Draws of the exact trajectory posterior at ``fit``'s hyperparameters.

    Parameters
    ----------
    fit : TrajectoryFit
    seed : int
    n_chains, n_draws : int
        Chains and draws kept per chain. The independence chains need no
        warm-up (each starts at a proposal); NUTS adapts over
        :data:`NUTS_WARMUP` steps first. :attr:`TrajectoryPosterior.ok` takes
        the largest R-hat over every coordinate and velocity at every frame:
        over thousands of them, 4 x 500 independent draws already reach
        R-hat 1.01 by chance (measured on a 151-frame walk: 1.011), 4 x 1000
        do not.
    sampler : ``"default"``, ``"imh"`` or ``"nuts"``
        ``"default"``: IMH; where its draws are not
        :attr:`~TrajectoryPosterior.ok`, IMH :data:`EXTENDED_THIN` times as
        long if its proposal fits, then NUTS (each on a stream of its own).

    Returns
    -------
    TrajectoryPosterior
    """
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    if n_draws < 8:
        raise ValueError(f"n_draws must be at least 8 (the diagnostics need them), got {n_draws}")
    start_time = time.perf_counter()
    laplace = fit.laplace
    imh_diagnostics = None
    with jax.enable_x64(True):
        key = jax.random.key(seed)
        if sampler in ("default", "imh"):
            first = _imh_posterior(fit, jax.random.fold_in(key, 0), n_chains, n_draws, 1)
            if sampler == "imh" or first.ok:
                return _timed(first, start_time)
            imh_diagnostics = first.diagnostics()
            if first.pareto_k <= PARETO_K_MAX:
                # the proposal fits, the chains are short: four times as long, thinned
                longer = _imh_posterior(
                    fit, jax.random.fold_in(key, 2), n_chains, n_draws, EXTENDED_THIN
                )
                if longer.ok:
                    longer = dataclasses.replace(longer, imh_diagnostics=imh_diagnostics)
                    return _timed(longer, start_time)
                imh_diagnostics = longer.diagnostics()
        q, velocity, acceptance, divergences = _nuts(
            laplace, jax.random.fold_in(key, 1), n_chains, n_draws
        )
    rhat, ess_bulk, ess_tail, per_frame = _diagnostics(q, velocity)
    posterior = TrajectoryPosterior(
        q,
        velocity,
        "nuts",
        acceptance,
        float("nan"),
        divergences,
        rhat,
        ess_bulk,
        ess_tail,
        imh_diagnostics,
        fit,
        0.0,
        per_frame,
    )
    return _timed(posterior, start_time)


def _imh_posterior(fit, key, n_chains, n_draws, thin) -> TrajectoryPosterior:
    q, velocity, acceptance, k_hat, rows = _imh(fit.laplace, key, n_chains, n_draws, thin)
    rhat, ess_bulk, ess_tail, per_frame = _diagnostics(q, velocity, rows)
    del rows
    name = "imh" if thin == 1 else "imh-extended"
    return TrajectoryPosterior(
        q, velocity, name, acceptance, k_hat, 0, rhat, ess_bulk, ess_tail, None, fit, 0.0, per_frame
    )


def _timed(posterior: TrajectoryPosterior, start_time: float) -> TrajectoryPosterior:
    return dataclasses.replace(posterior, duration_s=time.perf_counter() - start_time)
