"""How a recording is fitted: :class:`FitOptions`, and the prior a model file asks for."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.io import BadInput, ModelFile

CHUNK_FRAMES = 2000
"""Frames per chunk: working memory is proportional to it, not to the recording."""

BAYES_BATCH = 512
"""Frames per compiled B-IK call."""

MISFIT_SIGMA_M = 2e-3
"""sigma_hat above this flags a frame as ``misfit`` (default; ``FitOptions.misfit_sigma_m``):
optical motion capture measures markers to a fraction of a millimetre, so a
residual sd of several means the model does not describe the markers (soft
tissue moving them, a wrong segment length, a mislabelled marker), whatever
the rest of the recording does."""

RESIDUAL_CHOICES = ("independent", "ar1", "cluster", "evidence")
"""A trajectory's residual model: independent, AR(1) per marker coordinate, independent
about clusters moving rigidly on their segments, or the first two's by evidence."""

NOISE_CHOICES = ("evidence", "constant", "varying")
"""A trajectory's noise sd: by evidence, one for the recording, or varying over time."""

SMOOTHNESS_CHOICES = ("evidence", 1, 2)
"""A trajectory's smoothness prior: by evidence, or the order of the Wiener process."""

PRIOR_CHOICES = ("vague", "ls-normal", "custom")
"""Priors usable on real data (the others need the truth)."""


@dataclass(frozen=True)
class FitOptions:
    """How :func:`~bayesik.recording.fit_recording` runs.

    Parameters
    ----------
    prior : str or prior object
        ``"vague"`` (default), ``"ls-normal"`` or a :class:`bayesik.bayes.Custom`
        (see :func:`prior_for`).
    sampler : str
        A name of :data:`bayesik.bayes.SAMPLER_NAMES`.
    seed : int
        B-IK seed; frame ``f`` draws from its own stream, so results do not
        depend on chunking.
    bayes_every : int
        B-IK on frames ``0, k, 2k, ...`` (rotation: counted among all frames);
        0 for LS only.
    chunk_frames : int
        Frames per chunk.
    n_chains : int
    progress : bool
        A progress bar on stderr.
    misfit_sigma_m : float
        sigma_hat above this flags a frame ``misfit`` (m; see
        :data:`~bayesik.recording.status.MISFIT_SIGMA_M`).
    trajectory : bool
        Fit a chain's recording as one trajectory
        (:func:`~bayesik.recording.trajectory.fit_recording_trajectory`)
        instead of frame by frame.
    smoothness : ``"evidence"``, 1 or 2
        The trajectory's prior: white-noise acceleration (1) or jerk (2), or
        the one of higher evidence.
    n_draws : int
        The trajectory's draws per chain (per-frame B-IK keeps its sampler's).
    residual : ``"independent"``, ``"ar1"`` or ``"evidence"``
        The trajectory's residual model: independent noise (default), an
        AR(1) series per marker coordinate (experimental: on the real walk its
        near-unit correlation lets slowly drifting marker offsets trade
        against the pose, see README), or the one of higher evidence.
    noise : ``"evidence"``, ``"constant"`` or ``"varying"``
        The trajectory's noise sd: the one of higher evidence (default), one
        for the whole recording, or varying smoothly over time (with
        independent residuals only; :func:`~bayesik.trajectory.fit_trajectory`).
    """

    prior: object = "vague"
    sampler: str = "default"
    seed: int = 0
    bayes_every: int = 1
    chunk_frames: int = CHUNK_FRAMES
    n_chains: int = 4
    progress: bool = False
    misfit_sigma_m: float = MISFIT_SIGMA_M
    trajectory: bool = False
    smoothness: object = "evidence"
    n_draws: int = 1000
    residual: str = "independent"
    noise: str = "evidence"

    def __post_init__(self):
        if self.bayes_every < 0:
            raise BadInput(f"bayes_every must be >= 0, got {self.bayes_every}")
        if self.chunk_frames < 1:
            raise BadInput(f"chunk_frames must be positive, got {self.chunk_frames}")
        if not self.misfit_sigma_m > 0:
            raise BadInput(f"misfit_sigma_m must be positive, got {self.misfit_sigma_m}")
        if self.smoothness not in SMOOTHNESS_CHOICES:
            raise BadInput(
                f"smoothness must be one of {SMOOTHNESS_CHOICES}, got {self.smoothness!r}",
                argument="smoothness",
            )
        if self.residual not in RESIDUAL_CHOICES:
            raise BadInput(
                f"residual must be one of {RESIDUAL_CHOICES}, got {self.residual!r}",
                argument="residual",
            )
        if self.noise not in NOISE_CHOICES:
            raise BadInput(
                f"noise must be one of {NOISE_CHOICES}, got {self.noise!r}", argument="noise"
            )
        if self.noise == "varying" and self.residual == "ar1":
            raise BadInput(
                "a noise sd varying over time is fitted with independent residuals only",
                argument="noise",
            )
        if self.n_draws < 8:
            raise BadInput(f"n_draws must be at least 8, got {self.n_draws}", argument="draws")

    @property
    def prior_name(self) -> str:
        prior = self.prior
        return prior if isinstance(prior, str) else getattr(prior, "name", type(prior).__name__)


DEFAULT_OPTIONS = FitOptions()


def prior_for(name: str, model_file: ModelFile):
    """The prior of ``name`` (one of :data:`PRIOR_CHOICES`) for a recording of ``model_file``.

    ``custom`` is built from the model file's ``[priors]`` table; the others
    are passed on by name.

    Raises
    ------
    BadInput
        An unknown name, or ``custom`` for a model file without ``[priors]``.
    """
    if name not in PRIOR_CHOICES:
        raise BadInput(
            f"unknown prior {name!r}; choose one of {', '.join(PRIOR_CHOICES)}", argument="prior"
        )
    cluster = model_file.model.kind == "rigid3d"
    if name == "ls-normal" and cluster:
        raise BadInput(
            "the ls-normal prior is for planar models; a 3D cluster takes vague or custom",
            argument="prior",
        )
    if name != "custom":
        return name
    from bayesik.bayes import Custom, Normal, StudentT, Uniform

    if not model_file.priors:
        raise BadInput(
            f"the custom prior is read from a [priors] table, and {model_file.source} has none",
            argument="prior",
        )
    families = {"uniform": Uniform, "normal": Normal, "student_t": StudentT}
    params = {
        param: families[family](*values)
        for param, (family, *values) in model_file.priors.items()
        if param not in ("sigma", "rotation")
    }
    sigma = model_file.priors.get("sigma")
    sigma_range = None if sigma is None else tuple(sigma[1:])
    if not cluster:
        return Custom(params, sigma_range_m=sigma_range)
    from bayesik.bayes.rigid3d import Rigid3DCustom
    from bayesik.kinematics import so3

    rotation = model_file.priors.get("rotation")
    mean = None
    if rotation is not None:
        mean = so3.matrix_from_euler(np.array(rotation[1:4]), model_file.sequence)
    return Rigid3DCustom(
        translation=params,
        sigma_range_m=sigma_range,
        rotation_mean=mean,
        rotation_sd_rad=None if rotation is None else rotation[4],
    )
