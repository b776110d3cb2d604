"""Tables and figures from study results: compute (summaries), then draw (figures).

:func:`write_report` turns a reproduction's tidy files into the paper's
Table 1 and 2 beside the published values, Fig 5, Fig 6, the Appendix E
figures, interval coverage, noise estimates and ``report.md``.
"""

from bayesik.report.build import write_report

__all__ = ["write_report"]
