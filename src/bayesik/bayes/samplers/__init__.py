"""MCMC samplers for one pose's chain, in standardised coordinates.

Every module offers ``sample_chain(rng_key, logdensity_fn, z0, settings,
shape, output_fn)`` with the interface of :mod:`.base`, built on BlackJAX
kernels under ``jax.lax.scan``; :mod:`bayesik.bayes.program` vmaps it over
chains and poses.

====================  =======================================================
name                  what it is
====================  =======================================================
``imh`` (default)     independence Metropolis-Hastings (``blackjax.irmh``,
                      computed vectorised) with a proposal shaped like the
                      posterior by the Laplace fit
``nuts``              BlackJAX NUTS with Stan-style window adaptation
``metropolis-paper``  random-walk Metropolis with the paper's budgets
====================  =======================================================
"""
