"""A whole trajectory's posterior mode, its Laplace approximation and its evidence.

The model (:mod:`.prior`): every coordinate an integrated Wiener process of
density ``s[j]`` across frames; every observed marker coordinate
``y = f(q_t) + e``, missing markers dropping out, with ``e`` independent
``N(0, sigma_t^2)`` or an AR(1) series across frames (:attr:`Spec.residual`),
its sd one constant or varying smoothly over time (:attr:`Spec.noise_knot_frames`:
``log sigma_t`` linear between knots, :func:`noise_basis`). For given
``(s, sigma)`` the mode is found by Gauss–Newton over the whole trajectory
(an iterated extended Kalman/RTS smoother in information form,
:mod:`.banded`), from a start that only sets where it linearises first.
``(s, sigma)`` are set by type-II maximum likelihood: the evidence of the
model linearised at the mode (exact for that linear model, its gradient by
JAX with the linearisation point held), maximised by L-BFGS, then the mode
again, until neither moves; at the end the point is the mode and the value
the Laplace evidence.

Everything here sees only the markers (and the model): no truth.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy import optimize

from bayesik.trajectory import banded
from bayesik.trajectory.prior import (
    EVIDENCE_SKIP_FRAMES,
    initial_sd,
    scaled_density,
    transition,
)

RESIDUALS = ("independent", "ar1")
NOISES = ("constant", "varying")

MAX_NEWTON = 60
MAX_OUTER = 8
DECREMENT_TOLERANCE = 1e-9
"""Gauss–Newton stops once the objective's predicted decrease is below half this."""
GRADIENT_TOLERANCE = 0.1
"""A hyperparameter optimum: no log hyperparameter moves the evidence by more
than this many nats per unit (a 10% change in any of them by 0.01 nats);
L-BFGS's own successful stops were seen up to 0.06."""
LOG_DENSITY_FLOOR = math.log(1e-14)
"""L-BFGS keeps every log spectral density above this: a density of 1e-14
units^2 / s^(2 order + 1) lets a coordinate drift by well under a micrometre
(microradian) in a second, as good as none, where one tending to zero (a
cluster offset that the evidence would hold constant) makes the precision
overflow."""
HYPER_TOLERANCE = 1e-4
"""The outer loop stops once no log hyperparameter moves by more than this."""


