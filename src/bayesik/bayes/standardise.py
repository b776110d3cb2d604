"""Standardised coordinates: ``theta = mu + L z`` with the posterior of ``z`` near N(0, I).

:func:`standardise` builds them per pose from the LS Laplace fit and the
Gaussian parts of the prior; :func:`prior_standardisation` from the prior
alone (for sampling it); :func:`to_translation_coordinates` carries a
rotation's to the translation coordinates its samplers move in. The samplers
are exact whatever these are: they only have to be close.

Where a bounded uniform prior cuts the Laplace fit (:data:`CUT_SD`: e.g. a
knee range that excludes a hyperextended LS knee), the Gaussian about the LS
estimate straddles the bound: :func:`standardise` builds the coordinates of
such a pose from the posterior restricted to the box instead (its mode, by an
active-set solve of the quadratic; the Gaussian's conditional covariance of the
other parameters given the bounded one; the mean distance from the bound of the
truncated normal across it; the noise mode with the mass the bound leaves), and
names the bound, across which the IMH proposal is folded
(:meth:`Standardisation.fold_plane`). Where the LS estimate lies beyond the
bound, :func:`bayesik.bayes.bounds.relinearised` first moves the Laplace fit to
the LS fit held at the bound.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import special

from bayesik import kinematics
from bayesik.bayes.priors import NORMAL, STUDENT_T, PriorArrays
from bayesik.ls import LSResult

CUT_SD = 3.0
"""A bounded uniform prior "cuts" a pose's Laplace fit where a bound lies within
this many marginal sd of its mean, or within 1% of the support's width (where
the centre used to be clipped), or the mean is outside the support: the pose is
then standardised on the posterior restricted to the box, and its IMH proposal
folded across that bound. Every pose of the paper's studies is far inside
every bounded support (angles on the circle, positions +-100 mm), so none is."""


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
    inside the noise prior), which the IMH proposal then copies; 0 elsewhere.
    ``fold_index`` (n,): the parameter whose bound ``fold_bound`` (n,) cuts the
    Laplace fit, -1 for none; ``fold_upper`` (n,): whether it is the upper
    bound; ``fold_scale`` (n,): where the Gaussian's mean lies beyond the bound,
    the mean distance from it of the posterior across it (standardised units),
    which scales as ``sigma^fold_power`` (n,); 0 where the mode is inside (see
    :meth:`fold_plane`). ``centroid`` (n,), chains only: 1 where the sampler's
    coordinates of the root are those of the markers' centroid (see
    :func:`bayesik.bayes.program.build_program`), 0 where they are the root's.
    """

    mu: np.ndarray
    chol: np.ndarray
    ok: np.ndarray
    anchor: np.ndarray
    coupling: np.ndarray
    shift: np.ndarray
    noise_shape: np.ndarray
    fold_index: np.ndarray
    fold_bound: np.ndarray
    fold_upper: np.ndarray
    fold_scale: np.ndarray
    fold_power: np.ndarray
    centroid: np.ndarray

    def subset(self, index) -> Standardisation:
        return Standardisation(*(field[index] for field in self))

    @property
    def folded(self) -> bool:
        """Whether any pose has a bound to fold its proposal across."""
        return bool(np.any(self.fold_index >= 0))

    def fold_plane(self) -> tuple[np.ndarray, ...]:
        """The bound of every folded pose as a half-space of ``z``: ``normal . z <= offset``.

        ``normal`` (n, d) is a unit vector (0 in ``z_s``; all 0 where no bound
        is folded), ``offset`` (n,) >= 0 (the centre is inside the support).
        Computed from ``mu`` and ``chol`` as they are, so after
        :func:`to_translation_coordinates` too (a rotation's angle is one of its
        sampler coordinates). Returned with ``fold_scale`` and ``fold_power``:
        what the IMH proposal takes (:mod:`bayesik.bayes.samplers.imh`).
        """
        n, d = self.mu.shape
        folded = self.fold_index >= 0
        k = np.where(folded, self.fold_index, 0)
        row = self.chol[np.arange(n), k]  # theta_k = mu_k + row . z
        length = np.linalg.norm(row, axis=-1)
        usable = folded & (length > 0) & np.isfinite(length)
        sign = np.where(self.fold_upper, 1.0, -1.0)
        safe = np.where(usable, length, 1.0)
        normal = np.where(usable[:, None], sign[:, None] * row / safe[:, None], 0.0)
        gap = sign * (self.fold_bound - self.mu[np.arange(n), k])
        offset = np.where(usable, np.maximum(gap, 0.0) / safe, 0.0)
        scale = np.where(usable, self.fold_scale, 0.0)
        return normal, offset, scale, np.where(usable, self.fold_power, 0.0)


