"""Fitting a recording: multi-start LS, identifiability, B-IK with the real engine, outputs.

B-IK runs the real engine on small inputs with the ``imh`` sampler (the
default sampler without its NUTS fallback, whose recompiles would dominate the
suite's time); the command-line test runs the default sampler.
"""

import json
import pathlib
import warnings

import numpy as np
import pandas as pd
import pytest

from bayesik import io, ls, recording
from bayesik.bayes import Posterior
from bayesik.bayes.settings import FLAT_PRIOR_DRAWS
from bayesik.cli import main
from bayesik.kinematics import chain_markers, rotate_about
from bayesik.observation import ChainObservation
from bayesik.recording import status as flags
from bayesik.recording.run import _record_bayes
from bayesik.recording.table import FrameTable
from bayesik.simulate import simulate

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
CHAIN_TOML = EXAMPLES / "chain2.toml"
IMH = recording.FitOptions(sampler="imh", seed=0)
LS_ONLY = recording.FitOptions(bayes_every=0)


@pytest.fixture(scope="module")
def chain2():
    return io.read_model(CHAIN_TOML)


def make_recording(model_file, markers_m, time=None) -> io.Recording:
    data = io.MarkerData(np.array(markers_m, dtype=float), time, "test")
    ratio = io.marker_spacing_ratio(model_file.model, data)
    return io.Recording(model_file, data, "m", None, ratio)


def status(table, frame) -> str:
    return table.loc[frame, "status"]


# ----------------------------------------------------------------------------- local minima


def rss_gradient(obs, q):
    residual_and_jacobian, _ = ls.chain_residuals(obs)
    residual, jacobian, _ = residual_and_jacobian(q, np.arange(len(q)))
    return np.einsum("nmp,nm->np", jacobian, residual)


def local_minimum_case(model):
    # Constructed: the shank shows one marker only, so the plate fit cannot
    # orient it and starts it at 0 deg, about opposite its true orientation
    # (phi1 + phi2 = -190 deg). From there the solver settles in a genuine local
    # minimum (zero gradient) with an RSS of ~0.09 m^2, the thigh swung round.
    q_true = np.array([[0.0, 0.0, np.radians(-30.0), np.radians(-160.0)]])
    markers = chain_markers(q_true, model)
    markers[:, 5:] = np.nan
    return q_true, markers


def test_plate_fit_local_minimum_is_detected_and_the_global_one_kept(chain2):
    q_true, markers = local_minimum_case(chain2.model)
    obs = ChainObservation(chain2.model, markers)
    plate = ls.fit_chain_ls(obs)
    # the premise: plain `ls` really is stuck in a local minimum here
    assert plate.rss[0] > 1e-2
    assert np.abs(rss_gradient(obs, plate.q)).max() < 1e-10
    fit = ls.fit_chain_multistart(obs)
    assert fit.local_minimum.tolist() == [True] and fit.stalled.tolist() == [False]
    assert fit.result.rss[0] < 1e-20
    np.testing.assert_allclose(fit.result.q, q_true, atol=1e-9)
    assert fit.rss_plate_fit[0] == pytest.approx(plate.rss[0])


def test_local_minimum_reaches_the_status_and_bayes_never_silently_sits_there(chain2):
    _, markers = local_minimum_case(chain2.model)
    noisy = markers + 5e-4 * np.random.default_rng(0).standard_normal(markers.shape)
    table = recording.fit_recording(make_recording(chain2, noisy), IMH).table
    assert "ls-local-minimum(" in status(table, 0)
    assert table.loc[0, "phi1_ls"] == pytest.approx(np.radians(-30), abs=np.radians(1))
    mean, sd = table.loc[0, "phi1_mean"], table.loc[0, "phi1_sd"]
    # Either the posterior agrees with the global LS minimum, or the status says it failed.
    if np.isfinite(mean):
        assert abs(mean - table.loc[0, "phi1_ls"]) < sd
    else:
        assert "bayes-" in status(table, 0)


def test_multistart_changes_nothing_on_clean_data():
    truth, obs = simulate(fitting_model(), "paper-2019", 300, seed=4)
    fit = ls.fit_chain_multistart(obs)
    plate = ls.fit_chain_ls(obs)
    # with every marker present at paper noise, the plate-fit start is always best
    assert not fit.local_minimum.any() and not fit.stalled.any()
    np.testing.assert_array_equal(fit.result.q, plate.q)
    np.testing.assert_array_equal(fit.start, "plate-fit")


