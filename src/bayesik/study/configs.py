"""The study's three configurations, and exactly what each takes from the truth."""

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
    truth_uses : tuple of str
        In words, every use of the truth; empty for a truth-blind study.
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
    truth_uses: tuple[str, ...]
    valid_for_real_data: bool

    def to_dict(self) -> dict:
        return asdict(self)

    def centre_method(self, kind: str) -> str:
        """The LS method B-IK centres on for a model of ``kind`` ("chain" or "rotation")."""
        return {"chain": self.centre_chain, "rotation": self.centre_rotation}[kind]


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
        truth_uses=(),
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
        truth_uses=(
            "LS-IK (ls, ls-bfgs) is started at the true pose, as in the authors' code",
            "the noise precision prior is uniform on [0.1, 10] times the true precision",
            ROTATION_AS_TRANSLATION,
        ),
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
        truth_uses=(
            "LS-IK (ls, ls-bfgs) is started at the true pose, as in the authors' code",
            "the B-IK pose prior is centred on the true pose (the 2019 leak: the "
            "authors' get_pose returned the true pose where the LS estimate was meant)",
            "the noise precision prior is uniform on [0.1, 10] times the true precision",
            ROTATION_AS_TRANSLATION,
        ),
        valid_for_real_data=False,
    ),
}

CONFIG_NAMES = tuple(CONFIGS)


def config_by_name(name: str) -> StudyConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown configuration {name!r}; choose one of {', '.join(CONFIGS)}")
    return CONFIGS[name]
