"""Fit posteriors for a batch of poses: :func:`fit_posterior`, the entry point of B-IK.

For every pose it

1. takes the ``ls`` fit (estimate, sigma-hat, Laplace covariance), combines it
   with the Gaussian parts of the prior, and standardises the parameters
   ``theta = (q, log sigma) = mu + L z`` so that the posterior of ``z`` is close
   to N(0, I) (:mod:`bayesik.bayes.standardise`); where a bounded uniform
   prior cuts the Laplace fit, on the posterior restricted to the box, with
   the fit taken again at the LS estimate held at the bound
   (:mod:`bayesik.bayes.bounds`), and the IMH proposal folded across it;
2. runs ``n_chains`` chains of the chosen sampler on the exact posterior of
   ``z`` in one compiled program over poses and chains
   (:mod:`bayesik.bayes.program`), in batches whose diagnostics are computed
   while the next batch samples (:mod:`bayesik.bayes.schedule`);
3. for the default sampler, resamples any pose whose R-hat or ESS fails,
   first with an IMH chain four times as long, then, if that fails too, with
   NUTS (poses with at least two residual degrees of freedom), recording which
   it did (:mod:`bayesik.bayes.fallback`).

Every pose's random key is ``fold_in(PRNGKey(seed), pose_id)``, so its draws
do not depend on the batch it was fitted in.

JAX runs in 64-bit floats inside :func:`fit_posterior` (``jax.enable_x64``,
scoped to the call: the process's own setting is left as it is). The first
call turns on a persistent compilation cache
(:func:`~bayesik.bayes.program.configure_compilation_cache`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import numpy as np

from bayesik import ls
from bayesik.bayes import diagnostics, likelihood
from bayesik.bayes.bounds import relinearised
from bayesik.bayes.fallback import fall_back, low_dof, pilot_mixes
from bayesik.bayes.posterior import Posterior
from bayesik.bayes.prior_density import prior_parts
from bayesik.bayes.priors import prior_by_name, turn_resolved
from bayesik.bayes.program import ProgramSpec, configure_compilation_cache, pose_keys
from bayesik.bayes.schedule import SamplerInputs, run_sampler
from bayesik.bayes.settings import (
    DEFAULT_SAMPLER,
    FLAT_PRIOR_DRAWS,
    PILOT_DRAWS,
    SAMPLER_NAMES,
    settings_for,
)

__all__ = ["ROTATION_PARAMETERS", "SAMPLER_NAMES", "fit_posterior"]
from bayesik.bayes.standardise import (
    prior_standardisation,
    standardise,
    to_translation_coordinates,
)
from bayesik.ls import LSResult
from bayesik.models import marker_noise_scale
from bayesik.observation import ChainObservation, RotationObservation

ROTATION_PARAMETERS = ("cor", "translation")
"""How a rotation is parameterised: by its CoR ``(rx, ry, dphi)`` (ours) or by the
translation of ``x -> R x + d``, ``(dx, dy, dphi)`` (the 2019/2021 code's)."""


def _in_double_precision(function):
    """``function`` run with JAX's 64-bit floats on, for that call (and thread) only."""

    @functools.wraps(function)
    def run(*args, **kwargs):
        with jax.enable_x64(True):
            return function(*args, **kwargs)

    return run


@_in_double_precision
def fit_posterior(
    obs: ChainObservation | RotationObservation,
    *,
    prior="vague",
    sampler: str = "default",
    seed: int = 0,
    pose_ids=None,
    centre: LSResult | None = None,
    oracle_noise=None,
    oracle_pose=None,
    n_chains: int = 4,
    chunk_size: int = 1024,
    fallback: bool = True,
    progress: bool = False,
    use_likelihood: bool = True,
    rotation_parameters: str = "cor",
) -> Posterior:
    """B-IK: posterior draws of every pose in ``obs``.

    Parameters
    ----------
    obs : ChainObservation or RotationObservation
    prior : str or prior object
        A name from :data:`bayesik.bayes.priors.PRIOR_NAMES` or an instance
        (e.g. :class:`~bayesik.bayes.priors.Custom`).
    sampler : {"default", "imh", "nuts", "metropolis-paper"}
    seed : int
    pose_ids : array of int, optional
        Identifies each pose's random stream (default ``arange(n)``): pass the
        simulation or frame indices so results do not depend on batching.
    centre : LSResult, optional
        The LS result the prior centres on (default: ``ls`` on ``obs``). If it
        has a Laplace covariance, the sampler is standardised on it too.
    oracle_noise, oracle_pose : optional
        Named oracles for the priors that use the truth (see :mod:`bayesik.oracle`).
    n_chains : int
    chunk_size : int
        Poses per compiled call (memory is proportional to it).
    fallback : bool
        For the default sampler: run a pilot beside the first pass and
        resample every pose whose pilot mixes too slowly with a four times
        longer IMH chain (``sample_stats["extended"]``), and every pose whose
        IMH proposal does not fit (Pareto k-hat over 0.7) with NUTS
        (``sample_stats["fallback"]``), unless the pose has a single residual
        degree of freedom; the draws' own diagnostics decide nothing (see
        :mod:`bayesik.bayes.fallback`). Under the vague prior, a rotation whose
        LS turn is not resolved from zero goes to NUTS too
        (``sample_stats["unresolved_turn"]``).
    progress : bool
        Show a progress bar on stderr.
    use_likelihood : bool
        False samples the prior alone (a prior check): the markers are then
        used only through what the prior itself uses (e.g. the LS centre).
    rotation_parameters : {"cor", "translation"}
        For a rotation: the parameters the prior is on and the draws are of,
        the CoR ``(rx, ry, dphi)`` or, as in the 2019/2021 code, the translation
        ``(dx, dy, dphi)`` of ``x -> R x + d`` (then ``centre`` and
        ``oracle_pose`` given as CoR are converted). Either way the sampler
        moves in translation coordinates.

    Returns
    -------
    Posterior
    """
    prior = prior_by_name(prior) if isinstance(prior, str) else prior
    kind = obs.model.kind
    name = DEFAULT_SAMPLER if sampler == "default" else sampler
    settings_for(name, kind)  # refuses an unknown name early
    if rotation_parameters not in ROTATION_PARAMETERS:
        raise ValueError(
            f"unknown rotation_parameters {rotation_parameters!r}; "
            f"choose one of {', '.join(ROTATION_PARAMETERS)}"
        )
    rotation = kind == "rotation"
    translation = rotation and rotation_parameters == "translation"
    cor_params = rotation and not translation
    # standardise on the given centre when it carries a Laplace fit (e.g. the
    # best of several LS starts), else on a fresh ``ls`` fit
    has_laplace = (
        centre is not None
        and centre.cov is not None
        and centre.q.shape == (obs.n_poses, obs.model.n_params)
    )
    laplace = centre if has_laplace else ls.estimate("ls", obs)
    centre = laplace if centre is None else centre
    param_names = obs.model.param_names
    own_laplace = laplace  # in the model's own parameters (a rotation's CoR)
    if translation:
        laplace, centre = ls.as_translation(laplace), ls.as_translation(centre)
        param_names = ls.TRANSLATION_PARAM_NAMES
        if oracle_pose is not None:
            oracle_pose = oracle_pose.transformed(ls.translation_pose)
    angle_mask = obs.model.angle_mask
    truth_uses = getattr(prior, "truth_uses", None)  # a user's own prior may not say
    if truth_uses is not None:
        truth_uses(oracle_noise, oracle_pose)  # refuses a missing or unused oracle
    prior_rows = prior.arrays(angle_mask, centre, laplace, oracle_noise, oracle_pose)
    scale = marker_noise_scale(obs.model)
    if scale != 1.0 and getattr(prior, "sigma_range_m", None) is not None:
        # a custom sigma range is the marker noise's; the likelihood's sd is the residual's
        prior_rows = prior_rows._replace(
            log_sigma_low=prior_rows.log_sigma_low - np.log(scale),
            log_sigma_high=prior_rows.log_sigma_high - np.log(scale),
        )
    stats = (
        likelihood.chain_plate_stats(obs)
        if kind == "chain"
        else likelihood.rotation_plate_stats(obs)
    )
    n_coords = stats.n_coords.astype(float)
    # a bound is a plane of the sampler's coordinates except on a rotation's CoR
    foldable = np.arange(obs.model.n_params) >= 2 if cor_params else None
    standard = (
        standardise(laplace, prior_rows, n_coords, foldable)
        if use_likelihood
        else prior_standardisation(prior_rows)
    )
    if use_likelihood and standard.folded:
        # where a bound excludes the LS estimate: the Laplace fit taken where the
        # posterior's mass is, at the LS fit restricted to the bound
        moved = relinearised(obs, own_laplace, standard, translation)
        if moved is not None:
            standard = standardise(moved, prior_rows, n_coords, foldable)
    if kind == "chain" and use_likelihood:
        # the root's sampler coordinates at the markers' centroid (no banana),
        # except where a bound on the root's position is folded across: that
        # bound is a plane of the root's coordinates, not the centroid's
        on_root = (standard.fold_index == 0) | (standard.fold_index == 1)
        standard = standard._replace(centroid=np.where(on_root, 0.0, 1.0))
    if cor_params:
        # about the before-frame's marker centroid (data): no banana in u
        standard = to_translation_coordinates(standard, stats.local_mean[:, 0])
    spec_fields = {
        "kind": kind,
        "lengths_m": tuple(obs.model.lengths_m) if kind == "chain" else (),
        "cor_params": cor_params,
        "translation_measure": cor_params and _on_translation(prior_rows),
        # the likelihood's sd is the residual's; a rotation's carries both frames'
        # noise, and sigma is drawn as the marker noise sd (RotationModel.noise_frames)
        "noise_scale": scale,
    }
    options = SamplingOptions(
        sampler, seed, pose_ids, n_chains, chunk_size, fallback, progress, use_likelihood
    )
    # flat on the translation, a turn not resolved from zero leaves the CoR's
    # posterior heavy-tailed out to its box, which the IMH draws too wide: NUTS
    # draws those poses, decided from the LS fit alone
    unresolved = ~turn_resolved(own_laplace) if spec_fields["translation_measure"] else None
    return sample_posterior(
        spec_fields,
        stats,
        prior_rows,
        standard,
        param_names,
        angle_mask,
        prior.name,
        options,
        unresolved_turn=unresolved,
    )


def _on_translation(rows) -> bool:
    """Whether a rotation's prior rows weight the CoR's box to be flat on the
    translation (:attr:`PriorArrays.translation_measure`), for all poses or none."""
    measure = rows.translation_measure
    if measure is None:
        return False
    measure = np.asarray(measure, dtype=bool)
    if measure.any() and not measure.all():
        raise ValueError("a prior's translation_measure must hold for every pose or none")
    return bool(measure.all())


class SamplingOptions(NamedTuple):
    """How :func:`sample_posterior` samples: the arguments of :func:`fit_posterior`
    of the same names."""

    sampler: str = "default"
    seed: int = 0
    pose_ids: object = None
    n_chains: int = 4
    chunk_size: int = 1024
    fallback: bool = True
    progress: bool = False
    use_likelihood: bool = True


@_in_double_precision
def sample_posterior(
    spec_fields: dict,
    stats,
    prior_rows,
    standard,
    param_names,
    angle_mask,
    prior_name: str,
    options: SamplingOptions,
    unresolved_turn=None,
) -> Posterior:
    """Steps 2 and 3 of :func:`fit_posterior` for any model: the first pass of the
    sampler on the standardised posterior, then the fallback; ``spec_fields``
    holds the model's part of the :class:`ProgramSpec` (``kind``,
    ``lengths_m``, ``cor_params``). ``unresolved_turn`` (n,) bool, optional: the
    rotations whose turn the LS fit does not resolve from zero, which the
    default sampler gives to NUTS (``sample_stats["unresolved_turn"]``)."""
    sampler, seed, pose_ids, n_chains, chunk_size, fallback, progress, use_likelihood = options
    if n_chains < 2:
        raise ValueError("at least 2 chains are needed for R-hat")
    configure_compilation_cache()
    name = DEFAULT_SAMPLER if sampler == "default" else sampler
    n_coords = np.asarray(stats.n_coords, dtype=float)
    n_poses, p = len(n_coords), len(param_names)
    pose_ids = np.arange(n_poses) if pose_ids is None else np.asarray(pose_ids)
    if pose_ids.shape != (n_poses,):
        raise ValueError(f"pose_ids must have shape ({n_poses},), got {pose_ids.shape}")
    inputs = SamplerInputs(stats, prior_rows, standard, n_coords, pose_keys(seed, pose_ids))
    # the draws per chain, decided once for the call (first pass and
    # resamplings alike) from the pose prior's families: the same for every
    # pose under every bayesik prior
    terms = prior_parts(prior_rows)
    flat = use_likelihood and terms == ("uniform",)
    routed = fallback and use_likelihood and sampler == "default"
    spec = ProgramSpec(
        **spec_fields,
        sampler=name,
        n_chains=n_chains,
        use_likelihood=use_likelihood,
        prior_terms=terms,
        n_draws=FLAT_PRIOR_DRAWS if flat else None,
        folded=standard.folded,
        # the default sampler's routing is decided by a pilot run of its own
        pilot=PILOT_DRAWS if routed else 0,
    )
    found = np.empty((3, n_poses, p + 1))  # R-hat, bulk ESS, tail ESS

    def finish(theta, index):
        # a batch's draws (poses, p + 1, chains, draws) and their diagnostics,
        # computed while the next batch samples
        unusable = ~standard.ok[index]
        if unusable.any():
            theta = np.array(theta)  # writable
            theta[unusable] = np.nan
        found[:, index] = diagnostics.summary(theta)
        return theta

    draws, chain_stats, duration, compile_s = run_sampler(
        spec, inputs, chunk_size, progress, finish=finish
    )
    if routed:
        chain_stats["pilot_mixes"] = pilot_mixes(chain_stats.pop("pilot_draws"), spec)
        chain_stats["low_dof"] = low_dof(inputs, p)
        if unresolved_turn is not None:
            chain_stats["unresolved_turn"] = np.asarray(unresolved_turn, dtype=bool)
    chain_stats["extended"] = np.zeros(n_poses, dtype=bool)
    chain_stats["fallback"] = np.zeros(n_poses, dtype=bool)
    chain_stats["identifiable"] = standard.ok
    posterior = Posterior(
        name,
        prior_name,
        param_names,
        angle_mask,
        np.moveaxis(draws[:, :p], 1, -1),
        draws[:, p],
        duration,
        compile_s,
        chain_stats,
        tuple(found),  # each row's numbers do not depend on its batch (tested)
    )
    if routed:
        posterior = fall_back(posterior, spec, inputs, chunk_size, progress)
    return posterior
