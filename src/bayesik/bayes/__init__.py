"""Bayesian IK: priors, log-densities, samplers and posterior summaries.

None of these modules may import :mod:`bayesik.simulate` or :mod:`bayesik.study`;
the truth reaches a prior only through a named oracle from :mod:`bayesik.oracle`.
"""

from bayesik.bayes.fit import SAMPLER_NAMES, fit_posterior
from bayesik.bayes.posterior import Posterior
from bayesik.bayes.priors import PRIOR_NAMES, Custom, Normal, StudentT, Uniform, prior_by_name

__all__ = [
    "PRIOR_NAMES",
    "SAMPLER_NAMES",
    "Custom",
    "Normal",
    "Posterior",
    "StudentT",
    "Uniform",
    "fit_posterior",
    "prior_by_name",
]
