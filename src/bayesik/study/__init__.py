"""Monte Carlo studies: run estimators on observations, then score against truth.

- :mod:`~bayesik.study.configs`: the three configurations and what each takes
  from the truth;
- :mod:`~bayesik.study.estimate`: the estimators of a configuration on one
  batch, the truth handed on only as named oracles;
- :mod:`~bayesik.study.scoring`: the one place estimates meet the truth;
- :mod:`~bayesik.study.tidy`: the tidy ``estimates`` and ``poses`` tables;
- :mod:`~bayesik.study.tables`: Table 1, Table 2, coverage, noise;
- :mod:`~bayesik.study.runner`: :func:`run_study`, chunked and resumable;
- :mod:`~bayesik.study.reproduce`: every model under every configuration.

:func:`run_study` and :func:`run_reproduction` are loaded on first use, so
that :mod:`~bayesik.study.configs` can be read without the rest.
"""

from bayesik._lazy import lazy_exports

_EXPORTS = {"run_reproduction": "bayesik.study.reproduce", "run_study": "bayesik.study.runner"}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