@dataclass(frozen=True)
class Spec:
    """The model's fixed part, hashable (the compiled functions are keyed by it).

    Parameters
    ----------
    observe : callable
        JAX function of one pose ``q`` (d,) giving the predicted markers (m, k);
        equal models must give equal (and equally hashed) callables, or every
        fit compiles anew.
    dt_s : float
        Frame interval (s).
    order : int
        The integrated Wiener process's order (1 or 2).
    n_coords : int
        ``d``, the pose's length.
    residual : ``"independent"`` or ``"ar1"``
        The markers' residuals: independent N(0, sigma^2) in every frame, or
        each marker coordinate's an AR(1) series across frames, stationary sd
        sigma and lag-1 correlation rho (:func:`neg_log_likelihood`), with
        one more hyperparameter, ``atanh rho``.
    noise_knot_frames : int
        0: one noise sd for every frame; otherwise ``log sigma_t`` is linear
        between knots this many frames apart (the first at frame 0, the last at
        or after the last frame, :func:`noise_basis`), one hyperparameter per
        knot. Independent residuals only.
    first_sd : tuple of float, optional
        The first frame's prior sd of each coordinate (default
        :data:`~.prior.INITIAL_SD`'s, vague); a cluster offset's is informative.
    """

    observe: Callable
    dt_s: float
    order: int
    n_coords: int
    residual: str = "independent"
    noise_knot_frames: int = 0
    first_sd: tuple | None = None

    def __post_init__(self):
        if self.residual not in RESIDUALS:
            raise ValueError(f"residual must be one of {RESIDUALS}, got {self.residual!r}")
        if self.noise_knot_frames < 0 or self.noise_knot_frames == 1:
            raise ValueError(
                f"noise_knot_frames must be 0 (a constant sd) or at least 2, got "
                f"{self.noise_knot_frames}"
            )
        if self.noise_knot_frames and self.residual != "independent":
            raise ValueError(
                "a noise sd varying over time is fitted with independent residuals only"
            )

    @property
    def noise(self) -> str:
        """``"constant"`` or ``"varying"``: the noise sd's model."""
        return "varying" if self.noise_knot_frames else "constant"

    def n_noise(self, n_frames: int) -> int:
        """Noise hyperparameters for ``n_frames``: 1, or one per knot."""
        if not self.noise_knot_frames:
            return 1
        return -(-(max(n_frames, 2) - 1) // self.noise_knot_frames) + 1

    def n_hyper(self, n_frames: int) -> int:
        """``(log s_1, ..., log s_d, log sigma (one or per knot)[, atanh rho])``."""
        return self.n_coords + self.n_noise(n_frames) + (self.residual == "ar1")

    @property
    def state_size(self) -> int:
        return self.n_coords * (self.order + 1)


@dataclass(frozen=True, eq=False)
class Problem:
    """A spec and the markers it is fitted to.

    Parameters
    ----------
    spec : Spec
    markers : ndarray, shape (T, m, k)
        Observed markers (m); NaN where missing.
    """

    spec: Spec
    markers: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        return np.all(np.isfinite(self.markers), axis=-1)

    @property
    def n_frames(self) -> int:
        return self.markers.shape[0]

    def arrays(self):
        """Markers with zeros where missing, and the mask, as JAX arrays."""
        filled = np.where(np.isfinite(self.markers), self.markers, 0.0)
        return jnp.asarray(filled), jnp.asarray(self.mask)


@dataclass(frozen=True, eq=False)
class TrajectoryLaplace:
    """The Laplace approximation of a trajectory's posterior at type-II ML hyperparameters.

    Attributes
    ----------
    state : ndarray, shape (T, D)
        The mode, scaled state ``(q, dt q', ...)`` per frame (derivative-major).
    factors, unders : ndarray, shape (T, D, D)
        Block Cholesky factor of the Gauss–Newton posterior precision at the mode.
    covariance : ndarray, shape (T, D, D)
        Every frame's marginal covariance of the scaled state.
    density : ndarray, shape (d,)
        Spectral density of each coordinate (units^2 / s^(2 order + 1)).
    sigma_m : float
        Marker noise sd (m): the residuals' stationary sd; where it varies over
        time, its root mean square over frames.
    sigma_t : ndarray, shape (T,)
        The noise sd of every frame (m).
    hyper : ndarray
        ``(log s_1, ..., log s_d, log sigma (one or per knot)[, atanh rho])``.
    rho : float
        The residuals' lag-1 correlation across frames (0 for independent ones).
    log_evidence : float
        Laplace log evidence of all frames.
    conditional_log_evidence : float
        That of the frames after the first :data:`EVIDENCE_SKIP_FRAMES`
        observed ones given those (comparable between orders,
        :func:`conditional_evidence`), NaN for shorter recordings.
    n_newton, n_outer : int
        Gauss–Newton steps (all told) and hyperparameter rounds taken.
    converged : bool
    reason : str
        Why not, where it did not converge (empty otherwise).
    """

    problem: Problem
    state: np.ndarray
    factors: np.ndarray
    unders: np.ndarray
    covariance: np.ndarray
    density: np.ndarray
    sigma_m: float
    sigma_t: np.ndarray
    hyper: np.ndarray
    rho: float
    log_evidence: float
    conditional_log_evidence: float
    n_newton: int
    n_outer: int
    converged: bool
    reason: str = ""

    @property
    def spec(self) -> Spec:
        return self.problem.spec

    def derivative(self, k: int) -> np.ndarray:
        """The mode's ``k``-th derivative (units / s^k), (T, d)."""
        d = self.spec.n_coords
        return self.state[:, k * d : (k + 1) * d] / self.spec.dt_s**k

    def derivative_sd(self, k: int) -> np.ndarray:
        """Marginal posterior sd of the ``k``-th derivative, (T, d)."""
        d = self.spec.n_coords
        block = np.diagonal(self.covariance, axis1=-2, axis2=-1)[:, k * d : (k + 1) * d]
        return np.sqrt(block) / self.spec.dt_s**k


# ---------------------------------------------------------------------------
# The model's terms (JAX); ``spec`` is static, the rest traced

LOG_2PI = math.log(2 * math.pi)


def _process(spec: Spec, log_density):
    """Transition ``A`` (D, D), process precision ``Q^-1`` and ``log det Q``."""
    a1, q1 = transition(spec.order)
    d = spec.n_coords
    scaled = scaled_density(jnp.exp(log_density), spec.order, spec.dt_s)
    a = jnp.asarray(np.kron(a1, np.eye(d)))
    q_inv = jnp.kron(jnp.asarray(np.linalg.inv(q1)), jnp.diag(1.0 / scaled))
    log_det_q = d * math.log(np.linalg.det(q1)) + (spec.order + 1) * jnp.sum(jnp.log(scaled))
    return a, q_inv, log_det_q


def _initial_sd(spec: Spec):
    return jnp.asarray(initial_sd(spec.order, spec.dt_s, spec.n_coords, spec.first_sd))


def neg_log_prior(spec: Spec, state, log_density):
    """``-log p(state)`` of whole trajectories ``state`` (..., T, D), normalised."""
    a, q_inv, log_det_q = _process(spec, log_density)
    sd0 = _initial_sd(spec)
    size, n_frames = spec.state_size, state.shape[-2]
    first = 0.5 * jnp.sum((state[..., 0, :] / sd0) ** 2, axis=-1)
    first = first + jnp.sum(jnp.log(sd0)) + 0.5 * size * LOG_2PI
    innovation = state[..., 1:, :] - state[..., :-1, :] @ a.T
    rest = 0.5 * jnp.einsum("...ti,ij,...tj->...", innovation, q_inv, innovation)
    return first + rest + 0.5 * (n_frames - 1) * (size * LOG_2PI + log_det_q)


def residuals(spec: Spec, q, markers, mask):
    """Observed minus predicted markers (..., T, m, k), zero where missing."""
    predicted = jnp.vectorize(spec.observe, signature="(d)->(m,k)")(q)
    return jnp.where(mask[..., None], markers - predicted, 0.0)


def noise_basis(n_frames: int, n_knots: int, knot_frames: int) -> np.ndarray:
    """Hat functions (n_frames, n_knots): knot ``j`` at frame ``j * knot_frames``,
    each 1 there and falling linearly to 0 at its neighbours, so ``basis @ v``
    interpolates knot values ``v`` linearly (a partition of unity: equal values
    give a constant). The first rows of a longer recording's basis are a
    shorter one's, so the evidence of a recording's first frames
    (:func:`conditional_evidence`) uses the same sd there.

    Examples
    --------
    >>> noise_basis(5, 3, 2).tolist()
    [[1.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]]
    """
    frames = np.arange(n_frames)[:, None] / knot_frames
    return np.maximum(0.0, 1.0 - np.abs(frames - np.arange(n_knots)[None, :]))


def log_noise_sd(spec: Spec, noise_hyper, n_frames: int):
    """Every frame's log noise sd (n_frames,) from the noise hyperparameters; a
    constant sd's as one scalar (its terms then sum as they always have)."""
    if not spec.noise_knot_frames:
        return noise_hyper[0]
    basis = noise_basis(n_frames, noise_hyper.shape[0], spec.noise_knot_frames)
    return jnp.asarray(basis) @ noise_hyper


def _split(spec: Spec, hyper, n_frames: int):
    """``(log densities (d,), log sigma (per frame (n_frames,) or one), rho)`` of ``hyper``
    (rho 0 for independent residuals). The number of noise knots is what
    ``hyper`` holds past the densities (less rho)."""
    d = spec.n_coords
    n_noise = hyper.shape[0] - d - (spec.residual == "ar1")
    rho = jnp.tanh(hyper[-1]) if spec.residual == "ar1" else 0.0
    return hyper[:d], log_noise_sd(spec, hyper[d : d + n_noise], n_frames), rho


def _pairs(mask):
    """Where a marker is seen in a frame and in the one before, (..., T, m) (False in
    the first frame): where an AR(1) residual continues its series."""
    before = jnp.concatenate([jnp.zeros_like(mask[..., :1, :]), mask[..., :-1, :]], axis=-2)
    return mask & before


def _residual_nll(spec: Spec, residual, mask, log_sigma, rho):
    """``-log p`` of residuals (..., T, m, k), zero where missing, normalised;
    ``log_sigma`` the log noise sd of every frame (T,) or one for all.

    AR(1): a marker coordinate's residual given its value a frame before is
    ``N(rho e_{t-1}, sigma^2 (1 - rho^2))``; its first frame, and a frame after
    one where it was missing, ``N(0, sigma^2)``. The latter drops what a seen
    residual before a gap says of one after it (the exact conditional,
    ``rho^k``, would link frames ``k`` apart and end the banded structure), so
    a gap in one marker costs a little information, never adds any.
    """
    k = residual.shape[-1]
    if jnp.ndim(log_sigma):  # one sd per frame (independent residuals only)
        n_observed = jnp.sum(mask, axis=-1) * k  # (..., T)
        base = 0.5 * jnp.sum(n_observed * (LOG_2PI + 2 * log_sigma), axis=-1)
        rss = jnp.sum(residual**2, axis=(-2, -1))  # (..., T)
        return 0.5 * jnp.sum(rss * jnp.exp(-2 * log_sigma), axis=-1) + base
    n_observed = jnp.sum(mask, axis=(-2, -1)) * k
    base = 0.5 * n_observed * (LOG_2PI + 2 * log_sigma)
    if spec.residual == "independent":
        rss = jnp.sum(residual**2, axis=(-3, -2, -1))
        return 0.5 * rss * jnp.exp(-2 * log_sigma) + base
    pairs = _pairs(mask)
    first = jnp.zeros_like(residual[..., :1, :, :])
    before = jnp.concatenate([first, residual[..., :-1, :, :]], axis=-3)
    scale = 1.0 - rho**2
    innovation = jnp.where(pairs[..., None], (residual - rho * before) / jnp.sqrt(scale), residual)
    rss = jnp.sum(innovation**2, axis=(-3, -2, -1))
    n_pairs = jnp.sum(pairs, axis=(-2, -1)) * k
    return 0.5 * rss * jnp.exp(-2 * log_sigma) + base + 0.5 * n_pairs * jnp.log(scale)


def neg_log_likelihood(spec: Spec, q, markers, mask, log_sigma, rho=0.0):
    """``-log p(markers | q, sigma[, rho])`` for trajectories ``q`` (..., T, d),
    normalised; ``log_sigma`` per frame (T,) or one for all."""
    return _residual_nll(spec, residuals(spec, q, markers, mask), mask, log_sigma, rho)


def neg_log_posterior(spec: Spec, state, hyper, markers, mask):
    """``-log p(markers, state | hyper)`` (the unnormalised posterior of the state)."""
    d = spec.n_coords
    log_density, log_sigma, rho = _split(spec, hyper, state.shape[-2])
    likelihood = neg_log_likelihood(spec, state[..., :d], markers, mask, log_sigma, rho)
    return likelihood + neg_log_prior(spec, state, log_density)


def _prior_blocks(spec: Spec, log_density, n_frames: int):
    """Prior precision: diagonal blocks (T, D, D) and the blocks below them."""
    a, q_inv, _ = _process(spec, log_density)
    sd0 = _initial_sd(spec)
    forward = a.T @ q_inv @ a
    index = jnp.arange(n_frames)[:, None, None]
    diagonal = (
        jnp.where(index == 0, jnp.diag(1.0 / sd0**2), 0.0)
        + jnp.where(index >= 1, q_inv, 0.0)
        + jnp.where(index <= n_frames - 2, forward, 0.0)
    )
    below = jnp.broadcast_to(-q_inv @ a, (n_frames,) + a.shape)
    return diagonal, below


def _jacobian(spec: Spec, q):
    return jax.vmap(jax.jacfwd(spec.observe))(q)  # (T, m, k, d)


def precision(spec: Spec, state, hyper, mask):
    """Gauss–Newton posterior precision at ``state``: its diagonal and lower blocks.

    AR(1) residuals: frame ``t``'s whitened residual ``(e_t - rho e_{t-1}) / c``
    depends on the poses of ``t`` and ``t - 1``, which adds ``rho^2 J^T J / c^2``
    to the earlier frame's block and ``-rho J_t^T J_{t-1} / c^2`` below the
    diagonal: the precision stays block tridiagonal.
    """
    d, size = spec.n_coords, spec.state_size
    log_density, log_sigma, rho = _split(spec, hyper, state.shape[0])
    diagonal, below = _prior_blocks(spec, log_density, state.shape[0])
    jacobian = jnp.where(mask[..., None, None], _jacobian(spec, state[:, :d]), 0.0)
    weight = jnp.exp(-2 * log_sigma)
    if jnp.ndim(weight):
        weight = weight[:, None, None]  # per frame
    pad = ((0, 0), (0, size - d), (0, size - d))
    if spec.residual == "independent":
        flat = jacobian.reshape(state.shape[0], -1, d)
        information = jnp.einsum("toi,toj->tij", flat, flat) * weight
        return diagonal + jnp.pad(information, pad), below
    pairs = _pairs(mask)  # (T, m)
    scale = 1.0 - rho**2
    # each (t, marker) term's own weight: 1 / c^2 where the series continues, else 1
    own = jnp.where(pairs, 1.0 / scale, 1.0)
    after = jnp.concatenate([pairs[1:], jnp.zeros_like(pairs[:1])])  # (t + 1) continues t
    squared = jnp.einsum("tmki,tmkj->tmij", jacobian, jacobian)
    weights = own + jnp.where(after, rho**2 / scale, 0.0)
    information = jnp.einsum("tm,tmij->tij", weights, squared) * weight
    previous = jnp.concatenate([jnp.zeros_like(jacobian[:1]), jacobian[:-1]])
    cross = jnp.einsum("tm,tmki,tmkj->tij", jnp.where(pairs, -rho / scale, 0.0), jacobian, previous)
    return diagonal + jnp.pad(information, pad), below + jnp.pad(cross * weight, pad)


def _gauss_newton(spec, state, hyper, markers, mask):
    value, gradient = jax.value_and_grad(neg_log_posterior, argnums=1)(
        spec, state, hyper, markers, mask
    )
    factors, unders = banded.cholesky(*precision(spec, state, hyper, mask))
    step = -banded.solve(factors, unders, gradient)
    return value, step, factors, gradient


@functools.partial(jax.jit, static_argnums=0)
def _newton_step(spec, state, hyper, markers, mask):
    value, step, _, gradient = _gauss_newton(spec, state, hyper, markers, mask)
    return value, step, -jnp.sum(step * gradient)


_objective = jax.jit(neg_log_posterior, static_argnums=0)


def _linearised_evidence(spec, hyper, state, markers, mask):
    """Exact log evidence of the model linearised at ``state``.

    Its mode is one Gauss–Newton step away; at the nonlinear model's mode this
    is the Laplace approximation of that model's evidence (Gauss–Newton
    curvature).
    """
    d = spec.n_coords
    _, step, factors, _ = _gauss_newton(spec, state, hyper, markers, mask)
    q = state[:, :d]
    linear_residual = residuals(spec, q, markers, mask) - jnp.einsum(
        "tmkd,td->tmk", _jacobian(spec, q), step[:, :d]
    )
    linear_residual = jnp.where(mask[..., None], linear_residual, 0.0)
    log_density, log_sigma, rho = _split(spec, hyper, state.shape[0])
    neg_log_lik = _residual_nll(spec, linear_residual, mask, log_sigma, rho)
    neg_log_joint = neg_log_lik + neg_log_prior(spec, state + step, log_density)
    size = spec.state_size * state.shape[0]
    return -neg_log_joint + 0.5 * size * LOG_2PI - 0.5 * banded.log_det(factors)


_evidence = jax.jit(_linearised_evidence, static_argnums=0)
_evidence_and_grad = jax.jit(jax.value_and_grad(_linearised_evidence, argnums=1), static_argnums=0)


def posterior_mode(problem: Problem, state, hyper) -> tuple[np.ndarray, int, bool]:
    """Gauss–Newton with a backtracking line search: the mode for ``hyper``.

    Returns the mode (T, D), the steps taken and whether it converged: the
    Newton decrement ``g^T Lambda^-1 g`` (twice the objective's predicted
    decrease) below :data:`DECREMENT_TOLERANCE`.
    """
    spec = problem.spec
    markers, mask = problem.arrays()
    state, hyper = jnp.asarray(state), jnp.asarray(hyper)
    for n in range(1, MAX_NEWTON + 1):
        value, step, decrement = _newton_step(spec, state, hyper, markers, mask)
        decrement = float(decrement)
        if not np.isfinite(decrement):
            raise FloatingPointError(
                "the trajectory's posterior precision is not positive definite"
            )
        if decrement < DECREMENT_TOLERANCE:
            return np.asarray(state + step), n, True
        scale = 1.0
        while scale > 1e-6:
            trial = state + scale * step
            if float(_objective(spec, trial, hyper, markers, mask)) <= float(value):
                break
            scale /= 2
        else:  # no step lowers the objective: lost in rounding
            return np.asarray(state), n, decrement < 1e3 * DECREMENT_TOLERANCE
        state = trial
    return np.asarray(state), MAX_NEWTON, False


def _fit_hyper(problem: Problem, state, hyper):
    """``hyper`` maximising the evidence of the model linearised at ``state``.

    Returns ``(hyper, problem_text)``: ``problem_text`` is empty where L-BFGS
    converged and says why otherwise.
    """
    spec = problem.spec
    markers, mask = problem.arrays()
    state = jnp.asarray(state)

    def negative(h):
        value, gradient = _evidence_and_grad(spec, jnp.asarray(h), state, markers, mask)
        value, gradient = -float(value), -np.asarray(gradient, dtype=float)
        if not (np.isfinite(value) and np.all(np.isfinite(gradient))):
            # far outside the evidence's support (the precision not positive
            # definite): a value the line search backs away from
            return 1e300, np.zeros_like(gradient)
        return value, gradient

    d = spec.n_coords
    start = np.array(hyper, dtype=float)  # a copy: the densities may be floored
    start[:d] = np.maximum(start[:d], LOG_DENSITY_FLOOR)
    if negative(start)[0] >= 1e300:
        return start, "the evidence is not finite at the hyperparameters' start"
    result = optimize.minimize(negative, start, jac=True, method="L-BFGS-B")
    if np.any(result.x[:d] < LOG_DENSITY_FLOOR):
        # again with the floor as a bound (only then: bounds change L-BFGS-B's
        # path, and so the last digits of every other fit)
        bounds = [(LOG_DENSITY_FLOOR, None)] * d + [(None, None)] * (len(start) - d)
        result = optimize.minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds)
    # the projected gradient: a density held at its floor, where the evidence would
    # lower it further, is where it should be
    held = (result.x[:d] <= LOG_DENSITY_FLOOR + 1e-9) & (result.jac[:d] > 0)
    gradient = np.max(
        np.abs(np.where(np.append(held, np.zeros(len(start) - d, bool)), 0.0, result.jac))
    )
    # L-BFGS-B also stops "ABNORMAL" where its line search is lost in rounding
    # at the optimum: judged by the gradient it stopped at
    if not result.success and not gradient < GRADIENT_TOLERANCE:
        return result.x, (
            f"L-BFGS stopped on the hyperparameters ({result.message}) with a gradient "
            f"of {gradient:.2g} nats per unit of log hyperparameter"
        )
    return result.x, ""