def no_folds(n: int) -> tuple[np.ndarray, ...]:
    """The fold fields of ``n`` poses with no bound to fold across."""
    return np.full(n, -1), np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n)


def residual_dof(n_coords: np.ndarray, n_params: int, prior: PriorArrays) -> np.ndarray:
    """The exponent of ``sigma^-dof`` in the noise marginal of a flat pose prior:
    observed coordinates less parameters less the noise prior's slope (at least 1)."""
    return np.maximum(n_coords - n_params - prior.log_sigma_slope, 1.0)


def standardise(
    laplace: LSResult, prior: PriorArrays, n_coords: np.ndarray, foldable=None
) -> Standardisation:
    """Laplace approximation of the posterior of (q, log sigma) under ``prior``.

    The likelihood's Laplace fit ``N(q_LS, sigma_hat^2 (J^T J)^-1)`` is combined
    with the precision of the prior's normal and t families; ``log sigma`` gets
    the marginal mode and curvature of ``sigma^-(dof - slope) exp(-RSS / 2
    sigma^2)``. It only has to be close: the samplers are exact.

    Poses whose Laplace fit a bounded uniform prior cuts (see :data:`CUT_SD`)
    are standardised on the posterior restricted to the box instead
    (:func:`_restrict_to_the_box`); ``foldable`` (p,) bool says which
    parameters are sampler coordinates themselves, where a bound is a plane
    (default all; a rotation's CoR is not, when its prior is on the CoR).
    """
    n, p = laplace.q.shape
    cov = laplace.cov
    ok = np.all(np.isfinite(cov), axis=(-2, -1)) & np.isfinite(laplace.q).all(axis=-1)
    cov = np.where(ok[:, None, None], cov, np.eye(p))
    q_ls = np.where(ok[:, None], laplace.q, 0.0)
    is_t = prior.family == STUDENT_T
    nu = np.where(is_t, prior.c, 1.0)
    with np.errstate(divide="ignore"):  # a uniform's b may be 0 (only a bound)
        weight = np.where(
            prior.family == NORMAL,
            1 / prior.b**2,
            np.where(is_t, (nu + 1) / (nu * prior.b**2), 0.0),
        )
    dof = residual_dof(n_coords, p, prior)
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
    fisher = np.linalg.inv(cov)  # sigma_hat^-2 J^T J, kept for the box below
    precision_ls = fisher * rescale[:, None, None]
    precision = precision_ls + weight[..., None] * np.eye(p) + prior.joint_precision
    rhs = (
        np.einsum("nij,nj->ni", precision_ls, q_ls)
        + weight * np.where(weight > 0, prior.a, 0)
        + np.einsum("nij,nj->ni", prior.joint_precision, prior.joint_mean)
    )
    mu_q = np.linalg.solve(precision, rhs[..., None])[..., 0]
    mu_unclipped = mu_q
    # the share of the precision that scales with sigma^-2, and how the mean
    # moves with log sigma: d mu / ds = -2 P^-1 P_ls (q_ls - mu)
    coupling = np.trace(np.linalg.solve(precision, precision_ls), axis1=-2, axis2=-1) / p
    pull = np.einsum("nij,nj->ni", precision_ls, q_ls - mu_q)
    mean_slope = -2 * np.linalg.solve(precision, pull[..., None])[..., 0]
    # start inside every bounded support (a prior may exclude the LS point)
    uniform = (prior.family != NORMAL) & (prior.family != STUDENT_T)
    margin = 0.01 * (prior.b - prior.a)
    mu_q = np.where(uniform, np.clip(mu_q, prior.a + margin, prior.b - margin), mu_q)
    posterior_cov = np.linalg.inv(precision)
    chol_q = np.linalg.cholesky(posterior_cov)
    shift = np.linalg.solve(chol_q, mean_slope[..., None])[..., 0] * sd_s[:, None]
    shift = np.where(np.isfinite(shift) & ok[:, None], shift, 0.0)
    mu = np.concatenate([mu_q, mu_s[:, None]], axis=-1)
    chol = np.zeros((n, p + 1, p + 1))
    chol[:, :p, :p] = chol_q
    chol[:, p, p] = sd_s
    anchor = np.zeros((n, 2))  # set for rotations by to_translation_coordinates
    coupling = np.clip(coupling, 0, 1)
    # the gamma component where it fits: the likelihood alone sets the spread
    likelihood_shaped = gamma_shaped & (coupling > 0.99) & ok
    noise_shape = np.where(likelihood_shaped, 0.5 * dof, 0.0)
    standard = Standardisation(
        mu,
        chol,
        ok & (n_coords > p),
        anchor,
        coupling,
        shift,
        noise_shape,
        *no_folds(n),
        np.zeros(n),
    )
    foldable = np.ones(p, dtype=bool) if foldable is None else np.asarray(foldable, dtype=bool)
    bounded = uniform & foldable & ok[:, None]
    sd_q = np.sqrt(np.diagonal(posterior_cov, axis1=-2, axis2=-1))
    # cut: a bound within CUT_SD sd, or within the margin the centre was clipped
    # to (which moved it off the posterior's ridge, the others left where they were)
    distance = np.minimum(mu_unclipped - prior.a, prior.b - mu_unclipped)
    with np.errstate(invalid="ignore", divide="ignore"):
        near = ~(distance >= CUT_SD * sd_q) | ~(distance > margin)
    cut = np.flatnonzero(np.any(bounded & near, axis=-1))
    if len(cut):
        likelihood_precision = fisher * np.where(ok, laplace.sigma_hat_m**2, 1.0)[:, None, None]
        prior_precision = precision - precision_ls
        prior_rhs = rhs - np.einsum("nij,nj->ni", precision_ls, q_ls)
        box = _Box(likelihood_precision, prior_precision, prior_rhs, q_ls, bounded, prior)
        fields = {name: np.array(value) for name, value in standard._asdict().items()}
        for i in cut:
            _restrict_to_the_box(fields, i, box, dof[i], rss[i], s_margin[i])
        standard = Standardisation(**fields)
    return standard


