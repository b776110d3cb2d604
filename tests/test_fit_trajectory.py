"""``bayesik fit --trajectory``: a chain's recording fitted as one trajectory, end to end.

One fit (60 frames of the 2-link example, whose shank is unseen in 3 of them
and hidden here in 20 more, IMH draws) serves the tests of its outputs; the
refusals are checked before anything is fitted.
"""

import json
import pathlib

import numpy as np
import pandas as pd
import pytest

from bayesik import io
from bayesik.cli import main
from bayesik.io.opensim import read_storage
from bayesik.recording import FitOptions
from bayesik.recording.trajectory import frame_rate

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
CHAIN_TOML = EXAMPLES / "chain2.toml"
FIRST, STOP = 100, 160
GAP = slice(150 - FIRST, 153 - FIRST)  # frames 150-152 of the example show no shank marker
HIDDEN = slice(15, 35)  # rows whose shank markers are blanked here
SEEN = slice(38, 48)  # rows away from both gaps and the ends


def fit_argv(markers, out, *options, model=CHAIN_TOML) -> list[str]:
    return ["fit", "--model", str(model), "--markers", str(markers), "--out", str(out), *options]


def example_csv(folder: pathlib.Path, with_time: bool = True) -> pathlib.Path:
    markers = pd.read_csv(EXAMPLES / "chain2_markers.csv").iloc[FIRST:STOP].reset_index(drop=True)
    shank = [c for c in markers.columns if c.startswith("shank")]
    markers.loc[markers.index[HIDDEN], shank] = np.nan
    if not with_time:
        markers = markers.drop(columns="time")
    path = folder / "walk.csv"
    markers.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trajectory")
    out = folder / "fit"
    # not --quiet: the summary printed after the files are written is run too
    argv = fit_argv(example_csv(folder), out, "--units", "mm", "--trajectory")
    code = main(argv + ["--sampler", "imh", "--draws", "300"])
    assert code == 0
    return out, pd.read_csv(out / "estimates.csv"), json.loads((out / "config.json").read_text())


def test_a_trajectory_fit_writes_the_per_frame_outputs_and_the_velocities(fitted):
    out, table, config = fitted
    written = sorted(p.name for p in out.iterdir())
    assert written == [
        "config.json",
        "estimates.csv",
        "estimates.png",
        "ik.mot",
        "ik_ls.mot",
        "ik_marker_errors.sto",
        "ik_sd.sto",
        "ik_velocity.sto",
        "marker_residuals.csv",
        "posterior.nc",
        "velocities.png",
    ]
    assert config["files"] == written
    assert len(table) == STOP - FIRST
    for name in ("phi1", "phi2"):
        for suffix in ("ls", "mean", "sd", "ci_low", "ci_high", "rhat", "ess_bulk"):
            assert table[f"{name}_{suffix}"].notna().sum() > 0, f"{name}_{suffix}"
        for suffix in ("vel_mean", "vel_sd", "vel_ci_low", "vel_ci_high"):
            assert table[f"{name}_{suffix}"].notna().all(), f"{name}_{suffix}"
    trajectory = config["trajectory"]
    assert trajectory["smoothness_order"] in (1, 2) and trajectory["sampler"] == "imh"
    assert set(trajectory["log_evidence_by_order"]) == {"1", "2"}
    assert trajectory["n_draws"] == 300 and trajectory["n_chains"] == 4
    # the noise sd, constant or varying, by evidence less Schwarz's term: every
    # order with either
    assert set(trajectory["score_by_model"]) == {
        f"order {o}, independent{v}" for o in (1, 2) for v in ("", ", varying sd")
    }
    scores = trajectory["score_by_model"]
    chosen = f"order {trajectory['smoothness_order']}, independent" + (
        ", varying sd" if trajectory["noise"] == "varying" else ""
    )
    assert scores[chosen] == max(scores.values())
    # the fitted noise sd is the table's and agrees with the per-frame LS sigma-hat
    sigma = table["sigma_mean"].dropna()
    if trajectory["noise"] == "constant":
        assert sigma.unique().tolist() == [pytest.approx(trajectory["sigma_m"])]
    else:
        assert np.sqrt(np.mean(sigma**2)) == pytest.approx(trajectory["sigma_m"], rel=0.05)
    assert 0.5 < trajectory["sigma_m"] / table["sigma_ls"].median() < 2
    assert config["prior"] == "trajectory smoothness" and "vague_prior" not in config
    assert trajectory["warnings"] == [] and trajectory["residual"] == "independent"
    assert trajectory["rho"] == 0.0


