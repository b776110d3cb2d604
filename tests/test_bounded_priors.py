"""B-IK where a bounded uniform prior cuts the posterior (issue 15): the restricted
mode, the folded IMH proposal (exact), convergence, and the posterior against
quadrature; and that no pose of the paper's studies is touched."""

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize, special

from bayesik import ls
from bayesik.bayes import Custom, Uniform, diagnostics, fit_posterior, likelihood, prior_by_name
from bayesik.bayes.bounds import relinearised
from bayesik.bayes.samplers import imh
from bayesik.bayes.samplers.base import ProposalShape
from bayesik.bayes.standardise import box_mode, standardise, truncated_distance
from bayesik.kinematics import chain_markers
from bayesik.models import RotationModel, paper_chain
from bayesik.observation import ChainObservation
from bayesik.oracle import OracleNoise, OraclePose
from bayesik.simulate import simulate
from bayesik.truth import from_truth

KNEE = Custom({"phi2": Uniform(np.radians(-140.0), 0.0)})
"""A knee that does not hyperextend (the issue's prior)."""


def hyperextended_knees(n, seed, phi2_deg=(0.2, 3.0)):
    """The paper's 2-link chain with the knee slightly hyperextended (true phi2 > 0),
    sigma 0.5-2 mm: the LS knee angle mostly beyond the prior's bound at 0."""
    model = paper_chain(2)
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-0.02, 0.02, n),
            0.9 + rng.uniform(-0.01, 0.01, n),
            np.radians(rng.uniform(-100, -80, n)),
            np.radians(rng.uniform(*phi2_deg, n)),
        ]
    )
    sigma = rng.uniform(0.5e-3, 2e-3, n)
    noise = sigma[:, None, None] * rng.standard_normal((n, model.n_markers, 2))
    return ChainObservation(model, chain_markers(q, model) + noise)


def test_box_mode_is_the_minimum_of_the_quadratic_over_the_box():
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = int(rng.integers(2, 7))
        a = rng.normal(size=(p, p))
        precision = a @ a.T + 0.05 * np.eye(p)
        mean = 2 * rng.normal(size=p)
        low, high = -np.abs(rng.normal(size=p)), np.abs(rng.normal(size=p))
        bounded = rng.uniform(size=p) < 0.7
        q, at_low, at_high = box_mode(mean, precision, low, high, bounded)
        # the KKT conditions of a convex quadratic: feasible, no pull along a free
        # parameter, and a held one pushed against its bound
        gradient = precision @ (q - mean)
        free = ~(at_low | at_high)
        assert np.all(q[bounded] >= low[bounded] - 1e-12)
        assert np.all(q[bounded] <= high[bounded] + 1e-12)
        np.testing.assert_allclose(gradient[free], 0.0, atol=1e-9)
        assert np.all(gradient[at_low] >= -1e-9) and np.all(gradient[at_high] <= 1e-9)
        np.testing.assert_array_equal(q[at_low], low[at_low])
        np.testing.assert_array_equal(q[at_high], high[at_high])
        # and no better point than scipy's bounded minimiser finds
        box = [
            (lo, hi) if b else (None, None) for lo, hi, b in zip(low, high, bounded, strict=True)
        ]

        def objective(x, mean=mean, precision=precision):
            return 0.5 * (x - mean) @ precision @ (x - mean), precision @ (x - mean)

        reference = optimize.minimize(objective, q * 0, jac=True, bounds=box, method="L-BFGS-B")
        assert objective(q)[0] <= reference.fun + 1e-9


def test_truncated_distance():
    # E|Y| for Y ~ N(e, 1) restricted to Y <= 0, by quadrature
    y = np.linspace(-40, 0, 400001)
    for excess in (-2.0, 0.0, 0.5, 3.0, 12.0):
        w = np.exp(-0.5 * (y - excess) ** 2)
        mean = -np.trapezoid(w * y, y) / np.trapezoid(w, y)
        np.testing.assert_allclose(truncated_distance(excess), mean, rtol=1e-6)
    np.testing.assert_allclose(truncated_distance(0.0), np.sqrt(2 / np.pi), rtol=1e-12)


