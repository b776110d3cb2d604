"""B-IK of a 3D cluster on SO(3) (bayesik.bayes.rigid3d): the Haar prior, the
posterior against quadrature, determinism, the SO(3) summaries, and the custom
prior (translation families, sigma's range, a matrix-Fisher rotation prior)."""

import functools

import numpy as np
import pytest
from scipy import integrate, special, stats
from scipy.spatial.transform import Rotation

from bayesik.bayes import rigid3d
from bayesik.bayes.priors import Normal, StudentT, Uniform
from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import so3
from bayesik.models import Rigid3DModel
from bayesik.observation import Rigid3DObservation


def serrien(n, sigma, seed, s_range=(0.075, 0.150)):
    """Serrien et al.'s design: four markers, a Haar rotation about the origin, noise
    on both frames, the noisy first frame as the local positions."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(*s_range, n)[:, None]
    d = rng.uniform(0.100, 0.400, n)[:, None]
    z = np.zeros_like(s)
    corners = ((s, z), (-s, z), (z, s), (z, -s))
    local = np.stack([np.concatenate([x, y, d], 1) for x, y in corners], 1)
    rotation = Rotation.random(n, random_state=rng).as_matrix()
    before = local + sigma * rng.standard_normal(local.shape)
    after = np.einsum("nij,nkj->nki", rotation, local) + sigma * rng.standard_normal(local.shape)
    return Rigid3DObservation(Rigid3DModel(4, about_m=np.zeros(3)), before, after), rotation


def haar_angle_cdf(angle):
    """The rotation angle of a Haar rotation has density (1 - cos t) / pi on [0, pi]."""
    return (angle - np.sin(angle)) / np.pi


def test_the_haar_density_integrates_to_one_and_its_draws_are_uniform_rotations():
    # radial quadrature: 4 pi int_0^pi r^2 p(r) dr = 1
    r = np.linspace(0, np.pi, 20001)
    w = np.stack([r, np.zeros_like(r), np.zeros_like(r)])
    density = np.exp(rigid3d.haar_log_density(w, xp=np))
    assert np.trapezoid(4 * np.pi * r**2 * density, r) == pytest.approx(1.0, abs=1e-8)
    assert np.isneginf(rigid3d.haar_log_density(np.array([[3.2], [0.0], [0.0]]), xp=np))[0]
    # rejection draws of the density in the ball, mapped about any centre, are Haar
    rng = np.random.default_rng(0)
    ball = rng.uniform(-np.pi, np.pi, (3, 400_000))
    keep = np.log(rng.uniform(size=ball.shape[1])) < (
        rigid3d.haar_log_density(ball, xp=np) - np.log(1 / (8 * np.pi**2))
    )
    centre = Rotation.random(random_state=1).as_matrix()
    draws = centre @ so3.exp(ball[:, keep].T)
    assert stats.kstest(so3.angle(draws), haar_angle_cdf).pvalue > 0.001
    assert stats.kstest(draws[:, 2, 0], stats.uniform(-1, 2).cdf).pvalue > 0.001


def test_the_prior_alone_sampled_by_the_engine_is_uniform_on_so3():
    # a Haar R is Haar about any rotation: its angle from the LS rotation (the
    # centre of the parameterisation, where a wrong density in w would show:
    # uniform in the ball fails, p ~ 1e-24) and from the identity both follow
    # (t - sin t) / pi, and each column is uniform on the sphere
    obs, _ = serrien(8, 0.001, seed=2)
    prior = rigid3d.fit_rigid3d_posterior(obs, use_likelihood=False, seed=3)
    draws = prior.rotation_draws()
    centres = np.broadcast_to(prior.r_hat[:, None, None], draws.shape)
    thinned = (draws.reshape(-1, 3, 3)[::5], centres.reshape(-1, 3, 3)[::5])  # IMH draws: thin
    assert stats.kstest(so3.angular_distance(*thinned), haar_angle_cdf).pvalue > 0.001
    assert stats.kstest(so3.angle(thinned[0]), haar_angle_cdf).pvalue > 0.001
    for column in range(3):
        assert stats.kstest(thinned[0][:, 2, column], stats.uniform(-1, 2).cdf).pvalue > 0.001


def quadrature_marginals(obs, r_hat, laplace_sd, half_width=6.0, n=48, rotation_log_prior=None):
    """Posterior of w (about the LS rotation) on a grid: Haar prior (times
    ``rotation_log_prior(R)`` of the rotations (m, 3, 3), if given), the RSS summed
    over the markers directly (not through the sufficient statistics), sigma
    integrated out analytically under its log-uniform prior on [0.1, 10] sigma-hat."""
    axes = [np.linspace(-half_width * sd, half_width * sd, n) for sd in laplace_sd]
    grid = np.stack(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
    rotations = r_hat @ so3.exp(grid.T)  # (m, 3, 3)
    predicted = np.einsum("mij,kj->mki", rotations, obs.local_m[0])
    rss = np.sum((obs.markers_m[0] - predicted) ** 2, axis=(1, 2))
    log_haar = np.log((1 - np.cos(np.linalg.norm(grid, axis=0))) / np.sum(grid**2, axis=0))
    if rotation_log_prior is not None:
        log_haar = log_haar + rotation_log_prior(rotations)
    n_coords = 12
    sigma_hat = np.sqrt(rss.min() / (n_coords - 3))
    low, high = 0.1 * sigma_hat, 10 * sigma_hat
    # int sigma^-N exp(-rss / 2 sigma^2) dsigma / sigma
    #   = 1/2 (2 / rss)^(N/2) Gamma(N/2) [P(N/2, rss / 2 low^2) - P(N/2, rss / 2 high^2)]
    a = n_coords / 2
    mass = special.gammainc(a, rss / (2 * low**2)) - special.gammainc(a, rss / (2 * high**2))
    log_post = log_haar - a * np.log(rss) + np.log(mass)
    weight = np.exp(log_post - log_post.max())
    weight /= weight.sum()
    return grid, weight


def grid_cdf(values, weight):
    """The marginal CDF of one grid axis, ``values`` (m,) taking n equally spaced
    values: each point's weight spread over its cell (linear between cell edges,
    not a step at the points, whose jumps would be a few percent)."""
    axis, index = np.unique(values, return_inverse=True)
    half_step = 0.5 * (axis[1] - axis[0])
    edges = np.concatenate([[axis[0] - half_step], axis + half_step])
    cdf = np.concatenate([[0.0], np.cumsum(np.bincount(index, weights=weight))])
    return functools.partial(np.interp, xp=edges, fp=cdf)


def assert_matches_quadrature(draws, ess, grid, weight):
    """Each component's mean, sd and quantiles of ``draws`` (m, 3) against the grid's,
    within Monte Carlo error from its ``ess`` (3,)."""
    for i in range(3):
        mean = weight @ grid[i]
        sd_i = np.sqrt(weight @ (grid[i] - mean) ** 2)
        assert abs(draws[:, i].mean() - mean) < 5 * sd_i / np.sqrt(ess[i]), i
        assert draws[:, i].std() == pytest.approx(sd_i, rel=4 * np.sqrt(0.5 / ess[i])), i
        cdf = grid_cdf(grid[i], weight)
        for level in (0.1, 0.5, 0.9):  # the grid's CDF at the draws' quantiles
            found = cdf(np.quantile(draws[:, i], level))
            assert abs(found - level) < 5 * np.sqrt(level * (1 - level) / ess[i]), (i, level)


def test_the_posterior_matches_quadrature_on_a_grid_for_one_pose():
    # a small cluster and large noise (rotation sd 5-13 deg), so the posterior is
    # not the Laplace Gaussian; sigma integrated out on both sides; 8 chains for
    # an ESS of ~3500, which tells a 5% error in the spread
    obs, _ = serrien(1, 0.04, seed=4, s_range=(0.075, 0.076))
    posterior = rigid3d.fit_rigid3d_posterior(obs, seed=5, n_chains=8)
    sd = np.sqrt(np.diag(posterior.fit.cov[0]))
    grid, weight = quadrature_marginals(obs, posterior.fit.rotation[0], sd)
    draws = posterior.posterior.draws[0].reshape(-1, 3)
    assert_matches_quadrature(draws, posterior.posterior.diagnostics[1][0, :3], grid, weight)


def test_every_pose_converges_and_the_draws_do_not_depend_on_the_batch():
    obs, rotation = serrien(40, 0.001, seed=6)
    whole = rigid3d.fit_rigid3d_posterior(obs, seed=7)
    rhat, ess_bulk, ess_tail = whole.posterior.diagnostics
    assert np.all(rhat <= 1.01) and np.all(ess_bulk >= 400) and np.all(ess_tail >= 400)
    ids = np.arange(10, 13)
    part = rigid3d.fit_rigid3d_posterior(obs.subset(slice(10, 13)), seed=7, pose_ids=ids)
    np.testing.assert_array_equal(part.posterior.draws, whole.posterior.draws[10:13])
    # and the posterior mean is as accurate as LS (they are the same estimator to
    # first order at this noise)
    err_bayes = so3.angular_distance(whole.mean_rotation(), rotation)
    err_ls = so3.angular_distance(whole.fit.rotation, rotation)
    assert np.median(err_bayes) == pytest.approx(np.median(err_ls), rel=0.1)


def test_the_free_cluster_pose_has_a_translation_posterior_centred_on_ls():
    obs, _ = serrien(20, 0.001, seed=8)
    moved = obs.markers_m + np.array([0.1, 0.2, -0.3])
    free = Rigid3DObservation(Rigid3DModel(4), obs.local_m, moved)
    posterior = rigid3d.fit_rigid3d_posterior(free, seed=9)
    t_draws = posterior.posterior.draws[..., 3:].mean(axis=(1, 2))
    sd = np.sqrt(np.diagonal(posterior.fit.cov[:, 3:, 3:], axis1=-2, axis2=-1))
    assert np.all(np.abs(t_draws - posterior.fit.translation) < 0.2 * sd)
    assert np.all(posterior.posterior.diagnostics[0] <= 1.01)


def fake_posterior(centre, w):
    """A Rigid3DPosterior of given draws ``w`` (1, chains, draws, 3) about ``centre``."""
    draws = type("Draws", (), {"draws": w})()
    return rigid3d.Rigid3DPosterior(draws, centre[None], None)


def test_the_so3_summaries_of_a_known_spread():
    # draws exp(w) about a centre, w ~ N(0, s^2 I): the projected mean is the
    # centre, the 95% cone is s sqrt(chi2_3(0.95)), Cardan intervals straddle the centre's
    rng = np.random.default_rng(10)
    s, centre = 0.02, Rotation.from_euler("ZXY", [0.3, 0.2, -0.4]).as_matrix()
    w = s * rng.standard_normal((1, 4, 5000, 3))
    fake = fake_posterior(centre, w)
    assert so3.angular_distance(fake.mean_rotation(), centre[None])[0] < 5 * s / np.sqrt(20000)
    assert fake.cone_radius()[0] == pytest.approx(s * np.sqrt(stats.chi2(3).ppf(0.95)), rel=0.03)
    mean, low, high = fake.euler_intervals("ZXY")
    np.testing.assert_allclose(mean[0], [0.3, 0.2, -0.4], atol=5 * s / np.sqrt(20000) * 3)
    # away from +-pi the branch is scipy's: the interval is the draws' own quantiles
    theirs = Rotation.from_matrix(fake.rotation_draws().reshape(-1, 3, 3)).as_euler("ZXY")
    expected_low, expected_high = draw_quantile(theirs, [0.025, 0.975], axis=0)
    np.testing.assert_allclose(low[0], expected_low, atol=1e-12)
    np.testing.assert_allclose(high[0], expected_high, atol=1e-12)
    locked = Rotation.from_euler("ZXY", [0.3, np.pi / 2 - 0.05, -0.4]).as_matrix()
    with pytest.warns(RuntimeWarning, match="gimbal lock of ZXY"):
        fake_posterior(locked, w).euler_intervals("ZXY")


def test_an_unknown_prior_is_refused():
    obs, _ = serrien(2, 0.001, seed=11)
    with pytest.raises(ValueError, match="unknown prior"):
        rigid3d.fit_rigid3d_posterior(obs, prior="pybik")


def test_serriens_prior_alone_is_a_gamma_precision_in_mm():
    # tau = sigma^-2 ~ Gamma(1/3, rate 1/3) in mm^-2, cut at [0.01, 100] sigma-hat:
    # p(log sigma) ~ sigma^(-2/3) exp(-(1/3 mm^2) / sigma^2); KS against its CDF
    obs, _ = serrien(8, 0.001, seed=12)
    prior = rigid3d.fit_rigid3d_posterior(obs, prior="serrien", use_likelihood=False, seed=13)
    sigma_hat = prior.fit.sigma_hat_m
    for i in range(3):
        low, high = np.log(0.01 * sigma_hat[i]), np.log(100 * sigma_hat[i])
        s = np.linspace(low, high, 20001)
        density = np.exp(-2 / 3 * s - rigid3d.SERRIEN_RATE_M2 * np.exp(-2 * s))
        cdf = np.concatenate([[0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(s))])
        cdf /= cdf[-1]
        draws = np.log(prior.posterior.sigma_draws[i]).ravel()[::5]
        assert stats.kstest(draws, functools.partial(np.interp, xp=s, fp=cdf)).pvalue > 0.001, i


@pytest.mark.parametrize("about", [None, np.array([0.05, -0.02, 0.1])])
def test_the_rss_from_sufficient_statistics_is_the_sum_over_the_markers(about, x64):
    import jax.numpy as jnp

    from bayesik.ls import rigid3d as ls3d

    obs, _ = serrien(5, 0.003, seed=14)
    markers = np.array(obs.markers_m)
    markers[2, 1] = np.nan  # a missing marker
    model = Rigid3DModel(4, about_m=about)
    obs = Rigid3DObservation(model, obs.local_m, markers + np.array([0.2, -0.1, 0.05]))
    fit = ls3d.gauss_newton_fit(obs.local_m, obs.markers_m, about=about)
    statistics = rigid3d.sufficient_statistics(obs, fit)
    rng = np.random.default_rng(15)
    for pose in range(5):
        w = rng.normal(0, 0.3, 3)
        t = fit.translation[pose] + rng.normal(0, 0.01, 3)
        rotation = fit.rotation[pose] @ so3.exp(w)
        if about is None:
            u = np.concatenate([w, t])
            predicted = obs.local_m[pose] @ rotation.T + t
        else:
            u = w
            predicted = (obs.local_m[pose] - about) @ rotation.T + about
        direct = np.nansum((obs.markers_m[pose] - predicted) ** 2)
        row = rigid3d.Rigid3DStats(*(np.asarray(field)[pose] for field in statistics))
        found = float(rigid3d.rigid3d_rss(jnp.asarray(u), row))
        assert found == pytest.approx(direct, rel=1e-10), pose


def test_serriens_prior_alone_matches_scipys_gamma_on_the_precision():
    # the same draws as tau = sigma^-2 in mm^-2, against scipy's Gamma(1/3, scale 3)
    # cut where sigma's bounds cut it (an independent statement of the prior)
    obs, _ = serrien(4, 0.001, seed=16)
    prior = rigid3d.fit_rigid3d_posterior(obs, prior="serrien", use_likelihood=False, seed=17)
    gamma = stats.gamma(a=1 / 3, scale=3.0)
    for i in range(4):
        sigma_hat_mm = prior.fit.sigma_hat_m[i] * 1e3
        low, high = (100 * sigma_hat_mm) ** -2, (0.01 * sigma_hat_mm) ** -2
        mass = gamma.cdf(high) - gamma.cdf(low)
        tau = (prior.posterior.sigma_draws[i] * 1e3).ravel()[::5] ** -2
        cdf = functools.partial(lambda x, lo, m: (gamma.cdf(x) - lo) / m, lo=gamma.cdf(low), m=mass)
        assert stats.kstest(tau, cdf).pvalue > 0.001, i


def test_the_axis_cone_of_a_known_spread():
    # R = exp(theta0 u0 + e), e ~ N(0, s^2 I), theta0 >> s: the axis moves by
    # |e_perp| / theta0, Rayleigh with scale s / theta0: its 95% quantile is
    # (s / theta0) sqrt(-2 ln 0.05)
    rng = np.random.default_rng(18)
    s, theta0, u0 = 0.01, 1.2, np.array([0.0, 0.6, 0.8])
    w = theta0 * u0 + s * rng.standard_normal((1, 4, 5000, 3))
    axis, cone = fake_posterior(np.eye(3), w).axis_interval()
    assert np.degrees(np.arccos(axis[0] @ u0)) < 0.05
    expected = s / theta0 * np.sqrt(-2 * np.log(0.05))
    assert cone[0] == pytest.approx(expected, rel=0.05)


def test_nuts_on_so3_agrees_with_the_default_sampler():
    # the reference sampler on the same posterior: the same means and spreads of
    # w within Monte Carlo error (5 se of the difference, from both ESS)
    obs, _ = serrien(4, 0.002, seed=19)
    default = rigid3d.fit_rigid3d_posterior(obs, seed=20)
    nuts = rigid3d.fit_rigid3d_posterior(obs, seed=20, sampler="nuts")
    for posterior in (default, nuts):
        assert np.all(posterior.posterior.diagnostics[0] <= 1.01)
    ess = np.minimum(default.posterior.diagnostics[1], nuts.posterior.diagnostics[1])[:, :3]
    a, b = default.posterior.draws[..., :3], nuts.posterior.draws[..., :3]
    sd = a.std(axis=(1, 2))
    difference = np.abs(a.mean(axis=(1, 2)) - b.mean(axis=(1, 2)))
    assert np.all(difference < 5 * sd * np.sqrt(2 / ess))
    np.testing.assert_array_less(np.abs(b.std(axis=(1, 2)) / sd - 1), 5 * np.sqrt(1 / ess))


# the custom prior


def matrix_fisher_angle_cdf(kappa):
    """The CDF of the angle of ``R0^T R`` for an isotropic matrix Fisher of concentration
    ``kappa`` about ``R0``: the Haar angle's density times ``exp(kappa (1 + 2 cos t))``,
    ``∝ (1 - cos t) exp(2 kappa cos t)`` on [0, pi], by quadrature."""
    t = np.linspace(0, np.pi, 20001)
    density = (1 - np.cos(t)) * np.exp(2 * kappa * (np.cos(t) - 1))
    cdf = integrate.cumulative_trapezoid(density, t, initial=0)
    return functools.partial(np.interp, xp=t, fp=cdf / cdf[-1])


def test_the_fisher_term_and_the_rss_are_exact_about_any_centre(x64):
    # exact: the program's log prior is kappa tr(R0^T R) less its value at the
    # centre (the index convention of F), and recentring on another rotation
    # changes neither the RSS nor, up to that constant, the log prior
    import jax.numpy as jnp

    from bayesik.ls import rigid3d as ls3d

    obs, _ = serrien(3, 0.003, seed=30)
    obs = Rigid3DObservation(Rigid3DModel(4), obs.local_m, obs.markers_m + np.array([0.1, 0, 0]))
    mean = Rotation.from_euler("ZXY", [0.7, -0.4, 1.1]).as_matrix()
    prior = rigid3d.Rigid3DCustom(rotation_mean=mean, rotation_sd_rad=0.3)
    fit = ls3d.gauss_newton_fit(obs.local_m, obs.markers_m)
    about_ls = rigid3d.sufficient_statistics(obs, fit, prior=prior)
    about_mean = rigid3d.recentred(about_ls, mean)
    np.testing.assert_allclose(
        about_mean.fisher, np.broadcast_to(prior.kappa * np.eye(3), (3, 3, 3)), atol=1e-12
    )
    rng = np.random.default_rng(31)
    for pose in range(3):
        rotation = fit.rotation[pose] @ so3.exp(rng.normal(0, 0.5, 3))
        t = fit.translation[pose] + rng.normal(0, 0.01, 3)
        direct_rss = np.sum((obs.markers_m[pose] - obs.local_m[pose] @ rotation.T - t) ** 2)
        for statistics in (about_ls, about_mean):
            row = rigid3d.Rigid3DStats(*(np.asarray(field)[pose] for field in statistics))
            w = so3.log(row.r_hat.T @ rotation)
            u = jnp.asarray(np.concatenate([w, t]))
            assert float(rigid3d.rigid3d_rss(u, row)) == pytest.approx(direct_rss, rel=1e-9)
            found = float(rigid3d.fisher_log_density(jnp.asarray(w), jnp.asarray(row.fisher)))
            expected = prior.kappa * (np.trace(mean.T @ rotation) - np.trace(mean.T @ row.r_hat))
            assert found == pytest.approx(expected, rel=1e-10, abs=1e-12), pose


def test_a_matrix_fisher_prior_alone_sampled_by_the_engine_has_its_law():
    # sd 20 deg, kappa = 4.1: far from Haar. The angle of R0^T R follows
    # (1 - cos t) exp(2 kappa cos t) and its axis is isotropic, whatever the LS
    # rotations (Haar here, most far from R0: w is taken about R0)
    obs, _ = serrien(8, 0.001, seed=32)
    mean = Rotation.from_euler("ZXY", [0.5, -0.2, 1.0]).as_matrix()
    prior = rigid3d.Rigid3DCustom(rotation_mean=mean, rotation_sd_rad=np.radians(20.0))
    alone = rigid3d.fit_rigid3d_posterior(obs, prior=prior, use_likelihood=False, seed=33)
    rhat, ess, _ = alone.posterior.diagnostics
    assert np.all(rhat[:, :3] <= 1.01) and np.all(ess[:, :3] >= 400)
    vectors = so3.log(np.einsum("ji,ncdjk->ncdik", mean, alone.rotation_draws()))
    vectors = vectors.reshape(-1, 3)[::5]  # IMH draws: thin
    angle = np.linalg.norm(vectors, axis=-1)
    assert stats.kstest(angle, matrix_fisher_angle_cdf(prior.kappa)).pvalue > 0.001
    assert stats.kstest(angle, haar_angle_cdf).pvalue < 1e-10  # the test can fail
    for axis in (vectors / angle[:, None]).T:
        assert stats.kstest(axis, stats.uniform(-1, 2).cdf).pvalue > 0.001
    assert alone.posterior.prior == "custom"


def test_the_posterior_under_a_matrix_fisher_prior_matches_quadrature_for_one_pose():
    # the pose of the Haar quadrature test (rotation sd 5-13 deg), a prior of sd 8 deg
    # about a mean 12 deg from the truth: the grid adds kappa tr(R0^T R) computed from
    # the rotations themselves, so a wrong index convention of F would show
    obs, truth = serrien(1, 0.04, seed=4, s_range=(0.075, 0.076))
    mean = truth[0] @ so3.exp(np.radians(12.0) * np.array([0.6, -0.48, 0.64]))
    prior = rigid3d.Rigid3DCustom(rotation_mean=mean, rotation_sd_rad=np.radians(8.0))
    posterior = rigid3d.fit_rigid3d_posterior(obs, prior=prior, seed=5, n_chains=8)
    assert np.all(posterior.posterior.diagnostics[0] <= 1.01)
    ls_sd = np.sqrt(np.diag(posterior.fit.cov[0]))
    sd = 1 / np.sqrt(1 / ls_sd**2 + 1 / prior.rotation_sd_rad**2)  # the grid's spacing
    r_hat = posterior.fit.rotation[0]

    def fisher(rotations):
        return prior.kappa * np.einsum("ij,mij->m", mean, rotations)

    grid, weight = quadrature_marginals(obs, r_hat, sd, 7.0, 56, rotation_log_prior=fisher)
    draws = posterior.posterior.draws[0].reshape(-1, 3)
    ess = posterior.posterior.diagnostics[1][0, :3]
    assert_matches_quadrature(draws, ess, grid, weight)
    # and the prior moved the posterior: the Haar grid's means are many se away
    haar_grid, haar_weight = quadrature_marginals(obs, r_hat, ls_sd)
    moved = np.abs(weight @ grid.T - haar_weight @ haar_grid.T) / (draws.std(axis=0) / np.sqrt(ess))
    assert moved.max() > 20


def centred_free_cluster(n, sigma, seed, translation):
    """Serrien's clusters, free, in a local frame whose origin is the local points'
    centroid (so ``lbar = 0`` and ``t`` decouples from ``w``), every pose at
    ``translation`` (m)."""
    obs, rotation = serrien(n, sigma, seed)
    centroid = obs.local_m.mean(axis=1, keepdims=True)
    moved = obs.markers_m - np.einsum("nij,nkj->nki", rotation, centroid) + translation
    return Rigid3DObservation(Rigid3DModel(4), obs.local_m - centroid, moved)


def test_a_tight_normal_on_tx_pulls_its_posterior_as_the_gaussian_product_does():
    # lbar = 0: given sigma, tx is Gaussian, precision k / sigma^2 + 1 / sd^2, mean
    # (k t_hat / sigma^2 + mu / sd^2) / precision; with sd = 0.1 mm about 1 mm from
    # LS at sigma = 1 mm the mean moves ~0.96 mm. Checked given each draw's sigma
    # (the tower rule), so the tolerance is Monte Carlo error, a few um
    from bayesik.ls import rigid3d as ls3d

    obs = centred_free_cluster(4, 0.001, seed=34, translation=np.array([0.1, 0.2, -0.3]))
    t_hat = ls3d.gauss_newton_fit(obs.local_m, obs.markers_m).translation  # (n, 3)
    mu, sd = t_hat[:, 0].mean() + 1e-3, 1e-4
    prior = rigid3d.Rigid3DCustom(translation={"tx": Normal(mu, sd)})
    posterior = rigid3d.fit_rigid3d_posterior(obs, prior=prior, seed=35)
    assert posterior.posterior.prior == "custom"
    rhat, ess, _ = posterior.posterior.diagnostics
    assert np.all(rhat <= 1.01) and np.all(ess >= 400)
    t = posterior.posterior.draws[..., 3:]  # (n, chains, draws, 3)
    sigma = posterior.posterior.sigma_draws
    precision = 4 / sigma**2 + 1 / sd**2
    expected = (4 * t_hat[:, :1, None] / sigma**2 + mu / sd**2) / precision
    se = np.sqrt(np.mean(1 / precision, axis=(1, 2)) / ess[:, 3])
    tx_mean = t[..., 0].mean(axis=(1, 2))
    np.testing.assert_array_less(np.abs(tx_mean - expected.mean(axis=(1, 2))), 5 * se)
    pulled = (tx_mean - t_hat[:, 0]) / (mu - t_hat[:, 0])
    assert np.all(pulled > 0.85) and np.all(pulled < 1.0)
    standardised = ((t[..., 0] - expected) * np.sqrt(precision)).ravel()[::5]
    assert stats.kstest(standardised, "norm").pvalue > 0.001
    # ty and tz keep the vague box: their means stay at LS (sd sigma / 2)
    se_yz = t[..., 1:].std(axis=(1, 2)) / np.sqrt(ess[:, 4:6])
    np.testing.assert_array_less(np.abs(t[..., 1:].mean(axis=(1, 2)) - t_hat[:, 1:]), 5 * se_yz)


def test_a_custom_sigma_range_bounds_the_draws():
    obs, _ = serrien(4, 0.001, seed=36)
    prior = rigid3d.Rigid3DCustom(sigma_range_m=(0.5e-3, 2e-3))
    alone = rigid3d.fit_rigid3d_posterior(obs, prior=prior, use_likelihood=False, seed=37)
    log_sigma = np.log(alone.posterior.sigma_draws).ravel()[::5]
    uniform = stats.uniform(np.log(0.5e-3), np.log(4.0))
    assert stats.kstest(log_sigma, uniform.cdf).pvalue > 0.001


@pytest.mark.parametrize(
    "entries, match",
    [
        ({}, "at least one entry"),
        ({"translation": {"rx": Normal(0, 1)}}, "unknown translation components"),
        ({"translation": {"tx": Uniform(1.0, 0.0)}}, "low < high"),
        ({"translation": {"tx": StudentT(0.0, 0.0, 3.0)}}, "scale > 0"),
        ({"rotation_mean": np.eye(3)}, "both rotation_mean and rotation_sd_rad"),
        ({"rotation_sd_rad": 0.1}, "both rotation_mean and rotation_sd_rad"),
        ({"rotation_mean": np.diag([1.0, 1.0, -1.0]), "rotation_sd_rad": 0.1}, "a rotation"),
        ({"rotation_mean": 1.01 * np.eye(3), "rotation_sd_rad": 0.1}, "a rotation"),
        ({"rotation_mean": np.eye(3), "rotation_sd_rad": 0.0}, "must be > 0"),
        ({"rotation_mean": np.eye(3), "rotation_sd_rad": -0.1}, "must be > 0"),
        ({"sigma_range_m": (2e-3, 1e-3)}, "0 < low < high"),
    ],
)
def test_a_custom_prior_refuses_what_it_cannot_mean(entries, match):
    with pytest.raises(ValueError, match=match):
        rigid3d.Rigid3DCustom(**entries)


def test_a_translation_prior_about_a_known_centre_is_refused():
    obs, _ = serrien(2, 0.001, seed=38)  # about the origin: no translation
    prior = rigid3d.Rigid3DCustom(translation={"tz": Normal(0.0, 0.01)})
    with pytest.raises(ValueError, match="no translation"):
        rigid3d.fit_rigid3d_posterior(obs, prior=prior)


def test_custom_draws_are_those_of_the_markers_and_the_pose_alone():
    # fit_rigid3d_posterior takes an observation and no truth (truth-blind by
    # construction): a copy of the markers gives bit-identical draws, and a pose's
    # draws do not depend on the batch it is in (F is per pose)
    obs, _ = serrien(12, 0.001, seed=39)
    same = Rigid3DObservation(obs.model, obs.local_m.copy(), obs.markers_m.copy())
    mean = Rotation.from_euler("ZXY", [0.2, 0.1, -0.3]).as_matrix()
    prior = rigid3d.Rigid3DCustom(rotation_mean=mean, rotation_sd_rad=0.5)
    whole = rigid3d.fit_rigid3d_posterior(obs, prior=prior, seed=40).posterior.draws
    again = rigid3d.fit_rigid3d_posterior(same, prior=prior, seed=40).posterior.draws
    np.testing.assert_array_equal(whole, again)
    ids = np.arange(4, 7)
    part = rigid3d.fit_rigid3d_posterior(
        obs.subset(slice(4, 7)), prior=prior, seed=40, pose_ids=ids
    )
    np.testing.assert_array_equal(part.posterior.draws, whole[4:7])
