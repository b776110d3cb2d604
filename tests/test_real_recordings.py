"""Real recordings end to end: calibrate on a static trial, fit the walk, read it as OpenSim does.

The files are public (tests/data/README.md): OpenSim's subject01 static and
walk (TRC) with OpenSim's own IK of the walk, OpenSim's walking5 (Vicon C3D
with gaps) and a kineticstoolkit C3D whose labels carry a subject prefix. The
fits here are LS only (fast); the worked example runs B-IK too.
"""

import json
import pathlib

import numpy as np
import pytest

from bayesik.cli import main
from bayesik.io.opensim import read_storage

ROOT = pathlib.Path(__file__).parents[1]
DATA = ROOT / "tests" / "data"
OPENSIM = DATA / "opensim-core"


@pytest.fixture(scope="module")
def subject01(tmp_path_factory):
    out = tmp_path_factory.mktemp("subject01")
    model = out / "leg.toml"
    template = ROOT / "examples/lab/leg_template.toml"
    static = OPENSIM / "subject01_static.trc"
    assert main(["calibrate", "--template", str(template), "--static", str(static),
                 "--out", str(model)]) == 0  # fmt: skip
    fit = out / "walk"
    code = main(["fit", "--model", str(model), "--markers", str(OPENSIM / "subject01_walk1.trc"),
                 "--out", str(fit), "--ls-only", "--quiet"])  # fmt: skip
    assert code == 0
    return model, fit


def test_the_calibrated_leg_has_plausible_segments(subject01):
    from bayesik.io import read_model

    model = read_model(subject01[0]).model
    # an adult's thigh and shank are 0.35-0.5 m; the foot from ankle to toes 0.12-0.22 m
    thigh, shank, foot = model.lengths_m
    assert 0.35 < thigh < 0.5 and 0.35 < shank < 0.5 and 0.12 < foot < 0.22


def test_the_walk_agrees_with_opensims_own_ik(subject01):
    # OpenSim's planar model zeroes and shapes its joints otherwise (its knee
    # slides as it turns), so the curves are compared after a constant offset:
    # a sign, plane or label mistake shows as a poor correlation or tens of degrees
    _, fit = subject01
    _, ours = read_storage(fit / "ik_ls.mot")
    _, opensim = read_storage(OPENSIM / "subject01_walk_IK.mot")
    np.testing.assert_allclose(ours["time"], opensim["time"], atol=1e-3)
    for mine, theirs in (("knee_angle", "knee_angle_r"), ("ankle_angle", "ankle_angle_r")):
        gap = ours[mine] - opensim[theirs]
        assert np.corrcoef(ours[mine], opensim[theirs])[0, 1] > 0.94, mine
        assert gap.std() < 5.0, (mine, gap.std())
    knee = opensim["knee_angle_r"]
    assert knee.max() - knee.min() > 50  # a real swing: the check has something to see


def test_a_uniformly_misfit_walk_says_so(subject01):
    # skin markers on a walking leg: sigma-hat of several mm in every frame, and
    # residuals correlated in time and across coordinates
    _, fit = subject01
    config = json.loads((fit / "config.json").read_text())
    assert config["status_counts"].get("misfit", 0) == 151
    independence = config["residual_independence"]
    assert independence["independent"] is False and independence["lag1_autocorrelation"] > 0.9
    assert config["markers_file"]["labels"]["R.Thigh.Upper"] == "R.Thigh.Upper"
    assert "L.Thigh.Upper" in config["markers_file"]["labels_ignored"]
    assert config["markers_file"]["rate_hz"] == 60.0


WALKING5_TEMPLATE = """
kind = "chain"
plane = ["X", "Z"]   # walking along X, Z up (Vicon)

[joints]
hip.harrington = { side = "right", rasis = "RASI", lasis = "LASI", rpsis = "RPSI", lpsis = "LPSI" }
knee = { midpoint = ["RLFC", "RMFC"] }
ankle = { midpoint = ["RLMAL", "RMMAL"] }

[[segments]]
name = "thigh"
from = "hip"
to = "knee"
markers = ["RTH1", "RTH2", "RTH3"]

[[segments]]
name = "shank"
from = "knee"
to = "ankle"
markers = ["RTB1", "RTB2", "RTB3"]

[coordinates]
knee = { parameter = "phi2", zero = "static" }
"""


def test_a_c3d_walk_with_gaps_calibrates_and_fits(tmp_path):
    # no static trial here: the walk's own frames where every marker shows stand in
    template = tmp_path / "t.toml"
    template.write_text(WALKING5_TEMPLATE)
    model = tmp_path / "leg.toml"
    trial = OPENSIM / "walking5.c3d"
    assert main(["calibrate", "--template", str(template), "--static", str(trial),
                 "--out", str(model)]) == 0  # fmt: skip
    fit = tmp_path / "walk"
    assert main(["fit", "--model", str(model), "--markers", str(trial), "--out", str(fit),
                 "--ls-only", "--quiet"]) == 0  # fmt: skip
    import pandas as pd

    table = pd.read_csv(fit / "estimates.csv")
    assert len(table) == 1103
    # gaps: frames where a marker is missing say so; those with one marker per
    # segment are exactly determined, and their mirror pose fits as well: flagged
    assert table["status"].str.contains("missing(", regex=False).any()
    ambiguous = table["status"].str.contains("noise-undetermined", regex=False)
    assert (
        table.loc[ambiguous, "status"]
        .str.contains("ls-second-minimum(Delta chi2 0", regex=False)
        .mean()
        > 0.5
    )
    sound = table["knee_deg_ls"].notna() & ~table["status"].str.contains(
        "noise-undetermined|unidentifiable|ls-second-minimum"
    )
    assert sound.mean() > 0.4
    swing = table.loc[sound, "knee_deg_ls"]
    assert 40 < swing.max() - swing.min() < 90  # a knee's range in walking


def test_prefixed_c3d_labels_are_read_by_their_bare_names(tmp_path):
    model = tmp_path / "pelvis.toml"
    model.write_text(
        'kind = "rotation"\nplane = ["X", "Y"]\nmarkers = ["RASI", "LASI", "RPSI", "LPSI"]\n'
    )
    fit = tmp_path / "fit"
    trial = DATA / "kineticstoolkit" / "kinematics_tennis_serve_nan_frames101-400.c3d"
    assert main(["fit", "--model", str(model), "--markers", str(trial), "--out", str(fit),
                 "--ls-only", "--quiet"]) == 0  # fmt: skip
    config = json.loads((fit / "config.json").read_text())
    assert config["markers_file"]["labels"] == {
        name: f"Derrick:{name}" for name in ("RASI", "LASI", "RPSI", "LPSI")
    }
    assert config["markers_file"]["rate_hz"] == 50.0 and config["n_frames"] == 300
