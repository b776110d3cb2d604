"""Priors for B-IK, as named, composable objects.

Every prior is a frozen dataclass that states exactly what it uses. Its
``arrays(angle_mask, centre, laplace, oracle_noise, oracle_pose)`` turns it
into :class:`PriorArrays`, one row per pose, given the LS result it centres on
(``centre``) and the ``ls`` fit with sigma-hat and Laplace sd (``laplace``):
an independent family for every pose parameter (uniform, normal or Student-t) and a noise prior on
``s = log sigma`` of the form ``p(s) ∝ exp(slope * s)`` on ``[low, high]``
(slope 0: sigma log-uniform; slope -2: the precision ``1 / sigma^2`` uniform).
One log-density, :func:`bayesik.bayes.prior_density.log_prior`, serves them
all. Each prior says what it takes from the truth: ``requires`` and
``accepts`` name the oracles it needs or uses when given, and
:meth:`truth_uses` says in words what it takes, given those it is passed.

========================  ====================================================
name                      uses
========================  ====================================================
``vague`` (default)       the observation's LS estimate and sigma-hat only
``paper-uniform``         the true sigma (OracleNoise), and r centred on the
                          origin, the design's true joint position, as the
                          paper's text
``ls-normal``             the LS estimate; the true sigma if given, as the
                          corrected 2021 code did
``oracle``                the true pose and sigma (OraclePose, OracleNoise):
                          the 2019 leak, explicit
``custom``                what the user writes
========================  ====================================================

Angles: the likelihood is 2 pi-periodic, so a prior "uniform on the circle" is
written as uniform on ``(centre - pi, centre + pi]`` about the LS angle, which
covers the circle once; normal and uniform families for angles are moved to
the 2 pi branch nearest the LS angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numpy as np

from bayesik.kinematics import nearest_branch, wrap_angle
from bayesik.ls.result import LSResult
from bayesik.oracle import OracleNoise, OraclePose

UNIFORM, NORMAL, STUDENT_T = 0, 1, 2

MAX_HALF_WIDTH_M = 1000.0
"""No vague box is wider than this (m) either way: a position that uncertain is not
determined by the data at all (the LS fit flags it)."""
TURN_RESOLVED_SD = 6.0
"""A rotation's turn is resolved from zero when the LS turn is at least this many
of its Laplace sd from 0; an unresolved turn leaves the CoR undetermined (it
diverges as the turn goes to 0), and the ``vague`` prior's CoR box is then
:data:`MAX_HALF_WIDTH_M`."""


class PriorArrays(NamedTuple):
    """Per-pose prior parameters.

    ``family``, ``a``, ``b``, ``c``: shape (n, p): uniform on [a, b]; normal
    (mean a, sd b); Student-t (location a, scale b, dof c). ``log_sigma_low``,
    ``log_sigma_high``, ``log_sigma_slope``: shape (n,). ``joint_mean`` (n, p)
    and ``joint_precision`` (n, p, p): an optional correlated Gaussian factor
    ``exp(-(q - mean)^T P (q - mean) / 2)`` on top of the families (P = 0: none).
    ``translation_measure`` (n,) bool or None, for a rotation's CoR: the
    positions' box carries the weight ``|det(I - R(dphi))| = 4 sin^2(dphi / 2)``,
    so the prior is flat on the translation ``(I - R) r`` (see :class:`Vague`);
    None or False: flat on the CoR.
    """

    family: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    log_sigma_low: np.ndarray
    log_sigma_high: np.ndarray
    log_sigma_slope: np.ndarray
    joint_mean: np.ndarray
    joint_precision: np.ndarray
    translation_measure: np.ndarray | None = None


@dataclass(frozen=True)
class Normal:
    """Normal prior on one parameter: mean ``mu``, sd ``sd`` (SI units)."""

    mu: float
    sd: float


@dataclass(frozen=True)
class StudentT:
    """Student-t prior on one parameter: location, scale (SI units), degrees of freedom."""

    mu: float
    scale: float
    dof: float


@dataclass(frozen=True)
class Uniform:
    """Uniform prior on one parameter over [low, high] (SI units)."""

    low: float
    high: float


def _noise_from_sigma_hat(laplace: LSResult, factor: tuple[float, float]):
    low = np.log(factor[0] * laplace.sigma_hat_m)
    high = np.log(factor[1] * laplace.sigma_hat_m)
    return low, high, np.zeros_like(low)


def _noise_from_true_precision(oracle: OracleNoise, factor: tuple[float, float]):
    # precision tau ~ U[f0 tau_true, f1 tau_true]  <=>  sigma in
    # [sigma_true / sqrt(f1), sigma_true / sqrt(f0)], p(log sigma) ∝ sigma^-2
    sigma = np.asarray(oracle.sigma_true_m, dtype=float)
    low = np.log(sigma / np.sqrt(factor[1]))
    high = np.log(sigma / np.sqrt(factor[0]))
    return low, high, np.full_like(low, -2.0)


def _arrays(
    family, a, b, c, noise, joint_mean=None, joint_precision=None, translation_measure=False
) -> PriorArrays:
    n, p = a.shape
    return PriorArrays(
        np.broadcast_to(np.asarray(family, dtype=np.int32), (n, p)).copy(),
        a,
        b,
        np.broadcast_to(c, (n, p)).astype(float),
        *noise,
        np.zeros((n, p)) if joint_mean is None else joint_mean,
        np.zeros((n, p, p)) if joint_precision is None else joint_precision,
        np.ones(n, dtype=bool) if translation_measure else None,
    )


def _on_cor(centre: LSResult) -> bool:
    """Whether ``centre`` is a rotation's fit in CoR parameters ``(rx, ry, dphi)``."""
    return tuple(centre.param_names) == ("rx", "ry", "dphi")


