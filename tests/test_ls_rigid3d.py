"""Least-squares pose of a 3D cluster (bayesik.ls.rigid3d): SVD, Horn, Gauss-Newton."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesik.kinematics import so3
from bayesik.ls import rigid3d

METHODS = [rigid3d.svd_fit, rigid3d.quaternion_fit, rigid3d.gauss_newton_fit]


def serrien_cluster(rng, n):
    """Serrien et al.'s four markers at (+-s, 0, d), (0, +-s, d) m, s ~ U(75, 150) mm,
    d ~ U(100, 400) mm, one cluster per pose."""
    s = rng.uniform(0.075, 0.150, n)[:, None]
    d = rng.uniform(0.100, 0.400, n)[:, None]
    zero = np.zeros_like(s)
    points = [(s, zero), (-s, zero), (zero, s), (zero, -s)]
    return np.stack([np.concatenate([x, y, d], axis=1) for x, y in points], axis=1)


def poses(n, sigma, seed, about_origin=False):
    rng = np.random.default_rng(seed)
    local = serrien_cluster(rng, n)
    rotation = Rotation.random(n, random_state=rng).as_matrix()
    translation = np.zeros((n, 3)) if about_origin else rng.uniform(-0.5, 0.5, (n, 3))
    true = np.einsum("nij,nkj->nki", rotation, local) + translation[:, None, :]
    return local, true + sigma * rng.standard_normal(true.shape), rotation, translation


@pytest.mark.parametrize("fit", METHODS)
def test_noise_free_markers_give_the_pose_exactly(fit):
    local, observed, rotation, translation = poses(200, 0.0, seed=0)
    found = fit(local, observed)
    assert so3.angular_distance(found.rotation, rotation).max() < 1e-13
    np.testing.assert_allclose(found.translation, translation, atol=1e-13)
    assert found.converged.all() and found.rss.max() < 1e-26


def test_the_three_estimators_agree_and_equal_scipys_kabsch():
    local, observed, _, _ = poses(300, 0.002, seed=1)
    fits = [fit(local, observed) for fit in METHODS]
    for other in fits[1:]:
        assert so3.angular_distance(other.rotation, fits[0].rotation).max() < 1e-12
        np.testing.assert_allclose(other.rss, fits[0].rss, rtol=1e-12)
    centred_local = local - local.mean(axis=1, keepdims=True)
    centred_observed = observed - observed.mean(axis=1, keepdims=True)
    theirs = np.stack(
        [
            Rotation.align_vectors(o, lo)[0].as_matrix()
            for o, lo in zip(centred_observed, centred_local, strict=True)
        ]
    )
    assert so3.angular_distance(fits[0].rotation, theirs).max() < 1e-12


def test_the_svd_gives_a_rotation_where_the_best_orthogonal_matrix_is_a_reflection():
    # a cluster observed as its mirror image: the unconstrained best orthogonal
    # matrix is the reflection (det -1); the fix keeps det +1, and no rotation
    # fits better (Gauss-Newton from many starts finds nothing lower)
    local = np.array([[0.1, 0, 0], [-0.05, 0.08, 0], [-0.05, -0.08, 0.02], [0, 0, 0.12]])[None]
    mirrored = local * np.array([-1.0, 1.0, 1.0])
    centred = [points - points.mean(axis=1, keepdims=True) for points in (local, mirrored)]
    u, _, vt = np.linalg.svd(np.einsum("nki,nkj->nij", centred[1], centred[0]))
    assert np.linalg.det(u @ vt) < 0  # the case the fix is for
    found = rigid3d.svd_fit(local, mirrored)
    assert np.linalg.det(found.rotation[0]) == pytest.approx(1.0, abs=1e-14)
    starts = Rotation.random(50, random_state=2).as_matrix()
    local50, mirrored50 = np.repeat(local, 50, 0), np.repeat(mirrored, 50, 0)
    others = rigid3d.gauss_newton_fit(local50, mirrored50, start_rotation=starts)
    assert others.rss.min() >= found.rss[0] * (1 - 1e-12)
    assert rigid3d.quaternion_fit(local, mirrored).rss[0] == pytest.approx(found.rss[0], rel=1e-12)


def test_a_missing_marker_is_the_fit_without_it():
    local, observed, _, _ = poses(50, 0.001, seed=3)
    observed = observed.copy()
    gap = observed.copy()
    gap[:, 2] = np.nan
    for fit in METHODS:
        with_gap = fit(local, gap)
        without = fit(local[:, [0, 1, 3]], observed[:, [0, 1, 3]])
        assert so3.angular_distance(with_gap.rotation, without.rotation).max() < 1e-12
        np.testing.assert_allclose(with_gap.sigma_hat_m, without.sigma_hat_m, rtol=1e-10)


def test_collinear_markers_leave_the_rotation_undetermined():
    local = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    observed = local[None] + 1e-4 * np.random.default_rng(4).standard_normal((3, 4, 3))
    for fit in METHODS:
        found = fit(local, observed)
        assert np.isnan(found.rotation).all() and not found.converged.any()


@pytest.mark.parametrize("fit", METHODS)
def test_about_a_known_centre_the_translation_is_not_estimated(fit):
    local, observed, rotation, _ = poses(100, 0.001, seed=5, about_origin=True)
    found = fit(local, observed, about=np.zeros(3))
    np.testing.assert_array_equal(found.translation, 0.0)
    free = fit(local, observed)
    assert np.all(found.rss >= free.rss - 1e-18)  # fewer parameters fit no better
    assert so3.angular_distance(found.rotation, rotation).max() < np.radians(2)
    nlls = rigid3d.gauss_newton_fit(local, observed, about=np.zeros(3))
    assert so3.angular_distance(found.rotation, nlls.rotation).max() < 1e-12


def test_gauss_newton_converges_to_machine_precision_from_far_away():
    local, observed, _, _ = poses(100, 0.002, seed=6)
    best = rigid3d.svd_fit(local, observed)
    start = best.rotation @ so3.exp(np.full((100, 3), 0.9 / np.sqrt(3)))  # 52 deg off
    found = rigid3d.gauss_newton_fit(local, observed, start_rotation=start)
    assert found.converged.all() and found.n_iter.max() < rigid3d.MAX_ITERATIONS
    assert so3.angular_distance(found.rotation, best.rotation).max() < 1e-13
    np.testing.assert_allclose(found.rss, best.rss, rtol=1e-12)


def test_the_laplace_covariance_is_the_sampling_covariance():
    # one pose, 4000 noise draws: the estimates' spread in the tangent space at
    # the truth matches sigma^2 (J^T J)^-1 (the mean of the reported ones)
    rng = np.random.default_rng(7)
    local = serrien_cluster(rng, 1)[0]
    rotation = Rotation.random(random_state=8).as_matrix()
    translation = np.array([0.1, -0.2, 0.3])
    sigma, n = 0.002, 4000
    true = local @ rotation.T + translation
    observed = true + sigma * rng.standard_normal((n, 4, 3))
    found = rigid3d.gauss_newton_fit(local, observed)
    d = so3.log(np.swapaxes(rotation, -1, -2)[None] @ found.rotation)
    empirical = np.cov(np.concatenate([d, found.translation - translation], axis=1).T)
    reported = found.cov.mean(axis=0)
    # sd within 5% (4000 draws: se of an sd ~1.1%), correlations within 0.05
    np.testing.assert_allclose(np.sqrt(np.diag(empirical)), np.sqrt(np.diag(reported)), rtol=0.05)
    scale = np.sqrt(np.outer(np.diag(reported), np.diag(reported)))
    assert np.abs(empirical / scale - reported / scale).max() < 0.05
    # sigma_hat: sqrt(rss / (12 - 6)) is unbiased for sigma^2
    assert np.mean(found.sigma_hat_m**2) == pytest.approx(sigma**2, rel=0.05)