def test_frames_without_their_markers_are_bridged_with_wider_intervals(fitted):
    _, table, _ = fitted
    status = table["status"]
    unseen = np.zeros(len(table), dtype=bool)
    unseen[GAP] = unseen[HIDDEN] = True
    assert status[unseen].str.contains("bridged").all()
    assert status[~unseen].str.contains("bridged").sum() == 0
    # per-frame LS cannot place the shank there; the trajectory does, less surely
    assert table["phi2_ls"][unseen].isna().all()
    assert table["phi2_mean"][unseen].notna().all()
    # 20 frames (0.2 s) of a smooth movement: measured 1.34 times as wide mid-gap
    sd = table["phi2_sd"]
    assert sd.iloc[22:28].min() > 1.2 * sd.iloc[SEEN].max()
    # the widening is the gap's: it grows from the gap's edge towards its middle
    assert sd.iloc[SEEN].max() < sd.iloc[15] < sd.iloc[19] < sd.iloc[24]
    # where markers are seen, the posterior mean sits within its interval's reach of LS
    seen = table.iloc[SEEN]
    assert (np.abs(seen["phi2_mean"] - seen["phi2_ls"]) < 4 * seen["phi2_ls_sd"]).all()


def test_the_posterior_file_holds_the_draws_the_table_summarises_and_their_predictions(fitted):
    import arviz as az

    out, table, _ = fitted
    data = az.from_netcdf(out / "posterior.nc")
    assert {"posterior", "posterior_predictive", "sample_stats", "observed_data"} <= set(
        data.groups()
    )
    posterior = data.posterior
    assert posterior["phi2"].dims == ("chain", "draw", "frame")
    assert posterior.sizes["frame"] == STOP - FIRST
    np.testing.assert_allclose(
        posterior["phi2"].mean(("chain", "draw")).values, table["phi2_mean"], rtol=1e-8
    )
    np.testing.assert_allclose(
        posterior["phi2_velocity"].mean(("chain", "draw")).values,
        table["phi2_vel_mean"],
        rtol=1e-8,
    )
    predictive = data.posterior_predictive
    model = io.read_model(CHAIN_TOML).model
    assert sorted(predictive.data_vars) == sorted(
        f"{m}_{a}" for m in model.marker_names for a in "xy"
    )
    observed = data.observed_data["markers"]
    sigma = table["sigma_mean"].to_numpy()[SEEN]
    shank_x = predictive["shank1_x"]
    spread = shank_x.std(("chain", "draw")).values
    # an observed marker's prediction: its noise and the pose's uncertainty
    assert np.all(spread[SEEN] > 0.9 * sigma)
    seen = observed.sel(marker="shank1", axis="x").values[SEEN]
    z = (seen - shank_x.mean(("chain", "draw")).values[SEEN]) / spread[SEEN]
    assert np.all(np.abs(z) < 4)
    # the hidden shank is filled honestly: a prediction, wider than where it was seen
    assert np.isnan(observed.sel(marker="shank1").values[HIDDEN]).all()
    assert spread[22:28].min() > spread[SEEN].max()
    assert np.isfinite(predictive["shank1_y"].values).all()


def test_the_velocity_storage_file_is_the_table_s_velocities_in_degrees(fitted):
    out, table, _ = fitted
    header, columns = read_storage(out / "ik_velocity.sto")
    assert header["inDegrees"] == "yes"
    np.testing.assert_allclose(
        np.asarray(columns["phi2"], dtype=float),
        np.degrees(table["phi2_vel_mean"]),
        rtol=1e-9,  # estimates.csv keeps 10 significant digits
    )
    low = np.asarray(columns["phi2_ci_low"], dtype=float)
    high = np.asarray(columns["phi2_ci_high"], dtype=float)
    assert np.all(low < high)


@pytest.mark.parametrize(
    "options, words",
    [
        (("--prior", "ls-normal"), "does not apply"),
        (("--sampler", "metropolis-paper"), "samples with"),
        (("--ls-only",), "do not apply"),
        (("--residual", "ar1", "--noise", "varying"), "independent residuals only"),
    ],
)
def test_what_a_trajectory_cannot_do_is_refused_before_fitting(tmp_path, capsys, options, words):
    out = tmp_path / "fit"
    argv = fit_argv(example_csv(tmp_path), out, "--units", "mm", "--trajectory", *options)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and not out.exists()


def test_a_rotation_is_refused(tmp_path, capsys):
    model = EXAMPLES / "rotation.toml"
    markers = EXAMPLES / "rotation_markers.csv"
    out = tmp_path / "fit"
    assert main(fit_argv(markers, out, "--trajectory", model=model)) == 2
    assert "fits planar chains" in capsys.readouterr().err and not out.exists()


