"""``bayesik fit`` for a 3D cluster (``kind = "rigid3d"``): the model file, 3D marker
files (CSV, TRC, C3D), the per-frame pipeline and its outputs."""

import json
import pathlib
import re

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from bayesik import io, recording
from bayesik.bayes.quantiles import draw_quantile
from bayesik.cli import main
from bayesik.io.opensim import read_storage
from bayesik.kinematics import so3
from bayesik.ls import rigid3d as ls_rigid3d
from bayesik.recording import status as flags

DATA = pathlib.Path(__file__).parent / "data"
WALK = DATA / "opensim-core" / "subject01_walk1.trc"
SERVE = DATA / "kineticstoolkit" / "kinematics_tennis_serve_nan_frames101-400.c3d"

LOCAL = np.array([[0.04, 0.0, 0.0], [-0.03, 0.05, 0.01], [0.0, -0.04, 0.06], [0.02, 0.03, -0.05]])
NAMES = ("T1", "T2", "T3", "T4")
CLUSTER_TOML = """kind = "rigid3d"
name = "thigh cluster"
sequence = "ZXY"
angles = ["flexion", "adduction", "rotation"]

[markers]
T1 = [0.04, 0.00, 0.00]
T2 = [-0.03, 0.05, 0.01]
T3 = [0.00, -0.04, 0.06]
T4 = [0.02, 0.03, -0.05]
"""
LS_ONLY = recording.FitOptions(bayes_every=0)