def _irmh(rng_key, logdensity_fn, z0, settings, shape):
    """The chain by ``blackjax.irmh`` with the same folded proposal, step by step."""
    dim = z0.shape[-1]
    args = (shape.sd_s, settings, shape.shift, shape.noise_shape, shape.fold)
    algorithm = blackjax.irmh(
        logdensity_fn,
        lambda key: imh.proposal_draw(key, dim, *args),
        lambda from_state, to_state: imh.proposal_logdensity(to_state.position, *args),
    )

    def step(state, key):
        state, info = algorithm.step(key, state)
        return state, state.position

    keys = jax.random.split(rng_key, settings.n_warmup + settings.n_draws)
    _, positions = jax.lax.scan(step, algorithm.init(z0), keys)
    return positions[settings.n_warmup :]


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("scale, offset", [(0.0, 0.7), (0.4, 0.0)], ids=["normal", "laplace"])
def test_the_folded_imh_is_the_blackjax_chain(scale, offset):
    settings = imh.IMHSettings(n_warmup=20, n_draws=2000)
    normal = jnp.array([0.6, -0.8, 0.0, 0.0])
    shape = ProposalShape(0.2, jnp.array([0.3, -0.2, 0.1]), 1.5, (normal, offset, scale, 1.5))

    def target(z):  # a skewed target cut by the half-space normal . z <= offset
        density = -0.5 * jnp.sum(z**2) - 0.3 * z[0] * z[1] ** 2 / (1 + z[1] ** 2)
        return jnp.where(normal @ z <= offset, density, -jnp.inf)

    key, z0 = jax.random.PRNGKey(4), jnp.zeros(4)
    ours, _ = jax.jit(
        lambda k: imh.sample_chain(k, target, z0, settings, shape, batched=False, step_keys=True)
    )(key)
    theirs = jax.jit(lambda k: _irmh(k, target, z0, settings, shape))(key)
    ours = np.asarray(ours).T
    np.testing.assert_allclose(ours, np.asarray(theirs), rtol=0, atol=1e-12)
    assert len(np.unique(ours[:, 0])) > 500  # it moves


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize(
    "offset, scale, power, shift, noise_shape, q_dof",
    [
        (0.7, 0.0, 0.0, (0.3, -0.2), 0.0, 0.0),
        (0.7, 0.5, 1.5, (0.3, -0.2), 1.5, 0.0),
        (1.2, 0.8, 1.0, (-0.4, 0.1), 2.0, 0.0),
        (0.7, 0.0, 0.0, (0.3, -0.2), 0.0, 6.0),
        (0.7, 0.5, 1.5, (0.3, -0.2), 1.5, 6.0),
    ],
    ids=["normal", "laplace", "laplace-far", "t", "t-laplace"],
)
def test_the_folded_proposal_density_is_the_density_of_its_draws(
    offset, scale, power, shift, noise_shape, q_dof
):
    # E_q[f / q] over the proposal's own draws is the mass of f where q reaches:
    # for f = N(0, I) and the half-space n . z <= offset, Phi(offset). A plane off
    # the proposal's centre and a shifted centre, where q(Rz) != q(z): leaving out
    # the mirror term gives 1.05, 0.94 and 1e36 here
    settings = imh.IMHSettings(q_dof=q_dof)
    normal = jnp.array([0.6, -0.8, 0.0])
    fold = (normal, jnp.asarray(offset), jnp.asarray(scale), jnp.asarray(power))
    shift = jnp.array(shift)
    keys = jax.random.split(jax.random.PRNGKey(1), 400_000)
    draw = jax.vmap(lambda k: imh.proposal_draw(k, 3, 0.2, settings, shift, noise_shape, fold))
    z = draw(keys).T
    log_q = imh.proposal_logdensity(z, 0.2, settings, shift, noise_shape, fold)
    log_f = -0.5 * jnp.sum(z**2, axis=0) - 0.5 * np.log(2 * np.pi)  # q lacks the same constant
    weight = np.nan_to_num(np.asarray(jnp.exp(log_f - log_q)))
    error = weight.std() / np.sqrt(len(weight))
    assert abs(weight.mean() - special.ndtr(offset)) < 5 * error, (weight.mean(), error)
    assert error < 0.002


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize("excess", [0.0, 1.5, 4.0])
def test_the_folded_imh_samples_a_truncated_gaussian_exactly(excess):
    # z_q ~ N(excess n, I) restricted to n . z_q <= 0, z_s ~ N(0, 1): the proposal
    # folded at the bound through the centre, Laplace across it as standardise sets
    # it; n . z is then N(excess, 1) truncated at 0, the rest standard normal
    settings = imh.IMHSettings(n_warmup=20, n_draws=20000)
    normal = jnp.array([0.0, 0.6, 0.8, 0.0])
    scale = float(truncated_distance(excess)) if excess > 0 else 0.0
    shape = ProposalShape(0.2, 0.0, 0.0, (normal, 0.0, scale, 1.0))

    def target(z):  # batched: (4, m)
        t = jnp.tensordot(normal, z, axes=1)
        density = -0.5 * jnp.sum(z**2, axis=0) + excess * t
        return jnp.where(t <= 0, density, -jnp.inf)

    keys = jax.random.split(jax.random.PRNGKey(int(10 * excess)), 4)
    draws = jax.vmap(lambda k: imh.sample_chain(k, target, jnp.zeros(4), settings, shape)[0])(keys)
    draws = np.moveaxis(np.asarray(draws), 1, 0)  # (4 components, 4 chains, draws)
    t = np.tensordot(np.asarray(normal), draws, axes=1)
    _, ess_bulk, ess_tail = diagnostics.summary(t[None, None])
    ess = float(min(ess_bulk[0, 0], ess_tail[0, 0]))
    assert ess > 20000  # efficient, not just right
    # the CDF of n . z at the truncated normal's quantiles, within 5 Monte Carlo se
    levels = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    mass = special.ndtr(-excess)
    quantiles = excess + special.ndtri(levels * mass)
    found = np.array([np.mean(t <= x) for x in quantiles])
    assert np.all(np.abs(found - levels) < 5 * np.sqrt(levels * (1 - levels) / ess)), found
    # and the component along the bound (orthogonal to n) is standard normal
    along_bound = np.tensordot(np.array([0.0, 0.8, -0.6, 0.0]), draws, axes=1).ravel()
    assert abs(along_bound.mean()) < 5 / np.sqrt(ess) and abs(along_bound.var() - 1) < 0.05


