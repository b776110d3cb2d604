"""LS-IK: exact recovery, agreement with the paper's BFGS, rotation methods."""

import numpy as np
import pytest

from bayesik import ls
from bayesik.kinematics import chain_markers, rotate_about, rotation_matrix
from bayesik.ls.chain import chain_residuals
from bayesik.ls.rigid_fit import rigid_fit
from bayesik.ls.rotation import soderkvist_transform
from bayesik.models import RotationModel, paper_chain, paper_plate
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.oracle import OracleStart
from bayesik.simulate import simulate
from bayesik.study.scoring import errors
from bayesik.truth import from_truth


def random_poses(n_links, n, rng):
    r = rng.uniform(-0.5, 0.5, (n, 2))
    return np.concatenate([r, rng.uniform(-np.pi, np.pi, (n, n_links))], axis=-1)


@pytest.mark.parametrize("n_links", [1, 2, 3])
def test_ls_recovers_noise_free_poses_over_the_full_circle(n_links):
    model = paper_chain(n_links)
    q_true = random_poses(n_links, 500, np.random.default_rng(n_links))
    result = ls.fit_chain_ls(ChainObservation(model, chain_markers(q_true, model)))
    assert result.converged.all()
    assert np.abs(errors(result.q, q_true, model.angle_mask)).max() < 1e-9
    assert np.all(result.rss < 1e-20)


@pytest.mark.parametrize("n_links", [2, 3])
def test_ls_and_paper_bfgs_agree_on_noisy_data(n_links):
    # BFGS stops at the paper's gtol = 1e-6 (m^2 per unit of q): its estimates
    # sit within ~0.1 mm / 0.01 deg of the optimum, never below its RSS.
    truth, obs = simulate(paper_chain(n_links), "paper-2019", 60, seed=11)
    fast = ls.fit_chain_ls(obs)
    paper = ls.fit_chain_bfgs(obs, init=from_truth(truth, OracleStart))
    assert np.all(fast.rss <= paper.rss * (1 + 1e-9))
    difference = np.abs(errors(fast.q, paper.q, obs.model.angle_mask))
    assert difference[:, :2].max() < 2e-4 and difference[:, 2:].max() < 2e-4


def test_ls_uncertainty_matches_the_noise():
    truth, obs = simulate(paper_chain(2), "code-2021", 400, seed=3)
    result = ls.fit_chain_ls(obs)
    # sigma_hat^2 * dof / sigma^2 ~ chi2(dof): its mean ratio is 1 within ~1.5%
    ratio = (result.sigma_hat_m / truth.sigma_m) ** 2
    assert abs(ratio.mean() - 1) < 0.05
    z = errors(result.q, truth.q, obs.model.angle_mask) / result.sd
    assert np.all(np.abs(z.std(axis=0) - 1) < 0.12)


def test_missing_marker_drops_out():
    model = paper_chain(2)
    q_true = np.array([[0.01, 0.02, 0.3, -0.4]])
    markers = chain_markers(q_true, model).copy()
    markers[0, 5] = np.nan
    result = ls.fit_chain_ls(ChainObservation(model, markers))
    np.testing.assert_allclose(result.q, q_true, atol=1e-10)


def test_rigid_fit_agrees_with_svd():
    rng = np.random.default_rng(0)
    local = rng.normal(size=(50, 5, 2))
    angle = rng.uniform(-np.pi, np.pi, 50)
    rotated = np.einsum("nij,nkj->nki", rotation_matrix(angle), local)
    measured = rotated + rng.normal(size=(50, 1, 2))
    measured += 0.01 * rng.normal(size=measured.shape)
    fitted_angle, _ = rigid_fit(local, measured)
    obs = RotationObservation(
        RotationModel(plate_m=np.zeros((5, 2)) + np.arange(5)[:, None]), local, measured
    )
    rotation, _ = soderkvist_transform(obs)
    np.testing.assert_allclose(
        np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0]), fitted_angle, atol=1e-12
    )


def rotation_scene(cor, dphi, phi0=0.3):
    model = RotationModel()
    before = cor + paper_plate(0.45) @ rotation_matrix(phi0).T + np.array([0.1, -0.05])
    after = rotate_about(before, np.asarray(cor), dphi)
    return model, before, after


@pytest.mark.parametrize("method", ["soderkvist", "halvorsen", "ls", "ls-bfgs"])
@pytest.mark.parametrize("cor", [(0.0, 0.0), (0.3, -0.7), (-2.0, 1.5)])
def test_rotation_methods_recover_a_rotation_about_any_cor(method, cor):
    model, before, after = rotation_scene(np.array(cor), np.radians(40))
    result = ls.estimate(method, RotationObservation(model, before, after))
    tolerance = 1e-5 if method == "ls-bfgs" else 1e-9
    np.testing.assert_allclose(result.q[0], [cor[0], cor[1], np.radians(40)], atol=tolerance)