def _box_about(centre_q, angle_mask, half_width_m, position_centre):
    """Uniform boxes: positions ``position_centre +- half_width``, angles the circle about LS."""
    a = np.where(angle_mask, centre_q - np.pi, position_centre - half_width_m)
    b = np.where(angle_mask, centre_q + np.pi, position_centre + half_width_m)
    return a, b


def turn_resolved(laplace: LSResult) -> np.ndarray:
    """Per pose of a rotation's LS fit, whether its turn is at least
    :data:`TURN_RESOLVED_SD` Laplace sd from zero (False where the sd is NaN or
    the fit has no covariance: the vague prior's CoR box is then the widest)."""
    turn = np.abs(wrap_angle(laplace.q[:, 2]))
    sd = laplace.sd[:, 2] if laplace.sd is not None else np.full(len(turn), np.nan)
    with np.errstate(invalid="ignore"):
        return turn >= TURN_RESOLVED_SD * sd


def _need(value, what: str, prior: str):
    if value is None:
        raise ValueError(f"the {prior!r} prior needs {what}")
    return value


class _TakesFromTruth:
    """What a prior takes from the truth, stated once per class.

    ``requires``: the oracles it cannot be built without; ``accepts``: those it
    uses when given; ``built_in``: uses of the truth written into its
    definition itself (in words).
    """

    requires: ClassVar[tuple[type, ...]] = ()
    accepts: ClassVar[tuple[type, ...]] = ()
    built_in: ClassVar[tuple[str, ...]] = ()

    def truth_uses(self, oracle_noise=None, oracle_pose=None) -> tuple[str, ...]:
        """In words, everything this prior takes from the truth when passed these oracles.

        Raises
        ------
        ValueError
            An oracle it requires is missing, or one it does not take is given.
        """
        given = {OracleNoise: oracle_noise is not None, OraclePose: oracle_pose is not None}
        takes = self.requires + self.accepts
        for kind, present in given.items():
            if kind in self.requires and not present:
                raise ValueError(f"the {self.name!r} prior needs an {kind.__name__}")
            if present and kind not in takes:
                raise ValueError(f"the {self.name!r} prior takes no {kind.__name__}")
        uses = list(self.built_in)
        if given[OraclePose]:
            uses.append(POSE_FROM_TRUTH)
        if given[OracleNoise]:
            low, high = self.noise_factor
            uses.append(NOISE_FROM_TRUTH.format(low, high))
        return tuple(uses)