def test_a_hyperextended_knee_under_a_bounded_prior_converges_in_the_first_pass():
    # the issue: with the LS knee beyond the prior's bound, 13 of 16 frames failed
    # and 3 had chains that disagreed; the proposal straddled the bound. Now it is
    # built from the posterior restricted to the box.
    obs = hyperextended_knees(16, seed=7)
    laplace = ls.estimate("ls", obs)
    assert (laplace.q[:, 3] > 0).sum() >= 12  # mostly beyond the bound
    first = fit_posterior(obs, prior=KNEE, seed=0, fallback=False)
    assert first.converged().sum() >= 15, first.rhat.max(axis=1)
    post = fit_posterior(obs, prior=KNEE, seed=0)
    assert post.converged().all()
    assert not post.sample_stats["fallback"].any()


def test_the_restricted_fit_is_the_ls_fit_with_the_knee_held_at_its_bound():
    obs = hyperextended_knees(6, seed=3, phi2_deg=(1.5, 3.0))
    laplace = ls.estimate("ls", obs)
    assert np.all(laplace.q[:, 3] > 0)
    rows = KNEE.arrays(obs.model.angle_mask, laplace, laplace)
    n_coords = likelihood.chain_plate_stats(obs).n_coords.astype(float)
    first = standardise(laplace, rows, n_coords)
    np.testing.assert_array_equal(first.fold_index, 3)
    assert np.all(first.fold_upper) and np.all(first.fold_scale > 0)
    standard = standardise(relinearised(obs, laplace, first), rows, n_coords)
    # centred on the bound, the others at their LS fit given the knee there
    np.testing.assert_array_equal(standard.mu[:, 3], 0.0)
    for i in range(obs.n_poses):

        def residual(free, i=i):
            q = np.append(free, 0.0)[None]
            return (obs.markers_m[i] - chain_markers(q, obs.model)[0]).ravel()

        held = optimize.least_squares(residual, laplace.q[i, :3], xtol=1e-15, ftol=1e-15)
        np.testing.assert_allclose(standard.mu[i, :3], held.x, atol=1e-9)
    # the bound as a plane through the centre, its normal a unit vector
    normal, offset, scale, power = standard.fold_plane()
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0)
    np.testing.assert_allclose(offset, 0.0, atol=1e-15)
    assert np.all(normal[:, -1] == 0) and np.all((1 <= power) & (power <= 2))


