"""A frame's ``status``: the registry of flags, each a name, a test and its message.

Every flag is registered once here with its name, the meaning the README's
table gives it (a test keeps the two equal), the stage of the fit it judges
(``recording``, ``ls``, ``bayes``, ``cluster``: a 3D cluster's angles,
``trajectory``: a recording fitted as one trajectory, or ``after``: the whole
recording, once fitted), and a test. A test takes the
stage's :class:`LSFrames`, :class:`BayesFrames` or other context and returns
where the flag applies and its reason per frame (or None: a flag without a
reason). A frame's status is
``ok`` or its flags joined by ``"; "``, in the order registered here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bayesik.kinematics import angle_difference, so3
from bayesik.ls import LSFit, undetermined_parameters
from bayesik.recording.options import MISFIT_SIGMA_M

NOISE_FREE_M = 1e-9
"""sigma-hat below this (1 nm, a thousandth of any motion-capture resolution) means
the markers fit the model exactly: the posterior has no width to sample."""

SECOND_MINIMUM_CHI2 = 9.0
"""A distinct LS minimum with ``Delta RSS / sigma_hat^2`` below this is flagged: its
likelihood is within ``exp(-4.5) ~ 1/90`` of the best, enough to hold posterior mass."""

RHAT_DISAGREE = 1.1
"""R-hat above this means chains sit in different places (Gelman and Rubin's classic
threshold): summaries are withheld. Between 1.01 and this, a frame is only flagged."""

FAR_FROM_LS_SD = 1.0
"""Vague prior only: a posterior mean this many posterior sd from the LS estimate is
flagged. Under a flat pose prior the posterior of a linear Gaussian model is a
multivariate t centred on the LS estimate, so the two differ by the mean's Monte
Carlo error, sd / sqrt(ESS) (0.05 sd at ESS 400), and by the kinematics'
curvature, of order sigma / L; a gap of 1 sd means the chains sit elsewhere."""

POOR_FIT_FACTOR = 3.0
"""sigma_hat above this multiple of the recording's median sigma_hat flags a frame
(for 12 degrees of freedom, chance gives that once in ~10^9 frames)."""


PRIOR_CONFLICT_SD = 10.0
"""A custom normal (Student-t) prior whose mean (location) lies this many combined sd
(its sd or scale and the LS sd in quadrature) from the LS estimate, or a uniform
prior whose range lies this many LS sd from it, contradicts the data: its posterior
sits where neither explains the other (a chance of ~1e-23 under the model), and
samplers crawl there for minutes. Such a frame keeps its LS pose and gets no B-IK."""

OUT_OF_PLANE_M = 0.03
"""A marker this far (m) along the plane's normal from its median over the recording
flags the frame ``out-of-plane``: the planar model then misreads its position."""

SEPARATOR = "; "
"""Between the flags of one status."""

Reason = Callable[[int], str] | None
Test = Callable[[object], tuple[np.ndarray, Reason]]


@dataclass(frozen=True)
class Flag:
    """One status flag.

    Parameters
    ----------
    name : str
    shown : str
        How the README's table shows it (e.g. ``missing(names)``).
    meaning : str
        The README's explanation of it.
    stage : {"recording", "ls", "bayes", "cluster", "trajectory", "after"}
    test : callable
        ``test(context) -> (where, reason)``: a boolean per frame of the
        context, and ``reason(i)`` for frame ``i`` (None: no reason).
    in_figure : bool
        Marked under the curves of ``estimates.png``.
    """

    name: str
    shown: str
    meaning: str
    stage: str
    test: Test
    in_figure: bool = False

    def message(self, reason: Reason, i: int) -> str:
        """``name`` or ``name(reason)``; a reason never holds the flags' separator."""
        if reason is None:
            return self.name
        return f"{self.name}({reason(i).replace(SEPARATOR, ', ')})"


FLAGS: dict[str, Flag] = {}
"""Every flag, by name, in the order a status lists them."""


