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


def module_path(name: str) -> pathlib.Path | None:
    """The source file of a ``bayesik`` module (its ``__init__.py`` for a package)."""
    parts = name.split(".")[1:]
    if not parts:
        return PACKAGE / "__init__.py"
    relative = pathlib.Path(*parts)
    for path in (PACKAGE / relative.with_suffix(".py"), PACKAGE / relative / "__init__.py"):
        if path.is_file():
            return path
    return None


def imported_modules(name: str) -> set[str]:
    """The ``bayesik`` modules that module ``name`` imports anywhere in its source
    (function bodies too), each ``from M import n`` counted as ``M.n`` where that
    is a module, and every package whose module is imported."""
    tree = ast.parse(module_path(name).read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            targets = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            if target.split(".")[0] == "bayesik" and module_path(target) is not None:
                parts = target.split(".")
                found.update(".".join(parts[:k]) for k in range(1, len(parts) + 1))
    found.discard(name)
    return found


def reachable(start: str) -> dict[str, str]:
    """Every ``bayesik`` module reachable by imports from ``start``, each with the
    module that first imported it."""
    seen, queue = {start: ""}, [start]
    while queue:
        current = queue.pop()
        for module in imported_modules(current):
            if module not in seen:
                seen[module] = current
                queue.append(module)
    return seen


def import_path(seen: dict[str, str], module: str) -> str:
    chain = [module]
    while seen[chain[-1]]:
        chain.append(seen[chain[-1]])
    return " <- ".join(chain)


def package_modules(package: str) -> list[str]:
    names = []
    for path in sorted((PACKAGE / package).rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        names.append(".".join(("bayesik",) + parts).removesuffix(".__init__"))
    return names


@pytest.mark.parametrize("package", ["ls", "bayes", "trajectory"])
def test_estimators_never_import_truth_simulation_or_study_even_indirectly(package):
    modules = package_modules(package)
    assert len(modules) > 5
    for start in modules:
        seen = reachable(start)
        bad = [m for m in seen if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
        assert not bad, [import_path(seen, m) for m in bad]


def test_the_import_check_sees_through_other_modules():
    # bayesik.study.estimate imports bayesik.truth itself; bayesik.study.runner
    # reaches it only through other modules
    assert "bayesik.truth" in imported_modules("bayesik.study.estimate")
    assert "bayesik.truth" not in imported_modules("bayesik.study.runner")
    assert "bayesik.truth" in reachable("bayesik.study.runner")
    # the estimators may name the oracle types, which lead nowhere near the truth
    assert "bayesik.oracle" in reachable("bayesik.ls")
    assert "bayesik.truth" not in reachable("bayesik.oracle")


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


LEVELS = {
    "cli": 5,
    "report": 4,
    "validate": 4,
    "batch": 4,
    "study": 3,
    "recording": 3,
    "bench": 3,
    "bench_tree": 3,
    "demo": 3,
    "calibration": 3,
    "calibration_tree": 3,
    "bayes": 2,
    "trajectory": 2,
    "ls": 1,
    "io": 1,
}
"""The layers of docs/architecture.md, by top-level module; the rest is level 0."""


def level(module: str) -> int:
    parts = module.split(".")
    return LEVELS.get(parts[1], 0) if len(parts) > 1 else 0


def test_every_import_goes_down_the_layers_of_the_architecture_map():
    modules = package_modules(".")
    assert len(modules) > 60
    upward = [
        f"{module} -> {imported}"
        for module in modules
        for imported in imported_modules(module)
        if imported != "bayesik" and level(imported) > level(module)
    ]
    assert not upward, upward
