"""bayesik calibrate: a static trial made from a known chain gives that chain back."""

import pathlib

import numpy as np
import pytest

from bayesik import io
from bayesik.calibration import calibrate, model_text, read_template
from bayesik.io.marker_table import MarkerTable
from bayesik.kinematics import rotation_matrix

TEMPLATE = """
kind = "chain"
name = "right leg"
plane = ["X", "Y"]

[joints]
hip = { harrington = { side = "right", rasis = "R.ASIS", lasis = "L.ASIS", sacrum = "V.Sacral" } }
knee = { midpoint = ["R.Knee.Lat", "R.Knee.Med"] }
ankle = { midpoint = ["R.Ankle.Lat", "R.Ankle.Med"] }

[[segments]]
name = "thigh"
from = "hip"
to = "knee"
markers = ["R.Thigh.Upper", "R.Thigh.Front", "R.Thigh.Rear"]

[[segments]]
name = "shank"
from = "knee"
to = "ankle"
markers = ["R.Shank.Upper", "R.Shank.Front", "R.Shank.Rear"]

[coordinates]
hip_flexion = { parameter = "phi1", zero = "static" }
knee_flexion = { parameter = "phi2", sign = -1, zero = "static" }

[priors]
phi2 = { uniform = [-170, 10], unit = "deg" }
"""

LENGTHS = (0.41, 0.39)
PLATES = (
    np.array([[0.10, 0.04], [0.20, 0.06], [0.22, -0.05]]),
    np.array([[0.08, 0.03], [0.17, 0.05], [0.21, -0.04]]),
)
PSI = np.radians([-80.0, -95.0])  # global angles of thigh and shank in the static posture


def static_trial(n_frames: int = 12, noise_m: float = 0.0, seed: int = 0) -> MarkerTable:
    """A static trial in the lab's X (forward), Y (up), Z (right) of a known 2-link leg."""
    rng = np.random.default_rng(seed)
    # the pelvis square to the lab: ASIS midpoint O, width 0.24 m, depth 0.15 m
    origin = np.array([0.05, 1.00, 0.10])
    width, depth = 0.24, 0.15
    pw, pd = width * 1e3, depth * 1e3
    # Harrington et al. 2007 by hand, pelvis axes = lab axes (mm)
    hip = origin + 1e-3 * np.array([-0.24 * pd - 9.9, -0.30 * pw - 10.9, 0.33 * pw + 7.3])
    points = {
        "R.ASIS": origin + [0, 0, width / 2],
        "L.ASIS": origin - [0, 0, width / 2],
        "V.Sacral": origin - [depth, 0, 0],
    }
    joint = hip[:2]
    for i, (length, plate, psi) in enumerate(zip(LENGTHS, PLATES, PSI, strict=True)):
        rotation = rotation_matrix(psi)
        names = [("R.Thigh.", "R.Knee."), ("R.Shank.", "R.Ankle.")][i]
        for k, tag in enumerate(("Upper", "Front", "Rear")):
            xy = joint + rotation @ plate[k]
            points[names[0] + tag] = np.array([*xy, hip[2] + 0.03 * (k - 1)])  # off the plane
        distal = joint + rotation @ np.array([length, 0.0])
        half = 0.05 - 0.01 * i
        points[names[1] + "Lat"] = np.array([*distal, hip[2] + half])
        points[names[1] + "Med"] = np.array([*distal, hip[2] - half])
        joint = distal
    points["L.Toe"] = np.array([0.3, 0.0, -0.1])  # a label the template does not read
    labels = tuple(points)
    positions = np.stack([points[label] for label in labels])[None].repeat(n_frames, axis=0)
    positions = positions + noise_m * rng.standard_normal(positions.shape)
    return MarkerTable(
        labels=labels,
        positions_m=positions,
        time_s=np.arange(n_frames) / 60.0,
        rate_hz=60.0,
        units_in="mm",
        source="static.trc",
        first_frame=1,
    )


@pytest.fixture
def template(tmp_path):
    path = tmp_path / "template.toml"
    path.write_text(TEMPLATE)
    return read_template(path)


