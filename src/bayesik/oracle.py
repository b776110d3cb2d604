"""Named oracles: the only way truth may reach an estimator, on purpose.

The 2019 study leaked the true pose into its estimators through an innocent-
looking method. Here every such use is an object whose name says what it is,
built only from a :class:`bayesik.truth.Truth` by
:func:`bayesik.truth.from_truth`, so a configuration that uses the truth shows
it in its code and in its ``config.json``. The truth-blind configuration
builds none of these.

This module holds the oracle types only and does not import
:mod:`bayesik.truth`: the estimators may name these types (to accept them)
without any path, direct or not, to the truth itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_FROM_TRUTH = object()


def _require_token(oracle, token):
    if token is not _FROM_TRUTH:
        raise TypeError(f"{type(oracle).__name__} is built only by bayesik.truth.from_truth")


@dataclass(frozen=True, eq=False)
class OracleStart:
    """Start an optimiser at the true pose (the 2019 and 2021 LS-IK did).

    Parameters
    ----------
    q_true : ndarray, shape (n_poses, n_params)
    """

    q_true: np.ndarray
    _token: object = None

    def __post_init__(self):
        _require_token(self, self._token)

    def subset(self, index) -> OracleStart:
        return OracleStart(self.q_true[index], _FROM_TRUTH)


@dataclass(frozen=True, eq=False)
class OracleNoise:
    """The true marker noise sd, for noise priors built around it (2019, 2021).

    Parameters
    ----------
    sigma_true_m : ndarray, shape (n_poses,)
    """

    sigma_true_m: np.ndarray
    _token: object = None

    def __post_init__(self):
        _require_token(self, self._token)

    def subset(self, index) -> OracleNoise:
        return OracleNoise(self.sigma_true_m[index], _FROM_TRUTH)


@dataclass(frozen=True, eq=False)
class OraclePose:
    """The true pose, for priors centred on it (the 2019 leak made explicit).

    Parameters
    ----------
    q_true : ndarray, shape (n_poses, n_params)
    """

    q_true: np.ndarray
    _token: object = None

    def __post_init__(self):
        _require_token(self, self._token)

    def subset(self, index) -> OraclePose:
        return OraclePose(self.q_true[index], _FROM_TRUTH)

    def transformed(self, to_params) -> OraclePose:
        """The same true pose in other parameters, ``to_params(q_true)``."""
        return OraclePose(np.asarray(to_params(self.q_true)), _FROM_TRUTH)


ORACLE_TYPES = (OracleStart, OracleNoise, OraclePose)

KEYWORDS = {OracleStart: "init", OracleNoise: "oracle_noise", OraclePose: "oracle_pose"}
"""The keyword each oracle is passed as: ``init`` to LS, the others to ``fit_posterior``."""


def _issue(kind: type, values: np.ndarray):
    """An oracle of ``kind`` holding ``values``: for :func:`bayesik.truth.from_truth` only."""
    if kind not in ORACLE_TYPES:
        raise TypeError(f"unknown oracle {kind!r}")
    return kind(np.array(values), _FROM_TRUTH)