def fitting_model():
    from bayesik.models import paper_chain

    return paper_chain(2)


# ----------------------------------------------------------------------------- identifiability


def test_unidentifiable_frames_get_nan_and_a_status_saying_why(chain2):
    q = np.array([[0.01, 0.9, -1.4, -0.6]] * 6)
    markers = chain_markers(q, chain2.model)
    markers += 5e-4 * np.random.default_rng(1).standard_normal(markers.shape)
    markers[1, 4:] = np.nan  # no shank marker: phi2 free
    markers[2] = np.nan  # nothing at all
    markers[3, [1, 2, 3, 5, 6, 7]] = np.nan  # one marker per segment: 4 coordinates, 4 parameters
    markers[4, [1, 2, 3]] = np.nan  # one thigh marker, full shank: still identifiable
    table = recording.fit_recording(make_recording(chain2, markers), IMH).table

    assert "unidentifiable(phi2 not determined: markers present: thigh 4/4 shank 0/4)" in status(
        table, 1
    )
    assert "unidentifiable(rx ry phi1 phi2 not determined" in status(table, 2)
    for frame in (1, 2):
        row = table.loc[frame]
        assert row.filter(regex="_(ls|mean|sd|ci_low|ci_high)$").isna().all()
        assert np.isnan(row["sigma_ls"]) and np.isnan(row["sigma_mean"])
    # exactly determined: an LS pose, but no noise estimate and no B-IK
    assert "noise-undetermined(4 coordinates for 4 parameters)" in status(table, 3)
    assert np.isfinite(table.loc[3, "phi2_ls"]) and np.isnan(table.loc[3, "sigma_ls"])
    assert np.isnan(table.loc[3, "phi2_mean"])
    for frame in (0, 4, 5):
        assert table.loc[frame, "phi2_ls"] == pytest.approx(-0.6, abs=0.05)
        assert np.isfinite(table.loc[frame, "phi2_mean"])
        assert "unidentifiable" not in status(table, frame)
    assert status(table, 0) == "ok" and status(table, 4).startswith("missing(thigh2 thigh3 thigh4)")
    assert table["markers_present"].tolist() == [8, 4, 0, 2, 5, 8]


def test_a_swapped_marker_is_flagged_as_a_poor_fit(chain2):
    truth, obs = simulate(fitting_model(), "code-2021", 40, seed=5)
    markers = np.array(obs.markers_m)
    markers[17, [0, 4]] = markers[17, [4, 0]]  # thigh1 and shank1 labels swapped
    table = recording.fit_recording(make_recording(chain2, markers), LS_ONLY).table
    flagged = table.index[table["status"].str.contains("poor-fit")].tolist()
    assert flagged == [17]


# ----------------------------------------------------------------------------- missing markers


@pytest.fixture(scope="module")
def full_and_missing(chain2):
    truth, obs = simulate(fitting_model(), "code-2021", 200, seed=7)
    markers = np.array(obs.markers_m)
    gapped = markers.copy()
    gapped[:, chain2.model.marker_names.index("shank4")] = np.nan
    full = recording.fit_recording(make_recording(chain2, markers), IMH).table
    missing = recording.fit_recording(make_recording(chain2, gapped), IMH).table
    return truth, full, missing


def test_a_missing_marker_leaves_estimates_unbiased(full_and_missing):
    truth, _, missing = full_and_missing
    for j, name in enumerate(truth.param_names):
        for kind in ("ls", "mean"):
            error = missing[f"{name}_{kind}"].to_numpy() - truth.q[:, j]
            if name.startswith("phi"):
                error = (error + np.pi) % (2 * np.pi) - np.pi
            # |mean error| below 3 standard errors: a false alarm has
            # probability 0.3% per parameter, and the run is seeded.
            assert abs(error.mean()) < 3 * error.std(ddof=1) / np.sqrt(len(error)), (name, kind)


