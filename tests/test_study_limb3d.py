"""The 3D lower-limb study: its table, and that the truth only scores it."""

import numpy as np
import pandas as pd
import pytest

from bayesik.study import limb3d

pytestmark = pytest.mark.jax_programs("tree-ls")


@pytest.mark.slow
def test_the_study_is_truth_blind_and_scores_sensibly(tmp_path, monkeypatch, capsys):
    from bayesik import simulate
    from bayesik.cli import main

    assert main(["study", "--model", "limb3d", "--n", "40", "--out", str(tmp_path / "a")]) == 0
    table = pd.read_csv(tmp_path / "a" / "limb3d_table.csv")
    assert len(table) == 12 and (table["n_sims"] == 40).all()
    assert "| knee_flexion | deg |" in capsys.readouterr().out
    # 12 x 40 intervals: coverage near 95% pooled, LS near efficient
    assert 0.90 < table["bayes_coverage_95"].mean() < 0.99
    assert 0.7 < table["ls_error_over_crb"].mean() < 1.3
    assert (table["ls_rmse"] < 3.0).all()  # deg and mm, at sigma <= 2 mm

    # the same markers with another truth: every estimate bit-identical
    real = simulate.simulate_limb

    def other_truth(model, sims, **kwargs):
        truth, markers = real(model, sims, **kwargs)
        moved = type(truth)(truth.q + 0.1, truth.sigma_m * 2, truth.param_names, truth.sim)
        return moved, markers

    monkeypatch.setattr(simulate, "simulate_limb", other_truth)
    assert main(["study", "--model", "limb3d", "--n", "40", "--out", str(tmp_path / "b")]) == 0
    first = pd.read_csv(tmp_path / "a" / "limb3d_estimates.csv")
    second = pd.read_csv(tmp_path / "b" / "limb3d_estimates.csv")
    estimates = ["ls", "ls_sd", "bayes_mean", "bayes_low", "bayes_high", "rhat", "ess_bulk"]
    pd.testing.assert_frame_equal(first[estimates], second[estimates])
    assert not np.allclose(first["truth"], second["truth"])


def test_cramer_rao_bound_is_the_ls_spread_of_a_linear_case():
    """For a slider (linear in q) the bound is sigma / sqrt(sum of squared axis loads)."""
    from bayesik.kinematics.tree import Segment, TreeModel

    markers = (("a", (0.0, 0.0, 0.0)), ("b", (0.1, 0.0, 0.0)))
    model = TreeModel((Segment("s", None, "slider", translations="X", markers=markers),))
    q = np.array([[0.3]])
    sd = limb3d.cramer_rao_sd(model, q, np.array([0.002]))
    np.testing.assert_allclose(sd, [[0.002 / np.sqrt(2)]])
