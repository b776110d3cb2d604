"""The ``bayesik`` command: bad arguments, and ``study``/``reproduce`` end to end with tiny n."""

import pathlib
import re

import pytest

from bayesik.cli import main
from bayesik.io.tables import read_csv
from bayesik.study.tables import TABLE1_COLUMNS, TABLE2_COLUMNS

N_SIMS = 6  # as in test_study.py: the same batch shapes, reloaded from the compile cache
README = pathlib.Path(__file__).parents[1] / "README.md"
CONTRACT_HEADER = (
    "config,model,sim,sigma,param,truth,method,estimate,ci_low,ci_high,duration_s,rhat,ess_bulk"
)


def run(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def everything_under(folder: pathlib.Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize(
    "argv",
    [
        ["study", "--model", "chain4", "--out", "{out}"],
        ["study", "--model", "chain1", "--out", "{out}", "--config", "published-2020"],
        ["study", "--model", "chain1", "--out", "{out}", "--n", "0"],
        ["study", "--model", "chain1", "--out", "{out}", "--n", "-5"],
        ["study", "--model", "chain1", "--out", "{out}", "--n", "many"],
        ["study", "--out", "{out}"],
        ["study", "--model", "chain1"],
        ["reproduce", "--out", "{out}", "--n", "0"],
        ["reproduce", "--out", "{out}", "--config", "truthblind"],
        ["reproduce", "--out", "{out}", "--seed", "x"],
        ["reproduce"],
        ["study", "--model", "chain1", "--out", "{file}/results"],
        ["reproduce", "--out", "{file}/results/deeper"],
        ["reproduce", "--out", "{file}"],
        ["study", "--model", "rotation", "--out", "/proc/bayesik-not-here/results"],
    ],
)
def test_bad_arguments_exit_2_with_one_line_and_leave_nothing(argv, tmp_path, capsys):
    plain_file = tmp_path / "a-file"
    plain_file.write_text("not a folder")
    before = everything_under(tmp_path)
    argv = [a.format(out=tmp_path / "results", file=plain_file) for a in argv]
    code, out, err = run(argv, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert everything_under(tmp_path) == before
    assert plain_file.read_text() == "not a folder"


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "study" in text and "reproduce" in text


@pytest.mark.slow
def test_study_end_to_end_writes_the_contract_files_quietly(tmp_path, capsys):
    out = tmp_path / "study"
    code, stdout, err = run(
        ["study", "--model", "rotation", "--out", str(out), "--n", str(N_SIMS), "--seed", "2",
         "--config", "corrigendum-2021", "--quiet"],
        capsys,
    )  # fmt: skip
    assert code == 0
    for name in ("estimates.csv", "table1.csv", "table1.md", "table2.csv", "table2.md",
                 "config.json", "poses.csv"):  # fmt: skip
        assert (out / name).exists(), name
    assert (out / "estimates.csv").read_text().splitlines()[0] == CONTRACT_HEADER
    estimates = read_csv(out / "estimates.csv")
    assert set(estimates["method"]) == {"halvorsen", "soderkvist", "ls", "ls-bfgs", "bayes"}
    assert set(estimates["param"]) == {"rx", "ry", "dphi"}
    assert (estimates["config"] == "corrigendum-2021").all()
    table1 = read_csv(out / "table1.csv")
    assert {"halvorsen", "soderkvist"} <= set(table1["reference"])
    assert "%|" not in err  # --quiet: no progress bar
    assert "pct_bayes_better" in stdout


@pytest.mark.slow
def test_study_shows_a_progress_bar_unless_quiet(tmp_path, capsys):
    code, _, err = run(
        ["study", "--model", "chain1", "--out", str(tmp_path), "--n", str(N_SIMS)], capsys
    )
    assert code == 0
    assert re.search(r"truth-blind chain1: 100%\|", err)


@pytest.mark.slow
def test_reproduce_end_to_end_writes_every_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "results"
    code, stdout, err = run(["reproduce", "--out", str(out), "--n", str(N_SIMS), "--quiet"], capsys)
    assert code == 0, err
    contract = "estimates.csv table1.csv table1.md table2.csv table2.md fig5.png fig6.png"
    in_3d = " errors3d.csv table3d.csv table3d.md fig3d.png config3d.json"
    in_3d += " limb3d_estimates.csv limb3d_table.csv limb3d_table.md"
    for name in (contract + " figE1.png figE2.png report.md config.json" + in_3d).split():
        assert (out / name).stat().st_size > 0, name
    errors3d = read_csv(out / "errors3d.csv")
    assert set(errors3d["config"]) == {"serrien-2020", "truth-blind"}
    assert errors3d.groupby(["config", "sigma", "method"]).size().eq(N_SIMS).all()
    assert (out / "estimates.csv").read_text().splitlines()[0] == CONTRACT_HEADER
    estimates = read_csv(out / "estimates.csv")
    assert set(estimates["config"]) == {"truth-blind", "corrigendum-2021", "published-2019"}
    assert set(estimates["model"]) == {"chain1", "chain2", "chain3", "rotation"}
    per_study = estimates.groupby(["config", "model"])["sim"].nunique()
    assert (per_study == N_SIMS).all() and len(per_study) == 12
    table1 = read_csv(out / "table1.csv")
    assert tuple(table1.columns[:6]) == TABLE1_COLUMNS
    table2 = read_csv(out / "table2.csv")
    assert tuple(table2.columns[:5]) == TABLE2_COLUMNS
    report = (out / "report.md").read_text()
    assert "## 3D rotations" in report and "(fig3d.png)" in report
    assert "## A 3D lower limb" in report and "| knee_flexion | deg |" in report
    for image in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):
        assert (out / image).exists(), image
    assert "%|" not in err

    # the two runs below are checked on their tables alone: their figures (the
    # same drawing code as above, ~4 s a configuration) are not drawn again
    import bayesik.report.build as build

    def placeholders(scored_rows, config, paths):
        for path in paths.values():
            path.write_bytes(b"not drawn")

    monkeypatch.setattr(build, "draw_config_figures", placeholders)

    # resuming a finished reproduction recomputes nothing and rewrites the same estimates
    before = (out / "table1.csv").read_bytes()
    code, _, _ = run(
        ["reproduce", "--out", str(out), "--n", str(N_SIMS), "--quiet", "--resume"], capsys
    )
    assert code == 0 and (out / "table1.csv").read_bytes() == before

    # the default ran the studies on two worker processes; one after another in
    # this process, every estimate is the same to the bit
    # (one configuration's four studies, to keep the test short; the 3D study
    # runs in this process either way)
    serial = tmp_path / "serial"
    argv = ["reproduce", "--out", str(serial), "--n", str(N_SIMS), "--quiet", "--workers", "1",
            "--config", "truth-blind"]  # fmt: skip
    code, _, err = run(argv, capsys)
    assert code == 0, err
    again = read_csv(serial / "estimates.csv").drop(columns="duration_s")
    parallel = estimates[estimates["config"] == "truth-blind"].drop(columns="duration_s")
    assert len(again) and parallel.reset_index(drop=True).equals(again)


def test_readme_first_command_is_the_default_reproduction():
    commands = [
        line for line in README.read_text().splitlines() if line.startswith("python3 -m venv")
    ]
    assert commands[0].endswith("bayesik reproduce --out results")
    assert "pytest" in commands[1]


def test_the_readmes_call_the_installed_command_not_a_bare_bayesik():
    # after the set-up commands bayesik is in .venv/bin, not on the PATH
    readmes = [README, README.parent / "examples" / "lab" / "README.md"]
    for readme in readmes:
        blocks = re.findall(r"```bash\n(.*?)```", readme.read_text(), flags=re.S)
        lines = [line.strip() for block in blocks for line in block.splitlines()]
        assert lines, readme
        bare = [line for line in lines if re.match(r"bayesik\b", line)]
        assert not bare, (readme.name, bare)


@pytest.mark.parametrize("command", [["study", "--model", "chain1"], ["reproduce"]])
def test_a_study_into_a_folder_that_holds_files_is_refused(command, tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    (out / "table1.csv").write_text("an old run\n")
    code, _, err = run([*command, "--out", str(out), "--n", "2", "--quiet"], capsys)
    assert code == 2 and "not empty" in err and "--overwrite" in err, err
    assert everything_under(out) == ["table1.csv"]
    argv = [*command, "--out", str(out), "--n", "2", "--resume", "--overwrite"]
    code, _, err = run(argv, capsys)
    assert code == 2 and "exclude each other" in err
    assert (out / "table1.csv").read_text() == "an old run\n"


@pytest.mark.parametrize(
    "module, function, argv, message",
    [
        ("bayesik.cli.study", "run_study", ["study", "--model", "chain1"], "rerun with --resume"),
        ("bayesik.cli.study", "run_reproduce", ["reproduce"], "rerun with --resume"),
        (
            "bayesik.cli.fit",
            "run",
            ["fit", "--model", "m.toml", "--markers", "d.csv"],
            "nothing was written",
        ),
        ("bayesik.cli.bench", "run", ["bench", "--model", "chain1"], None),
    ],
)
def test_ctrl_c_exits_130_saying_what_is_left(module, function, argv, message, tmp_path, capsys):
    import importlib

    def interrupted(args):
        raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(importlib.import_module(module), function, interrupted)
        code, _, err = run(argv + ["--out", str(tmp_path / "out")], capsys)
    assert code == 130
    assert err.startswith("interrupted")
    if message is None:
        assert err.strip() == "interrupted"  # no --resume to point to
    else:
        assert message in err


HEAVY = ("jax", "jaxlib", "blackjax", "arviz", "pandas", "scipy", "matplotlib", "numba")


def modules_loaded_by(code: str) -> set[str]:
    """The top-level packages a fresh interpreter has loaded after running ``code``."""
    import subprocess
    import sys

    script = (
        f"import sys\n{code}\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def test_help_loads_no_heavy_package():
    loaded = modules_loaded_by(
        "from bayesik.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    )
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_importing_the_package_and_its_ls_api_loads_no_jax_nor_matplotlib():
    loaded = modules_loaded_by("import bayesik, bayesik.ls, bayesik.io, bayesik.models")
    assert not loaded & {"jax", "jaxlib", "blackjax", "arviz", "matplotlib", "numba"}


def test_an_ls_only_fit_loads_no_jax_blackjax_or_arviz(tmp_path):
    examples = pathlib.Path(__file__).parents[1] / "examples"
    loaded = modules_loaded_by(
        "from bayesik.cli import main\n"
        f"code = main(['fit', '--model', {str(examples / 'chain2.toml')!r}, '--markers', "
        f"{str(examples / 'chain2_markers.csv')!r}, '--units', 'mm', '--ls-only', '--quiet', "
        f"'--out', {str(tmp_path / 'out')!r}])\n"
        "assert code == 0"
    )
    assert not loaded & {"jax", "jaxlib", "blackjax", "arviz"}


def test_importing_bayesik_leaves_the_matplotlib_backend_alone():
    loaded = modules_loaded_by(
        "import matplotlib\nmatplotlib.use('svg')\n"
        "import bayesik.report.figures, bayesik.validate.plotting, bayesik.recording.figure\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()"
    )
    assert "matplotlib" in loaded