def test_a_missing_marker_widens_the_intervals_and_they_still_cover(full_and_missing):
    truth, full, missing = full_and_missing
    for j, name in enumerate(truth.param_names):
        width_full = full[f"{name}_ci_high"] - full[f"{name}_ci_low"]
        width_missing = missing[f"{name}_ci_high"] - missing[f"{name}_ci_low"]
        assert np.median(width_missing / width_full) > 1.0, name
        covered = (missing[f"{name}_ci_low"] <= truth.q[:, j]) & (
            truth.q[:, j] <= missing[f"{name}_ci_high"]
        )
        # 95% nominal; with 200 frames the binomial sd is 1.5%, so 3 sd is 4.6%.
        assert abs(covered.mean() - 0.95) < 0.046, name
    assert missing["status"].str.startswith("missing(shank4)").all()
    # and nothing else, but misfit where sigma-hat passes its 2 mm (sigma is up to 2 mm here)
    others = {name for value in missing["status"] for name in flags.flag_names(value)}
    assert others <= {"missing", "misfit"}
    misfit = missing["status"].str.contains("misfit", regex=False)
    np.testing.assert_array_equal(misfit, missing["sigma_ls"] > flags.MISFIT_SIGMA_M)


def test_posterior_mean_sits_on_the_ls_estimate_under_the_vague_prior(full_and_missing):
    # Under a flat pose prior the posterior of a linear Gaussian model is a
    # multivariate t centred on the LS estimate, so the posterior mean differs
    # from LS by its Monte Carlo error, sd / sqrt(ESS), and by the kinematics'
    # curvature, of order sigma / L ~ 0.003 sd here. Over 200 frames x 4
    # parameters, |z| > 4.5 has probability ~800 x 7e-6 = 0.5% by chance.
    # What FAR_FROM_LS_SD relies on: 1 sd is far beyond both.
    _, full, _ = full_and_missing
    for name in ("rx", "ry", "phi1", "phi2"):
        gap = (full[f"{name}_mean"] - full[f"{name}_ls"]).abs() / full[f"{name}_sd"]
        bound = 4.5 / np.sqrt(full[f"{name}_ess_bulk"]) + 0.01
        assert (gap < bound).all(), (name, (gap / bound).max())
    assert bound.max() < flags.FAR_FROM_LS_SD


# ----------------------------------------------------------------------------- chains


def two_mode_posterior(n_poses=3):
    rng = np.random.default_rng(0)
    draws = 0.001 * rng.standard_normal((n_poses, 4, 500, 4))
    sigma = 0.001 + 1e-5 * rng.standard_normal((n_poses, 4, 500))
    draws[1, 2:, :, 3] += 0.5  # pose 1: two chains sit in another mode of phi2
    return Posterior(
        "imh",
        "vague",
        ("rx", "ry", "phi1", "phi2"),
        np.array([0, 0, 1, 1], bool),
        draws,
        sigma,
        1.0,
    )


def test_chains_that_disagree_are_flagged_and_not_averaged():
    posterior = two_mode_posterior()
    table = FrameTable(3, posterior.param_names)
    _record_bayes(table, np.arange(3), posterior, np.zeros((3, 4)), "vague")
    frame = table.frame(None)
    assert status(frame, 1).startswith("bayes-chains-disagree(R-hat")
    assert "on phi2" in status(frame, 1)
    assert frame.loc[1].filter(regex="_(mean|sd|ci_low|ci_high)$").isna().all()
    assert frame.loc[1, "phi2_rhat"] > flags.RHAT_DISAGREE  # the diagnostic stays
    for pose in (0, 2):
        assert status(frame, pose) == "ok"
        assert np.isfinite(frame.loc[pose, "phi2_mean"])


# ----------------------------------------------------------------------------- outputs


def test_results_do_not_depend_on_chunking(tmp_path, chain2):
    truth, obs = simulate(fitting_model(), "code-2021", 20, seed=2)
    rec = make_recording(chain2, obs.markers_m)
    one = recording.write_fit(rec, tmp_path / "one", recording.FitOptions(sampler="imh"))
    chunked = recording.write_fit(
        rec, tmp_path / "chunked", recording.FitOptions(sampler="imh", chunk_frames=7)
    )
    pd.testing.assert_frame_equal(one.table, chunked.table)
    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        a = az.from_netcdf(tmp_path / "one" / "posterior.nc")
        b = az.from_netcdf(tmp_path / "chunked" / "posterior.nc")
    # 4 chains of the flat prior's draws per chain, 20 frames
    assert a.posterior["phi2"].shape == (4, FLAT_PRIOR_DRAWS, 20)
    np.testing.assert_array_equal(b.posterior["frame"].values, np.arange(20))
    np.testing.assert_array_equal(a.posterior["phi2"].values, b.posterior["phi2"].values)
    np.testing.assert_array_equal(
        b.observed_data["markers"].sel(marker="shank1", axis="y").values,
        np.asarray(obs.markers_m)[:, 4, 1],
    )


