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

A :class:`Rigid3DCustom` prior replaces any part of the vague one: the lab
translation's components by Normal, Student-t or uniform families, sigma's
range, and Haar on the rotation by an isotropic matrix-Fisher law about a
mean ``R0``, density w.r.t. Haar ``∝ exp(kappa tr(R0^T R))``. In the sampler's
coordinates its log is linear in ``exp([w]x)``, like the RSS,

    kappa tr(R0^T R_hat exp([w]x)) = const - sum_ij (I - exp([w]x))_ij F_ij,
    F = kappa (R0^T R_hat)^T,

so it costs nine products per draw, ``F`` a per-pose statistic
(:attr:`Rigid3DStats.fisher`, zero under the other priors: one compiled
program serves every prior). The sampler's coordinates then take in the
prior's Gaussian parts and where they put sigma (:func:`_standardise_with_prior`);
sampling a matrix-Fisher prior alone, ``w`` is taken about its mean
(:func:`recentred`).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesik.bayes.posterior import Posterior
from bayesik.bayes.priors import NORMAL, STUDENT_T, UNIFORM, Normal, PriorArrays, StudentT, Uniform
from bayesik.bayes.quantiles import draw_quantile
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
SO(3). Here the rotation is Haar under both. A :class:`Rigid3DCustom` gives any
other (its name: ``custom``)."""

SERRIEN_SHAPE = 1.0 / 3.0
SERRIEN_RATE_M2 = 1e-6 / 3.0
SERRIEN_SIGMA_FACTOR = (1e-2, 1e2)

T_HALF_WIDTH_M = 0.1
SIGMA_FACTOR = (0.1, 10.0)
TRANSLATION_NAMES = ("tx", "ty", "tz")
"""The translation's components a :class:`Rigid3DCustom` prior may name."""
ROTATION_TOLERANCE = 1e-6
"""A matrix-Fisher mean is a rotation when it is this near (max entry) its nearest rotation."""
BALL_MARGIN_SD = 4.0
"""A rotation prior's Gaussian (mean ``w0``, sd) shapes the sampler's coordinates only
where ``|w0| + BALL_MARGIN_SD sd < pi``: nearer the ball's boundary its mass wraps
to the antipodal side, which a proposal about ``w0`` would miss."""
STANDARDISE_PASSES = 5
"""Passes of :func:`_standardise_with_prior` under a prior with Gaussian parts: the
first on the LS fit's RSS, each further one on the misfit the last one's mean
adds (its sigma settles by the fourth or fifth in the cases measured)."""
GIMBAL_WARNING_RAD = so3.GIMBAL_MARGIN_RAD
"""Cardan intervals warn when a draw's middle angle is this near gimbal lock."""


def _family_values(spec) -> tuple:
    """``(family, a, b, c)`` of a :class:`~bayesik.bayes.priors.PriorArrays` row for
    one parameter's Normal, StudentT or Uniform."""
    if isinstance(spec, Normal):
        return NORMAL, spec.mu, spec.sd, 0.0
    if isinstance(spec, StudentT):
        return STUDENT_T, spec.mu, spec.scale, spec.dof
    return UNIFORM, spec.low, spec.high, 0.0