def register(name: str, shown: str, meaning: str, stage: str, in_figure: bool = False):
    """Decorator: register ``test`` as the test of flag ``name``."""

    def add(test: Test) -> Test:
        if name in FLAGS:
            raise ValueError(f"flag {name!r} is registered twice")
        FLAGS[name] = Flag(name, shown, meaning, stage, test, in_figure)
        return test

    return add


def flags_of(stage: str) -> list[Flag]:
    return [flag for flag in FLAGS.values() if flag.stage == stage]


def readme_table() -> str:
    """The Markdown table of every flag, as the README shows it."""
    lines = ["| flag | meaning |", "|---|---|"]
    lines += [f"| `{flag.shown}` | {flag.meaning} |" for flag in FLAGS.values()]
    return "\n".join(lines)


def split_status(status: str) -> list[str]:
    """A status's flags, each with its reason: split at the separator outside parentheses."""
    if status == "ok":
        return []
    flags, depth, start = [], 0, 0
    for i, char in enumerate(status):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if depth == 0 and status.startswith(SEPARATOR, i):
            flags.append(status[start:i])
            start = i + len(SEPARATOR)
    flags.append(status[start:])
    return flags


def flag_names(status: str) -> list[str]:
    """The flag names in a status (``ok`` has none)."""
    return [token.split("(", 1)[0] for token in split_status(status)]


# ---------------------------------------------------------------------------
# The contexts the tests read


@dataclass(frozen=True, eq=False)
class LSFrames:
    """What the LS stage knows of a chunk of frames.

    ``present`` (n, markers): markers seen; ``singular`` (n,): ``J^T J`` singular
    at the estimate; ``dof`` (n,): coordinates less parameters; ``groups``: the
    model's rigid marker groups ``(name, indices)``; ``residual_m`` (n,
    markers): each marker's distance from where the LS pose puts it (NaN if
    missing); ``out_of_plane_m`` (n, markers): a 3D file's distance along the
    plane's normal from each marker's median, or None.
    """

    fit: LSFit
    kind: str
    marker_names: np.ndarray
    present: np.ndarray
    singular: np.ndarray
    dof: np.ndarray
    groups: list
    residual_m: np.ndarray
    misfit_sigma_m: float = MISFIT_SIGMA_M
    out_of_plane_m: np.ndarray | None = None
    noise_scale: float = 1.0

    @property
    def ok(self) -> np.ndarray:
        return ~self.singular

    @property
    def sigma_m(self) -> np.ndarray:
        """sigma-hat as the marker noise sd (the residual's, times ``noise_scale``)."""
        return self.fit.result.sigma_hat_m * self.noise_scale


@dataclass(frozen=True, eq=False)
class BayesFrames:
    """What the B-IK stage knows of the frames it sampled (see :func:`bayes_frames`)."""

    diagnostic_names: tuple
    failed: np.ndarray
    disagree: np.ndarray
    max_rhat: np.ndarray
    worst: np.ndarray
    min_ess: np.ndarray
    far_sd: np.ndarray | None
    nuts_skipped: np.ndarray
    """Failed its diagnostics, and never given to NUTS: one residual degree of
    freedom (``bayesik.bayes.settings.NUTS_MIN_DOF``)."""
    pareto_k: np.ndarray | None = None
    """The last IMH pass's Pareto k-hat of its importance ratios (None: no IMH)."""
    resampled: np.ndarray | None = None
    """Drawn again by NUTS (the default sampler's fallback)."""


