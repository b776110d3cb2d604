"""The default sampler on rotations whose turn is not resolved from zero (issue 20).

At 10 mm noise a turn that is not resolved from zero leaves the angle's
posterior wide. About the LS CoR, the likelihood's centre in the sampler's
translation coordinates sweeps an arc of the plate's distance from the CoR as
the angle moves (a banana): the IMH proposal did not fit and NUTS drew the
CoR's and the turn's tails with a tail ESS of 10-25% of its draws, which
widened check 6a's 95% intervals by 1.5% there. About the before-frame's
marker centroid the centre does not move with the angle.
"""

import numpy as np
import pytest

from bayesik import ls
from bayesik.bayes import fit as fit_module
from bayesik.bayes import fit_posterior
from bayesik.bayes.priors import turn_resolved
from bayesik.bayes.settings import PARETO_K_MAX
from bayesik.bayes.standardise import to_translation_coordinates
from bayesik.models import model_by_name
from bayesik.simulate import simulate
from bayesik.validate import tails

PARETO_K_GOOD = 0.5
"""Vehtari et al.: below this k-hat the importance ratios have a finite variance."""


def _about_the_cor(standard, anchor):
    return to_translation_coordinates(standard)  # the anchor the CoR of the LS fit


@pytest.mark.slow
def test_unresolved_turns_are_sampled_about_the_marker_centroid(monkeypatch):
    model = model_by_name("rotation")
    _, obs = simulate(model, tails.HIGH_NOISE, 40, seed=7)
    unresolved = ~turn_resolved(ls.estimate("ls", obs))
    assert unresolved.sum() >= 10
    obs = obs.subset(np.flatnonzero(unresolved))
    k_centroid = fit_posterior(obs, sampler="imh", seed=1).sample_stats["pareto_k"]
    monkeypatch.setattr(fit_module, "to_translation_coordinates", _about_the_cor)
    k_cor = fit_posterior(obs, sampler="imh", seed=1).sample_stats["pareto_k"]
    # the Laplace proposal fits the posterior about the centroid, not about the CoR
    assert np.median(k_centroid) < PARETO_K_GOOD < np.median(k_cor)
    assert np.mean(k_centroid <= PARETO_K_MAX) > np.mean(k_cor <= PARETO_K_MAX)
