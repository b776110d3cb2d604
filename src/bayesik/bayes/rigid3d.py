"""B-IK for a 3D cluster: the posterior of its rotation on SO(3) (and translation).

The rotation is parameterised about the LS estimate, ``R = R_hat exp([w]x)``
with ``|w| <= pi``, so every rotation is counted once (the ball's boundary,
a null set, twice). In these coordinates the uniform (Haar) measure on SO(3)
has the density

    p(w) = (1 - cos|w|) / (4 pi^2 |w|^2),   |w| <= pi,

(docs/so3.md derives it): the Jacobian of the exponential map, the same about
any ``R_hat`` since the measure is invariant. The likelihood reduces to
per-pose sufficient statistics (:class:`Rigid3DStats`): with centred points
``l_c, y_c``, ``H = sum y_c l_c^T`` and ``M = R_hat^T H``,

    RSS(w, t) = E + 2 tr((I - exp([w]x))^T M) + k |t_hat - t + R_hat (I - exp([w]x)) lbar|^2

where ``E`` is the LS fit's own RSS (added to a difference that is small
near the fit, rather than subtracting two large sums); about a known centre
the points are taken about it and the last term is absent.

:func:`fit_rigid3d_posterior` runs this on the engine of the planar models
(:func:`bayesik.bayes.fit.sample_posterior`): standardised on the LS fit's
Laplace covariance in the tangent space, the default IMH sampler with its
diagnostics and fallback, or NUTS. No truth reaches it: it takes an
observation.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesik.bayes.posterior import Posterior
from bayesik.bayes.priors import UNIFORM, PriorArrays
from bayesik.bayes.standardise import prior_standardisation, standardise
from bayesik.kinematics import so3
from bayesik.ls import rigid3d as ls_rigid3d
from bayesik.ls.result import LSResult
from bayesik.observation import Rigid3DObservation

LOG_HAAR_CONSTANT = -np.log(4 * np.pi**2)

PRIOR_NAMES = ("vague", "serrien")
"""The priors of :func:`fit_rigid3d_posterior`. Both are Haar on the rotation and
uniform +-``T_HALF_WIDTH_M`` about LS on the translation. ``vague``: sigma
log-uniform over ``SIGMA_FACTOR`` times sigma-hat. ``serrien``: Serrien et
al.'s Gamma(1/3, 1/3) on the precision, in their units (mm^-2, rate 1/3 mm^2):
``p(log sigma) ~ sigma^(-2/3) exp(-RATE / sigma^2)`` with ``RATE`` = 1/3 mm^2,
cut at ``SERRIEN_SIGMA_FACTOR`` times sigma-hat (the likelihood leaves no mass
beyond). Their rotation priors differed by parameterisation (uniform angle and
axis, uniform Euler angles, a vague quaternion); only the last was uniform on
SO(3). Here the rotation is Haar under both."""

SERRIEN_SHAPE = 1.0 / 3.0
SERRIEN_RATE_M2 = 1e-6 / 3.0
SERRIEN_SIGMA_FACTOR = (1e-2, 1e2)

T_HALF_WIDTH_M = 0.1
SIGMA_FACTOR = (0.1, 10.0)
GIMBAL_WARNING_RAD = np.radians(10.0)
"""Cardan intervals warn when a draw's middle angle is this near gimbal lock."""


class Rigid3DStats(NamedTuple):
    """One pose's sufficient statistics (pose axis first in a batch).

    ``e``: the LS fit's RSS (m^2); ``m`` (3, 3): ``R_hat^T H``; ``r_hat`` (3, 3);
    ``lbar`` (3,): the centroid of the local points present (m); ``t_hat`` (3,):
    the LS translation (0 about a known centre); ``k``: markers present;
    ``n_coords``: ``3 k``; ``noise_rate``: the ``b`` of a noise prior term
    ``-b / sigma^2`` (m^2; 0 for none: the Gamma prior's rate).
    """

    e: np.ndarray
    m: np.ndarray
    r_hat: np.ndarray
    lbar: np.ndarray
    t_hat: np.ndarray
    k: np.ndarray
    n_coords: np.ndarray
    noise_rate: np.ndarray


