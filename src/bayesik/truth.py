"""Ground truth of simulated poses.

Only :mod:`bayesik.simulate` creates a :class:`Truth`, and only
:mod:`bayesik.study` holds one next to an observation. It shares no base class
with the observation types, and the estimators in :mod:`bayesik.ls` and
:mod:`bayesik.bayes` never import this module, directly or through another
(a test checks); they receive the truth only as a named oracle of
:mod:`bayesik.oracle`, built here by :func:`from_truth`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik import oracle


@dataclass(frozen=True, eq=False)
class Truth:
    """True parameters of simulated poses.

    Parameters
    ----------
    q : ndarray, shape (n_poses, n_params)
        True parameters (m, rad), in the order of ``param_names``.
    sigma_m : ndarray, shape (n_poses,)
        True marker noise standard deviation (m).
    param_names : tuple of str
    sim : ndarray of int, shape (n_poses,)
        Index of each pose in its study (fixes its random stream).
    """

    q: np.ndarray
    sigma_m: np.ndarray
    param_names: tuple[str, ...]
    sim: np.ndarray

    def __post_init__(self):
        for name in ("q", "sigma_m", "sim"):
            array = np.array(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_poses(self) -> int:
        return self.q.shape[0]

    def subset(self, index) -> Truth:
        return Truth(self.q[index], self.sigma_m[index], self.param_names, self.sim[index])


def from_truth(truth: Truth, kind: type):
    """Build the named oracle ``kind`` (OracleStart, OracleNoise or OraclePose) from a Truth.

    The only way an estimator can be handed anything of the truth, on purpose
    (see :mod:`bayesik.oracle`).
    """
    if not isinstance(truth, Truth):
        raise TypeError(f"an oracle is built from a Truth, got {type(truth).__name__}")
    values = truth.sigma_m if kind is oracle.OracleNoise else truth.q
    return oracle._issue(kind, values)