@dataclass(frozen=True, eq=False)
class Rigid3DCustom:
    """A 3D cluster's prior given by the user: any part of the vague one replaced.

    Parameters
    ----------
    translation : dict of str to Normal, StudentT or Uniform
        Priors on the lab translation's components ``tx``, ``ty``, ``tz`` (m,
        absolute lab coordinates, not about the LS estimate); components not
        named keep the vague box, uniform +-``T_HALF_WIDTH_M`` about LS. Only
        for a free cluster (a model with ``about_m`` has no translation).
    sigma_range_m : (float, float), optional
        sigma log-uniform over this range (m); default ``SIGMA_FACTOR`` times
        sigma-hat.
    rotation_mean : ndarray, shape (3, 3), optional
        The mean ``R0`` of an isotropic matrix-Fisher prior on the rotation,
        density w.r.t. Haar ``∝ exp(kappa tr(R0^T R))``; with ``rotation_sd_rad``
        (both or neither; neither: Haar).
    rotation_sd_rad : float, optional
        Its spread: ``kappa = 1 / (2 sd^2)``, so that near ``R0`` (``tr(R0^T R)
        ≈ 3 - theta^2``) each component of ``log(R0^T R)`` has sd ``≈ sd`` (rad).

    Examples
    --------
    >>> from bayesik.bayes.priors import Normal
    >>> prior = Rigid3DCustom(
    ...     translation={"tz": Normal(0.95, 0.002)},
    ...     rotation_mean=np.eye(3),
    ...     rotation_sd_rad=np.radians(5.0),
    ... )
    >>> round(prior.kappa, 1)
    65.7
    """

    translation: dict = field(default_factory=dict)
    sigma_range_m: tuple[float, float] | None = None
    rotation_mean: np.ndarray | None = None
    rotation_sd_rad: float | None = None
    name: str = field(default="custom", init=False)

    def __post_init__(self):
        translation = dict(self.translation)
        given = (translation, self.sigma_range_m, self.rotation_mean, self.rotation_sd_rad)
        if not translation and all(entry is None for entry in given[1:]):
            raise ValueError(
                "a custom prior needs at least one entry (translation, sigma_range_m or a "
                "rotation mean and sd); with none it would be the vague prior under another name"
            )
        unknown = sorted(set(translation) - set(TRANSLATION_NAMES))
        if unknown:
            raise ValueError(
                f"custom prior names unknown translation components {unknown}; "
                f"they are {', '.join(TRANSLATION_NAMES)}"
            )
        for name, spec in translation.items():
            if not isinstance(spec, Normal | StudentT | Uniform):
                raise TypeError(f"prior for {name} must be Normal, StudentT or Uniform")
            if isinstance(spec, Uniform) and not spec.low < spec.high:
                raise ValueError(f"uniform prior on {name} needs low < high")
            if isinstance(spec, Normal | StudentT) and not _family_values(spec)[2] > 0:
                raise ValueError(f"the prior on {name} needs a scale > 0")
        object.__setattr__(self, "translation", translation)
        if self.sigma_range_m is not None:
            low, high = self.sigma_range_m
            if not 0 < low < high:
                raise ValueError(f"sigma_range_m needs 0 < low < high, got {self.sigma_range_m}")
        if (self.rotation_mean is None) != (self.rotation_sd_rad is None):
            raise ValueError("a rotation prior needs both rotation_mean and rotation_sd_rad")
        if self.rotation_mean is not None:
            mean = np.array(self.rotation_mean, dtype=float)
            if mean.shape != (3, 3) or not np.all(np.isfinite(mean)):
                raise ValueError(f"rotation_mean must be a finite (3, 3) matrix, got {mean.shape}")
            # the nearest rotation of a reflection, or of a non-orthogonal matrix, is far from it
            if np.max(np.abs(mean - so3.nearest_rotation(mean))) > ROTATION_TOLERANCE:
                tolerance = ROTATION_TOLERANCE
                raise ValueError(
                    f"rotation_mean must be a rotation (orthogonal to {tolerance:g}, det +1)"
                )
            if not self.rotation_sd_rad > 0:
                raise ValueError(f"rotation_sd_rad must be > 0, got {self.rotation_sd_rad}")
            mean.setflags(write=False)
            object.__setattr__(self, "rotation_mean", mean)
            object.__setattr__(self, "rotation_sd_rad", float(self.rotation_sd_rad))

    @property
    def kappa(self) -> float | None:
        """The matrix-Fisher concentration ``1 / (2 sd^2)``; None under Haar."""
        if self.rotation_sd_rad is None:
            return None
        return 0.5 / self.rotation_sd_rad**2


class Rigid3DStats(NamedTuple):
    """One pose's sufficient statistics (pose axis first in a batch).

    ``e``: the RSS at ``r_hat`` with its best translation (m^2: the LS fit's own,
    unless :func:`recentred`); ``m`` (3, 3): ``R_hat^T H``; ``r_hat`` (3, 3): the
    centre of ``w``; ``lbar`` (3,): the centroid of the local points present (m);
    ``t_hat`` (3,): the translation best given ``r_hat`` (the LS translation; 0
    about a known centre); ``k``: markers present;
    ``n_coords``: ``3 k``; ``noise_rate``: the ``b`` of a noise prior term
    ``-b / sigma^2`` (m^2; 0 for none: the Gamma prior's rate); ``fisher``
    (3, 3): ``F = kappa (R0^T R_hat)^T`` of a matrix-Fisher rotation prior, the
    log prior's term ``-sum_ij (I - exp([w]x))_ij F_ij`` (0 for Haar).
    """

    e: np.ndarray
    m: np.ndarray
    r_hat: np.ndarray
    lbar: np.ndarray
    t_hat: np.ndarray
    k: np.ndarray
    n_coords: np.ndarray
    noise_rate: np.ndarray
    fisher: np.ndarray