def sufficient_statistics(obs: Rigid3DObservation, fit, noise_rate: float = 0.0) -> Rigid3DStats:
    """The :class:`Rigid3DStats` of every pose about its LS fit ``fit``
    (a :class:`~bayesik.ls.rigid3d.RigidPose3DResult`)."""
    about = obs.model.about_m
    observed = obs.markers_m
    weight = np.all(np.isfinite(observed), axis=-1).astype(float)
    y = np.where(weight[..., None] > 0, observed, 0.0)
    local = obs.local_m
    k = weight.sum(axis=-1)
    if about is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            lbar = np.einsum("nk,nkd->nd", weight, local) / k[:, None]
            ybar = np.einsum("nk,nkd->nd", weight, y) / k[:, None]
        lc, yc = local - lbar[:, None], y - ybar[:, None]
    else:
        lbar = np.zeros((obs.n_poses, 3))
        lc, yc = local - about, y - about
    h = np.einsum("nk,nki,nkj->nij", weight, yc, lc)
    r_hat = np.where(np.isfinite(fit.rotation), fit.rotation, np.eye(3))
    m = np.einsum("nji,njk->nik", r_hat, h)
    e = np.where(np.isfinite(fit.rss), fit.rss, 0.0)
    t_hat = np.zeros((obs.n_poses, 3)) if about is not None else np.nan_to_num(fit.translation)
    rate = np.full(obs.n_poses, float(noise_rate))
    return Rigid3DStats(e, m, r_hat, np.nan_to_num(lbar), t_hat, k, 3 * k, rate)


def rigid3d_rss(u, stats: Rigid3DStats):
    """RSS of ``u = (w, t)`` or ``(w,)`` (p, ...) from one pose's statistics (m^2), JAX.

    Components come first, further axes are batch axes.
    """
    w = jnp.moveaxis(u[:3], 0, -1)  # (..., 3)
    gap = jnp.eye(3) - so3.exp(w, xp=jnp)  # I - exp([w]x), no cancellation
    total = stats.e + 2.0 * jnp.einsum("...ij,ij->...", gap, stats.m)
    if u.shape[0] == 6:
        t = jnp.moveaxis(u[3:6], 0, -1)
        offset = stats.t_hat - t + jnp.einsum("ij,...jk,k->...i", stats.r_hat, gap, stats.lbar)
        total = total + stats.k * jnp.sum(offset**2, axis=-1)
    return total


def haar_log_density(w, xp=jnp):
    """``log p(w)`` of the Haar measure in exponential coordinates, components first
    (3, ...): ``log((1 - cos|w|) / (4 pi^2 |w|^2))`` inside the ball ``|w| <= pi``,
    ``-inf`` outside; smooth at 0 (where it is ``log(1 / (8 pi^2))``)."""
    angle_squared = xp.sum(w * w, axis=0)
    _, b = so3.rodrigues_coefficients(angle_squared, xp)
    inside = angle_squared <= np.pi**2
    return xp.where(inside, xp.log(xp.where(inside, b, 1.0)) + LOG_HAAR_CONSTANT, -xp.inf)


def prior_rows(prior: str, fit_q: np.ndarray, sigma_hat: np.ndarray) -> PriorArrays:
    """The rows of a prior of :data:`PRIOR_NAMES`: the rotation's box ``[-pi, pi]^3``
    (the Haar term and the ball are added in the program), ``t`` uniform about
    LS, sigma's bounds and slope (the Gamma's rate term is in the statistics'
    ``noise_rate``)."""
    n, p = fit_q.shape
    half = np.where(np.arange(p) < 3, np.pi, T_HALF_WIDTH_M)
    centre = np.where(np.arange(p) < 3, 0.0, fit_q)
    factor = SIGMA_FACTOR if prior == "vague" else SERRIEN_SIGMA_FACTOR
    low, high = np.log(factor[0] * sigma_hat), np.log(factor[1] * sigma_hat)
    # p(log sigma) of a Gamma(a, b) precision: sigma^(-2a) exp(-b / sigma^2)
    slope = np.zeros(n) if prior == "vague" else np.full(n, -2 * SERRIEN_SHAPE)
    return PriorArrays(
        np.full((n, p), UNIFORM, dtype=np.int32),
        centre - half,
        centre + half,
        np.zeros((n, p)),
        low,
        high,
        slope,
        np.zeros((n, p)),
        np.zeros((n, p, p)),
    )