class _Box(NamedTuple):
    """What :func:`_restrict_to_the_box` needs of every pose: the likelihood's
    precision at sigma = 1 (``J^T J``), the prior's Gaussian precision and its
    ``P a`` term, the LS estimate, which parameters are bounded, and the prior."""

    likelihood_precision: np.ndarray
    prior_precision: np.ndarray
    prior_rhs: np.ndarray
    q_ls: np.ndarray
    bounded: np.ndarray
    prior: PriorArrays

    def gaussian(self, i: int, log_sigma: float):
        """Pose ``i``'s Gaussian (unrestricted) at ``sigma = exp(log_sigma)``: precision, mean."""
        precision = self.likelihood_precision[i] * np.exp(-2 * log_sigma) + self.prior_precision[i]
        rhs = self.likelihood_precision[i] @ self.q_ls[i] * np.exp(-2 * log_sigma)
        return precision, np.linalg.solve(precision, rhs + self.prior_rhs[i])

    def mode(self, i: int, log_sigma: float):
        """The mode of pose ``i``'s Gaussian restricted to its box, and the bounds it rests on."""
        precision, mean = self.gaussian(i, log_sigma)
        return box_mode(mean, precision, self.prior.a[i], self.prior.b[i], self.bounded[i])


def box_mode(mean, precision, low, high, bounded, max_iterations: int = 50):
    """``argmin (q - mean)^T P (q - mean)`` over ``low <= q <= high`` where ``bounded``.

    A primal active-set method (exact for a quadratic: each step solves the
    free parameters given those held at a bound). Returns the mode and the
    masks of the parameters resting on their lower and upper bounds.
    """
    mean = np.asarray(mean, dtype=float)
    at_low = bounded & (mean < low)
    at_high = bounded & (mean > high)
    q = mean
    for _ in range(max_iterations):
        held = at_low | at_high
        q = np.where(at_low, low, np.where(at_high, high, mean))
        free = ~held
        if held.any() and free.any():
            coupling = precision[np.ix_(free, held)] @ (q[held] - mean[held])
            q[free] = mean[free] - np.linalg.solve(precision[np.ix_(free, free)], coupling)
        gradient = precision @ (q - mean)
        # a bound holds while pushing past it would lower the objective
        wrong = (at_low & (gradient < 0)) | (at_high & (gradient > 0))
        if wrong.any():
            j = np.argmax(np.where(wrong, np.abs(gradient), -np.inf))
            at_low[j] = at_high[j] = False
            continue
        below, above = free & bounded & (q < low), free & bounded & (q > high)
        if not (below.any() or above.any()):
            return q, at_low, at_high
        at_low |= below
        at_high |= above
    q = np.clip(q, np.where(bounded, low, -np.inf), np.where(bounded, high, np.inf))
    return q, at_low, at_high