def sufficient_statistics(
    obs: Rigid3DObservation, fit, noise_rate: float = 0.0, prior=None
) -> Rigid3DStats:
    """The :class:`Rigid3DStats` of every pose about its LS fit ``fit``
    (a :class:`~bayesik.ls.rigid3d.RigidPose3DResult`); ``prior``, a
    :class:`Rigid3DCustom` with a rotation mean, gives ``fisher``."""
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
    fisher = np.zeros((obs.n_poses, 3, 3))
    if prior is not None and prior.rotation_mean is not None:
        # kappa tr(R0^T R_hat E) = sum_ij E_ij F_ij with F = kappa (R0^T R_hat)^T
        fisher = prior.kappa * np.einsum("ji,njk->nki", prior.rotation_mean, r_hat)
    return Rigid3DStats(e, m, r_hat, np.nan_to_num(lbar), t_hat, k, 3 * k, rate, fisher)


def recentred(stats: Rigid3DStats, centre: np.ndarray) -> Rigid3DStats:
    """The same statistics about another rotation ``centre`` (3, 3), for every pose:
    ``w`` then parameterises ``R = centre exp([w]x)``.

    With ``A = R_hat^T centre``: ``M`` and ``F`` become ``A^T M`` and ``A^T F``,
    ``E`` the centred RSS at ``centre``, ``E + 2 tr((I - A)^T M)``, and ``t_hat``
    the translation best given it, ``ybar - centre lbar``; every RSS and log
    prior is unchanged (tested). ``E`` is no longer a small difference: this
    is for sampling the prior alone, where the RSS is not used.
    """
    a = np.einsum("nji,jk->nik", stats.r_hat, centre)
    e = stats.e + 2 * np.einsum("nij,nij->n", np.eye(3) - a, stats.m)
    t_hat = stats.t_hat + np.einsum("nij,nj->ni", stats.r_hat - centre, stats.lbar)
    return stats._replace(
        e=e,
        m=np.einsum("nji,njk->nik", a, stats.m),
        r_hat=np.broadcast_to(centre, stats.r_hat.shape).copy(),
        t_hat=t_hat,
        fisher=np.einsum("nji,njk->nik", a, stats.fisher),
    )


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


def fisher_log_density(w, fisher, xp=jnp):
    """``log`` of a matrix-Fisher rotation prior's density w.r.t. Haar in exponential
    coordinates about ``R_hat``, up to a constant: ``-sum_ij (I - exp([w]x))_ij F_ij``
    (``F`` = :attr:`Rigid3DStats.fisher`, (3, 3)), for ``w`` components first
    (3, ...). 0 at ``w = 0``, and exactly 0 everywhere when ``F = 0`` (Haar)."""
    gap = xp.eye(3) - so3.exp(xp.moveaxis(w, 0, -1), xp=xp)  # I - exp([w]x), no cancellation
    return -xp.einsum("...ij,ij->...", gap, fisher)


