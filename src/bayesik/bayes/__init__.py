"""Bayesian IK: priors, log-densities, samplers and posterior summaries.

None of these modules may import :mod:`bayesik.simulate` or :mod:`bayesik.study`;
the truth reaches a prior only through a named oracle from :mod:`bayesik.oracle`.
"""
