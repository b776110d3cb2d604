"""Exact posteriors of the one-plate models (chain1, rotation) by quadrature.

Both models put one rigid marker plate at an angle ``psi`` and an origin
``t`` (:mod:`bayesik.likelihood`): the residual sum of squares is

    RSS = E + 4 rho sin^2((psi - psi*) / 2) + k |t - c(psi)|^2,
    c(psi) = ybar - R(psi) lbar,

so given the angle and sigma the likelihood is an isotropic Gaussian in the
origin. For chain1 the origin is the joint ``(rx, ry)`` and ``psi = phi1``.
For the rotation, ``t = (I - R) r`` for the CoR ``r`` and ``psi = dphi``, and
``|(I - R) v|^2 = 2 (1 - cos dphi) |v|^2``: given the angle and sigma the CoR
is Gaussian about ``r*(dphi) = (I - R)^-1 c`` with variance
``sigma^2 / (2 k (1 - cos dphi))`` per coordinate. Under a uniform box on the
positions, the origin integrates analytically (a product of normal CDF
differences), leaving a 2-D integral over ``(psi, log sigma)`` that is done on
a grid: sinh-spaced in the angle about ``psi*`` (and, for the rotation, about
``dphi = 0`` too, where the CoR's spread diverges until the box cuts it), and
uniform in ``log sigma`` over the prior's range.

The marginal CDFs of the angle and sigma come from that grid; a position's
CDF at ``x`` is the grid's weighted mean of the truncated normals' CDFs, and
its quantiles are found by bisection on it. This is the reference the
high-noise check compares the default sampler with
(:mod:`bayesik.validate.tails`); ``tests/test_validate_quadrature.py`` checks
it against a direct 3-D grid and against long NUTS.

Only uniform position priors, the circle (or an interval) for the angle and a
power law in sigma on a range (the families of the ``vague`` prior) are
supported; anything else raises. A rotation's box may carry the weight
``|det(I - R)| = 2 (1 - cos dphi)`` (the ``vague`` prior's flat translation,
:attr:`~bayesik.bayes.priors.PriorArrays.translation_measure`): a factor on
each angle node.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import special

from bayesik.bayes.priors import UNIFORM, PriorArrays
from bayesik.models import marker_noise_scale
from bayesik.plates import chain_plate_stats, rotation_plate_stats

ANGLE_NODES = 1601
"""Nodes of each sinh-spaced angle grid."""
LOG_SIGMA_NODES = 401
"""Nodes of the uniform log-sigma grid."""
KEEP_WEIGHT = 1e-13
"""Grid nodes carrying less than this fraction of the largest node's weight are
dropped from the position integrals (their total is below 1e-7 of the mass)."""
NEWTON_STEPS = 100
CDF_TOLERANCE = 1e-9


class ExactMarginals(NamedTuple):
    """One pose's exact posterior summaries, in the model's parameter order then sigma.

    ``quantiles`` (len(probs), p + 1) at ``probs``; ``mean`` and ``sd``
    (p + 1,). Angles are on the branch of the LS estimate (within pi of it);
    sigma is the marker noise sd (a rotation's residual sd over sqrt(2)).
    """

    probs: tuple[float, ...]
    quantiles: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


def _flat(alpha, beta):
    """Where N(0, 1) is flat to double precision over [alpha, beta]."""
    return (beta - alpha < 1e-6) & (np.abs(0.5 * (alpha + beta)) < 1.0)


def _log_ndtr_diff(low, high):
    """``log(Phi(high) - Phi(low))`` for ``low <= high``, accurate in both tails."""
    upper = low > 0  # both in the upper tail: use the mirror image
    a = np.where(upper, -high, low)
    b = np.where(upper, -low, high)
    log_b, log_a = special.log_ndtr(b), special.log_ndtr(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = log_b + np.log1p(-np.exp(np.minimum(log_a - log_b, 0.0)))
        # a narrow interval near 0 (a CoR's spread far wider than the box):
        # the density at its middle times its width
        middle = 0.5 * (a + b)
        narrow = -0.5 * middle**2 - 0.5 * np.log(2 * np.pi) + np.log(b - a)
    return np.where(_flat(a, b), narrow, exact)


def _sinh_grid(centre: float, scale: float, low: float, high: float, n: int) -> np.ndarray:
    """``centre + scale sinh(u)``, u uniform, covering [low, high]."""
    u_low = np.arcsinh((low - centre) / scale)
    u_high = np.arcsinh((high - centre) / scale)
    return centre + scale * np.sinh(np.linspace(u_low, u_high, n))


def _trapezoid_weights(x: np.ndarray) -> np.ndarray:
    step = np.diff(x)
    weight = np.zeros_like(x)
    weight[:-1] += step / 2
    weight[1:] += step / 2
    return weight


class _Grid(NamedTuple):
    angle: np.ndarray  # (a,) rad
    log_sigma: np.ndarray  # (s,) log of the likelihood's sd
    log_weight: np.ndarray  # (a, s) log posterior mass of each node, normalised
    centre: np.ndarray  # (a, 2) mean of the positions given the angle, before the box
    spread: np.ndarray  # (a, s) sd of each position given angle and sigma
    low: np.ndarray  # (2,) the box
    high: np.ndarray  # (2,)


def _pose_grid(stats, pose: int, prior: PriorArrays, rotation: bool) -> _Grid:
    k = float(stats.count[pose, 0])
    best_rss, rho = float(stats.best_rss[pose, 0]), float(stats.rho[pose, 0])
    best_angle = float(stats.best_angle[pose, 0])
    ybar, lbar = stats.measured_mean[pose, 0], stats.local_mean[pose, 0]
    n_coords = 2 * k
    angle_low, angle_high = prior.a[pose, 2], prior.b[pose, 2]
    # the angle's scale about psi*: sigma / sqrt(rho), from the RSS at its best
    dof = max(n_coords - 3.0, 1.0)
    sigma_scale = np.sqrt(max(best_rss, 1e-30) / dof)
    angle_scale = max(sigma_scale / np.sqrt(max(rho, 1e-30)), 1e-9)
    parts = [_sinh_grid(best_angle, angle_scale / 4, angle_low, angle_high, ANGLE_NODES)]
    if rotation:
        # about dphi = 0 (on the branch inside the prior's interval)
        zero = 2 * np.pi * np.round((angle_low + angle_high) / (4 * np.pi))
        if angle_low < zero < angle_high:
            parts.append(_sinh_grid(zero, angle_scale / 1e3, angle_low, angle_high, ANGLE_NODES))
    angle = np.unique(np.concatenate(parts))
    log_sigma = np.linspace(prior.log_sigma_low[pose], prior.log_sigma_high[pose], LOG_SIGMA_NODES)
    sigma2 = np.exp(2 * log_sigma)[None, :]
    cos, sin = np.cos(angle), np.sin(angle)
    rotated = np.stack([cos * lbar[0] - sin * lbar[1], sin * lbar[0] + cos * lbar[1]], axis=-1)
    centre = ybar - rotated  # the origin's centre c(psi)
    if rotation:
        gap = np.maximum(2 * np.sin(0.5 * angle) ** 2, 1e-300)  # 1 - cos(dphi)
        # (I - R)^-1 c = ((1 - cos) c + J sin c ... ) / (2 (1 - cos)), J = 90 deg turn
        inv = np.stack(
            [gap * centre[:, 0] - sin * centre[:, 1], sin * centre[:, 0] + gap * centre[:, 1]],
            axis=-1,
        ) / (2 * gap[:, None])
        centre = inv
        precision_factor = 2 * k * gap  # k |(I - R) v|^2 = 2 k (1 - cos) |v|^2
    else:
        precision_factor = np.full_like(angle, k)
    spread = np.sqrt(sigma2 / precision_factor[:, None])  # (a, s)
    low, high = prior.a[pose, :2], prior.b[pose, :2]
    log_box = sum(
        _log_ndtr_diff(
            (low[j] - centre[:, j, None]) / spread, (high[j] - centre[:, j, None]) / spread
        )
        for j in range(2)
    )
    rss = best_rss + 4 * rho * np.sin(0.5 * (angle - best_angle)) ** 2
    slope = prior.log_sigma_slope[pose]
    log_density = (
        (slope - n_coords) * log_sigma[None, :]
        - 0.5 * rss[:, None] / sigma2
        + np.log(2 * np.pi)
        + 2 * log_sigma[None, :]
        - np.log(precision_factor)[:, None]
        + log_box
    )
    if rotation and prior.translation_measure is not None and prior.translation_measure[pose]:
        # flat on the translation: the CoR's box weighted by |det(I - R)| = 2 (1 - cos)
        log_density = log_density + np.log(2 * gap)[:, None]
    log_weight = (
        log_density
        + np.log(_trapezoid_weights(angle))[:, None]
        + np.log(_trapezoid_weights(log_sigma))[None, :]
    )
    log_weight -= special.logsumexp(log_weight)
    return _Grid(angle, log_sigma, log_weight, centre, spread, low, high)


def _grid_quantiles(x: np.ndarray, mass: np.ndarray, probs) -> np.ndarray:
    """Quantiles of a density tabulated at ``x`` with trapezoid masses ``mass``:
    the CDF at the midpoints between nodes, linearly interpolated."""
    cdf = np.concatenate([[0.0], np.cumsum(mass)])
    edges = np.concatenate([[x[0]], 0.5 * (x[1:] + x[:-1]), [x[-1]]])
    return np.interp(probs, cdf / cdf[-1], edges)


def _truncated_moments(centre, spread, low, high):
    """Mean and variance of N(centre, spread^2) restricted to [low, high]."""
    alpha, beta = (low - centre) / spread, (high - centre) / spread
    log_z = _log_ndtr_diff(alpha, beta)
    pdf_a = np.exp(-0.5 * alpha**2 - 0.5 * np.log(2 * np.pi) - log_z)
    pdf_b = np.exp(-0.5 * beta**2 - 0.5 * np.log(2 * np.pi) - log_z)
    shift = pdf_a - pdf_b
    alpha_term = np.where(np.isfinite(alpha), alpha * pdf_a, 0.0)
    beta_term = np.where(np.isfinite(beta), beta * pdf_b, 0.0)
    mean = centre + spread * shift
    var = spread**2 * (1 + alpha_term - beta_term - shift**2)
    flat = _flat(alpha, beta)  # uniform on the box
    mean = np.where(flat, 0.5 * (low + high), mean)
    var = np.where(flat, (high - low) ** 2 / 12, var)
    return mean, np.maximum(var, 0.0)


def _position_quantiles(weight, centre, spread, low, high, probs, guess) -> np.ndarray:
    """Quantiles of a mixture of normals truncated to [low, high] (weights sum to 1):
    safeguarded Newton steps from ``guess``, bisecting wherever a step leaves
    the bracket."""
    alpha, beta = (low - centre) / spread, (high - centre) / spread
    z = np.exp(_log_ndtr_diff(alpha, beta))
    start = special.ndtr(alpha)
    flat = _flat(alpha, beta)

    def cdf_pdf(x):
        inside = np.clip(x[:, None], low, high)
        standard = (inside - centre) / spread
        with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
            mass = (special.ndtr(standard) - start) / z
            density = np.exp(-0.5 * standard**2) / (np.sqrt(2 * np.pi) * spread * z)
        mass = np.where(flat, (inside - low) / (high - low), mass)
        density = np.where(flat, 1 / (high - low), density)
        return np.clip(mass, 0.0, 1.0) @ weight, np.nan_to_num(density) @ weight

    probs = np.asarray(probs, dtype=float)
    lower = np.full(len(probs), low, dtype=float)
    upper = np.full(len(probs), high, dtype=float)
    x = np.clip(guess, low, high)
    for _ in range(NEWTON_STEPS):
        cdf, pdf = cdf_pdf(x)
        if np.all(np.abs(cdf - probs) < CDF_TOLERANCE):
            return x
        below = cdf < probs
        lower, upper = np.where(below, x, lower), np.where(below, upper, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = x - (cdf - probs) / pdf
        inside = np.isfinite(step) & (step > lower) & (step < upper)
        x = np.where(inside, step, 0.5 * (lower + upper))
    raise RuntimeError(f"position quantiles did not converge: CDF {cdf} for {probs}")


def exact_marginals(obs, prior: PriorArrays, probs=(0.025, 0.25, 0.5, 0.75, 0.975)) -> list:
    """The exact posterior of every pose of a one-plate observation (chain1 or rotation).

    Parameters
    ----------
    obs : ChainObservation (one link) or RotationObservation
    prior : PriorArrays
        The prior B-IK used (e.g. ``Vague().arrays(...)``), in the model's own
        parameters (a rotation's CoR): uniform positions, a uniform angle and
        ``log sigma`` on a range with a power-law density.
    probs : sequence of float

    Returns
    -------
    list of ExactMarginals, one per pose
    """
    model = obs.model
    rotation = model.kind == "rotation"
    if not rotation and model.n_links != 1:
        raise ValueError("exact quadrature is for chain1 and the rotation only")
    if np.any(prior.family != UNIFORM) or np.any(prior.joint_precision != 0):
        raise ValueError("exact quadrature needs uniform pose priors without a joint factor")
    stats = rotation_plate_stats(obs) if rotation else chain_plate_stats(obs)
    if np.any(stats.count[:, 0] != model.n_markers):
        raise ValueError("exact quadrature needs every marker present")
    scale = marker_noise_scale(model)
    probs = np.asarray(probs, dtype=float)
    out = []
    for pose in range(obs.n_poses):
        grid = _pose_grid(stats, pose, prior, rotation)
        weight = np.exp(grid.log_weight)  # (a, s)
        angle_mass, sigma_mass = weight.sum(axis=1), weight.sum(axis=0)
        sigma = np.exp(grid.log_sigma) * scale
        keep = weight > KEEP_WEIGHT * weight.max()
        node_weight = weight[keep] / weight[keep].sum()
        angle_index = np.nonzero(keep)[0]
        quantiles = np.empty((len(probs), 4))
        mean, var = np.empty(4), np.empty(4)
        for j in range(2):
            centre = grid.centre[angle_index, j]
            spread = grid.spread[keep]
            node_mean, node_var = _truncated_moments(centre, spread, grid.low[j], grid.high[j])
            mean[j] = node_weight @ node_mean
            var[j] = node_weight @ (node_var + node_mean**2) - mean[j] ** 2
            guess = mean[j] + np.sqrt(var[j]) * special.ndtri(probs)
            quantiles[:, j] = _position_quantiles(
                node_weight, centre, spread, grid.low[j], grid.high[j], probs, guess
            )
        for j, (x, mass) in ((2, (grid.angle, angle_mass)), (3, (sigma, sigma_mass))):
            quantiles[:, j] = _grid_quantiles(x, mass, probs)
            mean[j] = mass @ x
            var[j] = mass @ x**2 - mean[j] ** 2
        out.append(ExactMarginals(tuple(probs.tolist()), quantiles, mean, np.sqrt(var)))
    return out