def bayes_frames(posterior, ls_q: np.ndarray, prior_name: str) -> BayesFrames:
    """The per-frame verdicts on ``posterior``: failed, chains disagreeing, worst R-hat..."""
    from bayesik.bayes.posterior import RHAT_MAX
    from bayesik.bayes.settings import FALLBACK_ESS

    rhat, ess = posterior.rhat, posterior.ess_bulk
    # R-hat is undefined (NaN) when chains do not move at all: a failed run.
    failed = ~np.all(np.isfinite(rhat), axis=-1)
    max_rhat = np.max(np.where(np.isfinite(rhat), rhat, -np.inf), axis=-1)
    ess_tail = np.nanmin(posterior.ess_tail, axis=-1)
    stats = posterior.sample_stats
    resampled = np.asarray(stats.get("fallback", np.zeros(len(rhat))), dtype=bool)
    far = None
    if prior_name == "vague":
        gap = angle_difference(posterior.mean, ls_q, posterior.angle_mask)
        far = np.nanmax(np.abs(gap) / posterior.sd, axis=-1)
    return BayesFrames(
        diagnostic_names=posterior.diagnostic_names,
        failed=failed,
        disagree=~failed & (max_rhat > RHAT_DISAGREE),
        max_rhat=max_rhat,
        worst=np.argmax(np.where(np.isfinite(rhat), rhat, -np.inf), axis=-1),
        min_ess=np.minimum(np.nanmin(ess, axis=-1), ess_tail),
        far_sd=far,
        nuts_skipped=np.asarray(stats.get("low_dof", np.zeros(len(rhat))), dtype=bool)
        & ~resampled
        & ~posterior.converged(RHAT_MAX, FALLBACK_ESS),
        pareto_k=np.asarray(stats["pareto_k"], dtype=float) if "pareto_k" in stats else None,
        resampled=resampled,
    )


@dataclass(frozen=True, eq=False)
class GimbalFrames:
    """A 3D cluster's frames: the smallest distance (rad) of the LS estimate's or any
    draw's middle angle from gimbal lock of ``sequence``."""

    margin: np.ndarray
    sequence: str


def _unless_nuts_skipped(c: BayesFrames, i: int) -> str:
    return ", 1 residual dof: NUTS not tried" if c.nuts_skipped[i] else ""


# ---------------------------------------------------------------------------
# The flags, in the order a status lists them


@register(
    "reference-frame",
    "reference-frame",
    "rotation (or 3D cluster listed without positions): the frame every other frame is "
    "estimated against; no estimates of its own",
    "recording",
)
def _reference_frame(_):
    return np.array([True]), None


@register(
    "missing",
    "missing(names)",
    "these markers drop out of this frame's LS and likelihood",
    "ls",
)
def _missing(c: LSFrames):
    where = ~c.present.all(axis=-1)
    return where, lambda i: " ".join(c.marker_names[~c.present[i]])


@register(
    "unidentifiable",
    "unidentifiable(params not determined: ...)",
    "too few markers (or, for a rotation, no turn): every estimate NaN",
    "ls",
    in_figure=True,
)
def _unidentifiable(c: LSFrames):
    names = c.fit.result.param_names

    def reason(i):
        lacking = " ".join(undetermined_parameters(c.fit.jtj[i], names))
        if c.kind == "rotation" and c.present[i].sum() >= 2:
            why = "no rotation to locate a centre by"
        else:
            counts = " ".join(f"{g} {c.present[i, idx].sum()}/{len(idx)}" for g, idx in c.groups)
            why = f"markers present: {counts}"
        return f"{lacking} not determined: {why}"

    return c.singular, reason


@register(
    "noise-undetermined",
    "noise-undetermined(...)",
    "as many coordinates as parameters: the LS pose, no σ̂, no B-IK",
    "ls",
)
def _noise_undetermined(c: LSFrames):
    n_params = len(c.fit.result.param_names)
    return c.ok & (
        c.dof <= 0
    ), lambda i: f"{int(c.fit.n_coords[i])} coordinates for {n_params} parameters"


@register(
    "noise-free",
    "noise-free(...)",
    "σ̂ under 1 nm: the markers fit exactly (simulated data?); the LS pose is exact, no B-IK "
    "(a posterior of zero width cannot be sampled)",
    "ls",
)
def _noise_free(c: LSFrames):
    sigma = c.sigma_m
    with np.errstate(invalid="ignore"):
        where = c.ok & (c.dof > 0) & (sigma < NOISE_FREE_M)
    return where, lambda i: f"sigma_hat {sigma[i]:.2g} m"


@register(
    "ls-not-converged",
    "ls-not-converged",
    "the LS solver stopped at its iteration limit",
    "ls",
)
def _ls_not_converged(c: LSFrames):
    return c.ok & ~c.fit.result.converged, None