POSE_FROM_TRUTH = (
    "the B-IK pose prior is centred on the true pose (the 2019 leak: the authors' get_pose "
    "returned the true pose where the LS estimate was meant)"
)
NOISE_FROM_TRUTH = "the noise precision prior is uniform on [{:g}, {:g}] times the true precision"


ROTATION_MEASURES = ("translation", "cor")
"""What the ``vague`` prior is flat on for a rotation: its translation (default)
or its CoR."""


@dataclass(frozen=True)
class Vague(_TakesFromTruth):
    """The truth-blind default.

    Uses the observation's LS estimate, its Laplace sd and sigma-hat only (no
    truth): each position uniform over +-``max(half_width_m, box_sd x Laplace
    sd)`` about the LS estimate (100 mm, or 20 sd where the data leave a
    position that uncertain: a vague box must not cut a posterior it knows is
    wide); angles uniform on the circle; sigma log-uniform over
    ``sigma_factor`` (0.1, 10) times sigma-hat. The half-width is capped at
    :data:`MAX_HALF_WIDTH_M`.

    A rotation's CoR ``r`` (``rotation_measure="translation"``, the default):
    flat on the planar rigid motion ``x -> R x + (I - R) r``, that is, the angle
    and the translation ``(I - R) r`` flat (the invariant measure of the planar
    motions), restricted to the motions whose CoR is in the box above. On the
    CoR itself that is the weight ``|det(I - R)| = 4 sin^2(dphi / 2)`` on the
    box, so the turn's prior alone is not uniform but ``∝ 1 - cos dphi`` (the
    area of the translations the box allows); the data's own factor
    ``1 / (1 - cos dphi)``, from the CoR's spread given the turn, cancels it
    wherever the box holds the CoRs the data allow, so the posterior is that of
    a flat turn and translation. A box flat on
    the CoR (``rotation_measure="cor"``) is not vague about the angle:
    integrating the CoR out over it leaves a factor ``1 / (1 - cos dphi)``
    times its area, which favours small turns the more the wider the box (in
    the validate stress design, a 5 deg turn at 10 mm noise, a 1 km box flat
    on the CoR covers the turn 0.5% of the time; flat on the translation,
    93.5%). With the translation flat the posterior does not depend on the box
    once the box holds the CoRs the data allow; where the turn is not resolved
    from zero (:data:`TURN_RESOLVED_SD`) those reach any distance, and the box
    is :data:`MAX_HALF_WIDTH_M`.
    """

    half_width_m: float = 0.1
    box_sd: float = 20.0
    sigma_factor: tuple[float, float] = (0.1, 10.0)
    rotation_measure: str = "translation"
    name: str = field(default="vague", init=False)

    def __post_init__(self):
        if self.rotation_measure not in ROTATION_MEASURES:
            raise ValueError(
                f"unknown rotation_measure {self.rotation_measure!r}; "
                f"choose one of {', '.join(ROTATION_MEASURES)}"
            )

    def arrays(
        self, angle_mask, centre: LSResult, laplace: LSResult, oracle_noise=None, oracle_pose=None
    ):
        on_translation = self.rotation_measure == "translation" and _on_cor(centre)
        half_widths = self.half_widths(laplace)
        if on_translation:
            half_widths[~turn_resolved(laplace), :2] = MAX_HALF_WIDTH_M
        return _arrays(
            UNIFORM,
            *_box_about(centre.q, angle_mask, half_widths, centre.q),
            0.0,
            _noise_from_sigma_hat(laplace, self.sigma_factor),
            translation_measure=on_translation,
        )

    def half_widths(self, laplace: LSResult) -> np.ndarray:
        """Each position's half-width (n, p) (m) of a box flat on the positions:
        ``half_width_m``, or ``box_sd`` Laplace sd where wider (NaN sd:
        ``half_width_m``), at most :data:`MAX_HALF_WIDTH_M`."""
        sd = laplace.sd if laplace.sd is not None else np.full(laplace.q.shape, np.nan)
        with np.errstate(invalid="ignore"):
            wide = np.fmax(self.half_width_m, self.box_sd * sd)
        return np.minimum(wide, MAX_HALF_WIDTH_M)

    def statement(self) -> str:
        """The prior in one line, for the README and ``config.json``."""
        rotation = (
            f"a rotation flat on its translation (I - R) r and its turn over the motions "
            f"whose CoR is in that box (+-{MAX_HALF_WIDTH_M:g} m where the turn is under "
            f"{TURN_RESOLVED_SD:g} Laplace sd from zero): the CoR's box weighted by "
            "4 sin^2(dphi/2), the turn's own prior then ∝ 1 - cos dphi"
            if self.rotation_measure == "translation"
            else "a rotation's CoR as the positions"
        )
        return (
            f"positions uniform over +-max({self.half_width_m * 1e3:g} mm, {self.box_sd:g} "
            f"Laplace sd) about LS (at most {MAX_HALF_WIDTH_M:g} m); angles uniform on the "
            f"circle about LS; sigma log-uniform over [{self.sigma_factor[0]:g}, "
            f"{self.sigma_factor[1]:g}] sigma-hat; {rotation}"
        )


