"""The study's three configurations, and exactly what each takes from the truth.

What a configuration takes from the truth is not written by hand: the oracles
it builds (:meth:`StudyConfig.oracles`) follow from its settings, and its
:attr:`~StudyConfig.truth_uses` from those and from its prior's own statement
(:meth:`bayesik.bayes.priors.Vague.truth_uses` and the like), so the record
cannot say less than the code does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class StudyConfig:
    """A named way of running the estimators of a study.

    Parameters
    ----------
    name : str
    design : str
        Key of :data:`bayesik.simulate.DESIGNS` used to draw the poses.
    ls_start : {"data", "truth"}
        ``data``: LS starts from a data-driven guess (plate fit, Soderkvist);
        ``truth``: LS is started at the true pose (an OracleStart).
    prior : str
        Name of the B-IK prior (see :mod:`bayesik.bayes.priors`).
    noise_prior_from_truth : bool
        Whether the noise prior is built around the true sigma.
    centre_chain, centre_rotation : str
        The LS method whose result B-IK is centred on and started from, for
        chains and for the rotation (the 2021 code: BFGS from the truth for
        chains, Soderkvist for the rotation). The figures show it as "LS".
    rotation_parameters : {"cor", "translation"}
        What the rotation's ``rx, ry`` hold for ``ls``, ``ls-bfgs``,
        ``soderkvist`` and ``bayes``: the CoR, or, as in the authors' code, the
        translation ``d`` of ``x -> R x + d`` (which is the CoR only when the
        CoR is the origin, as in their design). ``halvorsen`` always gives the CoR.
    valid_for_real_data : bool
    """

    name: str
    design: str
    ls_start: str
    prior: str
    noise_prior_from_truth: bool
    centre_chain: str
    centre_rotation: str
    rotation_parameters: str
    valid_for_real_data: bool

    def oracles(self) -> dict[str, type]:
        """The named oracles this configuration builds from the truth, by the keyword
        they are passed as (``init`` to LS; ``oracle_noise``, ``oracle_pose`` to B-IK).
        Empty for a truth-blind configuration."""
        from bayesik.bayes.priors import prior_by_name
        from bayesik.oracle import KEYWORDS, OracleNoise, OracleStart

        built = set(prior_by_name(self.prior).requires)
        if self.ls_start == "truth":
            built.add(OracleStart)
        if self.noise_prior_from_truth:
            built.add(OracleNoise)
        return {keyword: kind for kind, keyword in KEYWORDS.items() if kind in built}

    @property
    def truth_uses(self) -> tuple[str, ...]:
        """In words, every use of the truth; empty for a truth-blind study."""
        from bayesik.bayes.priors import prior_by_name

        oracles = self.oracles()
        uses = []
        if "init" in oracles:
            uses.append(LS_FROM_TRUTH)
        uses += prior_by_name(self.prior).truth_uses(
            oracle_noise=True if "oracle_noise" in oracles else None,
            oracle_pose=True if "oracle_pose" in oracles else None,
        )
        if self.rotation_parameters == "translation":
            uses.append(ROTATION_AS_TRANSLATION)
        return tuple(uses)

    def to_dict(self) -> dict:
        return {**asdict(self), "truth_uses": list(self.truth_uses)}

    def centre_method(self, kind: str) -> str:
        """The LS method B-IK centres on for a model of ``kind`` ("chain" or "rotation")."""
        return {"chain": self.centre_chain, "rotation": self.centre_rotation}[kind]


LS_FROM_TRUTH = "LS-IK (ls, ls-bfgs) is started at the true pose, as in the authors' code"

ROTATION_AS_TRANSLATION = (
    "for the rotation, ls, ls-bfgs, Soderkvist and B-IK estimate the translation d of "
    "x -> R x + d, as the authors' code did (B-IK's prior is on d), and d is scored "
    "against the true CoR: the two agree only because the true CoR is the origin"
)

CONFIGS = {
    "truth-blind": StudyConfig(
        name="truth-blind",
        design="code-2021",
        ls_start="data",
        prior="vague",
        noise_prior_from_truth=False,
        centre_chain="ls",
        centre_rotation="ls",
        rotation_parameters="cor",
        valid_for_real_data=True,
    ),
    "corrigendum-2021": StudyConfig(
        name="corrigendum-2021",
        design="code-2021-table1",
        ls_start="truth",
        prior="ls-normal",
        noise_prior_from_truth=True,
        centre_chain="ls-bfgs",
        centre_rotation="soderkvist",
        rotation_parameters="translation",
        valid_for_real_data=False,
    ),
    "published-2019": StudyConfig(
        name="published-2019",
        design="code-2021-table1",
        ls_start="truth",
        prior="oracle",
        noise_prior_from_truth=True,
        centre_chain="ls-bfgs",
        centre_rotation="soderkvist",
        rotation_parameters="translation",
        valid_for_real_data=False,
    ),
}

CONFIG_NAMES = tuple(CONFIGS)


def config_by_name(name: str) -> StudyConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown configuration {name!r}; choose one of {', '.join(CONFIGS)}")
    return CONFIGS[name]