def prior_rows(prior, fit_q: np.ndarray, sigma_hat: np.ndarray) -> PriorArrays:
    """The rows of a prior (a name of :data:`PRIOR_NAMES` or a :class:`Rigid3DCustom`):
    the rotation's box ``[-pi, pi]^3`` (the Haar term, the ball and a matrix-Fisher
    factor are added in the program), ``t`` uniform about LS unless a custom
    prior names its components, sigma's bounds and slope (the Gamma's rate
    term is in the statistics' ``noise_rate``)."""
    n, p = fit_q.shape
    half = np.where(np.arange(p) < 3, np.pi, T_HALF_WIDTH_M)
    centre = np.where(np.arange(p) < 3, 0.0, fit_q)
    family = np.full((n, p), UNIFORM, dtype=np.int32)
    a, b, c = centre - half, centre + half, np.zeros((n, p))
    factor = SERRIEN_SIGMA_FACTOR if prior == "serrien" else SIGMA_FACTOR
    low, high = np.log(factor[0] * sigma_hat), np.log(factor[1] * sigma_hat)
    # p(log sigma) of a Gamma(a, b) precision: sigma^(-2a) exp(-b / sigma^2)
    slope = np.full(n, -2 * SERRIEN_SHAPE) if prior == "serrien" else np.zeros(n)
    if isinstance(prior, Rigid3DCustom):
        for name, spec in prior.translation.items():
            j = 3 + TRANSLATION_NAMES.index(name)
            family[:, j], a[:, j], b[:, j], c[:, j] = _family_values(spec)
        if prior.sigma_range_m is not None:
            low, high = (np.full(n, np.log(bound)) for bound in prior.sigma_range_m)
    return PriorArrays(family, a, b, c, low, high, slope, np.zeros((n, p)), np.zeros((n, p, p)))


def rotation_prior_gaussian(prior: Rigid3DCustom, r_hat: np.ndarray):
    """The Gaussian of a matrix-Fisher prior in ``w`` about each ``R_hat`` (n, 3, 3).

    Returns ``(mean, sd, inside)``: ``w0 = log(R_hat^T R0)`` (n, 3), the prior's
    mode; its sd (rad): ``tr(R0^T R) = 1 + 2 cos theta`` has curvature ``2
    kappa = 1 / sd^2`` in the tangent space at ``R0``, the same in ``w`` to
    first order in ``|w0|`` (the Haar factor's own, 1/6, left out); and
    ``inside`` (n,), where ``|w0| + BALL_MARGIN_SD sd < pi`` so the mass does
    not wrap across the ball's boundary.
    """
    mean = so3.log(np.einsum("nji,jk->nik", r_hat, prior.rotation_mean))
    inside = np.linalg.norm(mean, axis=-1) + BALL_MARGIN_SD * prior.rotation_sd_rad < np.pi
    return mean, prior.rotation_sd_rad, inside