def truncated_distance(excess):
    """``E[X]`` for ``X = |Y|``, ``Y ~ N(excess, 1)`` restricted to ``Y <= 0``: the mean
    distance from the bound of a normal whose mean lies ``excess`` sd beyond it
    (``sqrt(2 / pi)`` at 0, ``1 / excess`` far beyond)."""
    excess = np.asarray(excess, dtype=float)
    with np.errstate(over="ignore"):
        mills = np.exp(-0.5 * excess**2 - 0.5 * np.log(2 * np.pi) - special.log_ndtr(-excess))
    return mills - excess


def _restrict_to_the_box(fields: dict, i, box: _Box, dof, rss, s_margin) -> None:
    """Pose ``i``'s standardisation (``fields`` of a :class:`Standardisation`, changed
    in place) on its posterior restricted to the prior's box.

    1. The mode of the Gaussian (LS Laplace fit and the prior's Gaussian parts)
       restricted to the box (:func:`box_mode`), and the bound it rests on or
       lies nearest to (``excess`` sd beyond it, negative inside): the bound the
       proposal is folded across.
    2. ``log sigma``: the mode and curvature of its marginal, ``sigma^-dof
       exp(-RSS / 2 sigma^2)`` times the mass the bound leaves, ``Phi(-excess
       sigma_0 / sigma)`` (on a grid over the noise prior); a gamma with that
       mode and curvature where the gamma component was used; where the
       noise prior's edge binds, a logistic just inside it.
    3. The Gaussian's covariance there, whose conditional of the other
       parameters given the bounded one the proposal copies; where the mean
       lies beyond the bound, the truncated normal across it is closer to an
       exponential than to a half normal, with mean distance
       :func:`truncated_distance` (``fold_scale``, in standardised units),
       which scales as ``sigma^fold_power`` (1 at the bound, 2 far beyond).
    """
    prior = box.prior
    p = fields["mu"].shape[-1] - 1
    s0, sd_s0 = fields["mu"][i, p], fields["chol"][i, p, p]

    def fold_of(log_sigma):
        precision, mean = box.gaussian(i, log_sigma)
        mode, at_low, at_high = box.mode(i, log_sigma)
        sd = np.sqrt(np.diagonal(np.linalg.inv(precision)))
        beyond = np.where(
            box.bounded[i], np.maximum((prior.a[i] - mean) / sd, (mean - prior.b[i]) / sd), -np.inf
        )
        k = int(np.argmax(beyond))
        upper = mean[k] - prior.b[i, k] > prior.a[i, k] - mean[k]
        return precision, mode, k, bool(upper), beyond[k]

    _, _, k, upper, excess = fold_of(s0)
    # 2. the noise marginal, with the share of the Gaussian the bound leaves
    mu_s, sd_s, noise_shape = s0, sd_s0, fields["noise_shape"][i]
    low, high = prior.log_sigma_low[i] + s_margin, prior.log_sigma_high[i] - s_margin
    grid = np.linspace(low, high, 2001)
    density = -dof * grid - 0.5 * rss * np.exp(-2 * grid)
    density = density + special.log_ndtr(-excess * np.exp(s0 - grid))
    top = int(np.argmax(density))
    step = grid[1] - grid[0]
    if 0 < top < len(grid) - 1:
        curvature = -(density[top - 1] - 2 * density[top] + density[top + 1]) / step**2
        if curvature > 0:
            mu_s, sd_s = grid[top], 1 / np.sqrt(curvature)
            # the gamma's k from the curvature (k >= 1/2 as for one residual dof)
            noise_shape = 0.25 * curvature if noise_shape > 0 and curvature >= 2 else 0.0
    else:
        # the noise prior binds (the bound asks for more noise than it allows):
        # the marginal decays from its edge like exp(-g |s - edge|), as in standardise
        inward = 1.0 if top == 0 else -1.0
        slope = abs(density[top] - density[top + int(inward)]) / step
        sd_s = min(1 / max(slope, 1e-12), 0.25 * (high - low))
        mu_s, noise_shape = grid[top] + inward * sd_s, 0.0
    precision, mode, k, upper, excess = fold_of(mu_s)
    # 3. the Gaussian's covariance; across the bound, the truncated normal's
    # mean distance from it and how that scales with sigma (excess ~ 1 / sigma)
    chol_q = np.linalg.cholesky(np.linalg.inv(precision))
    scale = power = 0.0
    if excess > 0:
        scale = float(truncated_distance(excess))
        step = 1e-4 * max(excess, 1.0)
        up, down = truncated_distance(excess + step), truncated_distance(excess - step)
        power = float(1 - excess * np.log(up / down) / (2 * step))
    # how the mode moves with log sigma, in the new standardised units
    step = 1e-4
    slope = (box.mode(i, mu_s + step)[0] - box.mode(i, mu_s - step)[0]) / (2 * step)
    shift = np.linalg.solve(chol_q, slope) * sd_s
    # a bounded support that is not a sampler coordinate (a rotation's CoR) only
    # keeps the centre inside, as for every pose
    uniform = (prior.family[i] != NORMAL) & (prior.family[i] != STUDENT_T) & ~box.bounded[i]
    margin = 0.01 * (prior.b[i] - prior.a[i])
    mode = np.where(uniform, np.clip(mode, prior.a[i] + margin, prior.b[i] - margin), mode)
    fields["mu"][i, :p], fields["mu"][i, p] = mode, mu_s
    fields["chol"][i, :p, :p], fields["chol"][i, p, p] = chol_q, sd_s
    fields["shift"][i] = np.where(np.isfinite(shift), shift, 0.0)
    fields["noise_shape"][i] = noise_shape
    fields["fold_index"][i] = k
    fields["fold_bound"][i] = prior.b[i, k] if upper else prior.a[i, k]
    fields["fold_upper"][i] = upper
    fields["fold_scale"][i], fields["fold_power"][i] = scale, power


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
        mu,
        chol,
        ok,
        np.zeros((n, 2)),
        np.zeros(n),
        np.zeros(centre.shape),
        np.zeros(n),
        *no_folds(n),
        np.zeros(n),
    )