def test_a_recording_fitted_in_parts_elsewhere_and_joined_is_the_one_fit(tmp_path, chain2):
    # as bayesik batch runs a long trial: parts on other processes, each with its own
    # posterior file, joined in order
    truth, obs = simulate(fitting_model(), "code-2021", 20, seed=2)
    rec = make_recording(chain2, obs.markers_m)
    options = recording.FitOptions(sampler="imh")
    one = recording.fit_recording(rec, options, tmp_path / "one.nc")
    bounds = [(0, 6), (6, 7), (7, 20)]
    parts = [recording.fit_part(rec, a, b, options, tmp_path / f"part{a}.nc") for a, b in bounds]
    joined = recording.join_parts(rec, parts, tmp_path / "joined.nc")
    pd.testing.assert_frame_equal(one.table, joined.table, check_exact=True)
    np.testing.assert_array_equal(one.residual_m, joined.residual_m)
    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        a, b = az.from_netcdf(tmp_path / "one.nc"), az.from_netcdf(tmp_path / "joined.nc")
    for group in ("posterior", "sample_stats", "observed_data"):
        assert a[group].equals(b[group]), group
    with pytest.raises(ValueError, match="do not follow"):
        recording.join_parts(rec, [parts[0], parts[2]])


def test_a_failure_leaves_nothing_half_written(tmp_path, chain2, monkeypatch):
    truth, obs = simulate(fitting_model(), "code-2021", 5, seed=2)
    rec = make_recording(chain2, obs.markers_m)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("bayesik.recording.write.plot_estimates", broken)
    with pytest.raises(RuntimeError):
        recording.write_fit(rec, tmp_path / "new", LS_ONLY)
    assert not (tmp_path / "new").exists()
    old = tmp_path / "old"
    old.mkdir()
    (old / "estimates.csv").write_text("previous results\n")
    # overwriting: the old set stays whole until the new one is complete
    with pytest.raises(RuntimeError):
        recording.write_fit(rec, old, LS_ONLY, overwrite=True)
    assert sorted(p.name for p in old.iterdir()) == ["estimates.csv"]
    assert (old / "estimates.csv").read_text() == "previous results\n"
    # ... also when the folder is named through ~ (it exists: it must survive)
    monkeypatch.setenv("HOME", str(tmp_path))
    with pytest.raises(RuntimeError):
        recording.write_fit(rec, "~/old", LS_ONLY, overwrite=True)
    assert (old / "estimates.csv").read_text() == "previous results\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]  # no staging left behind


def test_rotation_recording_pairs_every_frame_with_the_reference(tmp_path):
    rec = io.load_recording(EXAMPLES / "rotation.toml", EXAMPLES / "rotation_markers.csv")
    result = recording.write_fit(rec, tmp_path / "rot", IMH)
    table = result.table
    assert status(table, 0) == "reference-frame" and np.isnan(table.loc[0, "dphi_ls"])
    dphi = np.radians(np.linspace(0, 50, 41))
    rest = table.iloc[1:]
    # The model takes the reference frame as exact, but it is as noisy as the
    # others, so the true error sd is about sqrt(2) times the posterior sd:
    # 6 posterior sd is ~4 true sd (a miss has probability ~1e-4 per value).
    for name, true in (("rx", 0.10), ("ry", -0.05), ("dphi", dphi[1:])):
        z = (rest[f"{name}_mean"] - true) / rest[f"{name}_sd"]
        assert np.abs(z).max() < 6, name
        assert np.all(np.abs(rest[f"{name}_ls"] - rest[f"{name}_mean"]) < rest[f"{name}_sd"])
    assert (pathlib.Path(tmp_path / "rot") / "posterior.nc").exists()