@dataclass(frozen=True, eq=False)
class Rigid3DPosterior:
    """The posterior of a batch of 3D cluster poses.

    ``posterior``: the draws of ``(w, t)`` and sigma with their diagnostics
    (a :class:`~bayesik.bayes.posterior.Posterior`), ``w`` about each pose's
    ``r_hat`` (n, 3, 3): its LS rotation (sampling a matrix-Fisher prior alone,
    the prior's mean); ``fit``: the LS fit.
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
        return draw_quantile(self.distances_from_mean(), level, axis=(1, 2))

    def angle_interval(self, level: float = 0.95) -> np.ndarray:
        """The rotation angle (rad, of ``R`` itself) at the interval's ends, (n, 2)."""
        angles = so3.angle(self.rotation_draws())
        tail = 0.5 * (1 - level)
        return draw_quantile(angles, [tail, 1 - tail], axis=(1, 2)).T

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
        return axis, draw_quantile(np.arccos(cosine), level, axis=(1, 2))

    def euler_draws(self, sequence: str):
        """The mean rotation's angles in ``sequence`` (n, 3), every draw's on the branch
        nearest them (n, chains, draws, 3) (rad), and each pose's smallest distance
        of a draw from gimbal lock (rad, (n,); see :func:`~bayesik.kinematics.so3.lock_margin`)."""
        mean = so3.euler_from_matrix(self.mean_rotation(), sequence)
        draws = so3.euler_from_matrix(self.rotation_draws(), sequence)
        margin = so3.lock_margin(draws[..., 1], sequence).min(axis=(1, 2))
        offset = draws - mean[:, None, None]
        return mean, mean[:, None, None] + (offset + np.pi) % (2 * np.pi) - np.pi, margin

    def euler_intervals(self, sequence: str, level: float = 0.95):
        """Cardan/Euler angles of the mean rotation and their intervals (rad).

        Each draw's angles are taken on the branch nearest the mean's (no jump
        at +-pi). Returns ``(mean_angles (n, 3), low (n, 3), high (n, 3))``;
        warns (``RuntimeWarning``) for the poses where some draw lies within
        :data:`GIMBAL_WARNING_RAD` of gimbal lock, where the outer angles are
        ill-defined and their intervals wide.
        """
        mean, unwrapped, margin = self.euler_draws(sequence)
        tail = 0.5 * (1 - level)
        low, high = draw_quantile(unwrapped, [tail, 1 - tail], axis=(1, 2))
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
    prior: str | Rigid3DCustom = "vague",
    sampler: str = "default",
    seed: int = 0,
    pose_ids=None,
    n_chains: int = 4,
    chunk_size: int = 1024,
    fallback: bool = True,
    progress: bool = False,
    use_likelihood: bool = True,
    fit=None,
) -> Rigid3DPosterior:
    """B-IK for a 3D cluster: the posterior of every pose of ``obs``.

    The arguments are those of :func:`bayesik.bayes.fit_posterior`; ``prior``
    one of :data:`PRIOR_NAMES` or a :class:`Rigid3DCustom`. The LS fit is
    :func:`~bayesik.ls.rigid3d.gauss_newton_fit` (about the model's centre,
    if it has one), or ``fit``, that fit of ``obs`` already made.

    The sampler is standardised on the LS fit's Laplace covariance combined
    with the prior's Gaussian parts (a custom prior's Normal and Student-t
    translation families, and a matrix-Fisher rotation prior's Gaussian in
    ``w``, :func:`rotation_prior_gaussian`), with sigma's marginal where they
    put the pose (:func:`_standardise_with_prior`). Sampling the prior alone,
    on the prior's own spread; a matrix-Fisher prior's ``w`` then about its
    mean (:func:`recentred`; ``Rigid3DPosterior.r_hat`` says so).

    Examples
    --------
    >>> from scipy.spatial.transform import Rotation
    >>> from bayesik.models import Rigid3DModel
    >>> rng = np.random.default_rng(0)
    >>> local = rng.uniform(-0.1, 0.1, (4, 3))
    >>> rotation = Rotation.from_euler("ZXY", [0.3, 0.1, -0.2]).as_matrix()
    >>> markers = local @ rotation.T + 0.001 * rng.standard_normal((2, 4, 3))
    >>> obs = Rigid3DObservation(Rigid3DModel(4, about_m=np.zeros(3)), local, markers)
    >>> prior = Rigid3DCustom(rotation_mean=rotation, rotation_sd_rad=np.radians(2.0))
    >>> posterior = fit_rigid3d_posterior(obs, prior=prior)
    >>> posterior.posterior.prior, posterior.mean_rotation().shape
    ('custom', (2, 3, 3))
    """
    from bayesik.bayes import fit as engine

    custom = isinstance(prior, Rigid3DCustom)
    if not custom and prior not in PRIOR_NAMES:
        raise ValueError(
            f"unknown prior {prior!r} for a 3D cluster; choose one of {PRIOR_NAMES} "
            "or a Rigid3DCustom"
        )
    if custom and prior.translation and obs.model.about_m is not None:
        raise ValueError(
            "a cluster rotating about a known centre has no translation: "
            f"drop the custom prior's {sorted(prior.translation)}"
        )
    if fit is None:
        fit = ls_rigid3d.gauss_newton_fit(obs.local_m, obs.markers_m, about=obs.model.about_m)
    laplace = fit.in_tangent(obs.model.param_names)
    sigma_hat = np.where(np.isfinite(fit.sigma_hat_m), fit.sigma_hat_m, 1e-3)
    rows = prior_rows(prior, laplace.q, sigma_hat)
    rate = SERRIEN_RATE_M2 if prior == "serrien" else 0.0
    stats = sufficient_statistics(obs, fit, noise_rate=rate, prior=prior if custom else None)
    rotation_prior = custom and prior.rotation_mean is not None
    if use_likelihood:
        # a Gamma precision's rate b enters sigma's marginal as RSS does, sigma^-dof
        # exp(-(RSS / 2 + b) / sigma^2): standardise on RSS + 2 b
        centred = dataclasses.replace(laplace, rss=laplace.rss + 2 * rate)
        gaussian_rows = rows
        if rotation_prior:
            gaussian = rotation_prior_gaussian(prior, stats.r_hat)
            gaussian_rows = _with_rotation_factor(rows, *gaussian)
        standard = _standardise_with_prior(centred, gaussian_rows, stats.n_coords)
    else:
        standard = prior_standardisation(rows)
        if rotation_prior:
            # w about the prior's mean, where its mode is w = 0 for every pose (about
            # R_hat, far from R0, its mass could wrap across the ball)
            stats = recentred(stats, prior.rotation_mean)
            standard = _with_rotation_spread(standard, prior.rotation_sd_rad)
    options = engine.SamplingOptions(
        sampler, seed, pose_ids, n_chains, chunk_size, fallback, progress, use_likelihood
    )
    spec_fields = {"kind": "rigid3d", "lengths_m": (), "cor_params": False}
    names, mask = obs.model.param_names, obs.model.angle_mask
    name = prior.name if custom else prior
    posterior = engine.sample_posterior(
        spec_fields, stats, rows, standard, names, mask, name, options
    )
    return Rigid3DPosterior(posterior, stats.r_hat, fit)