def test_a_static_trial_of_a_known_chain_gives_it_back(template, tmp_path):
    calibration = calibrate(template, static_trial())
    model = calibration.model
    np.testing.assert_allclose(model.lengths_m, LENGTHS, rtol=0, atol=1e-12)
    for ours, true in zip(model.plates_m, PLATES, strict=True):
        np.testing.assert_allclose(ours, true, rtol=0, atol=1e-12)
    np.testing.assert_allclose(calibration.lengths_sd_m, 0.0, atol=1e-12)
    # the static posture's zeros: phi1 = psi1, phi2 = psi2 - psi1
    assert calibration.static_zeros["phi1"] == pytest.approx(PSI[0], abs=1e-9)
    assert calibration.static_zeros["phi2"] == pytest.approx(PSI[1] - PSI[0], abs=1e-9)
    # the file written is an ordinary model file, and it reads back
    path = tmp_path / "model.toml"
    path.write_text(model_text(template, calibration, "static.trc"))
    model_file = io.read_model(path)
    np.testing.assert_allclose(model_file.model.lengths_m, LENGTHS, atol=1e-6)
    assert model_file.model.marker_names[0] == "R.Thigh.Upper"
    assert model_file.plane.names == ("X", "Y")
    hip, knee = model_file.coordinates
    assert (knee.sign, knee.parameter) == (-1, "phi2")
    assert knee.of(PSI[1] - PSI[0]) == pytest.approx(0.0, abs=1e-4)  # 0 in the static posture
    assert "phi2" in model_file.priors


def test_the_spread_over_the_static_frames_is_reported(template):
    calibration = calibrate(template, static_trial(n_frames=200, noise_m=1e-3))
    # each marker's spread is ~sqrt(2) x 1 mm (two coordinates of 1 mm noise), joint
    # centres add theirs: between 1 and 3 mm; the lengths' sd, of a distance
    # between two noisy centres, ~1 mm
    for spread in calibration.positions_sd_m:
        assert np.all((spread > 1e-3) & (spread < 3e-3)), spread
    assert np.all((calibration.lengths_sd_m > 0.3e-3) & (calibration.lengths_sd_m < 2e-3))
    np.testing.assert_allclose(calibration.model.lengths_m, LENGTHS, atol=1e-3)


@pytest.mark.parametrize(
    "edit, words",
    [
        (('from = "knee"', 'from = "hip"'), "a chain's segments join end to start"),
        (('to = "ankle"', 'to = "heel"'), "which [joints] does not define"),
        (('plane = ["X", "Y"]', ""), "needs the model's plane"),
        (("knee = { midpoint", "knee = { middle"), "needs exactly one of"),
    ],
)
def test_a_bad_template_is_refused_with_its_line(tmp_path, edit, words):
    path = tmp_path / "t.toml"
    path.write_text(TEMPLATE.replace(edit[0], edit[1], 1))
    with pytest.raises(io.ModelFileError) as problem:
        read_template(path)
    assert words in str(problem.value) and "\n" not in str(problem.value)


def test_a_label_the_static_trial_lacks_is_named(template):
    table = static_trial()
    labels = tuple("R.Knee.Side" if label == "R.Knee.Med" else label for label in table.labels)
    table = MarkerTable(labels, table.positions_m, table.time_s, 60.0, "mm", "s.trc", 1)
    with pytest.raises(io.UnknownMarkerError, match="R.Knee.Med"):
        calibrate(template, table)


def test_the_template_of_the_worked_example_reads():
    template = pathlib.Path(__file__).parents[1] / "examples" / "lab" / "leg_template.toml"
    segments = read_template(template).segments
    assert [segment.name for segment in segments] == ["thigh", "shank", "foot"]


@pytest.mark.parametrize("name", ["RKNE", "R.Knee.Lat", "Subject:RKNE", "Knée", 'a"b', "a\\b"])
def test_every_key_calibrate_writes_reads_back_as_itself(name):
    import tomllib

    from bayesik.calibration import _toml_key

    assert list(tomllib.loads(f"{_toml_key(name)} = 1")) == [name]