def test_the_frame_rate_comes_from_the_file_its_time_column_or_the_user():
    model_file = io.read_model(CHAIN_TOML)
    markers = np.zeros((5, model_file.model.n_markers, 2))

    def recording(time):
        data = io.MarkerData(markers, time, "test.csv")
        return io.Recording(model_file, data, "m", None, 1.0)

    assert frame_rate(recording(np.arange(5) / 250.0)) == pytest.approx(250.0)
    # a time column written to the microsecond (120 Hz steps 1e-4 apart)
    # its rate within what 1e-6 s of rounding over 4 steps (0.033 s) leaves: 3e-5
    assert frame_rate(recording(np.round(np.arange(5) / 120.0, 6))) == pytest.approx(120.0, 1e-4)
    assert frame_rate(recording(None), rate_hz=60.0) == 60.0
    assert frame_rate(recording(np.arange(5) / 250.0), rate_hz=250.0) == pytest.approx(250.0)
    with pytest.raises(io.BadInput, match="contradicts"):
        frame_rate(recording(np.arange(5) / 250.0), rate_hz=60.0)
    with pytest.raises(io.BadInput, match="give --rate-hz"):
        frame_rate(recording(None))
    with pytest.raises(io.BadInput, match="unequal"):  # a frame dropped
        frame_rate(recording(np.array([0.0, 0.01, 0.02, 0.04, 0.05])))
    with pytest.raises(io.BadInput, match="positive"):
        frame_rate(recording(None), rate_hz=-1.0)


def test_a_csv_without_time_or_rate_is_refused(tmp_path, capsys):
    out = tmp_path / "fit"
    argv = fit_argv(example_csv(tmp_path, with_time=False), out, "--units", "mm", "--trajectory")
    assert main(argv) == 2
    assert "--rate-hz" in capsys.readouterr().err and not out.exists()


def test_a_named_coordinate_s_rate_drops_its_zero_and_keeps_its_sign():
    from bayesik.io.model_file import NamedCoordinate

    knee = NamedCoordinate("knee_flexion", "phi2", -1, 0.3, True)
    assert knee.rate(np.array([1.0])).tolist() == [pytest.approx(-np.degrees(1.0))]
    low, high = knee.rate_interval(np.array([0.5]), np.array([2.0]))
    assert low[0] == pytest.approx(-np.degrees(2.0)) and high[0] == pytest.approx(-np.degrees(0.5))
    hip = NamedCoordinate("hip_x", "rx", 1, 0.5, False)
    assert hip.rate(np.array([0.25])).tolist() == [0.25]


def test_trajectory_options_are_checked():
    with pytest.raises(io.BadInput, match="smoothness"):
        FitOptions(trajectory=True, smoothness=3)
    with pytest.raises(io.BadInput, match="n_draws"):
        FitOptions(trajectory=True, n_draws=2)
    with pytest.raises(io.BadInput, match="noise must be"):
        FitOptions(trajectory=True, noise="heteroscedastic")


def test_a_cluster_residual_fit_moves_the_markers_its_offsets_say(tmp_path):
    """``--residual cluster``: the table keeps the pose, the posterior file adds every
    segment's cluster offset, and the predictive markers ride on those offsets."""
    import arviz as az

    from bayesik.kinematics import clustered_markers

    out = tmp_path / "fit"
    argv = fit_argv(example_csv(tmp_path), out, "--units", "mm", "--trajectory", "--quiet")
    options = ["--residual", "cluster", "--smoothness", "1", "--noise", "constant"]
    assert main(argv + options + ["--sampler", "imh", "--draws", "300"]) == 0
    table = pd.read_csv(out / "estimates.csv")
    config = json.loads((out / "config.json").read_text())
    assert config["trajectory"]["residual"] == "cluster"
    offsets = ["offset1_x", "offset1_y", "offset2_x", "offset2_y"]
    assert set(config["trajectory"]["smoothness_density"]) == {"rx", "ry", "phi1", "phi2", *offsets}
    assert not [c for c in table.columns if c.startswith("offset")]
    assert table["phi2_mean"].iloc[SEEN].notna().all()
    data = az.from_netcdf(out / "posterior.nc")
    posterior = data.posterior
    names = ["rx", "ry", "phi1", "phi2", *offsets]
    assert all(posterior[name].dims == ("chain", "draw", "frame") for name in names)
    draws = np.stack([posterior[name].values for name in names], axis=-1)
    model = io.read_model(CHAIN_TOML).model
    # the predictive less each draw's clustered markers is the likelihood's noise alone
    position = clustered_markers(draws, model)[..., model.marker_names.index("thigh1"), 0]
    noise = data.posterior_predictive["thigh1_x"].values - position
    sigma = config["trajectory"]["sigma_m"]
    n = noise.shape[0] * noise.shape[1]
    assert np.all(np.abs(noise.mean(axis=(0, 1))) < 4.5 * sigma / np.sqrt(n))
    np.testing.assert_allclose(noise.std(axis=(0, 1)), sigma, rtol=0.15)
    # and the offsets moved them: without them the predictive would sit elsewhere
    offset = np.abs(posterior["offset1_x"].mean(("chain", "draw")).values).max()
    assert offset > 20 * sigma / np.sqrt(n)
