"""The trajectory study's truth, designs and scoring (its estimators are those of
test_trajectory and test_fit_trajectory; the study's own run, at n = 100, is
examples/trajectory_study)."""

import numpy as np
import pandas as pd
import pytest

from bayesik.cli import main
from bayesik.kinematics import chain_markers
from bayesik.study import trajectory as study


@pytest.fixture(scope="module")
def stride():
    model_file, _, _ = study.load_stride()
    t, q, velocity = study.truth_at()
    return model_file.model, t, q, velocity


def test_the_truth_is_one_real_stride_at_200_hz_with_its_velocity(stride):
    model, t, q, velocity = stride
    assert model.param_names == ("rx", "ry", "phi1", "phi2", "phi3")
    assert np.allclose(np.diff(t), 1 / study.RATE_HZ)
    assert 1.1 < t[-1] < 1.4  # a walking stride
    # one stride: the thigh starts and ends at its deepest extension (cut at the
    # 60 Hz frames nearest it, which the spline between them undershoots by ~1 deg)
    assert q[0, 2] == pytest.approx(q[:, 2].min(), abs=np.radians(2.0))
    assert q[-1, 2] == pytest.approx(q[:, 2].min(), abs=np.radians(2.0))
    # the knee flexes through a gait's range (deg)
    knee = np.degrees(q[:, 3])
    assert 50 < knee.max() - knee.min() < 90
    # the velocity is the pose's derivative
    central = (q[2:] - q[:-2]) * study.RATE_HZ / 2
    np.testing.assert_allclose(central, velocity[1:-1], atol=0.02 * np.abs(velocity).max())


def test_a_simulation_is_its_own_stream(stride):
    model, t, q, _ = stride
    first = study.simulate_trial(model, t, q, "base", 3, seed=0)
    np.testing.assert_array_equal(first, study.simulate_trial(model, t, q, "base", 3, seed=0))
    assert not np.array_equal(first, study.simulate_trial(model, t, q, "base", 4, seed=0))
    residual = first - chain_markers(q, model)
    assert 0.5e-3 < residual.std() < 1.5e-3  # noise sd between 0.5 and 1.5 mm


def test_the_gap_hides_the_foot_for_a_fifth_of_the_stride(stride):
    model, t, q, _ = stride
    markers = study.simulate_trial(model, t, q, "gap", 0, seed=0)
    hidden = np.isnan(markers).any(axis=-1)
    foot = np.asarray(model.marker_segment) == study.GAP_SEGMENT
    assert not hidden[:, ~foot].any()
    frames = np.flatnonzero(hidden[:, foot].all(axis=1))
    assert len(frames) == round(study.GAP_FRACTION * len(t))
    assert np.all(np.diff(frames) == 1)  # one run, in the middle
    assert frames[0] > 0.3 * len(t) and frames[-1] < 0.7 * len(t)


def test_the_artefact_moves_each_cluster_rigidly_with_its_joint(stride):
    model, t, q, _ = stride
    directions = np.random.default_rng(0).standard_normal((3, 2))
    offset = study.sta_offsets(model, q, directions)
    segments = np.asarray(model.marker_segment)
    for s, amplitude in enumerate(study.STA_AMPLITUDE_M):
        cluster = offset[:, segments == s]
        np.testing.assert_allclose(cluster, cluster[:, :1].repeat(cluster.shape[1], 1), atol=1e-12)
        size = np.linalg.norm(cluster[:, 0], axis=-1)
        # it follows the proximal joint's angle: largest at its extremes, nil mid-range
        angle = q[:, 2 + s]
        assert size[np.argmax(angle)] == pytest.approx(amplitude, rel=1e-9)
        assert size[np.argmin(angle)] == pytest.approx(amplitude, rel=1e-9)
        assert size.max() == pytest.approx(amplitude, rel=1e-9)
        middle = np.argmin(np.abs(angle - (angle.max() + angle.min()) / 2))
        assert size[middle] < 0.1 * amplitude
        # in the segment's frame: its direction turns with the segment
        psi = np.cumsum(q[:, 2:], axis=1)[:, s]
        far = np.argmax(angle)
        local = (
            np.array(
                [[np.cos(-psi[far]), -np.sin(-psi[far])], [np.sin(-psi[far]), np.cos(-psi[far])]]
            )
            @ cluster[far, 0]
        )
        unit = directions[s] / np.linalg.norm(directions[s])
        np.testing.assert_allclose(local, amplitude * unit, atol=1e-12)
    # and the design adds it to the markers
    sta = study.simulate_trial(model, t, q, "sta", 0, seed=0)
    assert np.abs(sta - chain_markers(q, model)).max() > 0.5 * max(study.STA_AMPLITUDE_M)


