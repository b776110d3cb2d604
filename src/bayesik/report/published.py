"""The published numbers our results are set beside (literature values, not results).

- Pataky, Vanrenterghem & Robinson (2019), J Biomech 82:324-329, Table 1 and
  Table 2, as printed (the leaky study).
- Their 2021 Corrigendum, corrected Table 1 (as quoted in DESIGN.md).

Table 1 rows are keyed by our names: the chains' "LS" reference is the
paper's BFGS, set beside both our ``ls`` and ``ls-bfgs`` rows; the rotation
references are ``halvorsen`` and ``soderkvist``; the paper's phi1 of the
rotation rows is our ``dphi``.
"""

from __future__ import annotations

import pandas as pd

_CHAIN_PARAMS = ("rx", "ry", "phi1", "phi2", "phi3")
_ROTATION_PARAMS = ("rx", "ry", "dphi")

# model, paper reference, values in parameter order
_TABLE1_2019 = {
    ("chain1", "ls"): (96.2, 97.1, 96.4),
    ("chain2", "ls"): (94.7, 94.2, 95.3, 94.8),
    ("chain3", "ls"): (95.4, 92.7, 94.1, 93.9, 95.7),
    ("rotation", "halvorsen"): (97.6, 97.1, 98.2),
    ("rotation", "soderkvist"): (67.9, 95.6, 93.0),
}
_TABLE1_2021 = {
    ("chain1", "ls"): (48.5, 46.4, 47.1),
    ("chain2", "ls"): (47.5, 47.8, 48.0, 48.3),
    ("chain3", "ls"): (50.8, 48.8, 49.8, 50.0, 47.3),
    ("rotation", "halvorsen"): (85.2, 90.5, 78.4),
    ("rotation", "soderkvist"): (48.2, 50.7, 51.4),
}

# Table 2 of the paper: mean duration per pose (s); its LS column is BFGS.
_TABLE2_2019_S = {
    ("chain1", "ls-bfgs"): 78.8e-3,
    ("chain2", "ls-bfgs"): 306.2e-3,
    ("chain3", "ls-bfgs"): 285.9e-3,
    ("rotation", "halvorsen"): 1.7e-3,
    ("rotation", "soderkvist"): 0.2e-3,
    ("chain1", "bayes"): 2044.0,
    ("chain2", "bayes"): 4746.2,
    ("chain3", "bayes"): 2987.0,
    ("rotation", "bayes"): 11.6,
}

PAPER_LS_REFERENCES = {
    "ls": ("ls", "ls-bfgs"),
    "halvorsen": ("halvorsen",),
    "soderkvist": ("soderkvist",),
}
"""The paper's reference of Table 1 -> our references it is set beside."""


def _long(values: dict, column: str) -> pd.DataFrame:
    rows = []
    for (model, reference), numbers in values.items():
        params = _ROTATION_PARAMS if model == "rotation" else _CHAIN_PARAMS
        for ours in PAPER_LS_REFERENCES[reference]:
            for param, value in zip(params, numbers, strict=False):
                rows.append({"model": model, "reference": ours, "param": param, column: value})
    return pd.DataFrame(rows)


def table1_published() -> pd.DataFrame:
    """Published Table 1 values: ``model, reference, param, published_2019, corrected_2021`` (%)."""
    return _long(_TABLE1_2019, "published_2019").merge(
        _long(_TABLE1_2021, "corrected_2021"), on=["model", "reference", "param"], how="outer"
    )


def table2_published() -> pd.DataFrame:
    """The paper's Table 2: ``model, method, paper_mean_duration_s`` (s per pose)."""
    return pd.DataFrame(
        [
            {"model": model, "method": method, "paper_mean_duration_s": value}
            for (model, method), value in _TABLE2_2019_S.items()
        ]
    )