def _one_link_cdfs(obs, low, high, sigma_hat):
    """The marginal CDFs of phi1 and sigma, on grids, for a 1-link chain under a flat
    prior on r, phi1 uniform on [low, high], sigma log-uniform on [0.1, 10] sigma-hat.

    Given the angle the markers are linear in r: integrating r leaves
    ``sigma^-(n - 2) exp(-RSS(phi) / 2 sigma^2)``, RSS(phi) that of the best r; over
    log sigma by the incomplete gamma function. No sampler, no standardisation."""
    local, y = obs.model.plates_m[0], obs.markers_m[0]
    n = y.size
    phi = np.linspace(low, high, 20001)
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    lc, yc = local - local.mean(0), y - y.mean(0)
    rotated = np.stack([c * lc[:, 0] - s * lc[:, 1], s * lc[:, 0] + c * lc[:, 1]], axis=-1)
    rss = np.sum((yc[None] - rotated) ** 2, axis=(-2, -1))
    m = (n - 2) / 2
    lo, hi = np.log(0.1 * sigma_hat), np.log(10 * sigma_hat)
    mass = special.gammainc(m, rss * np.exp(-2 * lo) / 2) - special.gammainc(
        m, rss * np.exp(-2 * hi) / 2
    )
    with np.errstate(divide="ignore"):  # no mass far out in the tails
        log_p = -m * np.log(rss) + np.log(mass)
    p = np.exp(log_p - log_p.max())
    log_sigma = np.linspace(lo, hi, 4001)
    log_w = -(n - 2) * log_sigma[:, None] - 0.5 * rss[None, ::10] * np.exp(-2 * log_sigma[:, None])
    p_sigma = np.exp(special.logsumexp(log_w, axis=1) - special.logsumexp(log_w))
    return (phi, np.cumsum(p) / p.sum()), (np.exp(log_sigma), np.cumsum(p_sigma) / p_sigma.sum())