def _laplace(obs: Rigid3DObservation, fit) -> LSResult:
    """The LS fit in the sampler's parameters: ``w = 0`` about ``R_hat``, then ``t``."""
    p = obs.model.n_params
    q = np.zeros((obs.n_poses, p))
    if p == 6:
        q[:, 3:] = fit.translation
    return LSResult(
        "nlls", q, obs.model.param_names, fit.rss, fit.sigma_hat_m, fit.cov,
        fit.converged, fit.n_iter, fit.duration_s,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class Rigid3DPosterior:
    """The posterior of a batch of 3D cluster poses.

    ``posterior``: the draws of ``(w, t)`` and sigma with their diagnostics
    (a :class:`~bayesik.bayes.posterior.Posterior`), ``w`` about each pose's LS
    rotation ``r_hat`` (n, 3, 3); ``fit``: that LS fit.
    """

    posterior: Posterior
    r_hat: np.ndarray
    fit: object

    def rotation_draws(self) -> np.ndarray:
        """Every draw as a rotation matrix, shape (n, chains, draws, 3, 3) (computed
        once, kept read-only: the summaries below all start from it)."""
        if "_rotations" not in self.__dict__:
            w = self.posterior.draws[..., :3]  # (n, chains, draws, 3)
            rotations = np.einsum("nij,ncdjk->ncdik", self.r_hat, so3.exp(w))
            rotations.setflags(write=False)
            self.__dict__["_rotations"] = rotations  # a cache; the fields stay frozen
        return self.__dict__["_rotations"]

    def mean_rotation(self) -> np.ndarray:
        """The projected arithmetic mean of the draws (n, 3, 3): the rotation
        nearest, in the Frobenius norm, to the mean of the draws' matrices (the
        SVD projection, with the reflection fix). Near the Karcher mean for a
        concentrated posterior, and unlike a mean of quaternions it has no sign
        to choose."""
        return so3.nearest_rotation(self.rotation_draws().mean(axis=(1, 2)))

    def distances_from_mean(self) -> np.ndarray:
        """Each draw's angular distance (rad) from :meth:`mean_rotation`, (n, chains, draws)."""
        mean = self.mean_rotation()
        return so3.angular_distance(self.rotation_draws(), mean[:, None, None])

    def cone_radius(self, level: float = 0.95) -> np.ndarray:
        """The credible cone: the angle (rad) about the mean rotation within which
        ``level`` of the draws lie, (n,)."""
        return np.quantile(self.distances_from_mean(), level, axis=(1, 2))

    def angle_interval(self, level: float = 0.95) -> np.ndarray:
        """The rotation angle (rad, of ``R`` itself) at the interval's ends, (n, 2)."""
        angles = so3.angle(self.rotation_draws())
        tail = 0.5 * (1 - level)
        return np.quantile(angles, [tail, 1 - tail], axis=(1, 2)).T

    def axis_interval(self, level: float = 0.95):
        """The rotation axis of the mean rotation (n, 3) and the credible cone of the
        axis (rad, (n,)): the angle from it within which ``level`` of the draws'
        axes lie. The axis of a rotation by ``theta`` is defined up to ``theta =
        pi`` (where ``u`` and ``-u`` meet) and spreads as ``1 / theta`` at small
        angles (the cone is wide there: the axis is not determined)."""
        mean = so3.log(self.mean_rotation())
        axis = mean / np.linalg.norm(mean, axis=-1, keepdims=True)
        vectors = so3.log(self.rotation_draws())
        axes = vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)
        cosine = np.clip(np.einsum("ncdi,ni->ncd", axes, axis), -1.0, 1.0)
        return axis, np.quantile(np.arccos(cosine), level, axis=(1, 2))

    def euler_intervals(self, sequence: str, level: float = 0.95):
        """Cardan/Euler angles of the mean rotation and their intervals (rad).

        Each draw's angles are taken on the branch nearest the mean's (no jump
        at +-pi). Returns ``(mean_angles (n, 3), low (n, 3), high (n, 3))``;
        warns (``RuntimeWarning``) for the poses where some draw lies within
        :data:`GIMBAL_WARNING_RAD` of gimbal lock, where the outer angles are
        ill-defined and their intervals wide.
        """
        mean = so3.euler_from_matrix(self.mean_rotation(), sequence)
        draws = so3.euler_from_matrix(self.rotation_draws(), sequence)
        offset = draws - mean[:, None, None]
        unwrapped = mean[:, None, None] + (offset + np.pi) % (2 * np.pi) - np.pi
        tail = 0.5 * (1 - level)
        low, high = np.quantile(unwrapped, [tail, 1 - tail], axis=(1, 2))
        margin = so3.lock_margin(draws[..., 1], sequence).min(axis=(1, 2))
        near = np.flatnonzero(margin < GIMBAL_WARNING_RAD)
        if len(near):
            warnings.warn(
                f"{len(near)} pose(s) (first: {near[:5].tolist()}) have draws within "
                f"{np.degrees(GIMBAL_WARNING_RAD):g} deg of gimbal lock of {sequence}: "
                "their outer angles are ill-defined there",
                RuntimeWarning,
                stacklevel=2,
            )
        return mean, low, high