def fit_laplace(problem: Problem, state, hyper) -> TrajectoryLaplace:
    """Mode and hyperparameters by turns until neither moves; the Laplace approximation there.

    Parameters
    ----------
    problem : Problem
    state : ndarray, shape (T, D)
        Where Gauss–Newton starts (where it first linearises, nothing more).
    hyper : ndarray, shape (spec.n_hyper(T),)
        Starting ``(log s_1, ..., log s_d, log sigma (one or per knot)[, atanh rho])``.
    """
    hyper = np.asarray(hyper, dtype=float)
    state, total_newton, newton_ok = posterior_mode(problem, state, hyper)
    reason = f"the hyperparameters still moved after {MAX_OUTER} rounds"
    n_outer = 0
    for n_outer in range(1, MAX_OUTER + 1):  # noqa: B007 (reported after the loop)
        new_hyper, trouble = _fit_hyper(problem, state, hyper)
        moved = float(np.max(np.abs(new_hyper - hyper)))
        try:
            new_state, n, newton_ok = posterior_mode(problem, state, new_hyper)
        except FloatingPointError as error:  # kept: the last hyperparameters and their mode
            reason = f"Gauss-Newton failed at the hyperparameters L-BFGS reached ({error})"
            break
        hyper, state = new_hyper, new_state
        total_newton += n
        if trouble:
            reason = trouble
            break
        if moved < HYPER_TOLERANCE:
            reason = "" if newton_ok else "Gauss-Newton did not converge on the mode"
            break
    return laplace_at(problem, state, hyper, total_newton, n_outer, reason)


