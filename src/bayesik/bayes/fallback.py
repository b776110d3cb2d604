"""The default sampler's fallback: poses its pilot finds hard are drawn again.

The first pass runs, beside its IMH chains, a pilot: the same chains a
quarter as long (:data:`~bayesik.bayes.settings.PILOT_DRAWS` draws each) on a
random stream of their own. A pose whose IMH proposal does not fit (a Pareto
k-hat of the first pass's importance ratios over
:data:`~bayesik.bayes.settings.PARETO_K_MAX`, ``sample_stats["pareto_k"]``) is
drawn again by NUTS (``nuts-fallback``, ``sample_stats["fallback"]``); one
whose pilot mixes too slowly (R-hat over :data:`~bayesik.bayes.settings.PILOT_RHAT_MAX`, or bulk or
tail ESS under :data:`~bayesik.bayes.settings.FALLBACK_ESS` scaled to the
pilot's length) by the IMH chain four times as long (``imh-extended``,
``sample_stats["extended"]``). Every other pose keeps its first-pass draws,
and every resampled pose its new draws, whatever their own diagnostics say
(``fit`` flags those that fail).

Why the pilot, and not the first pass's own R-hat and ESS: a pose whose IMH chain
happened to visit the far tails (where a proposal a little too light makes it
stick) is the one whose R-hat and ESS fail. Replacing exactly those runs and
keeping the rest keeps the runs that under-visited the tails: at sigma = 10 mm
that narrowed chain1's 95% intervals by 1.7-1.9% (SE 0.3%) while plain IMH and
NUTS were within 0.1% (``bayesik validate``, check 6a). Deciding on an
independent run leaves the kept draws' distribution what it is. The k-hat is
the first pass's own, from its 4 x 520 importance ratios: the pilot's 4 x 148
make too noisy an estimate (1.0-1.5% of the paper's poses over 0.7 against
0-0.1%, each sending a pose to NUTS), and routing on it showed no bias
(chain1 at 10 mm: 95% widths -1.68% with it, -1.75% without, SE 0.3%, both
from the R-hat/ESS replacement).

A rotation whose turn its LS fit does not resolve from zero
(``sample_stats["unresolved_turn"]``, :func:`bayesik.bayes.priors.turn_resolved`)
goes to NUTS too: flat on the translation its CoR's posterior is heavy-tailed
out to the prior's 1 km box. On check 6a's five such poses (10 mm noise, 32
seeds each) the extended IMH drew the CoR's 95% intervals 40-60% too wide
and the default sampler's mix of routes 4-22%, where NUTS was within 1.4%.
That is decided from the LS fit alone, so it selects nothing; ``sampler="imh"``
and ``fallback=False`` do not do it.

Poses with fewer than :data:`~bayesik.bayes.settings.NUTS_MIN_DOF` residual
degrees of freedom, which NUTS does not converge either, are never given to
NUTS (the longer IMH chain draws them if their pilot mixes slowly).
Resampled poses run in batches of exactly :data:`RESAMPLE_BATCH` (padded), so
each model compiles one program per resampler, whatever the number of poses.
"""

from __future__ import annotations

import numpy as np

from bayesik.bayes import diagnostics
from bayesik.bayes.posterior import Posterior
from bayesik.bayes.prior_density import prior_parts
from bayesik.bayes.program import ProgramSpec
from bayesik.bayes.schedule import SamplerInputs, run_sampler
from bayesik.bayes.settings import (
    FALLBACK_ESS,
    NUTS_MIN_DOF,
    PARETO_K_MAX,
    PILOT_RHAT_MAX,
    settings_for,
)
from bayesik.bayes.standardise import residual_dof

RESAMPLE_BATCH = {"imh-extended": 8, "nuts-fallback": 8}
"""Poses per resampling batch. Small, as a few poses in a hundred are resampled
under the paper's designs: each padded slot costs a pose's sampling."""

STEPS = (
    ("imh-extended", "extended", True),
    ("nuts-fallback", "fallback", False),
)
"""The resamplers: the statistic that marks the poses each drew, and whether it
folds its proposal across a cutting bound (NUTS has no proposal: given the
fold it would only compile a second program)."""


def low_dof(inputs: SamplerInputs, n_params: int) -> np.ndarray:
    """Poses (n,) with fewer than ``NUTS_MIN_DOF`` residual degrees of freedom, which
    NUTS is never given (``sample_stats["low_dof"]``)."""
    return residual_dof(inputs.n_coords, n_params, inputs.prior_rows) < NUTS_MIN_DOF


def pilot_mixes(pilot_draws: np.ndarray, spec: ProgramSpec) -> np.ndarray:
    """Poses (n,) whose pilot run passes R-hat and ESS, from its draws (n, p + 1,
    chains, draws); ``spec`` is the first pass's (for its length)."""
    first_draws = settings_for(spec.sampler, spec.kind, spec.n_draws)[1].n_draws
    ess_min = FALLBACK_ESS * pilot_draws.shape[-1] / first_draws
    rhat, bulk, tail = diagnostics.summary(np.asarray(pilot_draws))
    with np.errstate(invalid="ignore"):
        return (
            np.all(rhat <= PILOT_RHAT_MAX, axis=-1)
            & np.all(bulk >= ess_min, axis=-1)
            & np.all(tail >= ess_min, axis=-1)
        )


def fall_back(
    posterior: Posterior,
    spec: ProgramSpec,
    inputs: SamplerInputs,
    chunk_size: int,
    progress: bool = False,
) -> Posterior:
    """``posterior`` with every pose whose pilot failed drawn again (see the module doc).

    ``spec`` and ``inputs`` are those of the first pass (its sampler is
    replaced by each step's); a pose the standardisation found unusable is
    never resampled.
    """
    stats = posterior.sample_stats
    usable = inputs.standard.ok
    mixes = np.asarray(stats["pilot_mixes"], dtype=bool)
    with np.errstate(invalid="ignore"):  # NaN, inf: no fit to speak of
        fits = np.asarray(stats["pareto_k"], dtype=float) <= PARETO_K_MAX
    unresolved = np.asarray(stats.get("unresolved_turn", np.zeros(len(fits))), dtype=bool)
    to_nuts = (~fits | unresolved) & ~np.asarray(stats["low_dof"], dtype=bool) & usable
    chosen = {"imh-extended": ~mixes & ~to_nuts & usable, "nuts-fallback": to_nuts}
    for sampler, mark, folds in STEPS:
        if not chosen[sampler].any():
            continue
        index = np.flatnonzero(chosen[sampler])
        rows = inputs.subset(index)
        step = spec._replace(
            sampler=sampler,
            prior_terms=prior_parts(rows.prior_rows),
            folded=folds and rows.standard.folded,
            pilot=0,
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