def _standardise_with_prior(laplace: LSResult, rows: PriorArrays, n_coords: np.ndarray):
    """:func:`~bayesik.bayes.standardise.standardise` on the LS Laplace fit and the
    Gaussian parts of ``rows``, with sigma's marginal taken where that prior puts
    the pose.

    ``standardise`` gives log sigma the marginal of a flat pose prior,
    ``sigma^-(n - p) exp(-RSS_LS / 2 sigma^2)``. An informative Gaussian prior
    changes both factors: the pose it pulls the mean to (by ``delta``) fits the
    markers worse, by ``delta^T J^T J delta`` (the Laplace fit's ``sigma_hat^2
    delta^T cov^-1 delta``), and it, not the data, sets ``p (1 - coupling)`` of
    the parameters (the Gaussian marginal over the pose is ``sigma^(p
    coupling)``, not ``sigma^p``). Each pass standardises on the RSS and the
    observed coordinates the last pass's mean and coupling give
    (:data:`STANDARDISE_PASSES` in all; the pull grows with sigma, so they move
    together). Without such a prior (the vague and Serrien priors) it is
    ``standardise`` itself. A bound is a plane of the sampler's coordinates on
    ``t``, not on ``w`` (the ball): only ``t``'s are folded across.
    """
    p = laplace.q.shape[1]
    foldable = np.arange(p) >= 3
    standard = standardise(laplace, rows, n_coords, foldable)
    gaussian = (rows.family == NORMAL) | (rows.family == STUDENT_T)
    if not (np.any(gaussian) or np.any(rows.joint_precision != 0)):
        return standard
    ok = standard.ok
    cov = np.where(ok[:, None, None], laplace.cov, np.eye(p))
    for _ in range(STANDARDISE_PASSES - 1):
        pull = standard.mu[:, :p] - laplace.q
        misfit = np.einsum("ni,ni->n", pull, np.linalg.solve(cov, pull[..., None])[..., 0])
        misfit = np.where(ok, misfit * laplace.sigma_hat_m**2, 0.0)
        moved = dataclasses.replace(laplace, rss=laplace.rss + misfit)
        informed = n_coords + p * (1 - standard.coupling)
        standard = standardise(moved, rows, informed, foldable)._replace(ok=ok)
    return standard


def _with_rotation_factor(rows: PriorArrays, mean, sd, inside) -> PriorArrays:
    """``rows`` with a rotation prior's Gaussian in ``w`` as their joint factor, for
    :func:`~bayesik.bayes.standardise.standardise` only (the program's density
    has the exact prior, from the statistics' ``fisher``): where it wraps across
    the ball (not ``inside``), none."""
    n, p = rows.a.shape
    joint_mean = np.zeros((n, p))
    joint_precision = np.zeros((n, p, p))
    joint_mean[inside, :3] = mean[inside]
    joint_precision[inside, :3, :3] = np.eye(3) / sd**2
    return rows._replace(joint_mean=joint_mean, joint_precision=joint_precision)


def _with_rotation_spread(standard, sd: float):
    """The prior's own standardisation with ``w`` (about the prior's mean) spread as a
    matrix-Fisher prior of sd ``sd`` (rad), no wider than the box's own spread."""
    chol = standard.chol.copy()
    chol[:, :3, :3] = min(sd, 2 * np.pi / np.sqrt(12)) * np.eye(3)
    return standard._replace(chol=chol)
