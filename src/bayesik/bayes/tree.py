"""B-IK for 3D kinematic trees: the posterior of every coordinate and sigma, per frame.

The likelihood is the LS objective's: markers ``N(marker_k(q), sigma^2 / w_k)``
independently over the coordinates present, with the marker weights ``w_k`` of
:func:`bayesik.ls.tree.fit_tree_ls`; the kinematics are
:func:`bayesik.kinematics.tree.tree_markers` in JAX, evaluated for every
proposal of every chain at once. It runs on the engine of the planar models
(:func:`bayesik.bayes.fit.sample_posterior`): standardised on the LS fit's
Laplace covariance, the default IMH sampler with its pilot, diagnostics and
fallback to longer chains or NUTS, or NUTS alone.

The prior (:class:`TreePrior`):

- **vague** (the default): translations uniform over the vague box about LS
  (:class:`bayesik.bayes.priors.Vague`: +-100 mm, or 20 Laplace sd where
  wider), angles uniform on the circle about LS, sigma log-uniform over
  [0.1, 10] sigma-hat; a joint of three rotations (ball, and a free joint's
  rotation) is **uniform on SO(3)**: its Cardan angles carry the Haar density
  ``|cos b|`` of their middle angle ``b`` (``|sin b|`` for an Euler sequence),
  without which a "flat" prior favours rotations near gimbal lock, and the
  middle angle is confined to ``[-pi/2, pi/2]`` (Euler: ``[0, pi]``), so that
  every rotation is counted once, as LS reports it (the other angle triple of
  the same rotation lies outside). ``ball="cardan"`` drops the Haar factor
  (flat in the angles, as a user who writes Cardan ranges means).
- **joint ranges as bounded priors** (``ranges=True``): each coordinate the
  model gives a range (``.bioMod`` ``rangesQ``) uniform over it;
- **custom**: any coordinate a Normal, Student-t or Uniform (``params``), and
  sigma's range (``sigma_range_m``), as :class:`bayesik.bayes.priors.Custom`.

No truth reaches it: it takes markers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesik.bayes.posterior import Posterior
from bayesik.bayes.priors import UNIFORM, Custom, PriorArrays, Vague
from bayesik.kinematics.tree import TreeModel, tree_markers

BALLS = ("haar", "cardan")

TREE_CHUNK = 64
"""Frames per compiled call: each holds 4 chains of ~1500 proposals of every
segment's frame, about 30 MB a frame."""


class TreeStats(NamedTuple):
    """Per-frame likelihood inputs: ``observed`` (n, M, 3) with missing markers 0,
    ``root_w`` (n, M) the square roots of the weights (0 where missing),
    ``n_coords`` (n,) coordinates present."""

    observed: np.ndarray
    root_w: np.ndarray
    n_coords: np.ndarray


def tree_rss(u, stats_row: TreeStats, model: TreeModel):
    """The weighted RSS of every point ``u`` (n_q, ...) (components first), one frame.

    Through the batch-first markers: in the sampler's program (frames and
    chains vmapped) that measured 9.5 ms a frame for the 12-DoF limb, against
    13-14 ms summing marker by marker over components taken from ``u``.
    """
    q = jnp.moveaxis(u, 0, -1)
    residual = (stats_row.observed - tree_markers(q, model, xp=jnp)) * stats_row.root_w[:, None]
    return jnp.sum(residual**2, axis=(-2, -1))


def three_angle_joints(model: TreeModel) -> list[tuple[int, bool]]:
    """The index of each three-rotation joint's middle angle, and whether its
    sequence is Euler's (first axis = last)."""
    found, d = [], 0
    for s in model.segments:
        d += len(s.translations)
        if len(s.rotations) == 3:
            found.append((d + 1, s.rotations[0] == s.rotations[2]))
        d += len(s.rotations)
    return found


def haar_log_density(u, model: TreeModel):
    """The log Haar density of every three-rotation joint in its angles, summed:
    ``log |cos b|`` (Cardan) or ``log |sin b|`` (Euler) of the middle angle ``b``."""
    total = 0.0
    for middle, euler in three_angle_joints(model):
        b = u[middle]
        total = total + jnp.log(jnp.abs(jnp.sin(b) if euler else jnp.cos(b)))
    return total