@register(
    "ls-local-minimum",
    "ls-local-minimum(...)",
    "the plate-fit start ended in a worse minimum; another start's lower one is reported",
    "ls",
    in_figure=True,
)
def _ls_local_minimum(c: LSFrames):
    fit = c.fit
    return (
        c.ok & fit.local_minimum,
        lambda i: (
            f"plate-fit start reached RSS {fit.rss_plate_fit[i]:.3g} "
            f"m^2; start {fit.start[i]} reached {fit.result.rss[i]:.3g} m^2 and was kept"
        ),
    )


@register(
    "ls-stalled",
    "ls-stalled(...)",
    "the plate-fit start stopped at a worse point that is not a minimum; another start's is "
    "reported",
    "ls",
    in_figure=True,
)
def _ls_stalled(c: LSFrames):
    fit = c.fit
    return (
        c.ok & fit.stalled,
        lambda i: (
            f"plate-fit start stopped short at RSS {fit.rss_plate_fit[i]:.3g} "
            f"m^2, not a minimum; start {fit.start[i]} reached {fit.result.rss[i]:.3g} m^2, kept"
        ),
    )


@register(
    "ls-second-minimum",
    "ls-second-minimum(Delta chi2 ...)",
    "another distinct minimum within Δχ² = ΔRSS/σ̂² < 9: the pose is ambiguous",
    "ls",
    in_figure=True,
)
def _ls_second_minimum(c: LSFrames):
    fit = c.fit
    return c.ok & (
        fit.second_chi2 < SECOND_MINIMUM_CHI2
    ), lambda i: f"Delta chi2 {fit.second_chi2[i]:.2g} from start {fit.second_start[i]}"


@register(
    "small-rotation",
    "small-rotation(...)",
    "rotation: \\|Δφ\\| < 6 sd, the centre is not determined: B-IK's CoR has tails out to "
    "the vague prior's ±1 km box (use its interval, not its mean or sd)",
    "ls",
)
def _small_rotation(c: LSFrames):
    if c.kind != "rotation":
        return np.zeros(len(c.singular), dtype=bool), None
    from bayesik.bayes.priors import TURN_RESOLVED_SD, turn_resolved

    result = c.fit.result
    dphi = np.abs(result.q[:, 2])
    known = np.isfinite(result.sd[:, 2]) if result.sd is not None else np.zeros(len(dphi), bool)
    return c.ok & known & ~turn_resolved(result), (
        lambda i: f"|dphi| {dphi[i]:.2g} rad < {TURN_RESOLVED_SD:g} sd: centre not determined"
    )


@register(
    "misfit",
    "misfit(...)",
    "σ̂ over 2 mm (`--misfit-mm`), the worst marker named: the model does not describe the "
    "markers to motion-capture precision (soft tissue, a segment length, a label)",
    "ls",
    in_figure=True,
)
def _misfit(c: LSFrames):
    sigma = c.sigma_m
    with np.errstate(invalid="ignore"):
        where = c.ok & (sigma > c.misfit_sigma_m)
    residual = np.where(np.isfinite(c.residual_m), c.residual_m, -1.0)
    worst = np.argmax(residual, axis=-1)

    def reason(i):
        return (
            f"sigma_hat {sigma[i] * 1e3:.3g} mm > {c.misfit_sigma_m * 1e3:g} mm, worst marker "
            f"{c.marker_names[worst[i]]} {residual[i, worst[i]] * 1e3:.3g} mm"
        )

    return where, reason


@register(
    "out-of-plane",
    "out-of-plane(...)",
    "a 3D file's marker over 30 mm along the plane's normal from its median: the planar model "
    "misreads it",
    "ls",
)
def _out_of_plane(c: LSFrames):
    if c.out_of_plane_m is None:
        return np.zeros(len(c.singular), dtype=bool), None
    distance = np.where(np.isfinite(c.out_of_plane_m), np.abs(c.out_of_plane_m), 0.0)
    worst = np.argmax(distance, axis=-1)
    where = distance[np.arange(len(worst)), worst] > OUT_OF_PLANE_M
    return (
        where,
        lambda i: (
            f"{c.marker_names[worst[i]]} {distance[i, worst[i]] * 1e3:.3g} mm from its median"
        ),
    )