def write(tmp_path, name: str, text: str) -> pathlib.Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def simulated(n, seed, sigma=0.7e-3):
    """A cluster turning through ZXY angles of up to 35 deg while it moves."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 3, n)
    angles = np.stack([0.6 * np.sin(2 * t), 0.2 * np.sin(3 * t), 0.1 * np.cos(t)], 1)
    translation = np.stack([0.3 + 0.1 * t, 0.9 + 0.01 * np.sin(t), 0.1 * np.cos(t)], 1)
    rotation = so3.matrix_from_euler(angles, "ZXY")
    markers = np.einsum("nij,kj->nki", rotation, LOCAL) + translation[:, None]
    return markers + sigma * rng.standard_normal(markers.shape), angles, translation


def write_csv(path, markers, time=None) -> pathlib.Path:
    columns = {} if time is None else {"time": time}
    for k, name in enumerate(NAMES):
        for d, axis in enumerate("xyz"):
            columns[f"{name}_{axis}"] = markers[:, k, d]
    pd.DataFrame(columns).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = write(tmp_path_factory.mktemp("model"), "cluster.toml", CLUSTER_TOML)
    return io.read_model(path)


def make_recording(model_file, markers, reference_frame=None) -> io.Recording:
    data = io.MarkerData(np.array(markers, dtype=float), None, "test")
    ratio = io.marker_spacing_ratio(model_file.model, data)
    return io.Recording(model_file, data, "m", reference_frame, ratio)


# ----------------------------------------------------------------------------- the model file


def test_a_cluster_model_file_reads_its_markers_sequence_and_angle_names(model_file):
    model = model_file.model
    assert model.kind == "rigid3d" and model.marker_names == NAMES
    np.testing.assert_array_equal(model.local_m, LOCAL)
    assert model_file.sequence == "ZXY"
    assert model_file.angle_names == ("flexion", "adduction", "rotation")
    assert model.about_m is None and model.n_params == 6


def test_a_cluster_without_positions_or_names_gets_the_defaults(tmp_path):
    text = 'kind = "rigid3d"\nmarkers = ["A", "B", "C"]\nabout = [0, 0, 0.1]\n'
    model_file = io.read_model(write(tmp_path, "m.toml", text))
    assert model_file.model.local_m is None
    assert model_file.sequence == "ZXY"
    assert model_file.angle_names == ("rot1_Z", "rot2_X", "rot3_Y")
    np.testing.assert_array_equal(model_file.model.about_m, [0, 0, 0.1])
    assert model_file.model.param_names == ("wx", "wy", "wz")


@pytest.mark.parametrize(
    "text, message",
    [
        ('markers = ["A", "B"]', "at least 3 markers"),
        ("[markers]\nA = [0, 0, 0]\nB = [0.1, 0, 0]\nC = [0.2, 0, 0]", "collinear"),
        ("[markers]\nA = [0, 0]\nB = [0.1, 0]\nC = [0.2, 0.1]", "[x, y, z]"),
        ('plane = ["X", "Y"]\nmarkers = ["A", "B", "C"]', "takes no 'plane'"),
        ('sequence = "ZZY"\nmarkers = ["A", "B", "C"]', "sequence"),
        ('angles = ["a", "a", "b"]\nmarkers = ["A", "B", "C"]', "distinct"),
        ('angles = ["flexion", "sigma", "b"]\nmarkers = ["A", "B", "C"]', "share"),
        ('angles = ["angle_1", "a", "b"]\nmarkers = ["A", "B", "C"]', "share"),
        ('markers = ["A", "B", "C"]\n[priors]\nwx = { normal = [0, 1] }', "takes rotation"),
        (
            'about = [0, 0, 0]\nmarkers = ["A", "B", "C"]\n[priors]\ntx = { normal = [0, 1] }',
            "no translation",
        ),
        (
            'markers = ["A", "B", "C"]\n[priors]\nrotation = { mean = [0, 0], sd = 5 }',
            "3 angles",
        ),
        (
            'markers = ["A", "B", "C"]\n[priors]\nrotation = { mean = [0, 0, 0], sd = 0 }',
            "positive angle",
        ),
    ],
)
def test_a_bad_cluster_model_file_is_refused_in_one_line(tmp_path, text, message):
    path = write(tmp_path, "bad.toml", 'kind = "rigid3d"\n' + text + "\n")
    with pytest.raises(io.ModelFileError) as raised:
        io.read_model(path)
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_the_custom_prior_of_a_cluster_is_read_in_its_sequence(tmp_path):
    from bayesik.bayes import Normal

    text = CLUSTER_TOML.replace(
        "[markers]",
        "[priors]\nrotation = { mean = [30, -5, 2], sd = 4 }\n"
        'tx = { normal = [300, 2], unit = "mm" }\nsigma = { range = [0.1, 5], unit = "mm" }\n\n'
        "[markers]",
    )
    model_file = io.read_model(write(tmp_path, "c.toml", text))
    prior = recording.prior_for("custom", model_file)
    assert prior.name == "custom"
    expected = Rotation.from_euler("ZXY", [30, -5, 2], degrees=True).as_matrix()
    np.testing.assert_allclose(prior.rotation_mean, expected, atol=1e-12)
    assert prior.rotation_sd_rad == pytest.approx(np.radians(4))
    assert prior.translation == {"tx": Normal(0.3, 0.002)}
    assert prior.sigma_range_m == pytest.approx((1e-4, 5e-3))
    with pytest.raises(io.BadInput, match="planar"):
        recording.prior_for("ls-normal", model_file)


# ----------------------------------------------------------------------------- marker files


def test_a_cluster_csv_needs_x_y_and_z_columns(tmp_path, model_file):
    markers, _, _ = simulated(5, 0)
    path = write_csv(tmp_path / "m.csv", markers)
    data = io.read_markers(path, model_file.model)
    np.testing.assert_array_equal(data.markers_m, markers)
    frame = pd.read_csv(path).drop(columns="T3_z")
    frame.to_csv(path, index=False)
    with pytest.raises(io.BadInput, match="'T3_z'"):
        io.read_markers(path, model_file.model)


def test_a_trc_cluster_is_read_in_3d_and_fitted_against_its_reference_frame(tmp_path):
    text = 'kind = "rigid3d"\nmarkers = ["R.Thigh.Upper", "R.Thigh.Front", "R.Thigh.Rear"]\n'
    loaded = io.load_recording(write(tmp_path, "thigh.toml", text), WALK, reference_frame=3)
    table = io.read_marker_table(WALK)
    names = ["R.Thigh.Upper", "R.Thigh.Front", "R.Thigh.Rear"]
    index = [table.labels.index(name) for name in names]
    np.testing.assert_array_equal(loaded.data.markers_m, table.positions_m[:, index])
    fitted = recording.fit_recording(loaded, LS_ONLY).table
    assert fitted.loc[3, "status"] == "reference-frame"
    assert np.isnan(fitted.loc[3, "rot1_Z_ls"])
    # the rotation from frame 3 to frame f, by scipy's own Kabsch fit of the centred points
    before = table.positions_m[3, index]
    for f in (0, 40, 150):
        after = table.positions_m[f, index]
        expected, _ = Rotation.align_vectors(after - after.mean(0), before - before.mean(0))
        got = Rotation.from_euler("ZXY", fitted.loc[f, ["rot1_Z_ls", "rot2_X_ls", "rot3_Y_ls"]])
        assert (got.inv() * expected).magnitude() < 1e-9
        translation = after.mean(0) - expected.apply(before.mean(0))
        np.testing.assert_allclose(
            fitted.loc[f, ["tx_ls", "ty_ls", "tz_ls"]], translation, atol=1e-9
        )


def test_a_c3d_cluster_with_gaps_is_flagged_where_a_marker_is_missing(tmp_path):
    # the right upper arm of the tennis serve: RSHO is missing in four runs of frames
    text = 'kind = "rigid3d"\nmarkers = ["RSHO", "RUPA", "RELB", "RFRM"]\n'
    loaded = io.load_recording(write(tmp_path, "arm.toml", text), SERVE)
    fitted = recording.fit_recording(loaded, LS_ONLY).table
    missing = ~loaded.data.present[:, 0]
    assert 20 < missing.sum() < 60
    has_flag = fitted["status"].str.contains("missing(RSHO)", regex=False)
    np.testing.assert_array_equal(has_flag.to_numpy(), missing)
    # three markers still fix the pose: estimates where RSHO is missing
    assert np.isfinite(fitted.loc[missing, "rot1_Z_ls"]).all()


# ----------------------------------------------------------------------------- the pipeline


def test_the_ls_angles_are_those_of_gauss_newton_and_their_sd_is_the_delta_method(model_file):
    markers, _, _ = simulated(20, 1)
    fitted = recording.fit_recording(make_recording(model_file, markers), LS_ONLY).table
    direct = ls_rigid3d.gauss_newton_fit(LOCAL, markers)
    angles = so3.euler_from_matrix(direct.rotation, "ZXY")
    np.testing.assert_array_equal(
        fitted[["flexion_ls", "adduction_ls", "rotation_ls"]].to_numpy(), angles
    )
    np.testing.assert_array_equal(fitted[["tx_ls", "ty_ls", "tz_ls"]], direct.translation)
    np.testing.assert_allclose(
        fitted[["qw_ls", "qx_ls", "qy_ls", "qz_ls"]], so3.quaternion_from_matrix(direct.rotation)
    )
    # the delta method against Monte Carlo through the exact map
    rng = np.random.default_rng(2)
    for i in (0, 7):
        w = rng.multivariate_normal(np.zeros(3), direct.cov[i, :3, :3], size=200_000)
        spread = so3.euler_from_matrix(direct.rotation[i] @ so3.exp(w), "ZXY").std(axis=0)
        sd = fitted.loc[i, ["flexion_ls_sd", "adduction_ls_sd", "rotation_ls_sd"]].to_numpy()
        np.testing.assert_allclose(sd, spread, rtol=0.01)


def test_bik_of_a_cluster_covers_the_truth_and_flags_missing_markers(tmp_path, model_file):
    markers, angles, translation = simulated(400, 3)
    markers[30:35, 1] = np.nan
    markers[60:63, 1:3] = np.nan
    options = recording.FitOptions(seed=4)
    fitted = recording.fit_recording(make_recording(model_file, markers), options).table
    assert fitted.loc[31, "status"] == "missing(T2)"
    assert fitted.loc[61, "status"].startswith("missing(T2 T3); unidentifiable(")
    assert np.isnan(fitted.loc[61, "flexion_mean"])
    ok = fitted["status"].eq("ok").to_numpy()
    assert ok.sum() == 392
    names = ["flexion", "adduction", "rotation", "tx", "ty", "tz"]
    truth = np.concatenate([angles, translation], axis=1)
    low = fitted[[f"{n}_ci_low" for n in names]].to_numpy()[ok]
    high = fitted[[f"{n}_ci_high" for n in names]].to_numpy()[ok]
    inside = (low <= truth[ok]) & (truth[ok] <= high)
    # each coordinate over 392 frames with independent noise: binomial sd 1.1%
    coverage = inside.mean(axis=0)
    assert np.all((0.915 < coverage) & (coverage < 0.985)), dict(zip(names, coverage, strict=True))
    # the credible cone about the mean rotation holds the true rotation 95% of the time
    mean_rotation = so3.matrix_from_euler(
        fitted[["flexion_mean", "adduction_mean", "rotation_mean"]].to_numpy()[ok], "ZXY"
    )
    distance = so3.angular_distance(mean_rotation, so3.matrix_from_euler(angles[ok], "ZXY"))
    assert 0.915 < np.mean(distance <= fitted.loc[ok, "cone_radius"].to_numpy()) < 0.985
    # the mean rotation's angles are the reported means, its quaternion too
    mean_q = fitted[["qw_mean", "qx_mean", "qy_mean", "qz_mean"]].to_numpy()[ok]
    from_angles = so3.matrix_from_euler(
        fitted[["flexion_mean", "adduction_mean", "rotation_mean"]].to_numpy()[ok], "ZXY"
    )
    np.testing.assert_allclose(so3.quaternion_from_matrix(from_angles), mean_q, atol=1e-12)
    assert (fitted.loc[ok, "cone_radius"] > 0).all()
    assert (fitted.loc[ok, "flexion_rhat"] < 1.01).all()


def test_a_cluster_fit_does_not_depend_on_chunking(model_file):
    markers, _, _ = simulated(40, 5)
    data = make_recording(model_file, markers)
    whole = recording.fit_recording(data, recording.FitOptions(seed=1)).table
    chunked = recording.fit_recording(data, recording.FitOptions(seed=1, chunk_frames=7)).table
    pd.testing.assert_frame_equal(whole, chunked, check_exact=True)


def test_a_frame_near_gimbal_lock_is_flagged(model_file):
    angles = np.array([[0.3, 0.2, 0.1], [0.3, np.radians(85), 0.1]])
    rotation = so3.matrix_from_euler(angles, "ZXY")
    markers = np.einsum("nij,kj->nki", rotation, LOCAL)
    markers += 1e-4 * np.random.default_rng(0).standard_normal(markers.shape)
    fitted = recording.fit_recording(make_recording(model_file, markers), LS_ONLY).table
    assert fitted.loc[0, "status"] == "ok"
    pattern = r"gimbal-lock\(([0-9.]+) deg from the lock of ZXY\)"
    match = re.fullmatch(pattern, fitted.loc[1, "status"])
    assert match and 4.5 < float(match.group(1)) < 5.5
    assert flags.FLAGS["gimbal-lock"].in_figure


def test_cli_fit_of_a_cluster_writes_its_files(tmp_path, capsys):
    model = write(tmp_path, "cluster.toml", CLUSTER_TOML)
    markers, _, _ = simulated(30, 6)
    data = write_csv(tmp_path / "markers.csv", markers, time=np.arange(30) / 100)
    out = tmp_path / "out"
    argv = ["fit", "--model", str(model), "--markers", str(data), "--out", str(out), "--quiet"]
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["model_kind"] == "rigid3d" and config["sequence"] == "ZXY"
    assert config["param_names"] == ["flexion", "adduction", "rotation", "tx", "ty", "tz"]
    assert set(config["files"]) >= {"estimates.csv", "posterior.nc", "ik.mot", "ik_sd.sto"}
    table = pd.read_csv(out / "estimates.csv")
    header, motion = read_storage(out / "ik_ls.mot")
    assert header["inDegrees"] == "yes"
    np.testing.assert_allclose(motion["flexion"], np.degrees(table["flexion_ls"]), rtol=1e-9)
    np.testing.assert_allclose(motion["tx"], table["tx_ls"], rtol=1e-9)
    import arviz as az

    posterior = az.from_netcdf(out / "posterior.nc")
    assert set(posterior.posterior.data_vars) == {
        "flexion", "adduction", "rotation", "tx", "ty", "tz", "sigma"
    }  # fmt: skip
    draws = posterior.posterior["flexion"].sel(frame=4).to_numpy()
    assert draw_quantile(draws, 0.025) == pytest.approx(table.loc[4, "flexion_ci_low"], abs=1e-9)
    # a reference frame is refused where the model file gives the local positions
    assert main([*argv, "--overwrite", "--reference-frame", "2"]) == 2
    assert "every frame has its own pose" in capsys.readouterr().err


def test_reported_parameters_of_a_cluster_about_a_point(tmp_path):
    text = 'kind = "rigid3d"\nmarkers = ["A", "B", "C"]\nabout = [0, 0, 0]\nsequence = "xyz"\n'
    model_file = io.read_model(write(tmp_path, "m.toml", text))
    names, mask = recording.table.reported_parameters(model_file)
    assert names == ("rot1_X", "rot2_Y", "rot3_Z") and mask.all()


def test_a_custom_rotation_prior_from_the_model_file_pulls_as_the_gaussian_product(tmp_path):
    # a prior about a rotation away from the data's, as tight as the data: for small
    # spreads the posterior is near the product of two Gaussians in the tangent space
    # at the LS rotation, the data's (the Laplace covariance, times dof / (dof - 2)
    # for sigma integrated out) and the prior's (sd per axis, about log(R_hat^T R0))
    markers, angles, _ = simulated(6, 8)
    prior_angles = angles[3] + np.radians([1.5, -1.0, 0.8])
    spec = ", ".join(f"{v:.6f}" for v in prior_angles)
    text = CLUSTER_TOML.replace(
        "[markers]",
        f'[priors]\nrotation = {{ mean = [{spec}], sd = 0.012, unit = "rad" }}\n\n[markers]',
    )
    model_file = io.read_model(write(tmp_path, "c.toml", text))
    options = recording.FitOptions(prior=recording.prior_for("custom", model_file), seed=2)
    fitted = recording.fit_recording(make_recording(model_file, markers[3:4]), options).table
    assert fitted.loc[0, "status"] == "ok"
    direct = ls_rigid3d.gauss_newton_fit(LOCAL, markers[3:4])
    r_hat, dof = direct.rotation[0], 3 * 4 - 6
    data_precision = np.linalg.inv(direct.cov[0, :3, :3] * dof / (dof - 2))
    prior_precision = np.eye(3) / 0.012**2
    pull = so3.log(r_hat.T @ so3.matrix_from_euler(prior_angles, "ZXY"))
    expected = np.linalg.solve(data_precision + prior_precision, prior_precision @ pull)
    mean = so3.matrix_from_euler(
        fitted.loc[0, ["flexion_mean", "adduction_mean", "rotation_mean"]].to_numpy(float), "ZXY"
    )
    got = so3.log(r_hat.T @ mean)
    # the pull is ~1 deg; its error within 15% of it (a kappa off by 2 moves it ~30%)
    assert np.linalg.norm(got - expected) < 0.15 * np.linalg.norm(expected), (got, expected)
