"""The default sampler's fallback: poses whose diagnostics fail are drawn again.

First with the same IMH chain four times as long (``imh-extended``,
``sample_stats["extended"]``), then, where that fails too or the IMH proposal
does not fit the pose (its Pareto k-hat, ``sample_stats["pareto_k"]``), with
NUTS (``nuts-fallback``, ``sample_stats["fallback"]``), except poses with fewer
than :data:`~bayesik.bayes.settings.NUTS_MIN_DOF` residual degrees of freedom,
which NUTS does not converge either (they keep the longer IMH chain's draws,
and their diagnostics say they failed). Resampled poses run in batches of
exactly :data:`RESAMPLE_BATCH` (padded), so each model compiles one program
per resampler, whatever the number of failed poses.
"""

from __future__ import annotations

import numpy as np

from bayesik.bayes.posterior import RHAT_MAX, Posterior
from bayesik.bayes.prior_density import prior_parts
from bayesik.bayes.program import ProgramSpec
from bayesik.bayes.schedule import SamplerInputs, run_sampler
from bayesik.bayes.settings import FALLBACK_ESS, NUTS_MIN_DOF, PARETO_K_MAX
from bayesik.bayes.standardise import residual_dof

RESAMPLE_BATCH = {"imh-extended": 8, "nuts-fallback": 8}
"""Poses per resampling batch. Small, as a few poses in a thousand fail: each
padded slot costs a pose's sampling."""

STEPS = (
    ("imh-extended", "extended", 0, True, False),
    ("nuts-fallback", "fallback", NUTS_MIN_DOF, False, True),
)
"""The resamplers in order: the statistic that marks the poses each drew, the
fewest residual degrees of freedom of a pose it resamples, whether it folds
its proposal across a cutting bound (NUTS has no proposal: given the fold it
would only compile a second program), and whether it also takes the poses
whose IMH proposal does not fit (Pareto k-hat over
:data:`~bayesik.bayes.settings.PARETO_K_MAX`): the longer IMH chain has the
same proposal, so those go to NUTS alone."""


def proposal_misfit(posterior: Posterior) -> np.ndarray:
    """Poses whose last IMH pass had a Pareto k-hat over ``PARETO_K_MAX`` (n,)."""
    k = np.asarray(posterior.sample_stats.get("pareto_k", np.zeros(posterior.n_poses)))
    with np.errstate(invalid="ignore"):
        return ~(k <= PARETO_K_MAX)  # NaN, inf: no fit to speak of


def fall_back(
    posterior: Posterior,
    spec: ProgramSpec,
    inputs: SamplerInputs,
    chunk_size: int,
    progress: bool = False,
) -> Posterior:
    """``posterior`` with every pose that fails R-hat or ESS drawn again, step by step.

    ``spec`` and ``inputs`` are those of the first pass (its sampler is
    replaced by each step's); a pose the standardisation found unusable is
    never resampled.
    """
    dof = residual_dof(inputs.n_coords, posterior.draws.shape[-1], inputs.prior_rows)
    for sampler, mark, min_dof, folds, tails in STEPS:
        failed = ~posterior.converged(RHAT_MAX, FALLBACK_ESS)
        if tails:
            failed |= proposal_misfit(posterior)
        failed &= inputs.standard.ok
        failed &= dof >= min_dof
        if not failed.any():
            continue
        index = np.flatnonzero(failed)
        rows = inputs.subset(index)
        step = spec._replace(
            sampler=sampler,
            prior_terms=prior_parts(rows.prior_rows),
            folded=folds and rows.standard.folded,
        )
        theta, stats, duration, compile_s = run_sampler(
            step, rows, chunk_size, progress, fixed_batch=RESAMPLE_BATCH[sampler]
        )
        n_draws = posterior.draws.shape[2]
        if theta.shape[-1] < n_draws:
            raise RuntimeError(f"the {sampler} resampling drew fewer draws than the first pass")
        posterior = posterior.with_resampled(
            index, theta[..., -n_draws:], stats, duration, compile_s, mark
        )
    return posterior