@dataclass(frozen=True, eq=False)
class PriorFrames:
    """What the prior-conflict test needs: ``z`` (n, p), each parameter's distance from
    its prior in sd (:meth:`bayesik.bayes.priors.Custom.conflict`), and the LS pose."""

    z: np.ndarray
    q: np.ndarray
    param_names: tuple[str, ...]
    prior: object


@register(
    "prior-conflict",
    "prior-conflict(...)",
    "custom prior: the LS estimate is over 10 sd from the prior (normal or Student-t: "
    "its sd or scale and the LS sd in quadrature; uniform: outside its range by 10 LS sd): "
    "the prior and the data disagree; "
    "the LS pose, no B-IK",
    "prior",
)
def _prior_conflict(c: PriorFrames):
    z = np.where(np.isfinite(c.z), c.z, 0.0)
    worst = np.argmax(z, axis=-1) if z.size else np.zeros(len(z), dtype=int)
    where = z.max(axis=-1, initial=0.0) > PRIOR_CONFLICT_SD

    def reason(i):
        name = c.param_names[worst[i]]
        return (
            f"{name} LS {c.q[i, worst[i]]:.4g}, {z[i, worst[i]]:.3g} sd from its prior "
            f"{c.prior.describe(name)}"
        )

    return where, reason


@register(
    "bayes-failed",
    "bayes-failed(...)",
    "the chains did not move; summaries withheld",
    "bayes",
    in_figure=True,
)
def _bayes_failed(c: BayesFrames):
    return c.failed, lambda i: "R-hat undefined: the chains did not move; summaries withheld"


@register(
    "bayes-chains-disagree",
    "bayes-chains-disagree(...)",
    "R-hat > 1.1: chains sit in different places; posterior summaries are withheld, not "
    "averaged (the draws stay in `posterior.nc`)",
    "bayes",
    in_figure=True,
)
def _bayes_chains_disagree(c: BayesFrames):
    return (
        c.disagree,
        lambda i: (
            f"R-hat {c.max_rhat[i]:.3g} on {c.diagnostic_names[c.worst[i]]}: summaries withheld"
        ),
    )


@register(
    "bayes-not-converged",
    "bayes-not-converged(...)",
    "R-hat > 1.01: summaries kept, to be read with care",
    "bayes",
)
def _bayes_not_converged(c: BayesFrames):
    from bayesik.bayes.posterior import RHAT_MAX

    kept = ~(c.failed | c.disagree)
    return (
        kept & (c.max_rhat > RHAT_MAX),
        lambda i: f"R-hat {c.max_rhat[i]:.3g}{_unless_nuts_skipped(c, i)}",
    )


@register(
    "bayes-low-ess",
    "bayes-low-ess(...)",
    "bulk or tail ESS < 400: summaries kept, to be read with care",
    "bayes",
)
def _bayes_low_ess(c: BayesFrames):
    from bayesik.bayes.posterior import ESS_MIN

    kept = ~(c.failed | c.disagree)
    return (
        kept & (c.min_ess < ESS_MIN),
        lambda i: f"{c.min_ess[i]:.0f}{_unless_nuts_skipped(c, i)}",
    )


@register(
    "bayes-proposal-tails",
    "bayes-proposal-tails(...)",
    "the IMH proposal's tails are lighter than the posterior's (Pareto k̂ of its importance "
    "ratios over 0.7): NUTS drew the frame instead, or, where it could not, the IMH draws' "
    "tails are suspect",
    "bayes",
)
def _bayes_proposal_tails(c: BayesFrames):
    from bayesik.bayes.settings import PARETO_K_MAX

    if c.pareto_k is None:
        return np.zeros(len(c.failed), dtype=bool), None
    with np.errstate(invalid="ignore"):
        where = ~(c.pareto_k <= PARETO_K_MAX)

    def reason(i):
        done = "NUTS drew the frame" if c.resampled[i] else "IMH draws kept, tails suspect"
        return f"pareto k-hat {c.pareto_k[i]:.2f} > {PARETO_K_MAX}: {done}"

    return where, reason


