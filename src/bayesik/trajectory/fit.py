"""Fitting a chain's whole trajectory at once: :func:`fit_trajectory`.

The per-frame LS (``ls``, from the plate fit) only sets where Gauss–Newton
first linearises and where the hyperparameters start; the mode, the
smoothness and the noise sd are then the trajectory model's own
(:mod:`.laplace`). Frames whose markers cannot fix a pose are bridged by the
prior, and their intervals widen accordingly: nothing is interpolated into
the data.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from bayesik.bayes.program import configure_compilation_cache
from bayesik.kinematics import chain_markers, clustered_markers
from bayesik.ls import fit_chain_ls
from bayesik.models import ChainModel
from bayesik.observation import ChainObservation
from bayesik.trajectory.laplace import (
    NOISES,
    RESIDUALS,
    Problem,
    Spec,
    TrajectoryLaplace,
    first_scored_frame,
    fit_laplace,
)
from bayesik.trajectory.prior import INITIAL_SD, ORDERS, SmoothnessPrior
from bayesik.trajectory.threads import map_x64

DENSITY_STARTS = (0.0, math.log(1e-4))
"""Shifts of the log densities the hyperparameters start from, beside the LS
start: each order is fitted from each, the higher Laplace evidence kept. At
high noise the LS start is as rough as the noise, and held a 2-link chain
(60 frames at 50 mm) in an optimum 113 nats lower, its distal angle 0.83 rad
RMS off (worse than per-frame LS); started 1e-4 lower it found 0.07 rad. Over
five designs and the real walk, both orders, the lower start was never the
worse; 1e-8 lower sometimes was (the chain stuck straight)."""

RHO_START_MAX = 0.9
"""The AR(1) residuals' correlation starts at the LS residuals' median lag-1
autocorrelation, at most this (an L-BFGS start at a near-unit correlation sits
where the evidence's curvature is extreme)."""

NOISE_KNOT_S = 0.25
"""Knot spacing (s) of a noise sd that varies over time (``noise="varying"``):
``log sigma_t`` linear between knots this far apart, about a stance phase's
loading or a swing's fastest part; a stride at 1 s gets five."""

RESIDUAL_MODELS = RESIDUALS + ("cluster",)
"""``"cluster"`` (experimental): independent noise about markers whose clusters
each move rigidly in their segment's frame, by an offset that drifts smoothly
(soft-tissue artefact as it is usually described): two more coordinates per
segment (:class:`ClusterObserve`), each an integrated Wiener process of its own
density, starting N(0, :data:`CLUSTER_OFFSET_SD_M`)."""

CLUSTER_OFFSET_SD_M = 0.02
"""Prior sd of each cluster's offset in the first frame (m): thigh clusters
move 10 to 30 mm on the bone in gait, shank ones 5 to 10 mm (Leardini et al.
2005). Informative on purpose: a free offset of every cluster would leave the
chain's position unidentified (the root cluster's offset is its translation)."""

CLUSTER_DENSITY_START = 1e-4
"""The offsets' spectral density start (m^2 / s^3 at order 1: a drift of
about 6 mm over a second, sd ``sqrt(s t^3 / 3)``), four times it at order 2
(m^2 / s^5: about 4.5 mm over a second, ``sqrt(s t^5 / 20)``)."""

MIN_FRAMES = 10
"""Fewer usable frames than this leave the smoothness barely identified: a warning."""

MIN_MARKERS_PER_SEGMENT = 2
"""A frame's per-frame LS starts the trajectory where every segment shows at
least this many markers (a segment's angle is then fixed by its own markers)."""


class ChainObserve:
    """A chain's forward kinematics in JAX, equal (and hashed) by its geometry."""

    def __init__(self, model: ChainModel):
        self.model = model
        self._key = (
            np.asarray(model.lengths_m).tobytes(),
            np.asarray(model.markers_local_m).tobytes(),
            np.asarray(model.marker_segment).tobytes(),
        )

    def __call__(self, q):
        return chain_markers(q, self.model, xp=jnp)

    def __eq__(self, other):
        return isinstance(other, ChainObserve) and self._key == other._key

    def __hash__(self):
        return hash(self._key)


class ClusterObserve:
    """A chain's markers with every segment's cluster moved rigidly in its
    segment's frame: the pose ``(d,)`` then each segment's offset ``(x, y)``."""

    def __init__(self, model: ChainModel):
        self.model = model
        self._key = ("cluster",) + ChainObserve(model)._key

    @property
    def n_coords(self) -> int:
        return self.model.n_params + 2 * self.model.n_links

    def __call__(self, q):
        return clustered_markers(q, self.model, xp=jnp)

    def __eq__(self, other):
        return isinstance(other, ClusterObserve) and self._key == other._key

    def __hash__(self):
        return hash(self._key)


def cluster_names(model: ChainModel) -> tuple[str, ...]:
    """The offset coordinates' names: ``offset1_x``, ``offset1_y``, ... (segment 1 first)."""
    return tuple(f"offset{s + 1}_{a}" for s in range(model.n_links) for a in "xy")


@dataclass(frozen=True, eq=False)
class TrajectoryFit:
    """A chain's trajectory posterior in its Laplace approximation.

    Attributes
    ----------
    laplace : TrajectoryLaplace
        The chosen order's fit (mode, factor, marginal covariances, evidence).
    param_names : tuple of str
    rate_hz : float
    evidence_by_order : dict
        Conditional log evidence of every order fitted (with the residual
        model chosen).
    evidence_by_model : dict
        Conditional log evidence of every model fitted (order, residual, noise).
    score_by_model : dict
        What the models were chosen by: that evidence less Schwarz's term for
        their hyperparameters (:func:`_score`).
    duration_s : float
    """

    laplace: TrajectoryLaplace
    param_names: tuple[str, ...]
    rate_hz: float
    evidence_by_order: dict
    duration_s: float
    evidence_by_model: dict = None
    score_by_model: dict = None

    @property
    def order(self) -> int:
        return self.laplace.spec.order

    @property
    def residual(self) -> str:
        """``"independent"``, ``"ar1"`` or ``"cluster"``: the residual model fitted."""
        if isinstance(self.laplace.spec.observe, ClusterObserve):
            return "cluster"
        return self.laplace.spec.residual

    @property
    def n_pose(self) -> int:
        """The pose's coordinates: the first of ``param_names`` (a cluster model's
        offsets follow them)."""
        return self.laplace.spec.observe.model.n_params

    @property
    def noise(self) -> str:
        """``"constant"`` or ``"varying"``: the noise sd's model."""
        return self.laplace.spec.noise

    @property
    def sigma_t(self) -> np.ndarray:
        """The noise sd of every frame (T,), m."""
        return self.laplace.sigma_t

    @property
    def rho(self) -> float:
        """The AR(1) residuals' lag-1 correlation (0 for independent ones)."""
        return self.laplace.rho

    @property
    def q(self) -> np.ndarray:
        """The posterior mode (T, d): m and rad, angles unwrapped (continuous)."""
        return self.laplace.derivative(0)

    @property
    def q_sd(self) -> np.ndarray:
        return self.laplace.derivative_sd(0)

    @property
    def velocity(self) -> np.ndarray:
        """The mode's time derivative (T, d): m/s and rad/s."""
        return self.laplace.derivative(1)

    @property
    def velocity_sd(self) -> np.ndarray:
        return self.laplace.derivative_sd(1)

    @property
    def sigma_m(self) -> float:
        """The noise sd (m); where it varies over time, its RMS over frames."""
        return self.laplace.sigma_m

    @property
    def density(self) -> np.ndarray:
        """Each coordinate's spectral density (units^2 / s^(2 order + 1))."""
        return self.laplace.density


@functools.lru_cache(maxsize=32)
def _observe(model: ChainModel) -> ChainObserve:
    return ChainObserve(model)


def _evidence_key(fit: TrajectoryLaplace) -> float:
    return fit.log_evidence if np.isfinite(fit.log_evidence) else -np.inf


def usable_frames(obs: ChainObservation) -> np.ndarray:
    """Frames where every segment shows :data:`MIN_MARKERS_PER_SEGMENT` markers, (T,) bool."""
    present = np.all(np.isfinite(obs.markers_m), axis=-1)
    segment = np.asarray(obs.model.marker_segment)
    counts = np.stack([present[:, segment == s].sum(axis=1) for s in range(obs.model.n_links)])
    return np.all(counts >= MIN_MARKERS_PER_SEGMENT, axis=0)


def start_from_ls(
    obs: ChainObservation,
    dt_s: float,
    order: int,
    residual: str = "independent",
    noise_knot_frames: int = 0,
):
    """Per-frame LS, angles unwrapped and bridged across unusable frames.

    Returns the start ``state`` (T, D) of the scaled state and the start
    ``hyper``: the median LS sigma-hat (with knots ``noise_knot_frames``
    apart, at each knot the median over the usable frames within a knot
    spacing of it, the overall one where there are none; for AR(1) residuals, then the LS
    residuals' median lag-1 autocorrelation, at most :data:`RHO_START_MAX`),
    and densities from the variance of
    the LS trajectory's ``(order + 1)``-th differences less what the LS
    noise alone gives them (``binom(2 order + 2, order + 1)`` times each
    coordinate's median Laplace variance). Where noise is all there is, the
    start is a thousandth of the raw variance: a start at the noise's own
    roughness can hold the hyperparameters in a poorer optimum (a 2-link
    chain at 50 mm did, 113 nats below the better one).
    """
    usable = usable_frames(obs)
    if usable.sum() < order + 2:
        raise ValueError(
            f"a trajectory needs at least {order + 2} frames in which every segment shows "
            f"{MIN_MARKERS_PER_SEGMENT} markers; this one has {int(usable.sum())}"
        )
    ls = fit_chain_ls(obs.subset(np.flatnonzero(usable)))
    q_ls = ls.q.copy()
    angles = obs.model.angle_mask
    q_ls[:, angles] = np.unwrap(q_ls[:, angles], axis=0)
    frames = np.arange(obs.n_poses)
    kept = np.flatnonzero(usable)
    q = np.stack([np.interp(frames, kept, q_ls[:, j]) for j in range(q_ls.shape[1])], axis=1)
    derivatives = [q]
    for _ in range(order):
        derivatives.append(np.gradient(derivatives[-1], axis=0))  # per frame: dt^k q^(k)
    state = np.concatenate(derivatives, axis=1)
    sigma = np.nanmedian(ls.sigma_hat_m)
    if not np.isfinite(sigma) or sigma <= 0:
        sigma = 1e-3
    spread = np.var(np.diff(q_ls, n=order + 1, axis=0), axis=0)
    noise = math.comb(2 * order + 2, order + 1) * np.nanmedian(
        np.diagonal(ls.cov, axis1=-2, axis2=-1), axis=0
    )
    signal = np.where(spread - noise > 1e-3 * spread, spread - noise, 1e-3 * spread)
    density = np.maximum(np.nan_to_num(signal, nan=1e-12), 1e-12) / dt_s ** (2 * order + 1)
    if residual == "cluster":  # every offset starts at zero, still
        n_offsets = 2 * obs.model.n_links
        state = np.concatenate(
            [np.pad(block, ((0, 0), (0, n_offsets))) for block in np.split(state, order + 1, 1)],
            axis=1,
        )
        offset_density = CLUSTER_DENSITY_START * 4.0 ** (order - 1)
        density = np.append(density, np.full(n_offsets, offset_density))
    hyper = np.append(np.log(density), np.log(sigma))
    if noise_knot_frames:
        spec = Spec(None, dt_s, order, len(density), "independent", noise_knot_frames)
        centres = np.arange(spec.n_noise(obs.n_poses)) * noise_knot_frames
        local = np.full(len(centres), sigma)
        for j, centre in enumerate(centres):
            near = np.abs(kept - centre) <= noise_knot_frames
            value = np.nanmedian(ls.sigma_hat_m[near]) if near.any() else np.nan
            if np.isfinite(value) and value > 0:
                local[j] = value
        hyper = np.append(np.log(density), np.log(local))
    if residual == "ar1":
        rho = _lag1(obs.markers_m[usable] - chain_markers(ls.q, obs.model))
        hyper = np.append(hyper, np.arctanh(np.clip(rho, 0.0, RHO_START_MAX)))
    return state, hyper


def _lag1(residual: np.ndarray) -> float:
    """The median lag-1 autocorrelation of residual series (T, m, k) (0 if none)."""
    series = residual.reshape(len(residual), -1)
    values = []
    for column in series.T:
        pair = np.isfinite(column[1:]) & np.isfinite(column[:-1])
        if pair.sum() >= 3 and np.std(column[1:][pair]) > 0 and np.std(column[:-1][pair]) > 0:
            values.append(np.corrcoef(column[1:][pair], column[:-1][pair])[0, 1])
    return float(np.median(values)) if values else 0.0


def fit_trajectory(
    obs: ChainObservation,
    rate_hz: float,
    prior: SmoothnessPrior | None = None,
    residual: str = "independent",
    noise: str = "constant",
) -> TrajectoryFit:
    """The posterior of a chain's whole trajectory, in its Laplace approximation.

    Parameters
    ----------
    obs : ChainObservation
        One row per frame, in time order; NaN marks a missing marker.
    rate_hz : float
        Frame rate (frames are equally spaced).
    prior : SmoothnessPrior, optional
        The prior linking frames (default: Wiener velocity).
    residual : ``"independent"``, ``"ar1"``, ``"cluster"`` or ``"evidence"``
        The markers' residuals: independent across frames, each marker
        coordinate's an AR(1) series (soft tissue and model mismatch move
        markers smoothly, not frame by frame), independent about clusters
        that each move rigidly on their segment (:data:`RESIDUAL_MODELS`,
        experimental: the fit's coordinates then end with the offsets,
        :func:`cluster_names`), or whichever of the first two has the
        higher conditional evidence (each fitted at every order).
    noise : ``"constant"``, ``"varying"`` or ``"evidence"``
        The noise sd: one for the whole recording, or varying smoothly over
        time (``log sigma_t`` linear between knots :data:`NOISE_KNOT_S`
        apart, each knot's value a type-II ML hyperparameter), or whichever
        has the higher conditional evidence. A varying sd goes with
        independent residuals only.

    Returns
    -------
    TrajectoryFit

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> model = paper_chain(1)
    >>> t = np.arange(30) / 100.0
    >>> q = np.stack([0 * t, 0 * t, 0.5 + np.sin(2 * np.pi * t)], axis=1)
    >>> noise = 1e-3 * np.random.default_rng(0).normal(size=(30, model.n_markers, 2))
    >>> markers = chain_markers(q, model) + noise
    >>> fit = fit_trajectory(ChainObservation(model, markers), rate_hz=100.0)
    >>> bool(np.all(np.abs(fit.q - q)[:, 2] < 4 * fit.q_sd[:, 2]))
    True
    """
    start_time = time.perf_counter()
    configure_compilation_cache()  # a later process reuses this one's compiled programs
    prior = SmoothnessPrior() if prior is None else prior
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    dt_s = 1.0 / rate_hz
    if residual not in RESIDUAL_MODELS + ("evidence",):
        raise ValueError(
            f"residual must be one of {RESIDUAL_MODELS} or 'evidence', got {residual!r}"
        )
    if noise not in NOISES + ("evidence",):
        raise ValueError(f"noise must be one of {NOISES} or 'evidence', got {noise!r}")
    if residual == "ar1" and noise == "varying":
        raise ValueError("a noise sd varying over time is fitted with independent residuals only")
    orders = ORDERS if prior.order == "evidence" else (prior.order,)
    residuals = RESIDUALS if residual == "evidence" else (residual,)
    noises = NOISES if noise == "evidence" else (noise,)
    models = [
        (order, res, sd)
        for res in residuals
        for sd in noises
        for order in orders
        if not (res == "ar1" and sd == "varying")
    ]
    knot_frames = max(2, round(NOISE_KNOT_S * rate_hz))
    d = obs.model.n_params
    fits = {}
    with jax.enable_x64(True):
        for order, res, sd in models:
            knots = knot_frames if sd == "varying" else 0
            spec = _spec(obs.model, dt_s, order, res, knots)
            state, hyper = start_from_ls(obs, dt_s, order, res, knots)
            problem = Problem(spec, obs.markers_m)
            starts = [np.append(hyper[:d] + shift, hyper[d:]) for shift in DENSITY_STARTS]
            # each start's fit on a thread of its own (they share nothing)
            candidates = map_x64(functools.partial(_fit_or_error, problem, state), starts)
            fitted = [c for c in candidates if isinstance(c, TrajectoryLaplace)]
            if not fitted:
                raise FloatingPointError(
                    f"the trajectory (order {order}, {res} residuals, {sd} noise sd) could not "
                    f"be fitted from any start: {candidates[0]}"
                )
            fits[order, res, sd] = max(fitted, key=_evidence_key)
    evidence = {key: fit.conditional_log_evidence for key, fit in fits.items()}
    scores = {key: _score(fit) for key, fit in fits.items()}
    best = models[0]
    if len(fits) > 1:
        finite = {key: value for key, value in scores.items() if np.isfinite(value)}
        if finite:
            best = max(finite, key=finite.get)
        if len(finite) < len(evidence):
            warnings.warn(
                f"the models' evidence could not all be compared ({evidence}): order "
                f"{best[0]} with {best[1]} residuals and a {best[2]} noise sd is kept",
                RuntimeWarning,
                stacklevel=2,
            )
    _warn_if_doubtful(fits[best], usable_frames(obs))
    return TrajectoryFit(
        laplace=fits[best],
        param_names=obs.model.param_names
        + (cluster_names(obs.model) if best[1] == "cluster" else ()),
        rate_hz=float(rate_hz),
        evidence_by_order={o: v for (o, *rest), v in evidence.items() if rest == list(best[1:])},
        duration_s=time.perf_counter() - start_time,
        evidence_by_model={_model_name(*key): v for key, v in evidence.items()},
        score_by_model={_model_name(*key): v for key, v in scores.items()},
    )


def _score(laplace: TrajectoryLaplace) -> float:
    """What models are chosen by: the conditional log evidence less half the log of
    the observed marker coordinates it counts per hyperparameter (Schwarz 1978).

    The hyperparameters are maximised, not integrated out, so a model that
    nests another (a varying noise sd a constant one, AR(1) residuals
    independent ones) never has the lower evidence, whatever the data; the
    term is Schwarz's approximation of what integrating them would cost.
    Orders 1 and 2 have as many hyperparameters, so it does not change their
    comparison."""
    markers, mask = laplace.problem.markers, laplace.problem.mask
    first = first_scored_frame(mask)
    if first is None:
        return float("nan")
    n_cells = int(mask[first:].sum()) * markers.shape[-1]
    return laplace.conditional_log_evidence - 0.5 * len(laplace.hyper) * math.log(max(n_cells, 2))


def _fit_or_error(problem: Problem, state, hyper):
    """:func:`fit_laplace` from one start, or the error that stopped it (a start
    where the precision is not positive definite in floating point)."""
    try:
        return fit_laplace(problem, state, hyper)
    except FloatingPointError as error:
        return error


def _spec(model: ChainModel, dt_s: float, order: int, residual: str, knots: int) -> Spec:
    """The Laplace fit's spec of a residual model (``"cluster"``: independent noise
    about clusters that move, :class:`ClusterObserve`)."""
    if residual != "cluster":
        return Spec(_observe(model), dt_s, order, model.n_params, residual, knots)
    observe = ClusterObserve(model)
    first_sd = (INITIAL_SD[0],) * model.n_params + (CLUSTER_OFFSET_SD_M,) * (2 * model.n_links)
    return Spec(observe, dt_s, order, observe.n_coords, "independent", knots, first_sd)


def _model_name(order: int, residual: str, noise: str) -> str:
    """A fitted model's name in ``evidence_by_model``: ``"order 1, independent"``,
    with ``", varying sd"`` where its noise sd varies over time."""
    return f"order {order}, {residual}" + (", varying sd" if noise == "varying" else "")


def _warn_if_doubtful(laplace: TrajectoryLaplace, usable: np.ndarray) -> None:
    """A warning where the fit did not converge or its hyperparameters are not identified."""
    problems = []
    if not laplace.converged:
        problems.append(f"the fit did not converge: {laplace.reason}")
    if laplace.sigma_m < 1e-9:
        problems.append(
            f"the noise sd came out {laplace.sigma_m:.1e} m: the markers fit exactly "
            "(simulated without noise?), and the intervals mean nothing"
        )
    if usable.sum() < MIN_FRAMES:
        problems.append(
            f"only {int(usable.sum())} frames show every segment: the smoothness is "
            "barely identified, and the intervals depend on where it started"
        )
    for problem in problems:
        warnings.warn(problem, RuntimeWarning, stacklevel=3)


@dataclass(frozen=True)
class _SegmentMarkers:
    """One segment's markers of a chain, as :func:`~bayesik.kinematics.chain_markers`
    reads a model: the chain's lengths, these markers' local positions and segment."""

    lengths_m: tuple
    markers_local_m: np.ndarray
    marker_segment: np.ndarray


class SegmentwiseObserve(ChainObserve):
    """:class:`ChainObserve` a segment at a time, the markers then put back in the
    model's order: the same markers to the bit (tested), in 40% of the time over
    many poses at once, where XLA, given the whole chain, recomputes a
    segment's cosine and sine for every marker coordinate it gathers them into.
    The sampler weighs its proposals by it; the fit keeps :class:`ChainObserve`
    (its reductions, compiled around either, differ in the last bits)."""

    def __init__(self, model: ChainModel):
        super().__init__(model)
        segment = np.asarray(model.marker_segment)
        local = np.asarray(model.markers_local_m)
        groups = [np.flatnonzero(segment == s) for s in np.unique(segment)]
        self._segments = [_SegmentMarkers(model.lengths_m, local[i], segment[i]) for i in groups]
        order = np.concatenate(groups)
        self._order = None if np.array_equal(order, np.arange(len(order))) else np.argsort(order)

    def __call__(self, q):
        markers = jnp.concatenate(
            [chain_markers(q, segment, xp=jnp) for segment in self._segments], axis=-2
        )
        return markers if self._order is None else markers[..., self._order, :]

    def __eq__(self, other):
        return isinstance(other, SegmentwiseObserve) and self._key == other._key

    def __hash__(self):
        return hash(("segmentwise", self._key))
