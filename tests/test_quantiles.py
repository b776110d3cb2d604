"""The reported quantiles' estimator (bayesik.bayes.quantiles)."""

import numpy as np

from bayesik.bayes.quantiles import draw_quantile


def test_the_median_unbiased_95_interval_is_not_pulled_in_as_numpy_s_default_is():
    # 20000 replicates of 2000 normal draws (the default sampler's 4 x 500): the
    # width's mean error has an SE of 0.015% of the width
    rng = np.random.default_rng(0)
    true_width = 2 * 1.959963984540054
    ours, linear = [], []
    for _ in range(40):
        draws = rng.standard_normal((500, 2000))
        low, high = draw_quantile(draws, [0.025, 0.975], axis=1)
        ours.append(high - low)
        low, high = np.quantile(draws, [0.025, 0.975], axis=1)
        linear.append(high - low)
    ours_error = np.concatenate(ours).mean() / true_width - 1
    linear_error = np.concatenate(linear).mean() / true_width - 1
    assert abs(ours_error) < 0.0006  # +0.04% expected
    assert -0.0028 < linear_error < -0.0016  # -0.22% expected