@register(
    "bayes-far-from-ls",
    "bayes-far-from-ls(...)",
    "vague prior only: the posterior mean is over 1 sd from the LS estimate (normally within "
    "its Monte Carlo error, about 1/√ESS sd)",
    "bayes",
)
def _bayes_far_from_ls(c: BayesFrames):
    if c.far_sd is None:
        return np.zeros(len(c.failed), dtype=bool), None
    kept = ~(c.failed | c.disagree)
    return kept & (c.far_sd > FAR_FROM_LS_SD), lambda i: f"{c.far_sd[i]:.2g} sd"


@register(
    "gimbal-lock",
    "gimbal-lock(...)",
    "3D cluster: the estimate or a posterior draw is within 10° of gimbal lock of the "
    "angles' sequence; the outer angles are ill-defined there (the quaternion columns are not)",
    "cluster",
    in_figure=True,
)
def _gimbal_lock(c: GimbalFrames):
    with np.errstate(invalid="ignore"):
        where = c.margin < so3.GIMBAL_MARGIN_RAD
    return where, lambda i: f"{np.degrees(c.margin[i]):.3g} deg from the lock of {c.sequence}"


@dataclass(frozen=True, eq=False)
class TrajectoryFrames:
    """A recording fitted as one trajectory (``fit --trajectory``): which frames the
    markers fix (``usable``: per-frame LS identifiable), and the whole fit's
    verdicts: ``converged`` and why not (``reason``), the sampler that drew,
    its Pareto k-hat and its bound, and NUTS's divergent transitions."""

    usable: np.ndarray
    converged: bool
    reason: str
    sampler: str
    pareto_k: float
    pareto_k_max: float
    divergences: int = 0


@register(
    "bridged",
    "bridged",
    "trajectory only: the frame's markers cannot fix its pose (per-frame LS "
    "`unidentifiable`), so it comes from the smoothness prior across the frames around it "
    "(its interval widens)",
    "trajectory",
    in_figure=True,
)
def _bridged(c: TrajectoryFrames):
    return ~c.usable, None


@register(
    "trajectory-not-converged",
    "trajectory-not-converged(...)",
    "trajectory only: the fit of the smoothness and noise sd, or of the mode, did not converge "
    "(every frame flagged): read the intervals with care",
    "trajectory",
    in_figure=True,
)
def _trajectory_not_converged(c: TrajectoryFrames):
    return np.full(len(c.usable), not c.converged), lambda i: c.reason


@register(
    "trajectory-proposal-tails",
    "trajectory-proposal-tails(...)",
    "trajectory only, `--sampler imh`: the Laplace proposal's tails are lighter than the "
    "posterior's (Pareto k̂ over 0.5; the default sampler would have drawn again), every "
    "frame flagged",
    "trajectory",
)
def _trajectory_proposal_tails(c: TrajectoryFrames):
    suspect = c.sampler.startswith("imh") and not c.pareto_k <= c.pareto_k_max
    reason = f"pareto k-hat {c.pareto_k:.2f} > {c.pareto_k_max}: IMH draws kept, tails suspect"
    return np.full(len(c.usable), suspect), lambda i: reason


@register(
    "trajectory-divergent",
    "trajectory-divergent(...)",
    "trajectory only: NUTS drew the trajectory with divergent transitions (every frame "
    "flagged): the draws may miss part of the posterior",
    "trajectory",
    in_figure=True,
)
def _trajectory_divergent(c: TrajectoryFrames):
    return (
        np.full(len(c.usable), c.divergences > 0),
        lambda i: f"{c.divergences} divergent transitions",
    )


@register(
    "poor-fit",
    "poor-fit(...)",
    "σ̂ over 3× the recording's median (a swapped or mislabelled marker?)",
    "after",
    in_figure=True,
)
def _poor_fit(sigma_ls: np.ndarray):
    if not np.isfinite(sigma_ls).any():
        return np.zeros(len(sigma_ls), dtype=bool), None
    median = np.nanmedian(sigma_ls)
    return (
        sigma_ls > POOR_FIT_FACTOR * median,
        lambda i: f"sigma_hat {sigma_ls[i] / median:.3g}x the median",
    )