def test_the_posterior_under_a_bound_matches_quadrature_for_one_link():
    # phi1 uniform on [-120, -90] deg, the true angle 0.2-3 deg beyond -90 (1-4 sd):
    # the posterior CDF of phi1 and of sigma at the quadrature's quantiles, within
    # 5 Monte Carlo se sqrt(q (1 - q) / ESS)
    model = paper_chain(1)
    rng = np.random.default_rng(2)
    low, bound = np.radians(-120.0), np.radians(-90.0)
    n = 6
    q = np.column_stack([np.zeros((n, 2)), bound + np.radians(rng.uniform(0.2, 3.0, n))])
    obs = ChainObservation(model, chain_markers(q, model) + 1e-3 * rng.standard_normal((n, 4, 2)))
    laplace = ls.estimate("ls", obs)
    assert np.all(laplace.q[:, 2] > bound)
    post = fit_posterior(obs, prior=Custom({"phi1": Uniform(low, bound)}), seed=3)
    assert post.converged().all()
    levels = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    for i in range(n):
        cdfs = _one_link_cdfs(obs.subset([i]), low, bound, laplace.sigma_hat_m[i])
        draws = (post.draws[i, ..., 2], post.sigma_draws[i])
        for column, x_draws, (x, cdf) in zip((2, 3), draws, cdfs, strict=True):
            found = np.array([np.mean(x_draws <= x_q) for x_q in np.interp(levels, cdf, x)])
            ess = min(post.ess_bulk[i, column], post.ess_tail[i, column])
            se = np.sqrt(levels * (1 - levels) / ess)
            assert np.all(np.abs(found - levels) < 5 * se), (i, column, found)


def test_a_bounded_rotation_angle_converges_with_either_parameterisation():
    from bayesik.kinematics import rotate_about
    from bayesik.observation import RotationObservation

    model = RotationModel()
    rng = np.random.default_rng(3)
    n = 8
    before = np.broadcast_to(rotate_about(model.plate_m, np.zeros(2), np.radians(30.0)), (n, 4, 2))
    after = rotate_about(before, np.array([[0.05, -0.02]]), np.radians(rng.uniform(20, 22, n)))
    obs = RotationObservation(
        model, *(x + 1e-3 * rng.standard_normal(x.shape) for x in (before, after))
    )
    prior = Custom({"dphi": Uniform(0.0, np.radians(20.0))})
    for parameters in ("cor", "translation"):
        post = fit_posterior(
            obs, prior=prior, seed=0, fallback=False, rotation_parameters=parameters
        )
        assert post.converged().all(), parameters
        assert post.draws[..., 2].max() <= np.radians(20.0)


@pytest.mark.parametrize("model", ["chain1", "chain2", "chain3", "rotation"])
def test_no_pose_of_the_studies_is_standardised_on_a_bound(model):
    # the studies' priors hold every LS estimate far inside every bounded support:
    # no pose is folded, so their draws are those of before (bit for bit)
    from bayesik.models import model_by_name

    for design in ("code-2021", "paper-2019"):
        truth, obs = simulate(model_by_name(model), design, 200, seed=5)
        laplace = ls.estimate("ls", obs)
        stats = (
            likelihood.chain_plate_stats(obs)
            if obs.model.kind == "chain"
            else likelihood.rotation_plate_stats(obs)
        )
        n_coords = stats.n_coords.astype(float)
        noise = from_truth(truth, OracleNoise)
        pose = from_truth(truth, OraclePose)
        oracles = {
            "vague": {},
            "ls-normal": {"oracle_noise": noise},
            "paper-uniform": {"oracle_noise": noise},
            "oracle": {"oracle_noise": noise, "oracle_pose": pose},
        }
        for name, given in oracles.items():
            rows = prior_by_name(name).arrays(
                obs.model.angle_mask,
                laplace,
                laplace,
                given.get("oracle_noise"),
                given.get("oracle_pose"),
            )
            standard = standardise(laplace, rows, n_coords)
            assert not standard.folded, (model, design, name)
        if obs.model.kind == "rotation":  # and the translation parameters of the 2021 code
            translated = ls.as_translation(laplace)
            moved = pose.transformed(ls.translation_pose)
            for name in ("ls-normal", "oracle"):
                rows = prior_by_name(name).arrays(
                    obs.model.angle_mask, translated, translated, noise, moved
                )
                assert not standardise(translated, rows, n_coords).folded, (design, name)