@dataclass(frozen=True)
class PaperUniform(_TakesFromTruth):
    """The priors as the 2019 paper's text states them.

    ``r`` uniform +-100 mm about the origin, angles uniform +-180 deg (the
    circle), noise precision uniform over [0.1, 10] times the *true* precision
    (needs an :class:`~bayesik.oracle.OracleNoise`). The origin is the
    simulation design's true joint position, so centring on it is a use of
    the truth too (``built_in``).
    """

    half_width_m: float = 0.1
    precision_factor: tuple[float, float] = (0.1, 10.0)
    name: str = field(default="paper-uniform", init=False)
    requires: ClassVar = (OracleNoise,)
    built_in: ClassVar = (
        "the B-IK position prior is centred on the origin, the design's true joint position "
        "(as the 2019 paper's text has it)",
    )

    @property
    def noise_factor(self) -> tuple[float, float]:
        return self.precision_factor

    def arrays(
        self, angle_mask, centre: LSResult, laplace: LSResult, oracle_noise=None, oracle_pose=None
    ):
        oracle_noise = _need(oracle_noise, "an OracleNoise (the true sigma)", self.name)
        a, b = _box_about(centre.q, angle_mask, self.half_width_m, 0.0)
        return _arrays(
            UNIFORM, a, b, 0.0, _noise_from_true_precision(oracle_noise, self.precision_factor)
        )


@dataclass(frozen=True)
class LSNormal(_TakesFromTruth):
    """The corrected 2021 code's priors: normal about the LS estimate.

    Chains: ``r ~ N(r_LS, 0.1 m)``, each angle ``~ N(phi_LS, pi/4)``. Rotation:
    ``r ~ N(r_Soderkvist, 1 mm)``, ``dphi ~ N(dphi_Soderkvist, pi/40)`` (pass the
    Soderkvist result as the centre); the 2021 code put the 1 mm on the
    translation ``d`` of ``x -> R x + d`` instead (``fit_posterior(...,
    rotation_parameters="translation")``). Noise: precision uniform over [0.1, 10]
    times the true precision when an OracleNoise is given (as the 2021 code);
    otherwise sigma log-uniform over [0.1, 10] sigma-hat, truth-blind.
    """

    position_sd_m: float | None = None
    angle_sd_rad: float | None = None
    factor: tuple[float, float] = (0.1, 10.0)
    name: str = field(default="ls-normal", init=False)
    accepts: ClassVar = (OracleNoise,)

    @property
    def noise_factor(self) -> tuple[float, float]:
        return self.factor

    def arrays(
        self, angle_mask, centre: LSResult, laplace: LSResult, oracle_noise=None, oracle_pose=None
    ):
        rotation = centre.param_names[-1] == "dphi"
        position_sd = self.position_sd_m or (1e-3 if rotation else 0.1)
        angle_sd = self.angle_sd_rad or (np.pi / 40 if rotation else np.pi / 4)
        sd = np.where(angle_mask, angle_sd, position_sd) * np.ones_like(centre.q)
        noise = (
            _noise_from_true_precision(oracle_noise, self.factor)
            if oracle_noise is not None
            else _noise_from_sigma_hat(laplace, self.factor)
        )
        return _arrays(NORMAL, np.array(centre.q), sd, 0.0, noise)


