"""bayesik bench: every method on the same poses, the contract columns (no timing asserted)."""

import numpy as np
import pandas as pd
import pytest

from bayesik.bench import BENCH_COLUMNS, run_bench
from bayesik.cli import main


@pytest.mark.slow
def test_bench_writes_every_method_with_the_contract_columns(tmp_path, capsys):
    assert (
        main(
            [
                "bench",
                "--model",
                "rotation",
                "--n",
                "8",
                "--subset",
                "4",
                "--repeats",
                "1",
                "--out",
                str(tmp_path),
                "--quiet",
            ]
        )
        == 0
    )
    table = pd.read_csv(tmp_path / "bench.csv")
    assert list(table.columns[: len(BENCH_COLUMNS)]) == BENCH_COLUMNS
    assert list(table.method) == [
        "ls",
        "ls-bfgs",
        "ls-bfgs-from-truth",
        "soderkvist",
        "halvorsen",
        "bayes",
        "bayes-nuts",
        "bayes-metropolis-paper",
    ]
    # the paper's LS, the ratios' references, on the default sampler's poses
    assert table.set_index("method").loc["ls-bfgs", "n"] == 8
    assert table.set_index("method").loc["bayes-nuts", "n"] == 4
    # every row's ratios are its per-pose time over the two references' (the same
    # run), to the 6 significant digits bench.csv keeps
    rows = table.set_index("method")
    for reference, column in (
        ("ls-bfgs", "ratio_to_ls_bfgs"),
        ("ls-bfgs-from-truth", "ratio_to_ls_bfgs_from_truth"),
    ):
        np.testing.assert_allclose(
            rows[column], rows["per_pose_s"] / rows.loc[reference, "per_pose_s"], rtol=2e-5
        )
    assert table.set_index("method").loc["ls-bfgs-from-truth", "n"] == 8
    assert table.loc[table.method.str.startswith("bayes"), "rhat_max"].notna().all()
    assert "ls-bfgs" in capsys.readouterr().out


@pytest.mark.slow
def test_the_3d_bench_has_the_ls_methods_and_bik_beside_them(tmp_path, capsys):
    argv = ["bench", "--model", "rotation3d", "--n", "8", "--subset", "4", "--repeats", "1",
            "--out", str(tmp_path), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    table = pd.read_csv(tmp_path / "bench.csv")
    assert list(table.columns[: len(BENCH_COLUMNS)]) == BENCH_COLUMNS
    rows = table.set_index("method")
    assert list(rows.index) == ["svd", "quaternion", "nlls", "bayes", "bayes-serrien", "bayes-nuts"]
    assert rows.loc["bayes-nuts", "n"] == 4 and rows.loc["bayes", "n"] == 8
    np.testing.assert_allclose(
        rows["ratio_to_nlls"], rows["per_pose_s"] / rows.loc["nlls", "per_pose_s"], rtol=2e-5
    )
    assert rows.loc[["bayes", "bayes-serrien", "bayes-nuts"], "rhat_max"].notna().all()
    assert "/ nlls" in capsys.readouterr().out


def test_bench_refuses_bad_arguments(tmp_path, capsys):
    assert main(["bench", "--model", "chain9", "--out", str(tmp_path)]) == 2
    assert main(["bench", "--model", "chain1", "--n", "0", "--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2
    with pytest.raises(ValueError):
        run_bench("chain1", 5, repeats=0)


@pytest.mark.slow
def test_the_trajectory_bench_times_every_method_on_one_run(tmp_path, capsys):
    argv = ["bench", "--model", "trajectory", "--n", "20", "--repeats", "1", "--quiet"]
    assert main(argv + ["--out", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "bench.csv")
    assert table.method.tolist() == [
        "per-frame LS",
        "LS + Butterworth 6 Hz",
        "Kalman/RTS smoother",
        "trajectory Laplace fit",
        "trajectory draws",
        "trajectory posterior (fit + draws)",
    ]
    assert (table.total_s > 0).all() and (table.n == 20).all()
    kalman = table.set_index("method").loc["Kalman/RTS smoother"]
    assert kalman.ratio_to_kalman == pytest.approx(1.0)
    posterior = table.set_index("method").loc["trajectory posterior (fit + draws)"]
    parts = table.set_index("method").loc[["trajectory Laplace fit", "trajectory draws"]]
    assert posterior.total_s == pytest.approx(parts.total_s.sum(), rel=1e-5)
    assert np.isfinite(posterior.rhat_max) and posterior.sampler in ("imh", "imh-extended", "nuts")
    assert "trajectory posterior" in capsys.readouterr().out
    assert main(argv[:3] + ["--n", "5", "--out", str(tmp_path / "b")]) == 2
    assert "at least 20 frames" in capsys.readouterr().err
