import numpy as np
import pytest

from bayesik.models import ChainModel, RotationModel, model_by_name, paper_chain, paper_plate


def test_paper_geometry():
    model = paper_chain(3)
    assert model.lengths_m == (0.45, 0.35, 0.25)
    assert model.n_markers == 12
    assert model.param_names == ("rx", "ry", "phi1", "phi2", "phi3")
    np.testing.assert_allclose(model.plates_m[2].mean(axis=0), [0.7 * 0.25, 0.0])
    np.testing.assert_array_equal(model.marker_segment, np.repeat([0, 1, 2], 4))
    assert model_by_name("rotation").param_names == ("rx", "ry", "dphi")


def test_plate_is_a_10_by_4_cm_rectangle():
    plate = paper_plate(0.35)
    np.testing.assert_allclose(plate.max(axis=0) - plate.min(axis=0), [0.10, 0.04])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(lengths_m=(), plates_m=()), "at least one segment"),
        (dict(lengths_m=(0.4, -1.0), plates_m=(paper_plate(0.4), paper_plate(0.4))), "positive"),
        (dict(lengths_m=(0.4,), plates_m=()), "marker plates"),
        (dict(lengths_m=(0.4,), plates_m=(np.zeros((1, 2)),)), "at least 2 markers"),
        (dict(lengths_m=(0.4,), plates_m=(np.zeros((3, 3)),)), "shape"),
    ],
)
def test_bad_chains_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ChainModel(**kwargs)


def test_geometry_is_immutable():
    model = paper_chain(1)
    with pytest.raises(ValueError):
        model.plates_m[0][0, 0] = 1.0
    assert RotationModel().n_markers == 4
    with pytest.raises(ValueError, match="unknown model"):
        model_by_name("chain4")
