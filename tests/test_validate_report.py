"""bayesik validate: bad arguments, and a quick run that writes the whole report."""

import pytest

from bayesik.cli import main

# ---------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "argv",
    [
        ["validate"],
        ["validate", "--out", "{out}", "--n", "0"],
        ["validate", "--out", "{out}", "--n", "x"],
        ["validate", "--out", "{out}", "--seed", "one"],
        ["validate", "--out", "{file}/deeper"],
    ],
)
def test_validate_bad_arguments_exit_2_with_one_line(argv, tmp_path, capsys):
    plain_file = tmp_path / "a-file"
    plain_file.write_text("x")
    argv = [a.format(out=tmp_path / "out", file=plain_file) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.filterwarnings("error::RuntimeWarning")  # one reached stderr: std of 1 value
def test_validate_quick_writes_the_report(tmp_path, capsys):
    out = tmp_path / "validation"
    assert main(["validate", "--out", str(out), "--quick", "--n", "8", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    figures = {"efficiency", "coverage", "sbc", "reference", "dphi", "priors_tell"}
    assert {f"{f}.png" for f in figures} <= names
    assert {"validate.md", "config.json", "verdicts.csv", "efficiency.csv"} <= names
    assert not [n for n in names if n.startswith(".")]  # no temporaries left
    text = (out / "validate.md").read_text()
    for figure in figures:
        assert f"({figure}.png)" in text
    assert "## 1. LS is efficient" in text and "## 5. Priors tell" in text
    assert "Not run in quick mode" in text  # checks 6a and 6b
    assert "| check |" in capsys.readouterr().out