def test_a_frame_without_rotation_has_no_centre(tmp_path):
    rec = io.load_recording(EXAMPLES / "rotation.toml", EXAMPLES / "rotation_markers.csv")
    markers = np.array(rec.data.markers_m[:4])
    markers[1] = markers[0]  # not turned at all: no centre of rotation
    # turned by 0.02 deg, measured with 0.1 mm noise: the turn is within 3 sd of none
    turned = rotate_about(markers[0], np.array([0.10, -0.05]), np.radians(0.02))
    markers[2] = turned + 1e-4 * np.random.default_rng(0).standard_normal(turned.shape)
    data = io.MarkerData(markers, None, "test")
    rec = io.Recording(rec.model_file, data, "m", 0, rec.spacing_ratio)
    table = recording.fit_recording(rec, LS_ONLY).table
    assert status(table, 1) == (
        "unidentifiable(rx ry not determined: no rotation to locate a centre by)"
    )
    assert table.loc[1].filter(regex="_ls$").isna().all()
    assert status(table, 2).startswith("small-rotation(")
    assert status(table, 3) == "ok"


# ----------------------------------------------------------------------------- command line


def tiny_csv(tmp_path, chain2) -> pathlib.Path:
    markers = pd.read_csv(EXAMPLES / "chain2_markers.csv").iloc[140:152]
    path = tmp_path / "tiny.csv"
    markers.to_csv(path, index=False)
    return path


def fit_argv(markers, out, *options, model=CHAIN_TOML) -> list[str]:
    """``bayesik fit`` arguments for ``markers`` into ``out``, with further ``options``."""
    return ["fit", "--model", str(model), "--markers", str(markers), "--out", str(out), *options]


def test_cli_fit_end_to_end(tmp_path, chain2, capsys):
    out = tmp_path / "fit"
    code = main(fit_argv(tiny_csv(tmp_path, chain2), out, "--units", "mm", "--quiet"))
    assert code == 0, capsys.readouterr().err
    written = sorted(p.name for p in out.iterdir())
    assert written == [
        "config.json",
        "estimates.csv",
        "estimates.png",
        "ik.mot",
        "ik_ls.mot",
        "ik_marker_errors.sto",
        "ik_sd.sto",
        "marker_residuals.csv",
        "posterior.nc",
    ]
    assert json.loads((out / "config.json").read_text())["files"] == written
    table = pd.read_csv(out / "estimates.csv")
    assert len(table) == 12 and table["time"].iloc[0] == pytest.approx(1.40)
    for column in (
        "phi2_ls",
        "phi2_mean",
        "phi2_sd",
        "phi2_ci_low",
        "phi2_ci_high",
        "phi2_rhat",
        "phi2_ess_bulk",
        "sigma_ls",
        "sigma_mean",
        "status",
    ):
        assert column in table
    # frames 150-152 of the example have no shank markers
    assert table["status"].iloc[10:].str.contains("unidentifiable").all()
    assert table["status"].iloc[:10].str.contains("unidentifiable").sum() == 0
    assert (table["phi1_ls"].iloc[:10] < 0).all()  # SI radians, thigh pointing down
    config = json.loads((out / "config.json").read_text())
    assert config["units_in"] == "mm" and config["sampler"] == "default"
    # the predictive markers: every model marker at every draw, noise included
    import arviz as az

    data = az.from_netcdf(out / "posterior.nc")
    predictive = data.posterior_predictive
    names = chain2.model.marker_names
    assert sorted(predictive.data_vars) == sorted(f"{m}_{a}" for m in names for a in "xy")
    assert predictive["shank1_x"].dims == ("chain", "draw", "frame")
    sampled = data.posterior["phi2"].sizes
    assert predictive["shank1_x"].sizes == sampled
    observed = data.observed_data["markers"].sel(marker="thigh1", axis="x").values
    predicted = predictive["thigh1_x"]
    sigma = data.posterior["sigma"].mean(("chain", "draw")).values
    spread = predicted.std(("chain", "draw")).values
    assert np.all(spread >= 0.9 * sigma)  # the noise and the pose's uncertainty
    z = (observed - predicted.mean(("chain", "draw")).values) / spread
    assert np.all(np.abs(z) < 4)


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda text: text.replace("shank3_x", "knee_x", 1), "names marker 'knee'"),
        (lambda text: text.replace(",", ";"), "reads comma-separated values"),
        (lambda text: "", "the file is empty"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path, chain2, capsys, edit, words
):
    path = tiny_csv(tmp_path, chain2)
    path.write_text(edit(path.read_text()))
    out = tmp_path / "fit"
    code = main(fit_argv(path, out, "--units", "mm"))
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("bayesik fit: ") and words in err
    assert "Traceback" not in err and not out.exists()


