"""posterior.nc's posterior_predictive group for a planar rotation's recording."""

import arviz as az
import numpy as np
import pytest

from bayesik.cli import main
from bayesik.models import RotationModel
from bayesik.recording.posterior_file import rotation_predictive

EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"


def test_a_rotation_s_predictive_turns_the_first_frame_and_adds_both_frames_noise():
    model = RotationModel()
    before = np.array([[[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1]]])
    before[0, 3] = np.nan  # unseen in the first frame: nothing to turn
    q = np.zeros((2, 4000, 1, 3))
    q[..., 2] = np.pi / 2  # a quarter turn about the origin
    sigma = np.full((2, 4000, 1), 0.002)
    data = rotation_predictive(model, before, q, sigma, np.array([7]), seed=0)
    names = model.marker_names
    x = data[f"{names[0]}_x"].values.astype(float)
    y = data[f"{names[0]}_y"].values.astype(float)
    assert np.mean(x) == pytest.approx(0.0, abs=2e-4)
    assert np.mean(y) == pytest.approx(0.1, abs=2e-4)
    # the likelihood's sd per coordinate: sigma sqrt(2), the first frame's noise too
    assert np.std(x) == pytest.approx(0.002 * np.sqrt(2), rel=0.03)
    assert np.isnan(data[f"{names[3]}_x"].values).all()
    again = rotation_predictive(model, before, q, sigma, np.array([7]), seed=0)
    np.testing.assert_array_equal(again[f"{names[0]}_x"].values, x.astype(np.float32))


@pytest.mark.slow
def test_a_rotation_fit_writes_the_second_frame_s_predictive(tmp_path):
    out = tmp_path / "fit"
    argv = ["fit", "--model", str(EXAMPLES / "rotation.toml"), "--markers",
            str(EXAMPLES / "rotation_markers.csv"), "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    data = az.from_netcdf(out / "posterior.nc")
    predictive = data.posterior_predictive
    observed = data.observed_data["markers_after"]
    names = [str(m) for m in observed["marker"].values]
    assert sorted(predictive.data_vars) == sorted(f"{m}_{a}" for m in names for a in "xy")
    sigma = data.posterior["sigma"].mean(("chain", "draw")).values
    for k, name in enumerate(names):
        draws = predictive[f"{name}_x"]
        seen = observed.values[:, k, 0]
        mean = draws.mean(("chain", "draw")).values
        spread = draws.std(("chain", "draw")).values
        # the noise of both frames at least (the pose's uncertainty adds to it)
        assert np.all(spread > 0.9 * np.sqrt(2) * sigma), name
        # each observed reading sits in its predictive (it informed the posterior,
        # so |z| runs small: this checks the centre, not the width)
        assert np.nanmax(np.abs((seen - mean) / spread)) < 4, name