def test_scoring_gives_bias_rmse_width_and_coverage(stride):
    model, t, q, velocity = stride
    shift = np.zeros(model.n_params)
    shift[3] = np.radians(1.0)  # the knee 1 deg off
    half = np.full(model.n_params, np.radians(0.5))
    estimate = q + shift
    none = np.full_like(q, np.nan)
    missing = estimate.copy()
    missing[:10] = np.nan
    results = {
        "shifted": (estimate, estimate - half, estimate + half, velocity, none, none),
        "partial": (missing, none, none, velocity + 1.0, none, none),
    }
    rows = pd.DataFrame(study.score(results, q, velocity, model, "base", 0))
    knee = rows.set_index(["method", "quantity", "coordinate"]).loc[("shifted", "pose", "phi2")]
    assert knee.bias == pytest.approx(1.0) and knee.mse == pytest.approx(1.0)
    assert knee.width == pytest.approx(1.0) and knee.covered == 0.0  # 1 deg off, 0.5 half-width
    hip = rows.set_index(["method", "quantity", "coordinate"]).loc[("shifted", "pose", "phi1")]
    assert hip.bias == pytest.approx(0.0, abs=1e-9) and hip.covered == 1.0
    partial = rows.set_index(["method", "quantity", "coordinate"]).loc[("partial", "pose", "phi1")]
    assert partial.estimated == pytest.approx(1 - 10 / len(t)) and np.isnan(partial.covered)
    rate = rows.set_index(["method", "quantity", "coordinate"]).loc[("partial", "velocity", "phi1")]
    assert rate.bias == pytest.approx(np.degrees(1.0))  # 1 rad/s in deg/s
    # an angle on another branch scores as the same angle
    wrapped = {"turned": (estimate + 2 * np.pi, none, none, velocity, none, none)}
    turned = pd.DataFrame(study.score(wrapped, q, velocity, model, "base", 0))
    assert turned.query("quantity == 'pose' and coordinate == 'phi2'").bias.item() == (
        pytest.approx(1.0)
    )
    table = study.trajectory_table(pd.concat([rows, rows.assign(sim=1)]))
    shifted = table.query("method == 'shifted' and quantity == 'pose' and coordinate == 'phi2'")
    assert shifted.rmse.item() == pytest.approx(1.0) and shifted.n_sims.item() == 2


def test_the_study_command_refuses_what_it_cannot_do(tmp_path, capsys):
    argv = ["study", "--model", "trajectory", "--out", str(tmp_path)]
    assert main(argv + ["--config", "published-2019"]) == 2
    assert "truth-blind only" in capsys.readouterr().err
    (tmp_path / "trajectory_scores.csv").write_text("kept")
    assert main(argv) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "trajectory_scores.csv").read_text() == "kept"


def test_a_killed_study_resumes_to_the_result_of_one_uninterrupted_run(
    stride, tmp_path, monkeypatch, capsys
):
    model, t, q, velocity = stride
    calls = []

    def quick(obs, rate_hz, seed):  # every method: the truth moved by the trial's markers
        calls.append(seed)
        moved = q + np.nanmean(obs.markers_m) + 1e-3 * seed
        none = np.full_like(q, np.nan)
        return {m: (moved, moved - 0.01, moved + 0.01, velocity, none, none) for m in study.METHODS}

    monkeypatch.setattr(study, "estimate", quick)
    whole = study.run_trajectory_study(tmp_path / "whole", n=3, progress=False)
    killed = tmp_path / "killed"
    study.run_trajectory_study(killed, n=2, progress=False)
    scores = killed / "trajectory_scores.csv"
    scores.write_bytes(scores.read_bytes()[:-7])  # killed writing sim 2's last design
    calls.clear()
    resumed = study.run_trajectory_study(killed, n=3, progress=False, resume=True)
    assert len(calls) == 1 + len(study.DESIGNS)  # the one cut off, and sim 3
    assert resumed["scores"].read_bytes() == whole["scores"].read_bytes()
    assert resumed["table"].read_bytes() == whole["table"].read_bytes()
    with pytest.raises(ValueError, match="seed 0"):
        study.run_trajectory_study(killed, n=3, seed=1, progress=False, resume=True)
    with monkeypatch.context() as patch:  # edited code: its estimates would not mix
        patch.setattr(study, "code_fingerprint", lambda: "edited")
        with pytest.raises(ValueError, match="other code"):
            study.run_trajectory_study(killed, n=3, progress=False, resume=True)
    argv = ["study", "--model", "trajectory", "--quiet", "--resume", "--out"]
    assert main(argv + [str(tmp_path / "none")]) == 2
    assert "no trajectory study to resume" in capsys.readouterr().err
    assert main(argv + [str(killed), "--n", "4"]) == 0  # goes on past the first run's n
    assert len(calls) == 1 + 2 * len(study.DESIGNS)


def test_the_shipped_result_is_the_table_of_its_own_scores():
    # examples/trajectory_study: n = 100 of every design, and its table is what
    # trajectory_table makes of its scores (nothing edited by hand)
    from pathlib import Path

    from bayesik.io.tables import read_csv

    folder = Path(__file__).parents[1] / "examples" / "trajectory_study"
    scores = read_csv(folder / "trajectory_scores.csv")
    counts = scores.groupby(["design", "sim"]).size()
    n_params = study.load_stride()[0].model.n_params
    rows_each = len(study.METHODS) * n_params * len(study.QUANTITIES)
    assert len(counts) == 100 * len(study.DESIGNS) and (counts == rows_each).all()
    shipped = read_csv(folder / "trajectory_table.csv")
    table = study.trajectory_table(scores)
    pd.testing.assert_frame_equal(
        table.reset_index(drop=True), shipped.reset_index(drop=True), check_dtype=False
    )
    assert (shipped["n_sims"] == 100).all()