def test_cli_units_mix_up_suggests_the_flag(tmp_path, chain2, capsys):
    code = main(fit_argv(tiny_csv(tmp_path, chain2), tmp_path / "o"))
    assert code == 2 and "pass --units mm" in capsys.readouterr().err


def test_cli_custom_prior_needs_a_priors_table(tmp_path, chain2, capsys):
    model = tmp_path / "m.toml"
    model.write_text(CHAIN_TOML.read_text().split("# Used only with --prior custom")[0])
    code = main(
        fit_argv(
            tiny_csv(tmp_path, chain2),
            tmp_path / "o",
            "--units",
            "mm",
            "--prior",
            "custom",
            model=model,
        )
    )
    assert code == 2 and "has none" in capsys.readouterr().err


def test_the_readme_flag_table_is_the_registry():
    readme = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    assert flags.readme_table() in readme


def test_every_flag_a_status_can_carry_is_registered(chain2):
    # a recording that trips many flags: every name in its statuses is a registered flag
    q = np.array([[0.01, 0.9, -1.4, -0.6]] * 8)
    markers = chain_markers(q, chain2.model)
    markers += 5e-4 * np.random.default_rng(3).standard_normal(markers.shape)
    markers[1, 4:] = np.nan
    markers[2, [1, 2, 3, 5, 6, 7]] = np.nan
    markers[3, [0, 4]] = markers[3, [4, 0]]
    table = recording.fit_recording(make_recording(chain2, markers), LS_ONLY).table
    seen = {name for value in table["status"] for name in flags.flag_names(value)}
    assert seen and seen <= set(flags.FLAGS), seen - set(flags.FLAGS)
    assert {"unidentifiable", "noise-undetermined", "missing", "poor-fit"} <= seen


def test_the_posterior_file_takes_statistics_a_later_chunk_adds(tmp_path):
    # the NUTS fallback adds statistics (n_divergent, ...) to the chunks where it
    # ran: a later chunk may bring variables the file does not have yet
    import arviz as az

    from bayesik.recording.posterior_file import PosteriorWriter

    rng = np.random.default_rng(4)

    def posterior(n, stats):
        draws = rng.normal(size=(n, 4, 20, 3))
        sigma = np.exp(rng.normal(size=(n, 4, 20)))
        mask = np.array([False, False, True])
        return Posterior("imh", "vague", ("rx", "ry", "dphi"), mask, draws, sigma, 1.0, 0.0, stats)

    first = posterior(3, {"fallback": np.zeros(3, dtype=bool)})
    second = posterior(2, {"fallback": np.array([True, False]), "n_divergent": np.array([2.0, 0])})
    writer = PosteriorWriter(tmp_path / "p.nc")
    writer.append(first, np.arange(3), {"markers": np.zeros((3, 2, 2))})
    writer.append(second, np.arange(3, 5), {"markers": np.zeros((2, 2, 2))})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        idata = az.from_netcdf(tmp_path / "p.nc")
    assert idata.posterior["rx"].shape == (4, 20, 5)
    np.testing.assert_array_equal(
        idata.sample_stats["fallback"].values[0, 0], [False, False, False, True, False]
    )
    np.testing.assert_array_equal(idata.sample_stats["n_divergent"].values[0, 0], [0, 0, 0, 2, 0])
    np.testing.assert_array_equal(
        idata.posterior["dphi"].values[..., 3:], np.moveaxis(second.draws[..., 2], 0, -1)
    )


# ----------------------------------------------------------------------------- lab outputs


def with_coordinates(tmp_path) -> pathlib.Path:
    path = tmp_path / "named.toml"
    path.write_text(
        CHAIN_TOML.read_text()
        + '\n[coordinates]\nknee_flexion = "-phi2"\n'
        + 'hip_flexion = { parameter = "phi1", zero = -90 }\n'
    )
    return path