def to_translation_coordinates(standard: Standardisation, anchor=None) -> Standardisation:
    """Carry a rotation's standardisation from CoR to translation coordinates.

    The coordinates are ``u = (I - R)(r - a)`` and the angle, about the anchor
    ``a`` (n, 2): by default the CoR of ``mu``; :func:`fit_posterior` gives the
    before-frame's marker centroid, about which the likelihood's centre in
    ``u`` given the angle does not move with the angle (about the CoR it
    sweeps an arc of the plate's distance from it, a banana where the turn is
    uncertain). ``mu`` maps to ``u = (I - R)(r_mu - a)``, the covariance is
    carried by the Jacobian there (exact for a Laplace covariance at a mode),
    and moving the scene moves ``a`` with it, so the draws repeat to rounding.
    Poses where that is singular keep their CoR-space spread (about ``a`` = the
    CoR of ``mu``).
    """
    mu, chol = standard.mu, standard.chol
    angle = mu[:, 2]
    own = mu[:, :2].copy()
    anchor = own if anchor is None else np.array(anchor, dtype=float)
    anchor = np.where(np.isfinite(anchor), anchor, own)
    jac = np.broadcast_to(np.eye(mu.shape[1]), chol.shape).copy()
    jac[:, :3, :3] = kinematics.translation_jacobian(own - anchor, angle)
    cov = jac @ chol @ np.swapaxes(jac @ chol, -1, -2)
    usable = standard.ok & np.all(np.isfinite(cov), axis=(-2, -1))
    usable &= np.abs(np.sin(0.5 * angle)) > 1e-6
    anchor = np.where(usable[:, None], anchor, own)
    moved = mu.copy()
    moved[:, :2] = kinematics.translation_from_cor(own - anchor, angle)
    jac[:, :3, :3] = kinematics.translation_jacobian(own - anchor, angle)
    carried = jac @ chol @ np.swapaxes(jac @ chol, -1, -2)
    cov = np.where(usable[:, None, None], carried, chol @ np.swapaxes(chol, -1, -2))
    chol_u = np.linalg.cholesky(cov)
    jac = np.where(usable[:, None, None], jac, np.eye(mu.shape[1]))
    # the direction z moves in as sigma changes, in the new standardised units
    direction = np.concatenate([standard.shift, np.ones((len(mu), 1))], axis=-1)
    moved_direction = np.linalg.solve(chol_u, (jac @ chol @ direction[..., None]))[..., 0]
    shift = moved_direction[:, :-1] / moved_direction[:, -1:]
    return standard._replace(mu=moved, chol=chol_u, anchor=anchor, shift=shift)