def test_rotation_methods_with_noise_are_unbiased_about_an_offset_cor():
    rng = np.random.default_rng(4)
    cor = np.array([0.2, 0.1])
    model, before, after = rotation_scene(cor, np.radians(-50))
    sigma = 0.5e-3
    n = 400
    noisy_before = before + sigma * rng.standard_normal((n,) + before.shape)
    noisy_after = after + sigma * rng.standard_normal((n,) + after.shape)
    obs = RotationObservation(model, noisy_before, noisy_after)
    for method in ("soderkvist", "halvorsen", "ls"):
        q = ls.estimate(method, obs).q
        spread = q.std(axis=0) / np.sqrt(n)
        assert np.all(np.abs(q.mean(axis=0) - [*cor, np.radians(-50)]) < 4 * spread + 1e-4), method
    # ls on this model is the Procrustes problem: it reproduces Soderkvist
    np.testing.assert_allclose(
        ls.estimate("ls", obs).q, ls.estimate("soderkvist", obs).q, atol=1e-10
    )


def test_unknown_method_and_start_are_refused():
    _, obs = simulate(paper_chain(1), "code-2021", 2, seed=0)
    with pytest.raises(ValueError, match="unknown LS method"):
        ls.estimate("soderkvist", obs)
    with pytest.raises(ValueError, match="unknown start"):
        ls.estimate("ls", obs, init="truth")
    other_truth, _ = simulate(paper_chain(1), "code-2021", 3, seed=0)
    with pytest.raises(ValueError, match="OracleStart has shape"):
        ls.estimate("ls", obs, init=from_truth(other_truth, OracleStart))
    with pytest.raises(TypeError, match="only by bayesik.truth.from_truth"):
        OracleStart(np.zeros((2, 3)))


def test_converged_means_stationary_even_where_the_hessian_is_indefinite():
    # A plate with a single marker leaves the plate-fit start far off and the
    # Newton Hessian indefinite on the way: uphill steps must be refused, and
    # every pose reported converged must have a vanishing gradient.
    model = paper_chain(2)
    rng = np.random.default_rng(12)
    q_true = np.column_stack([np.zeros((200, 2)), rng.uniform(-np.pi, np.pi, (200, 2))])
    markers = chain_markers(q_true, model) + 2e-3 * rng.standard_normal((200, 8, 2))
    markers[:, 5:8] = np.nan
    obs = ChainObservation(model, markers)
    result = ls.fit_chain_ls(obs)
    residual_and_jacobian, _ = chain_residuals(obs)
    residual, jacobian, _ = residual_and_jacobian(result.q, np.arange(200))
    gradient = np.einsum("bmi,bm->bi", jacobian, residual)
    scale = np.sqrt(result.rss)[:, None] * np.linalg.norm(jacobian, axis=1)
    assert result.converged.mean() > 0.9
    assert np.all(np.abs(gradient[result.converged]) <= 1e-6 * scale[result.converged] + 1e-14)


def test_plate_fit_of_a_one_marker_plate_is_undetermined():
    model = paper_chain(2)
    markers = chain_markers(np.array([[0.0, 0.0, 0.3, 0.2]]), model).copy()
    markers[0, 5:8] = np.nan
    start = ls.plate_fit_start(ChainObservation(model, markers))
    assert np.isnan(start[0, 3]) and np.isfinite(start[0, :3]).all()


def test_the_bfgs_objectives_are_the_direct_sums_of_squares(direct_rss):
    # the paper's BFGS minimises the sum over markers; ours evaluates it from
    # per-plate statistics: the same function to rounding, with missing markers
    from bayesik.ls.bfgs import chain_objective, rotation_objective
    from bayesik.plates import chain_plate_stats, rotation_plate_stats

    rng = np.random.default_rng(2)
    truth, obs = simulate(paper_chain(3), "code-2021", 5, seed=1)
    markers = obs.markers_m.copy()
    markers[0, [1, 6]] = np.nan
    holed = ChainObservation(obs.model, markers)
    q = truth.q + rng.normal(0, 0.05, truth.q.shape)
    stats = chain_plate_stats(holed)
    ours = [chain_objective(stats, i, holed.model.lengths_m)(q[i]) for i in range(5)]
    np.testing.assert_allclose(ours, direct_rss["chain"](q, holed), rtol=1e-12, atol=0)
    truth, obs = simulate(RotationModel(), "code-2021", 5, seed=1)
    q = truth.q + rng.normal(0, 0.05, truth.q.shape)
    stats = rotation_plate_stats(obs)
    ours = [rotation_objective(stats, i)(q[i]) for i in range(5)]
    np.testing.assert_allclose(ours, direct_rss["rotation"](q, obs), rtol=1e-12, atol=0)