def test_a_fit_writes_opensim_files_with_named_signed_coordinates(tmp_path, chain2):
    from bayesik.io.opensim import read_storage

    rec = io.load_recording(with_coordinates(tmp_path), tiny_csv(tmp_path, chain2), "mm")
    out = tmp_path / "fit"
    result = recording.write_fit(rec, out, IMH)
    names = sorted(p.name for p in out.iterdir())
    assert {
        "ik.mot",
        "ik_ls.mot",
        "ik_sd.sto",
        "ik_marker_errors.sto",
        "marker_residuals.csv",
    } <= set(names)
    header, ls_mot = read_storage(out / "ik_ls.mot")
    assert header["inDegrees"] == "yes"
    # time first, then the model's order with the named coordinates in place of their parameters
    assert list(ls_mot.columns) == ["time", "rx", "ry", "hip_flexion", "knee_flexion"]
    table = result.table
    np.testing.assert_allclose(
        ls_mot["knee_flexion"], -np.degrees(table["phi2_ls"]), equal_nan=True
    )
    np.testing.assert_allclose(
        ls_mot["hip_flexion"], np.degrees(table["phi1_ls"]) + 90, equal_nan=True
    )
    np.testing.assert_allclose(ls_mot["time"], table["time"])
    _, mean_mot = read_storage(out / "ik.mot")
    np.testing.assert_allclose(
        mean_mot["knee_flexion"], -np.degrees(table["phi2_mean"]), equal_nan=True
    )
    # the sd file: a sign of -1 turns the interval round, so low <= high still
    _, sd = read_storage(out / "ik_sd.sto")
    seen = np.isfinite(sd["knee_flexion_ci_low"])
    assert (
        seen.any() and (sd["knee_flexion_ci_low"][seen] <= sd["knee_flexion_ci_high"][seen]).all()
    )
    np.testing.assert_allclose(
        sd["knee_flexion_ci_low"], -np.degrees(table["phi2_ci_high"]), equal_nan=True
    )
    # estimates.csv keeps the raw parameters and adds the named ones in degrees
    assert "phi2_ls" in table and "knee_flexion_deg_ls" in table
    np.testing.assert_allclose(
        table["knee_flexion_deg_mean"], mean_mot["knee_flexion"], equal_nan=True
    )


def test_marker_errors_count_only_the_markers_seen(tmp_path, chain2):
    from bayesik.io.opensim import read_storage

    rec = io.load_recording(CHAIN_TOML, tiny_csv(tmp_path, chain2), "mm")
    result = recording.write_fit(rec, tmp_path / "fit", LS_ONLY)
    assert not (tmp_path / "fit" / "ik.mot").exists()  # LS only: the LS files alone
    header, errors = read_storage(tmp_path / "fit" / "ik_marker_errors.sto")
    assert list(errors.columns[:4]) == [
        "time",
        "total_squared_error",
        "marker_error_RMS",
        "marker_error_max",
    ]
    residual = np.linalg.norm(result.residual_m, axis=-1)  # (frames, markers)
    seen = np.isfinite(residual)
    expected_rms = np.sqrt(np.nansum(residual**2, axis=1) / seen.sum(axis=1))
    fitted = seen.any(axis=1)
    np.testing.assert_allclose(errors["marker_error_RMS"][fitted], expected_rms[fitted])
    np.testing.assert_allclose(
        errors["marker_error_max"][fitted], np.nanmax(residual[fitted], axis=1)
    )
    markers = header["markers"].split(",")
    worst = errors["worst_marker"][fitted].astype(int) - 1
    assert [markers[k] for k in worst] == list(
        pd.read_csv(tmp_path / "fit" / "marker_residuals.csv")["worst_marker"][fitted]
    )
    # frame 10 of the tiny file has no shank markers: 4 seen, the others not counted
    assert seen[0].sum() == 8 and (~seen[10]).sum() > 0


