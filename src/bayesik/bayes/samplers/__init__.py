"""MCMC samplers for one pose's chain, in standardised coordinates.

Each module offers ``sample_chain(rng_key, logdensity_fn, z0, settings)`` which
runs one chain of BlackJAX kernels under ``jax.lax.scan`` and returns
``(draws, stats)``: draws of shape (n_draws, dim) and a dict of scalar chain
statistics. :mod:`bayesik.bayes.fit` vmaps them over chains and poses.

==================  =======================================================
name                what it is
==================  =======================================================
``imh`` (default)   independence Metropolis-Hastings (``blackjax.irmh``)
                    with a multivariate-t proposal from the Laplace fit
``nuts``            BlackJAX NUTS with Stan-style window adaptation
``metropolis-paper``  random-walk Metropolis with the paper's budgets
==================  =======================================================
"""
