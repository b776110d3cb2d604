import numpy as np
import pytest

from bayesik.kinematics import chain_markers
from bayesik.models import RotationModel, paper_chain
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.simulate import DESIGNS, simulate
from bayesik.truth import Truth


@pytest.mark.parametrize("model", [paper_chain(2), RotationModel()], ids=["chain2", "rotation"])
def test_simulation_i_does_not_depend_on_batching(model):
    truth_all, obs_all = simulate(model, "paper-2019", 10, seed=5)
    truth_part, obs_part = simulate(model, "paper-2019", [7, 3], seed=5)
    np.testing.assert_array_equal(truth_part.q, truth_all.q[[7, 3]])
    np.testing.assert_array_equal(truth_part.sigma_m, truth_all.sigma_m[[7, 3]])
    frames = ["markers_m"] if model.kind == "chain" else ["markers_before_m", "markers_after_m"]
    for frame in frames:
        np.testing.assert_array_equal(getattr(obs_part, frame), getattr(obs_all, frame)[[7, 3]])


def test_seeds_and_streams_differ():
    model = paper_chain(1)
    a = simulate(model, "code-2021", 3, seed=1)[1].markers_m
    b = simulate(model, "code-2021", 3, seed=2)[1].markers_m
    c = simulate(model, "code-2021", 3, seed=1, stream=1)[1].markers_m
    assert not np.array_equal(a, b) and not np.array_equal(a, c)


def test_designs_draw_in_their_ranges():
    truth, obs = simulate(paper_chain(3), "code-2021", 500, seed=0)
    design = DESIGNS["code-2021"]
    assert np.all((truth.sigma_m >= 0.2e-3) & (truth.sigma_m <= 2e-3))
    assert np.all(np.abs(truth.q[:, 2:]) < np.pi / 2)
    np.testing.assert_array_equal(truth.q[:, :2], 0.0)
    # noise is iid with the drawn sd: standardised residuals have unit variance
    z = (obs.markers_m - chain_markers(truth.q, obs.model)) / truth.sigma_m[:, None, None]
    assert abs(z.std() - 1) < 0.02 and abs(z.mean()) < 0.02
    paper = simulate(paper_chain(1), "paper-2019", 2000, seed=0)[0]
    assert paper.q[:, 2].min() < 0.05 and paper.q[:, 2].max() > 2 * np.pi - 0.05
    low, high = design.sigma_range_m
    assert truth.sigma_m.min() < low + 0.01e-3 and truth.sigma_m.max() > high - 0.01e-3


def test_rotation_design():
    truth, obs = simulate(RotationModel(), "code-2021", 200, seed=0)
    assert isinstance(obs, RotationObservation)
    assert np.all((truth.q[:, 2] >= np.radians(30)) & (truth.q[:, 2] <= np.radians(60)))


def test_truth_and_observation_share_no_base():
    truth, obs = simulate(paper_chain(1), "code-2021", 1, seed=0)
    assert isinstance(obs, ChainObservation) and isinstance(truth, Truth)
    shared = set(type(obs).__mro__) & set(type(truth).__mro__)
    assert shared == {object}
    assert not any(isinstance(v, Truth) for v in vars(obs).values())


def test_bad_sims_are_refused():
    with pytest.raises(ValueError):
        simulate(paper_chain(1), "code-2021", 0)


def test_the_authors_table1_rotation_turns_by_30_degrees_about_the_origin():
    truth, _ = simulate(RotationModel(), "code-2021-table1", 50, seed=0)
    np.testing.assert_allclose(truth.q[:, 2], np.radians(30.0), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(truth.q[:, :2], 0.0)