def first_scored_frame(mask) -> int | None:
    """The first frame the conditional evidence scores: the one after the first
    :data:`EVIDENCE_SKIP_FRAMES` frames with a marker seen (None if none is)."""
    observed = np.flatnonzero(np.asarray(mask).any(axis=1))
    if len(observed) == 0:
        return None
    return int(observed[min(EVIDENCE_SKIP_FRAMES, len(observed)) - 1] + 1)


def conditional_evidence(spec: Spec, hyper, state, markers, mask, evidence: float) -> float:
    """Evidence of the frames after the first :data:`EVIDENCE_SKIP_FRAMES` observed, given those.

    ``evidence`` (all frames) less that of the frames up to there, computed on
    those frames alone (frames after them integrate out exactly, and a long
    masked tail would only cost precision). NaN where the recording is too
    short or either is not finite.
    """
    first = first_scored_frame(mask)
    if first is None or first >= state.shape[0]:
        return float("nan")
    head = float(_evidence(spec, hyper, state[:first], markers[:first], mask[:first]))
    value = evidence - head
    return value if np.isfinite(value) else float("nan")


@functools.partial(jax.jit, static_argnums=0)
def _approximation(spec, state, hyper, markers, mask):
    """The factor, the marginal covariances and the evidence at ``state``, compiled as
    one program (op by op they were some 50 to 100 small compilations per shape)."""
    factors, unders = banded.cholesky(*precision(spec, state, hyper, mask))
    covariance = banded.marginal_covariances(factors, unders)
    return factors, unders, covariance, _linearised_evidence(spec, hyper, state, markers, mask)