@dataclass(frozen=True)
class Oracle(_TakesFromTruth):
    """The 2019 leak, made explicit: a prior centred on the *true* pose.

    The pose ``~ N(q_true, Sigma_LS)``, with ``Sigma_LS`` the LS Laplace
    covariance: a prior exactly as informative as the data, centred on the
    answer, so the posterior sits about halfway between the LS estimate and
    the truth (inside the ``vague`` box). With the 2021 code's wide widths,
    0.1 m and pi/4, a correctly mixing sampler forgets the centre; the 2019
    run also started its poorly mixing Metropolis chains there. Noise:
    precision uniform over [0.1, 10] times the true precision. Needs an
    :class:`~bayesik.oracle.OraclePose` and an OracleNoise, which only code
    holding a :class:`~bayesik.truth.Truth` can build. Invalid for real data.
    """

    factor: tuple[float, float] = (0.1, 10.0)
    name: str = field(default="oracle", init=False)
    requires: ClassVar = (OraclePose, OracleNoise)

    @property
    def noise_factor(self) -> tuple[float, float]:
        return self.factor

    def arrays(
        self, angle_mask, centre: LSResult, laplace: LSResult, oracle_noise=None, oracle_pose=None
    ):
        oracle_pose = _need(oracle_pose, "an OraclePose (the true pose)", self.name)
        oracle_noise = _need(oracle_noise, "an OracleNoise (the true sigma)", self.name)
        mean = np.where(
            angle_mask, nearest_branch(oracle_pose.q_true, centre.q), oracle_pose.q_true
        )
        a, b = _box_about(centre.q, angle_mask, 0.1, centre.q)
        cov = np.where(np.isfinite(laplace.cov), laplace.cov, 0.0)
        identifiable = np.all(np.isfinite(laplace.cov), axis=(-2, -1))
        precision = np.zeros_like(cov)
        precision[identifiable] = np.linalg.inv(cov[identifiable])
        return _arrays(
            UNIFORM,
            a,
            b,
            0.0,
            _noise_from_true_precision(oracle_noise, self.factor),
            joint_mean=mean,
            joint_precision=precision,
        )


