"""The 3D rotation study (bayesik.study.rotation3d) and its command line."""

import numpy as np
import pytest

from bayesik.cli import main
from bayesik.io.tables import read_csv
from bayesik.kinematics import so3
from bayesik.study import rotation3d


def test_each_simulation_has_its_own_stream_and_the_papers_design():
    before, after, rotation = rotation3d.simulate(10, 0.0, seed=3, sigma_index=1)
    first = rotation3d.simulate(4, 0.0, seed=3, sigma_index=1)
    for whole, part in zip((before, after, rotation), first, strict=True):
        np.testing.assert_array_equal(whole[:4], part)
    size = np.abs(before[:, :2, 0])  # markers 1, 2 at (+-s, 0, d)
    assert np.all((size >= 0.075) & (size <= 0.150))
    assert np.all((before[..., 2] >= 0.1) & (before[..., 2] <= 0.4))
    np.testing.assert_allclose(after, np.einsum("nij,nkj->nki", rotation, before), atol=1e-15)
    angles = so3.angle(rotation)
    assert np.all((angles >= 0) & (angles <= np.pi))
    other = rotation3d.simulate(4, 0.0, seed=3, sigma_index=2)[2]
    assert not np.allclose(other, rotation[:4])  # another sigma, other streams


def test_latent_local_positions_integrate_out_to_twice_the_variance():
    # int N(y0 | l, s^2 I) N(y1 | R l, s^2 I) dl = N(y1 | R y0, 2 s^2 I), by Monte
    # Carlo over l ~ N(y0, s^2 I): the truth-blind configuration rests on it
    rng = np.random.default_rng(5)
    sigma, rotation = 0.002, so3.exp(np.array([0.4, -0.9, 0.3]))
    y0 = np.array([0.1, 0.05, 0.3])
    for y1 in (rotation @ y0, rotation @ y0 + np.array([0.002, -0.003, 0.001])):
        latent = y0 + sigma * rng.standard_normal((1_000_000, 3))
        density = np.exp(-np.sum((y1 - latent @ rotation.T) ** 2, axis=1) / (2 * sigma**2))
        density /= (2 * np.pi * sigma**2) ** 1.5
        expected = np.exp(-np.sum((y1 - rotation @ y0) ** 2) / (4 * sigma**2))
        expected /= (4 * np.pi * sigma**2) ** 1.5
        error = density.std() / np.sqrt(len(density))
        assert abs(density.mean() - expected) < 5 * error


def test_the_3d_study_writes_its_files_with_the_contract_columns(tmp_path, capsys):
    out = tmp_path / "s3d"
    argv = ["study", "--model", "rotation3d", "--config", "serrien-2020", "--n", "8",
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert "median_error_deg" in capsys.readouterr().out
    for name in ("errors3d.csv", "table3d.csv", "table3d.md", "fig3d.png", "config3d.json"):
        assert (out / name).stat().st_size > 0, name
    header = (out / "errors3d.csv").read_text().splitlines()[0]
    assert header == ",".join(rotation3d.ERRORS_COLUMNS)
    errors = read_csv(out / "errors3d.csv")
    assert set(errors["method"]) == set(rotation3d.METHODS["serrien-2020"])
    assert len(errors) == 8 * 3 * 5 and set(errors["sigma"]) == set(rotation3d.SIGMAS_M)
    # the LS methods are the same estimator: equal errors, no one "better"
    table = read_csv(out / "table3d.csv")
    ls_rows = table[table["method"].isin(["svd", "quaternion"])]
    assert (ls_rows["pct_better_than_nlls"] == 0).all()
    by_method = errors.pivot_table(
        index=["sigma", "sim"], columns="method", values="angle_error_deg"
    )
    np.testing.assert_allclose(by_method["svd"], by_method["nlls"], atol=1e-9)
    bayes = table[table["method"] == "bayes"]
    assert bayes["coverage_95"].between(0, 1).all() and (bayes["converged"] == 1).all()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--model", "chain1", "--config", "serrien-2020"], "is for --model rotation3d"),
        (["--model", "rotation3d", "--config", "corrigendum-2021"], "takes --config"),
        (["--model", "rotation3d", "--resume"], "does not resume"),
    ],
)
def test_the_3d_study_refuses_what_it_does_not_do(argv, words, tmp_path, capsys):
    assert main(["study", *argv, "--out", str(tmp_path / "x"), "--n", "2"]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_reproduce_leaves_the_3d_configuration_to_the_3d_study(tmp_path, capsys):
    argv = ["reproduce", "--config", "serrien-2020", "--out", str(tmp_path / "r"), "--n", "2"]
    assert main(argv) == 2
    assert "bayesik study --model rotation3d" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_truth_blind_rows_derived_from_serriens_are_a_run_of_their_own():
    errors, coverage = rotation3d.run_config("truth-blind", 4, seed=6)
    derived = rotation3d.truth_blind_from(*rotation3d.run_config("serrien-2020", 4, seed=6))
    timing = ["duration_s"]
    assert errors.drop(columns=timing).equals(derived[0].drop(columns=timing))
    assert coverage.equals(derived[1])