def laplace_at(problem: Problem, state, hyper, n_newton=0, n_outer=0, reason=""):
    """The Laplace approximation at ``state`` (a mode) for fixed ``hyper``; ``reason``
    says why the fit did not converge (empty where it did)."""
    spec = problem.spec
    markers, mask = problem.arrays()
    state_j, hyper_j = jnp.asarray(state), jnp.asarray(hyper)
    factors, unders, covariance, evidence = _approximation(spec, state_j, hyper_j, markers, mask)
    evidence = float(evidence)
    conditional = conditional_evidence(spec, hyper_j, state_j, markers, mask, evidence)
    hyper = np.asarray(hyper, dtype=float)
    _, log_sigma, rho = _split(spec, hyper_j, state_j.shape[0])
    sigma_t = np.broadcast_to(np.exp(np.asarray(log_sigma, dtype=float)), state_j.shape[:1])
    return TrajectoryLaplace(
        problem=problem,
        state=np.asarray(state),
        factors=np.asarray(factors),
        unders=np.asarray(unders),
        covariance=np.asarray(covariance),
        density=np.exp(hyper[: spec.n_coords]),
        sigma_m=float(np.sqrt(np.mean(sigma_t**2))),
        sigma_t=sigma_t,
        hyper=hyper,
        rho=float(rho),
        log_evidence=evidence,
        conditional_log_evidence=conditional,
        n_newton=int(n_newton),
        n_outer=int(n_outer),
        converged=not reason,
        reason=reason,
    )