@dataclass(frozen=True)
class Custom(_TakesFromTruth):
    """Per-parameter priors given by the user, e.g. joint ranges from anatomy.

    Parameters
    ----------
    params : dict of str to Normal, StudentT or Uniform
        Priors by parameter name (SI units: m, rad); parameters not named get
        the ``vague`` prior (for a rotation, its flat translation unless ``rx``
        or ``ry`` is named: then the CoR's box is flat on the CoR). Angles are
        moved to the 2 pi branch nearest the LS estimate.
    sigma_range_m : (float, float), optional
        sigma log-uniform over this range (m); default [0.1, 10] sigma-hat.

    Examples
    --------
    >>> knee = Custom({"phi2": Uniform(np.radians(-150), np.radians(5))})
    """

    params: dict = field(default_factory=dict)
    sigma_range_m: tuple[float, float] | None = None
    name: str = field(default="custom", init=False)

    def __post_init__(self):
        if not self.params and self.sigma_range_m is None:
            raise ValueError(
                "a custom prior needs at least one entry (a parameter's prior or sigma_range_m); "
                "with none it would be the vague prior under another name"
            )

    def arrays(
        self, angle_mask, centre: LSResult, laplace: LSResult, oracle_noise=None, oracle_pose=None
    ):
        # a prior the user puts on the CoR is flat on the CoR as written; one on
        # the angle alone keeps the vague prior's flat translation
        on_cor = {"rx", "ry"} & set(self.params)
        base = Vague(rotation_measure="cor" if on_cor else "translation").arrays(
            angle_mask, centre, laplace
        )
        family, a, b, c = (np.array(x, dtype=float) for x in base[:4])
        unknown = set(self.params) - set(centre.param_names)
        if unknown:
            raise ValueError(
                f"custom prior names unknown parameters {sorted(unknown)}; "
                f"parameters are {', '.join(centre.param_names)}"
            )
        for j, name in enumerate(centre.param_names):
            spec = self.params.get(name)
            if spec is None:
                continue
            if isinstance(spec, Normal):
                values = (NORMAL, spec.mu, spec.sd, 0.0)
            elif isinstance(spec, StudentT):
                values = (STUDENT_T, spec.mu, spec.scale, spec.dof)
            elif isinstance(spec, Uniform):
                if not spec.low < spec.high:
                    raise ValueError(f"uniform prior on {name} needs low < high")
                values = (UNIFORM, spec.low, spec.high, 0.0)
            else:
                raise TypeError(f"prior for {name} must be Normal, StudentT or Uniform")
            family[:, j], a[:, j], b[:, j], c[:, j] = values
            if angle_mask[j]:
                anchor = 0.5 * (a[:, j] + b[:, j]) if values[0] == UNIFORM else a[:, j]
                shift = nearest_branch(anchor, centre.q[:, j]) - anchor
                a[:, j] += shift
                if values[0] == UNIFORM:
                    b[:, j] += shift
        if self.sigma_range_m is None:
            noise = base[4:7]
        else:
            low, high = np.log(self.sigma_range_m)
            noise = (np.full(len(a), low), np.full(len(a), high), np.zeros(len(a)))
        return PriorArrays(family.astype(np.int32), a, b, c, *noise, *base[7:])

    def conflict(self, param_names, q: np.ndarray, sd: np.ndarray, angle_mask) -> np.ndarray:
        """How far (in sd) each LS estimate ``q`` (n, p) with LS sd ``sd`` lies from
        this prior: a normal's mean (a Student-t's location) in the prior's sd (scale)
        and the LS sd in quadrature, a uniform's range in LS sd (0 inside); 0 for
        parameters the prior leaves vague. Angles are compared on the nearest branch.
        (A Student-t's tails do reach far data, but a spike far narrower than the
        data's resolution, far from them, stalls every sampler all the same.)
        """
        q, sd = np.atleast_2d(q), np.atleast_2d(sd)
        z = np.zeros(q.shape)
        for j, name in enumerate(param_names):
            spec = self.params.get(name)
            if isinstance(spec, Normal | StudentT):
                scale = spec.sd if isinstance(spec, Normal) else spec.scale
                mu = nearest_branch(spec.mu, q[:, j]) if angle_mask[j] else spec.mu
                z[:, j] = np.abs(q[:, j] - mu) / np.hypot(scale, sd[:, j])
            elif isinstance(spec, Uniform):
                centre = 0.5 * (spec.low + spec.high)
                shift = nearest_branch(centre, q[:, j]) - centre if angle_mask[j] else 0.0
                outside = np.maximum(spec.low + shift - q[:, j], q[:, j] - spec.high - shift)
                z[:, j] = np.maximum(outside, 0.0) / sd[:, j]
        return z

    def describe(self, name: str) -> str:
        """The prior of ``name`` in a few words, SI units (for a status message)."""
        spec = self.params.get(name)
        if isinstance(spec, Normal):
            return f"normal({spec.mu:.4g}, {spec.sd:.3g})"
        if isinstance(spec, Uniform):
            return f"uniform({spec.low:.4g}, {spec.high:.4g})"
        if isinstance(spec, StudentT):
            return f"student_t({spec.mu:.4g}, {spec.scale:.3g}, {spec.dof:.3g})"
        return "vague"


PRIORS = {
    "vague": Vague,
    "paper-uniform": PaperUniform,
    "ls-normal": LSNormal,
    "oracle": Oracle,
    "custom": Custom,
}
PRIOR_NAMES = tuple(PRIORS)


def prior_by_name(name: str):
    """The prior called ``name`` with its default settings (``custom`` has none: build a
    :class:`Custom` with its entries)."""
    if name not in PRIORS:
        raise ValueError(f"unknown prior {name!r}; choose one of {', '.join(PRIORS)}")
    if name == "custom":
        raise ValueError("the custom prior is built with its entries: Custom({name: family, ...})")
    return PRIORS[name]()