@dataclass(frozen=True)
class TreePrior:
    """The prior of a tree's coordinates and sigma (see the module doc).

    Parameters
    ----------
    ball : {"haar", "cardan"}
        Three-rotation joints uniform on SO(3) (default) or flat in their angles.
    ranges : bool
        Coordinates with a range in the model uniform over it.
    params : dict of str to Normal, StudentT or Uniform
        Priors by coordinate name (m, rad), over the rest.
    sigma_range_m : (float, float), optional
        sigma log-uniform over this range (m); default [0.1, 10] sigma-hat.
    """

    ball: str = "haar"
    ranges: bool = False
    params: dict = field(default_factory=dict)
    sigma_range_m: tuple[float, float] | None = None

    def __post_init__(self):
        if self.ball not in BALLS:
            raise ValueError(f"unknown ball {self.ball!r}; choose one of {BALLS}")

    @property
    def name(self) -> str:
        return "custom" if self.params or self.sigma_range_m or self.ranges else "vague"

    def arrays(self, model: TreeModel, laplace) -> PriorArrays:
        """One row per frame, about the LS fit ``laplace``."""
        mask = model.angle_mask
        if self.params or self.sigma_range_m:
            rows = Custom(dict(self.params), self.sigma_range_m).arrays(mask, laplace, laplace)
        else:
            rows = Vague().arrays(mask, laplace, laplace)
        family, a, b = np.array(rows.family), np.array(rows.a), np.array(rows.b)
        if self.ranges:
            bounds = model.ranges()
            for j, name in enumerate(model.param_names):
                if name not in self.params and np.all(np.isfinite(bounds[j])):
                    family[:, j], a[:, j], b[:, j] = UNIFORM, bounds[j, 0], bounds[j, 1]
        for middle, euler in three_angle_joints(model):
            low, high = (0.0, np.pi) if euler else (-0.5 * np.pi, 0.5 * np.pi)
            uniform = family[:, middle] == UNIFORM
            a[:, middle] = np.where(uniform, np.maximum(a[:, middle], low), a[:, middle])
            b[:, middle] = np.where(uniform, np.minimum(b[:, middle], high), b[:, middle])
        if np.any((family == UNIFORM) & ~(a < b)):
            raise ValueError("a coordinate's range leaves no room for the middle angle's branch")
        return rows._replace(family=family, a=a, b=b)

    def statement(self) -> str:
        """The prior in one line, for ``config.json``."""
        ball = (
            "three-rotation joints uniform on SO(3) (Haar: |cos| of the Cardan middle angle)"
            if self.ball == "haar"
            else "three-rotation joints flat in their Cardan angles"
        )
        parts = [Vague().statement().split("; a rotation")[0], ball]
        if self.ranges:
            parts.append("coordinates with a model range uniform over it")
        if self.params:
            parts.append(f"custom: {sorted(self.params)}")
        if self.sigma_range_m:
            parts.append(f"sigma log-uniform over {self.sigma_range_m} m")
        return "; ".join(parts)


@dataclass(frozen=True)
class TreePosterior:
    """A tree's posterior: the draws (:class:`~bayesik.bayes.posterior.Posterior`),
    the LS fit it was standardised on, and the prior."""

    posterior: Posterior
    fit: object
    prior: TreePrior

    def __getattr__(self, name):  # the Posterior's summaries, directly
        return getattr(self.posterior, name)


def fit_tree_posterior(
    model: TreeModel,
    markers,
    weights=None,
    *,
    prior: TreePrior | None = None,
    sampler: str = "default",
    seed: int = 0,
    frame_ids=None,
    n_chains: int = 4,
    chunk_size: int = TREE_CHUNK,
    fallback: bool = True,
    progress: bool = False,
    fit=None,
) -> TreePosterior:
    """B-IK of every frame of ``markers`` (n_frames, n_markers, 3) (m; NaN missing).

    ``weights`` as :func:`bayesik.ls.tree.fit_tree_ls`; ``fit`` that LS fit,
    if already made; ``frame_ids`` identify each frame's random stream
    (default ``arange``): results do not depend on the batch. The other
    arguments are those of :func:`bayesik.bayes.fit_posterior`.

    Examples
    --------
    >>> from bayesik.kinematics.tree import tree_markers
    >>> from bayesik.models import lower_limb
    >>> limb = lower_limb()
    >>> rng = np.random.default_rng(0)
    >>> q = np.zeros((2, 12)); q[:, 1] = 0.9; q[:, 9] = -0.5
    >>> markers = tree_markers(q, limb) + 0.002 * rng.standard_normal((2, 14, 3))
    >>> posterior = fit_tree_posterior(limb, markers)
    >>> posterior.draws.shape, posterior.param_names[9]
    ((2, 4, 500, 12), 'knee_flexion')
    """
    from bayesik.bayes import fit as engine
    from bayesik.bayes.standardise import standardise
    from bayesik.ls.tree import fit_tree_ls

    prior = TreePrior() if prior is None else prior
    observed = np.asarray(markers, dtype=float)
    if observed.ndim == 2:
        observed = observed[None]
    if fit is None:
        fit = fit_tree_ls(model, observed, weights)
    present = np.all(np.isfinite(observed), axis=-1)
    w = np.broadcast_to(1.0 if weights is None else np.asarray(weights, float), present.shape)
    root_w = np.sqrt(np.where(present, w, 0.0))
    n_coords = 3.0 * np.sum(present & (w > 0), axis=-1)
    stats = TreeStats(np.where(present[..., None], observed, 0.0), root_w, n_coords)
    rows = prior.arrays(model, fit)
    standard = standardise(fit, rows, n_coords)
    spec_fields = {"kind": "tree3d", "lengths_m": (), "tree": model, "haar": prior.ball == "haar"}
    if not three_angle_joints(model):
        spec_fields["haar"] = False
    options = engine.SamplingOptions(
        sampler, seed, frame_ids, n_chains, chunk_size, fallback, progress, True
    )
    posterior = engine.sample_posterior(
        spec_fields, stats, rows, standard, model.param_names, model.angle_mask, prior.name, options
    )
    return TreePosterior(posterior, fit, prior)
