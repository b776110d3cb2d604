"""What every sampler of :mod:`bayesik.bayes.samplers` shares: its interface.

Each sampler module offers

    sample_chain(rng_key, logdensity_fn, z0, settings, shape, output_fn) -> (draws, stats)

running one chain in the standardised coordinates ``z`` (where the posterior is
close to N(0, I)): ``logdensity_fn`` takes a point of shape (dim,) or, for the
samplers that evaluate many at once, points components first (dim, m);
``shape`` is the :class:`ProposalShape` the standardisation found (samplers
that do not use it ignore it); ``output_fn`` maps points (dim, m) to what is
kept of them (k, m), e.g. the model's parameters. ``draws`` are ``output_fn``
of the chain's kept positions, components first, shape (k, n_draws); ``stats``
a dict of scalar chain statistics. :mod:`bayesik.bayes.program` vmaps
``sample_chain`` once over every pose's chains.
"""

from __future__ import annotations

from typing import NamedTuple


class ProposalShape(NamedTuple):
    """How the posterior of ``z = (z_q, z_s)`` departs from N(0, I), per pose.

    ``sd_s``: how the pose's spread scales with sigma (``exp(sd_s z_s)``);
    ``shift`` (dim - 1,): how the pose's mean moves with ``z_s``;
    ``noise_shape``: the ``k`` of ``sigma^-2 ~ Gamma(k)`` where the likelihood
    alone sets the noise (0: none); ``fold``: None, or ``(normal, offset,
    scale, power)``, a prior's bound as the half-space ``normal . z <= offset``
    across which the IMH proposal is folded (a zero normal: no bound), with the
    scale of its spread across the bound (see
    :meth:`~bayesik.bayes.standardise.Standardisation.fold_plane`).
    """

    sd_s: object = 0.0
    shift: object = 0.0
    noise_shape: object = 0.0
    fold: object = None


NO_SHAPE = ProposalShape()
"""The default shape: the posterior taken as N(0, I)."""


def identity(points):
    """The default ``output_fn``: the points themselves."""
    return points
