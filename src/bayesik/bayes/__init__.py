"""Bayesian IK: priors, log-densities, samplers and posterior summaries.

=======================  =====================================================
module                   what it holds
=======================  =====================================================
:mod:`.fit`              :func:`fit_posterior`, the entry point
:mod:`.priors`           the priors, each stating what it uses
:mod:`.likelihood`       the Gaussian marker likelihood, per plate
:mod:`.standardise`      the coordinates the samplers move in
:mod:`.bounds`           the Laplace fit where a prior's bound excludes the LS
:mod:`.program`          the compiled program over poses and chains
:mod:`.schedule`         batches, padding, pipelining
:mod:`.fallback`         the default sampler's resampling of failed poses
:mod:`.settings`         the samplers by name and their settings
:mod:`.samplers`         the samplers, one interface
:mod:`.posterior`        :class:`Posterior`: draws, summaries, export
:mod:`.diagnostics`      R-hat and ESS, batched
=======================  =====================================================

None of these modules may import :mod:`bayesik.truth`, :mod:`bayesik.simulate`
or :mod:`bayesik.study`, directly or through another; the truth reaches a
prior only through a named oracle from :mod:`bayesik.oracle`.

The names below are loaded on first use, so that importing a module of this
package that needs no JAX (e.g. :mod:`.diagnostics`) does not load JAX.
"""

from bayesik._lazy import lazy_exports

_EXPORTS = {
    "SAMPLER_NAMES": "bayesik.bayes.settings",
    "fit_posterior": "bayesik.bayes.fit",
    "Posterior": "bayesik.bayes.posterior",
    "PRIOR_NAMES": "bayesik.bayes.priors",
    "Custom": "bayesik.bayes.priors",
    "Normal": "bayesik.bayes.priors",
    "StudentT": "bayesik.bayes.priors",
    "Uniform": "bayesik.bayes.priors",
    "Rigid3DCustom": "bayesik.bayes.rigid3d",
    "prior_by_name": "bayesik.bayes.priors",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