def fit_rigid3d_posterior(
    obs: Rigid3DObservation,
    *,
    prior: str = "vague",
    sampler: str = "default",
    seed: int = 0,
    pose_ids=None,
    n_chains: int = 4,
    chunk_size: int = 1024,
    fallback: bool = True,
    progress: bool = False,
    use_likelihood: bool = True,
) -> Rigid3DPosterior:
    """B-IK for a 3D cluster: the posterior of every pose of ``obs``.

    The arguments are those of :func:`bayesik.bayes.fit_posterior`; ``prior``
    one of :data:`PRIOR_NAMES`. The LS fit is
    :func:`~bayesik.ls.rigid3d.gauss_newton_fit` (about the model's centre,
    if it has one).
    """
    from bayesik.bayes import fit as engine

    if prior not in PRIOR_NAMES:
        raise ValueError(f"unknown prior {prior!r} for a 3D cluster; choose one of {PRIOR_NAMES}")
    fit = ls_rigid3d.gauss_newton_fit(obs.local_m, obs.markers_m, about=obs.model.about_m)
    laplace = _laplace(obs, fit)
    sigma_hat = np.where(np.isfinite(fit.sigma_hat_m), fit.sigma_hat_m, 1e-3)
    rows = prior_rows(prior, laplace.q, sigma_hat)
    rate = SERRIEN_RATE_M2 if prior == "serrien" else 0.0
    stats = sufficient_statistics(obs, fit, noise_rate=rate)
    p = obs.model.n_params
    # a Gamma precision's rate b enters sigma's marginal as RSS does, sigma^-dof
    # exp(-(RSS / 2 + b) / sigma^2): standardise on RSS + 2 b
    centred = dataclasses.replace(laplace, rss=laplace.rss + 2 * rate)
    standard = (
        standardise(centred, rows, stats.n_coords, np.zeros(p, dtype=bool))
        if use_likelihood
        else prior_standardisation(rows)
    )
    options = engine.SamplingOptions(
        sampler, seed, pose_ids, n_chains, chunk_size, fallback, progress, use_likelihood
    )
    spec_fields = {"kind": "rigid3d", "lengths_m": (), "cor_params": False}
    names, mask = obs.model.param_names, obs.model.angle_mask
    posterior = engine.sample_posterior(
        spec_fields, stats, rows, standard, names, mask, prior, options
    )
    return Rigid3DPosterior(posterior, stats.r_hat, fit)