@pytest.mark.parametrize(
    "break_it",
    ["length", "swap_xy", "one_marker_in_m", "labels_swapped"],
)
def test_a_recording_the_model_does_not_fit_is_flagged_misfit(tmp_path, chain2, break_it):
    # the outside fuzzing run's silently wrong cases: each was `ok` on most frames
    truth, obs = simulate(fitting_model(), "code-2021", 30, seed=21)
    markers = np.array(obs.markers_m)
    model_path = CHAIN_TOML
    if break_it == "length":
        model_path = tmp_path / "short.toml"
        model_path.write_text(CHAIN_TOML.read_text().replace("length = 0.45", "length = 0.40"))
    elif break_it == "swap_xy":
        markers[:, 0] = markers[:, 0, ::-1]
    elif break_it == "one_marker_in_m":
        markers[:, 5] *= 1e-3  # one marker read 1000 times too small
    else:
        markers[:, [1, 6]] = markers[:, [6, 1]]  # two labels swapped in every frame
    model_file = io.read_model(model_path)
    table = recording.fit_recording(make_recording(model_file, markers), LS_ONLY).table
    flagged = table["status"].str.contains("misfit(", regex=False)
    assert flagged.mean() > 0.9, table["status"].head()
    assert table.loc[flagged.idxmax(), "status"].count("worst marker") == 1


def test_clean_data_are_not_misfit_and_the_threshold_is_an_option(chain2):
    truth, obs = simulate(fitting_model(), "code-2021", 30, seed=22)  # sigma 0.2-2 mm
    table = recording.fit_recording(make_recording(chain2, obs.markers_m), LS_ONLY).table
    sigma = table["sigma_ls"]
    flagged = table["status"].str.contains("misfit", regex=False)
    np.testing.assert_array_equal(flagged, sigma > 2e-3)
    tight = recording.FitOptions(bayes_every=0, misfit_sigma_m=0.5e-3)
    table = recording.fit_recording(make_recording(chain2, obs.markers_m), tight).table
    np.testing.assert_array_equal(
        table["status"].str.contains("misfit", regex=False), sigma > 0.5e-3
    )


def test_residuals_correlated_in_time_are_reported(chain2):
    from bayesik.recording.run import residual_independence

    rng = np.random.default_rng(3)
    white = rng.normal(size=(300, 8, 2))
    drift = np.cumsum(rng.normal(size=(300, 8, 2)), axis=0)  # a random walk: lag-1 ~1
    assert residual_independence(white)["independent"] is True
    assert abs(residual_independence(white)["lag1_autocorrelation"]) < 0.15
    slow = residual_independence(drift)
    assert slow["independent"] is False and slow["lag1_autocorrelation"] > 0.9
    assert "far from it" in slow["note"]


def test_an_output_folder_that_holds_files_is_refused_unless_overwritten(tmp_path, chain2, capsys):
    out = tmp_path / "fit"
    out.mkdir()
    (out / "old.txt").write_text("another run's file")
    code = main(fit_argv(tiny_csv(tmp_path, chain2), out, "--units", "mm", "--ls-only"))
    err = capsys.readouterr().err
    assert code == 2 and "not empty" in err and "pass --overwrite" in err
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    code = main(
        fit_argv(
            tiny_csv(tmp_path, chain2), out, "--units", "mm", "--ls-only", "--overwrite", "--quiet"
        )
    )
    assert code == 0
    names = sorted(p.name for p in out.iterdir())
    assert "old.txt" not in names and "estimates.csv" in names  # replaced whole
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bayesik")]  # no leftovers


def test_an_input_inside_the_output_folder_is_refused(tmp_path, chain2, capsys):
    out = tmp_path / "fit"
    out.mkdir()
    markers = tiny_csv(out, chain2)
    code = main(fit_argv(markers, out, "--units", "mm", "--ls-only", "--overwrite"))
    assert code == 2 and "holds an input" in capsys.readouterr().err
    assert markers.exists()


def test_a_status_reason_never_holds_the_separator_and_counts_are_by_flag(chain2):
    _, markers = local_minimum_case(chain2.model)
    noisy = markers + 5e-4 * np.random.default_rng(0).standard_normal(markers.shape)
    table = recording.fit_recording(make_recording(chain2, noisy), LS_ONLY).table
    status = table.loc[0, "status"]
    assert "ls-local-minimum(" in status
    for part in flags.split_status(status):
        assert flags.SEPARATOR not in part
    counts = recording.status_counts(table["status"])
    assert set(counts) <= set(flags.FLAGS) | {"ok"}, counts
