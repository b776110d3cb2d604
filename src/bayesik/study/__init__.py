"""Monte Carlo studies: run estimators on observations, then score against truth.

- :mod:`~bayesik.study.configs`: the three configurations and what each takes
  from the truth;
- :mod:`~bayesik.study.estimate`: the estimators of a configuration on one
  batch, the truth handed on only as named oracles;
- :mod:`~bayesik.study.scoring`: the one place estimates meet the truth;
- :mod:`~bayesik.study.tidy`: the tidy ``estimates`` and ``poses`` tables;
- :mod:`~bayesik.study.tables`: Table 1, Table 2, coverage, noise;
- :mod:`~bayesik.study.runner`: :func:`run_study`, chunked and resumable;
- :mod:`~bayesik.study.reproduce`: every model under every configuration;
- :mod:`~bayesik.study.files`: atomic writes.
"""

from bayesik.study.reproduce import run_reproduction
from bayesik.study.runner import run_study

__all__ = ["run_reproduction", "run_study"]
