"""Truth never reaches an estimator: import rules and the bit-identical invariant."""

import ast
import pathlib

import numpy as np
import pytest

import bayesik
from bayesik.models import RotationModel, paper_chain
from bayesik.simulate import simulate
from bayesik.study.configs import config_by_name
from bayesik.study.estimate import run_ls
from bayesik.truth import Truth

PACKAGE = pathlib.Path(bayesik.__file__).parent
FORBIDDEN = {"bayesik.truth", "bayesik.simulate", "bayesik.study"}


def imported_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", ["ls", "bayes"])
def test_estimators_never_import_truth_simulation_or_study(package):
    for path in sorted((PACKAGE / package).rglob("*.py")):
        imports = imported_modules(path)
        bad = {m for m in imports if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)}
        assert not bad, f"{path.name} imports {bad}"


def swapped_truth(truth: Truth) -> Truth:
    return Truth(
        q=truth.q[::-1] + 0.3,
        sigma_m=truth.sigma_m[::-1] * 5,
        param_names=truth.param_names,
        sim=truth.sim,
    )


@pytest.mark.parametrize("model", [paper_chain(3), RotationModel()], ids=["chain3", "rotation"])
def test_truth_blind_ls_is_bit_identical_under_another_truth(model):
    truth, obs = simulate(model, "paper-2019", 20, seed=9)
    config = config_by_name("truth-blind")
    first = run_ls(obs, truth, config)
    second = run_ls(obs, swapped_truth(truth), config)
    for method in first:
        np.testing.assert_array_equal(first[method].q, second[method].q)
        np.testing.assert_array_equal(first[method].rss, second[method].rss)


def test_the_invariant_can_fail_an_oracle_configuration_sees_the_truth():
    truth, obs = simulate(paper_chain(3), "paper-2019", 5, seed=9)
    config = config_by_name("corrigendum-2021")
    first = run_ls(obs, truth, config, methods=("ls-bfgs",))["ls-bfgs"]
    second = run_ls(obs, swapped_truth(truth), config, methods=("ls-bfgs",))["ls-bfgs"]
    assert not np.array_equal(first.q, second.q)
