"""The samplers by name, and the settings each runs with."""

from __future__ import annotations

from bayesik.bayes.posterior import ESS_MIN
from bayesik.bayes.samplers import imh, metropolis, nuts

SAMPLER_NAMES = ("default", "imh", "nuts", "metropolis-paper")
"""What ``fit_posterior(sampler=...)`` takes."""

DEFAULT_SAMPLER = "imh"
"""The sampler ``default`` runs, then resamples from (see :mod:`bayesik.bayes.fallback`)."""

FALLBACK_ESS = ESS_MIN
"""The default sampler resamples a pose whose pilot's bulk or tail ESS, scaled to
the first pass's length, is below this."""

POSE_DOF = 0.0
"""Degrees of freedom of the per-pose IMH proposal's pose component given sigma
(``IMHSettings.q_dof``; 0: normal)."""

EXTENDED_IMH = imh.IMHSettings(n_warmup=4 * imh.DEFAULT.n_warmup, thin=4)
"""The resampling of a pose whose pilot mixes too slowly: the same IMH chain four
times as long, thinned to the same number of draws (cheap: no gradient, no tree)."""

FALLBACK_NUTS = nuts.NUTSSettings(n_warmup=500, n_draws=imh.DEFAULT.n_draws)
"""The last resampling: NUTS, adapted in the standardised coordinates (where
500 warm-up steps suffice) and drawing as many draws as the default sampler."""

PARETO_K_MAX = 0.7
"""The default sampler's IMH proposal fits a pose when the Pareto k-hat of its
importance ratios (pooled over the chains: ``sample_stats["pareto_k"]``) is at
most this (Vehtari et al. 2024: above it importance sampling is unreliable at
any practical sample size). Above it the proposal's tails are lighter than the
posterior's, the chain mixes badly there without R-hat seeing it, and the
fallback gives the pose to NUTS. With chains sampled at their markers'
centroid (:func:`bayesik.bayes.program.build_program`), of 1000 code-2021 poses
(4 x 500 draws) none exceeds it in chain1, chain2 and the rotation (largest
-0.01, 0.67, -0.03) and 0.2% do in chain3 (largest 0.84; 0 and 0.57 before);
at sigma = 10 mm none, 6.5%, 7.2% and 0.4% do (16.5%, 7.9%, 10.5% and 0.4%
before) (``benchmarks/bench_proposal_tails.py``)."""

PILOT_DRAWS = 128
"""Draws per chain of the default sampler's pilot: the same IMH chains, shorter,
on a stream of their own, run beside the first pass in the same program. Their
diagnostics decide whether the first pass's draws are kept or the pose is drawn
again, so that decision never looks at the draws kept (see
:mod:`bayesik.bayes.fallback`)."""

PILOT_RHAT_MAX = 1.03
"""The pilot passes with R-hat at most this (its chains are a quarter as long
as the first pass's, and R-hat's noise grows as they shorten), bulk and tail
ESS at least ``FALLBACK_ESS`` scaled by its length over the first pass's, and
a Pareto k-hat of its importance ratios at most ``PARETO_K_MAX``."""

NUTS_MIN_DOF = 2
"""The NUTS fallback resamples only poses with at least this many residual degrees
of freedom (observed coordinates less parameters less the noise prior's slope).
With one (a 4-marker body missing two markers), sigma's posterior falls off
only as 1 / sigma up to the noise prior's bound, and the pose spreads with it:
a funnel that NUTS converged in none of 84 such poses, drawing no better than
the extended IMH chain, at the price of its own program (``benchmarks/bench_low_dof.py``)."""

FLAT_PRIOR_DRAWS = 500
"""Draws per chain of the default sampler when the pose prior is flat (uniform
families only, no joint factor). There the likelihood shapes the posterior and
the IMH proposal's log-gamma noise component fits it, so 500 draws per chain
reach bulk ESS >= 1000 in as many poses as 600 did with the logistic alone
(``benchmarks/bench_proposal.py`` measures both). Under other priors the chain
keeps ``imh.DEFAULT.n_draws``. The few flat-prior poses where the logistic
stays (a noise prior that excludes sigma-hat) draw 500 too; the fallback
resamples those that fall below :data:`FALLBACK_ESS`."""

FLAT_PRIOR_SAMPLERS = ("imh", "imh-extended", "nuts-fallback")
"""The default sampler and its resamplings: they draw as many draws as each other."""


def settings_for(sampler: str, kind: str, n_draws: int | None = None):
    """The sampler module and settings of ``sampler`` (a name of :data:`SAMPLER_NAMES`,
    less ``default``, or a resampling: ``imh-extended``, ``nuts-fallback``) for a model
    of ``kind``; ``n_draws`` replaces the draws per chain of :data:`FLAT_PRIOR_SAMPLERS`."""
    if sampler == "imh":
        module, settings = imh, imh.IMHSettings(q_dof=POSE_DOF)
    elif sampler == "imh-extended":
        module, settings = imh, EXTENDED_IMH._replace(q_dof=POSE_DOF)
    elif sampler == "nuts":
        module, settings = nuts, nuts.NUTSSettings()
    elif sampler == "nuts-fallback":
        module, settings = nuts, FALLBACK_NUTS
    elif sampler == "metropolis-paper":
        budget = metropolis.ROTATION_BUDGET if kind == "rotation" else metropolis.POSTURE_BUDGET
        module, settings = metropolis, budget
    else:
        raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLER_NAMES)}")
    if sampler in FLAT_PRIOR_SAMPLERS and n_draws is not None:
        settings = settings._replace(n_draws=n_draws)
    return module, settings
