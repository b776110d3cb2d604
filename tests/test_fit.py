"""B-IK: seeded recovery, sampler agreement, the circle, truth-blindness, determinism."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from bayesik import ls
from bayesik.bayes import fit_posterior, prior_by_name
from bayesik.bayes.quantiles import draw_quantile
from bayesik.kinematics import chain_markers, nearest_branch
from bayesik.models import ChainModel, RotationModel, paper_chain
from bayesik.observation import ChainObservation
from bayesik.oracle import KEYWORDS, OracleNoise, OraclePose
from bayesik.simulate import simulate
from bayesik.study.scoring import errors
from bayesik.truth import Truth, from_truth


def dense_one_link(n_poses, seed, sigma=0.3e-3):
    """A 1-link segment carrying 60 markers: the likelihood is nearly Gaussian and
    sigma has 117 degrees of freedom, so the Laplace approximation is close to exact."""
    rng = np.random.default_rng(seed)
    plate = np.column_stack([rng.uniform(0.1, 0.45, 60), rng.uniform(-0.03, 0.03, 60)])
    model = ChainModel(lengths_m=(0.45,), plates_m=(plate,))
    q = np.column_stack([rng.uniform(-0.01, 0.01, (n_poses, 2)), rng.uniform(-3, 3, n_poses)])
    markers = chain_markers(q, model) + sigma * rng.standard_normal((n_poses, 60, 2))
    return ChainObservation(model, markers)


def test_posterior_matches_laplace_where_it_is_nearly_exact():
    obs = dense_one_link(10, seed=0)
    laplace = ls.fit_chain_ls(obs)
    post = fit_posterior(obs, seed=1)
    assert post.converged().all()
    # mean within 4 Monte Carlo standard errors of the LS estimate
    se = post.sd / np.sqrt(post.ess_bulk[:, :3])
    assert np.all(np.abs(errors(post.mean, laplace.q, obs.model.angle_mask)) < 4 * se)
    # sd within 5% of the Laplace sd, after the exact small-sample factor of a
    # t posterior, sqrt(dof / (dof - 2)) = 1.009 with dof = 117; the Monte Carlo
    # error of an sd from ESS ~ 1500 draws is ~2%, so pool the 10 poses
    dof = 2 * 60 - 3
    ratio = post.sd / (laplace.sd * np.sqrt(dof / (dof - 2)))
    assert abs(ratio.mean() - 1) < 0.05
    assert np.all(np.abs(ratio - 1) < 0.1)


@pytest.mark.parametrize("model", [paper_chain(2), RotationModel()], ids=["chain2", "rotation"])
def test_every_sampler_agrees_with_nuts(model):
    truth, obs = simulate(model, "code-2021", 4, seed=7)
    reference = fit_posterior(obs, sampler="nuts", seed=2)
    # ESS >= 100 is enough for the Monte Carlo errors below to be meaningful
    assert reference.converged(ess_min=100).all()
    for sampler in ("default", "metropolis-paper"):
        other = fit_posterior(obs, sampler=sampler, seed=3)
        # the paper's fixed Metropolis budget need not converge on every pose
        # (its diagnostics then say so); compare where it did
        ok = other.converged(ess_min=100)
        assert ok.sum() >= 3 if sampler == "metropolis-paper" else ok.all(), sampler
        other, ref = other.subset(ok), reference.subset(ok)
        se = np.sqrt(ref.sd**2 / ref.ess_bulk[:, :-1] + other.sd**2 / other.ess_bulk[:, :-1])
        gap = np.abs(errors(other.mean, ref.mean, model.angle_mask))
        assert np.all(gap < 5 * se), sampler
        # spread: compare quantiles, whose Monte Carlo error stays bounded with
        # the heavy (t, 5 dof) tails of these posteriors (an sd's does not). A
        # p-quantile's se is sqrt(p (1 - p) / ESS) / f(q_p): 1.36 sd / sqrt(ESS)
        # for quartiles of a normal (1.2 for a t5), 4.0 sd / sqrt(tail ESS) for
        # the 2.5% and 97.5% quantiles of a t5 (2.7 for a normal).
        for level, factor, ess in ((0.5, 1.36, "ess_bulk"), (0.95, 4.0, "ess_tail")):
            ours, theirs = np.array(other.interval(level)), np.array(ref.interval(level))
            q_se = factor * np.sqrt(
                ref.sd**2 / getattr(ref, ess)[:, :-1] + other.sd**2 / getattr(other, ess)[:, :-1]
            )
            assert np.all(np.abs(ours - theirs) < 5 * q_se), (sampler, level)
        sigma_se = np.sqrt(
            ref.sigma_draws.var(axis=(1, 2)) / ref.ess_bulk[:, -1]
            + other.sigma_draws.var(axis=(1, 2)) / other.ess_bulk[:, -1]
        )
        assert np.all(np.abs(other.sigma_mean - ref.sigma_mean) < 5 * sigma_se)


def test_an_angle_at_180_degrees_gives_one_unimodal_posterior():
    model = paper_chain(1)
    q_true = np.array([[0.0, 0.0, np.pi - 2e-3]])
    rng = np.random.default_rng(5)
    markers = chain_markers(q_true, model) + 1e-3 * rng.standard_normal((1, 4, 2))
    post = fit_posterior(ChainObservation(model, markers), seed=0)
    angle = post.draws[0, ..., 2].ravel()
    # contiguous: the draws span a few hundredths of a radian, not the circle
    assert np.ptp(angle) < 0.5
    assert abs(errors(post.mean, q_true, model.angle_mask)[0, 2]) < 0.05
    assert post.sd[0, 2] < 0.05
    # the mean is wrapped to [-pi, pi); its interval is the draws' 2.5-97.5%
    # quantiles moved to the mean's branch, so it brackets the mean
    low, high = post.interval(0.95)
    shift = nearest_branch(angle.mean(), post.mean[0, 2]) - angle.mean()
    np.testing.assert_allclose(
        [low[0, 2], high[0, 2]], draw_quantile(angle, [0.025, 0.975]) + shift, rtol=0, atol=1e-12
    )
    assert low[0, 2] < post.mean[0, 2] < high[0, 2]
    hist, _ = np.histogram(angle, bins=20)
    assert np.argmax(hist) not in (0, 19)


def swapped(truth: Truth) -> Truth:
    """Another truth for the same observation: other poses and other noise sds."""
    return Truth(truth.q[::-1] + 0.2, truth.sigma_m[::-1] * 3, truth.param_names, truth.sim)


@pytest.mark.parametrize(
    "prior, oracles",
    [
        ("vague", ()),
        ("ls-normal", ()),
        ("ls-normal", (OracleNoise,)),
        ("paper-uniform", (OracleNoise,)),
        ("oracle", (OracleNoise, OraclePose)),
    ],
)
def test_a_prior_is_truth_blind_exactly_when_it_says_it_takes_nothing(prior, oracles):
    # the same observation under a different truth (poses and sigma both differ):
    # bit-identical draws if and only if the prior states no use of the truth
    truth, obs = simulate(paper_chain(2), "code-2021", 6, seed=8)

    def run(t):
        given = {KEYWORDS[kind]: from_truth(t, kind) for kind in oracles}
        # the invariant is about what reaches the prior: the IMH sampler alone
        # (no NUTS fallback) is enough to show it
        return fit_posterior(obs, prior=prior, sampler="imh", seed=4, **given).draws

    uses = prior_by_name(prior).truth_uses(**{KEYWORDS[kind]: True for kind in oracles})
    assert np.array_equal(run(truth), run(swapped(truth))) == (uses == ())


def test_an_oracle_a_prior_does_not_take_is_refused():
    truth, obs = simulate(paper_chain(1), "code-2021", 2, seed=8)
    with pytest.raises(ValueError, match="takes no OracleNoise"):
        fit_posterior(obs, prior="vague", oracle_noise=from_truth(truth, OracleNoise))
    with pytest.raises(ValueError, match="needs an OraclePose"):
        fit_posterior(obs, prior="oracle", oracle_noise=from_truth(truth, OracleNoise))


def test_draws_do_not_depend_on_the_batch():
    truth, obs = simulate(paper_chain(3), "code-2021", 20, seed=9)
    whole = fit_posterior(obs, seed=5)
    part = fit_posterior(obs.subset(slice(3, 9)), seed=5, pose_ids=np.arange(3, 9))
    small_chunks = fit_posterior(obs, seed=5, chunk_size=8)
    np.testing.assert_array_equal(whole.draws[3:9], part.draws)
    np.testing.assert_array_equal(whole.draws, small_chunks.draws)
    assert not np.array_equal(whole.draws, fit_posterior(obs, seed=6).draws)


def test_double_precision_is_scoped_to_the_call():
    import jax

    truth, obs = simulate(paper_chain(1), "code-2021", 6, seed=2)
    assert not jax.config.jax_enable_x64  # nothing turned it on for the process
    posterior = fit_posterior(obs, seed=1)
    assert not jax.config.jax_enable_x64  # and the call left it off
    assert posterior.draws.dtype == np.float64 and posterior.sigma_draws.dtype == np.float64


def test_diagnostics_found_as_the_draws_arrive_equal_those_of_all_the_draws():
    # fit_posterior computes each batch's diagnostics while the next samples; a
    # posterior built from the same draws without them computes them afresh
    truth, rotations = simulate(RotationModel(), "code-2021", 20, seed=14)
    truth, chains = simulate(paper_chain(2), "code-2021", 20, seed=15)
    markers = np.array(chains.markers_m)
    markers[4, 4:] = np.nan  # the distal plate is gone: NaN draws, NaN diagnostics
    chains = ChainObservation(chains.model, markers)
    for obs in (rotations, chains):
        post = fit_posterior(obs, seed=2, fallback=False, chunk_size=8)
        fresh = replace(post, diagnostics=None)
        for ours, theirs in zip(post.diagnostics, fresh.diagnostics, strict=True):
            np.testing.assert_array_equal(ours, theirs)
        assert np.isfinite(post.rhat[[0, 5]]).all()
    assert np.isnan(post.rhat[4]).all()


def test_a_posterior_cannot_be_changed_once_built():
    truth, obs = simulate(paper_chain(1), "code-2021", 3, seed=10)
    post = fit_posterior(obs, seed=0, fallback=False)
    with pytest.raises(TypeError):
        post.sample_stats["fallback"] = np.ones(3, dtype=bool)
    with pytest.raises(AttributeError):
        post.diagnostics = None
    with pytest.raises(ValueError, match="read-only"):
        post.draws[0, 0, 0, 0] = 1.0
    # ... and it travels: pickled (as multiprocessing does) it comes back the same
    import pickle

    again = pickle.loads(pickle.dumps(post))
    np.testing.assert_array_equal(again.draws, post.draws)
    assert again.sample_stats.keys() == post.sample_stats.keys()
    with pytest.raises(TypeError):
        again.sample_stats["fallback"] = None


def test_results_and_export():
    truth, obs = simulate(paper_chain(1), "code-2021", 3, seed=10)
    post = fit_posterior(obs, seed=0)
    assert post.draws.shape[:2] == (3, 4) and post.sigma_draws.shape == post.draws.shape[:3]
    # a near-Gaussian posterior (a t with dof = 5 here): its 95% interval is about
    # 2 x 1.96 sd wide (a t5's is 1.016 times that), within Monte Carlo error
    low, high = post.interval(0.95)
    width = (high - low) / (2 * 1.96 * post.sd)
    assert np.all((width > 0.9) & (width < 1.15)), width
    assert np.all(post.sample_stats["acceptance_rate"] > 0.3)
    assert post.sample_stats["fallback"].dtype == bool
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        idata = post.to_inference_data({"markers": obs.markers_m})
    assert set(idata.groups()) == {"posterior", "sample_stats", "observed_data"}
    assert idata.posterior["phi1"].shape == (4, post.draws.shape[2], 3)
    # every sampler statistic is kept, per pose ones broadcast over chains and draws
    assert set(idata.sample_stats.data_vars) == set(post.sample_stats)
    for name in ("fallback", "extended", "identifiable"):
        exported = idata.sample_stats[name].values  # (chain, draw, pose)
        assert (exported == post.sample_stats[name][None, None, :]).all()
    with pytest.raises(ValueError, match="unknown sampler"):
        fit_posterior(obs, sampler="gibbs")
    with pytest.raises(ValueError, match="level"):
        post.interval(1.5)


def test_an_unidentifiable_pose_gets_nan_not_a_crash():
    truth, obs = simulate(paper_chain(2), "code-2021", 3, seed=11)
    markers = np.array(obs.markers_m)
    markers[1, 4:] = np.nan  # the distal plate is gone: phi2 is not identified
    post = fit_posterior(ChainObservation(obs.model, markers), seed=0)
    assert np.isnan(post.mean[1]).all() and not post.sample_stats["identifiable"][1]
    assert np.isfinite(post.mean[[0, 2]]).all()
    # a rotation frame with no markers: NaN from every LS method and from B-IK
    # (the SVD start once failed for the whole batch, and ls kept its start)
    import dataclasses

    truth, obs = simulate(RotationModel(), "code-2021", 3, seed=11)
    before = np.array(obs.markers_before_m)
    before[1] = np.nan
    obs = dataclasses.replace(obs, markers_before_m=before)
    for method in ls.METHODS["rotation"]:
        result = ls.estimate(method, obs)
        assert np.isnan(result.q[1]).all() and np.isfinite(result.q[[0, 2]]).all(), method
        assert not result.converged[1], method
    post = fit_posterior(obs, seed=0)
    assert np.isnan(post.mean[1]).all() and np.isfinite(post.mean[[0, 2]]).all()


def test_fallback_resamples_exactly_the_poses_whose_pilot_fails(monkeypatch):
    # the decision is the pilot's, an independent run: the first pass's own
    # diagnostics never choose which of its draws are kept
    from bayesik.bayes import diagnostics, fallback
    from bayesik.bayes import fit as fit_module

    truth, obs = simulate(RotationModel(), "code-2021", 16, seed=13)
    first = fit_posterior(obs, seed=1, fallback=False)  # the same first pass
    seen = {}

    def half_fail(pilot_draws, spec):
        # a threshold that half the pilots fail: the fallback must take exactly those
        _, bulk, tail = diagnostics.summary(np.asarray(pilot_draws))
        least = np.minimum(bulk.min(axis=1), tail.min(axis=1))
        scale = (
            pilot_draws.shape[-1]
            / fallback.settings_for(spec.sampler, spec.kind, spec.n_draws)[1].n_draws
        )
        monkeypatch.setattr(fallback, "FALLBACK_ESS", float(np.median(least)) / scale)
        seen["mixes"] = fallback.pilot_mixes(pilot_draws, spec)
        return seen["mixes"]

    monkeypatch.setattr(fit_module, "pilot_mixes", half_fail)
    post = fit_posterior(obs, seed=1)
    mixes = seen["mixes"]
    assert 0 < (~mixes).sum() < 16
    misfit = ~(np.asarray(post.sample_stats["pareto_k"]) <= fallback.PARETO_K_MAX)
    np.testing.assert_array_equal(post.sample_stats["fallback"], misfit)
    np.testing.assert_array_equal(post.sample_stats["extended"], ~mixes & ~misfit)
    # the poses kept are the first pass's, draws and diagnostics alike, passing or not
    kept = mixes & ~misfit
    np.testing.assert_array_equal(post.draws[kept], first.draws[kept])
    for ours, theirs in zip(post.diagnostics, first.diagnostics, strict=True):
        np.testing.assert_array_equal(ours[kept], theirs[kept])
    # and every pose's diagnostics are those of its draws
    fresh = diagnostics.summary(post.components_first())
    for ours, theirs in zip(post.diagnostics, fresh, strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-12)


def _quadrature_moments(obs, laplace, half_width_sd=12.0, n_grid=121):
    """Posterior mean, sd and kurtosis of (rx, ry, dphi) of a one-pose rotation under
    ``vague`` flat on the CoR (``rotation_measure="cor"``), by quadrature on a CoR
    grid: the CoR over the prior's whole box about the LS CoR (100 mm, or 20
    Laplace sd where wider), dphi over +-``half_width_sd`` sd, points
    sinh-spaced (dense at the mode, sparse in the tails); sigma (log-uniform
    on [0.1, 10] sigma-hat) is integrated exactly,
    ``∫ s^-n exp(-RSS / 2 s^2) ds / s ∝ RSS^(-n/2) ΔP(n/2, ·)``. No sampler and
    no change of variables: an independent check of both."""
    from scipy import special

    from bayesik.bayes.priors import Vague
    from bayesik.kinematics import rotate_about

    q0, sd = laplace.q[0], laplace.sd[0]
    half = np.append(
        Vague(rotation_measure="cor").half_widths(laplace)[0, :2], half_width_sd * sd[2]
    )
    axes, volumes = [], []
    for m, h, s in zip(q0, half, sd, strict=True):
        scale = 0.25 * s
        u = np.linspace(-np.arcsinh(h / scale), np.arcsinh(h / scale), n_grid)
        axes.append(m + scale * np.sinh(u))
        volumes.append(scale * np.cosh(u))  # dx/du
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    volume = np.einsum("i,j,k->ijk", *volumes).ravel()
    before, after = obs.markers_before_m[0], obs.markers_after_m[0]
    predicted = rotate_about(before[None], grid[:, :2], grid[:, 2])
    rss = np.sum((after[None] - predicted) ** 2, axis=(-2, -1))
    n = after.size
    sigma_hat = laplace.sigma_hat_m[0]
    x_low, x_high = rss / (2 * (0.1 * sigma_hat) ** 2), rss / (2 * (10 * sigma_hat) ** 2)
    mass = special.gammainc(n / 2, x_low) - special.gammainc(n / 2, x_high)
    inside = mass > 0
    log_w = np.full(len(grid), -np.inf)
    log_w[inside] = -n / 2 * np.log(rss[inside]) + np.log(mass[inside])
    density = np.exp(log_w - log_w.max())
    # the grid must hold the posterior in dphi (the CoR ends where the prior's box does)
    cube = density.reshape((n_grid,) * 3)
    faces = max(np.abs(np.take(cube, i, axis=2)).max() for i in (0, -1))
    assert faces < 1e-4, faces
    w = density * volume
    w /= w.sum()
    mean = w @ grid
    centred = grid - mean
    var = w @ centred**2
    return mean, np.sqrt(var), (w @ centred**4) / var**2


def _small_turn(seed, dphi_deg, sigma=2e-3):
    """One rotation by only ``dphi_deg`` about the origin: a wide, curved CoR posterior."""
    from bayesik.kinematics import rotate_about
    from bayesik.observation import RotationObservation

    model = RotationModel()
    rng = np.random.default_rng(seed)
    before = rotate_about(model.plate_m, np.zeros(2), np.radians(30.0))
    after = rotate_about(before, np.zeros(2), np.radians(dphi_deg))
    noisy = [x + sigma * rng.standard_normal(x.shape) for x in (before, after)]
    return RotationObservation(model, noisy[0][None], noisy[1][None])


def _rotation_case(case):
    if case.startswith("sim"):
        _, obs = simulate(RotationModel(), "code-2021", [int(case[3:])], seed=11)
        return obs
    dphi = float(case[4:6])
    return _small_turn({"turn12-a": 1, "turn12-b": 2, "turn20": 3}[case], dphi)


@pytest.mark.parametrize("case", ["sim0", "sim1", "sim2", "turn12-a", "turn12-b", "turn20"])
def test_rotation_posterior_matches_quadrature_in_cor_space(case):
    # the sampler moves in translation coordinates with a Jacobian; quadrature
    # in the CoR itself, under a prior flat on the CoR, must agree within Monte
    # Carlo error: 5 se of the mean, and the sd within 5 se of an sd, sd *
    # sqrt((kurtosis - 1) / (4 ESS)), the kurtosis the quadrature's (the small
    # turns' CoR tails are heavy, out to the vague box). The small turns make
    # the Jacobian matter: with it left out, all three of them fail.
    from bayesik.bayes.priors import Vague

    obs = _rotation_case(case)
    laplace = ls.fit_rotation_ls(obs)
    mean, sd, kurtosis = _quadrature_moments(obs, laplace)
    post = fit_posterior(obs, prior=Vague(rotation_measure="cor"), seed=5)
    ess = post.ess_bulk[0, :3]
    z_mean = (post.mean[0] - mean) / (sd / np.sqrt(ess))
    z_sd = (post.sd[0] - sd) / (sd * np.sqrt((kurtosis - 1) / (4 * ess)))
    assert np.all(np.abs(z_mean) < 5), z_mean
    assert np.all(np.abs(z_sd) < 5), z_sd


@pytest.mark.parametrize("case", ["sim0", "turn12-a", "turn20"])
def test_the_default_rotation_posterior_is_flat_on_the_translation(case):
    # the default vague prior, flat on the translation, against the exact
    # quadrature of bayesik.validate.quadrature under the same prior: 5 se of
    # the mean and of the sd (the kurtosis from the draws)
    from bayesik.bayes.priors import Vague
    from bayesik.validate.quadrature import exact_marginals

    obs = _rotation_case(case)
    laplace = ls.estimate("ls", obs)
    prior = Vague().arrays(obs.model.angle_mask, laplace, laplace)
    assert prior.translation_measure.all()
    (exact,) = exact_marginals(obs, prior)
    post = fit_posterior(obs, seed=5)
    draws = post.draws[0].reshape(-1, 3)
    kurtosis = np.mean((draws - draws.mean(0)) ** 4, axis=0) / draws.var(0) ** 2
    ess = post.ess_bulk[0, :3]
    mean, sd = exact.mean[:3], exact.sd[:3]
    z_mean = (post.mean[0] - mean) / (sd / np.sqrt(ess))
    z_sd = (post.sd[0] - sd) / (sd * np.sqrt((kurtosis - 1) / (4 * ess)))
    assert np.all(np.abs(z_mean) < 5), z_mean
    assert np.all(np.abs(z_sd) < 5), z_sd


def test_the_gamma_noise_proposal_is_used_where_the_likelihood_shapes_the_posterior():
    from bayesik.bayes import likelihood
    from bayesik.bayes.priors import LSNormal
    from bayesik.bayes.standardise import standardise

    truth, obs = simulate(paper_chain(2), "code-2021", 8, seed=4)
    laplace = ls.estimate("ls", obs)
    stats = likelihood.chain_plate_stats(obs)
    n_coords = stats.n_coords.astype(float)

    def shape(prior, sigma_true=None):
        # the standardisation's noise shape, and k = dof / 2 with the prior's slope in dof
        noise = None
        if sigma_true is not None:
            noise = from_truth(replace(truth, sigma_m=sigma_true), OracleNoise)
        prior = prior_by_name(prior) if isinstance(prior, str) else prior
        rows = prior.arrays(obs.model.angle_mask, laplace, laplace, noise)
        k = (n_coords - obs.model.n_params - rows.log_sigma_slope) / 2
        return standardise(laplace, rows, n_coords).noise_shape, k

    # a flat pose prior: the likelihood alone, sigma^-2 ~ Gamma(dof / 2) for a linear model
    np.testing.assert_array_equal(*shape("vague"))
    # ... and so with the paper's noise prior about the true sigma, which holds sigma-hat
    np.testing.assert_array_equal(*shape("paper-uniform", truth.sigma_m))
    # a wide Gaussian pose prior (the 2021 code's for chains) leaves the likelihood in charge
    np.testing.assert_array_equal(*shape("ls-normal"))
    # a tight one adds precision that does not scale with sigma: the logistic
    tight = LSNormal(position_sd_m=1e-4, angle_sd_rad=1e-3)
    assert np.all(shape(tight)[0] == 0)
    # a noise prior that excludes sigma-hat (the true sigma taken 100 times too large)
    assert np.all(shape("paper-uniform", 100 * truth.sigma_m)[0] == 0)


def _one_link_missing_two(n, seed, design="code-2021"):
    """A 1-link chain whose frames each miss two of their four markers: one residual
    degree of freedom (4 coordinates, 3 parameters), as in a recording with occlusions."""
    truth, obs = simulate(paper_chain(1), design, n, seed=seed)
    markers = np.array(obs.markers_m)
    rng = np.random.default_rng(seed)
    for i in range(n):
        markers[i, rng.choice(4, 2, replace=False)] = np.nan
    return ChainObservation(obs.model, markers)


def test_one_residual_degree_of_freedom_gets_the_gamma_noise_proposal():
    # the Wilson-Hilferty proposal's density is exact and its tails heavier than
    # the gamma's for any k > 1/3: at k = 1/2 it fits better than the logistic
    # (issue 15: such frames failed the first pass 86% of the time, 34% with it)
    from bayesik.bayes import likelihood
    from bayesik.bayes.standardise import standardise

    obs = _one_link_missing_two(8, seed=2)
    laplace = ls.estimate("ls", obs)
    rows = prior_by_name("vague").arrays(obs.model.angle_mask, laplace, laplace)
    n_coords = likelihood.chain_plate_stats(obs).n_coords.astype(float)
    np.testing.assert_array_equal(n_coords, 4)
    standard = standardise(laplace, rows, n_coords)
    # (a pose whose position sd is a third of the box's half-width is standardised
    # on the box, its k from the marginal's curvature there)
    plain = standard.fold_index < 0
    assert plain.sum() >= 6 and np.all(standard.noise_shape > 0)
    np.testing.assert_array_equal(standard.noise_shape[plain], 0.5)


def test_the_nuts_fallback_skips_poses_it_does_not_converge(monkeypatch):
    # one residual degree of freedom: sigma's posterior falls off as 1 / sigma up to
    # the noise prior's bound, a funnel NUTS does not converge either; such poses
    # keep the longer IMH chain's draws (and fail their diagnostics), and no NUTS
    # program is built for them (issue 15: 4x slower per frame). Since chains are
    # sampled at their markers' centroid, the longer chain converges every such
    # pose of the paper's noise; at 10 mm a few still fail (4 of these 48)
    from bayesik.bayes import fallback
    from bayesik.validate.tails import HIGH_NOISE

    ran = []
    resample = fallback.run_sampler

    def traced(spec, rows, *args, **kwargs):
        ran.append((spec.sampler, rows.n_poses))
        return resample(spec, rows, *args, **kwargs)

    monkeypatch.setattr(fallback, "run_sampler", traced)
    obs = _one_link_missing_two(48, seed=2, design=HIGH_NOISE)
    post = fit_posterior(obs, seed=0)
    stats = post.sample_stats
    assert (~post.converged()).any()  # some fail after the longer chain...
    assert ran and all(sampler == "imh-extended" for sampler, _ in ran)  # ...no NUTS
    assert not stats["fallback"].any()
    # a pose failing its diagnostics was drawn by the longer chain, or its pilot passed
    np.testing.assert_array_equal(stats["extended"] | post.converged() | stats["pilot_mixes"], True)
    np.testing.assert_array_equal(stats["extended"], ~stats["pilot_mixes"])
    # and a recording's status says why they were left as they are
    from bayesik.bayes.posterior import RHAT_MAX
    from bayesik.bayes.settings import FALLBACK_ESS
    from bayesik.recording import status

    verdict = status.bayes_frames(post, ls.estimate("ls", obs).q, "vague")
    failing = ~post.converged(RHAT_MAX, FALLBACK_ESS)
    assert stats["low_dof"].all()
    np.testing.assert_array_equal(verdict.nuts_skipped, failing)
    flagged, reason = status._bayes_low_ess(verdict)
    assert flagged.any()
    assert all(
        reason(i).endswith("1 residual dof: NUTS not tried") for i in np.flatnonzero(flagged)
    )


def test_the_rotations_sigma_is_the_marker_noise_and_covers_it():
    # both frames are noisy: the residual sd is sqrt(2) sigma; LS sigma-hat and the
    # posterior are reported divided by sqrt(2) (95% covered 73.7% before, issue 20)
    from scipy import stats

    from bayesik.study.tidy import pose_rows

    model = RotationModel()
    truth, obs = simulate(model, "code-2021", 256, seed=7)
    fit = ls.fit_rotation_ls(obs)
    posterior = fit_posterior(obs, centre=fit, seed=3)
    rows = pose_rows("truth-blind", "rotation", truth, {"ls": fit, "bayes": posterior})
    sigma_ls = rows.loc[rows["method"] == "ls", "sigma_estimate"].to_numpy()
    np.testing.assert_allclose(sigma_ls, fit.sigma_hat_m / np.sqrt(2), rtol=1e-12)
    low, high = posterior.sigma_interval(0.95)
    covered = np.mean((low <= truth.sigma_m) & (truth.sigma_m <= high))
    lo, hi = stats.binom(256, 0.95).ppf([0.0005, 0.9995]) / 256
    assert lo <= covered <= hi, (covered, lo, hi)
    # and sigma-hat's median ratio to sigma_true is near 1 (it was near sqrt 2)
    assert 0.9 < np.median(sigma_ls / truth.sigma_m) < 1.1


def test_the_vague_box_widens_to_20_laplace_sd_where_the_data_leave_a_position_wide():
    from bayesik.bayes.priors import MAX_HALF_WIDTH_M, Vague

    q = np.zeros((4, 3))
    sd = np.array([[1e-3, 1e-3, 0.1], [0.02, 1e-3, 0.1], [np.nan, 1e-3, 0.1], [1e3, 1, 0.1]])
    laplace = ls.LSResult("ls", q, ("rx", "ry", "dphi"), np.zeros(4), np.ones(4), None,
                          np.ones(4, bool), np.ones(4, int), 0.0)  # fmt: skip
    laplace = replace(laplace, cov=np.stack([np.diag(row**2) for row in np.nan_to_num(sd)]))
    widths = Vague().half_widths(laplace)[:, :2]
    np.testing.assert_allclose(widths[0], [0.1, 0.1])
    np.testing.assert_allclose(widths[1], [0.4, 0.1])  # 20 x 20 mm
    np.testing.assert_allclose(widths[3], [MAX_HALF_WIDTH_M, 20.0])
    # (the turns are 0: flat on the translation the CoR's box would be the widest)
    rows = Vague(rotation_measure="cor").arrays(np.array([False, False, True]), laplace, laplace)
    np.testing.assert_allclose(rows.b[1, 0] - rows.a[1, 0], 0.8)
    assert "20 Laplace sd" in Vague().statement()


def test_poses_whose_proposal_does_not_fit_go_to_nuts_even_when_they_converged(monkeypatch):
    # issue 20: where the IMH proposal's tails are too light (Pareto k-hat over the
    # bound) the chain can pass R-hat and ESS and still be biased in the tails
    from bayesik.bayes import fallback
    from bayesik.recording import status

    model = paper_chain(1)
    truth, obs = simulate(model, "code-2021", 8, seed=3)
    first = fit_posterior(obs, seed=0)
    k = np.asarray(first.sample_stats["pareto_k"])
    assert first.converged().all() and not first.sample_stats["fallback"].any()
    assert np.all(k < fallback.PARETO_K_MAX)  # under the paper's design the proposal fits
    bound = np.sort(k)[3]  # as if the four largest were over it
    monkeypatch.setattr(fallback, "PARETO_K_MAX", bound)
    monkeypatch.setattr("bayesik.bayes.settings.PARETO_K_MAX", bound)
    post = fit_posterior(obs, seed=0)
    np.testing.assert_array_equal(post.sample_stats["fallback"], k > bound)
    assert not post.sample_stats["extended"].any()  # the same proposal, longer: no use
    np.testing.assert_array_equal(post.draws[k <= bound], first.draws[k <= bound])
    verdict = status.bayes_frames(post, ls.fit_chain_ls(obs).q, "vague")
    flagged, reason = status._bayes_proposal_tails(verdict)
    np.testing.assert_array_equal(flagged, k > bound)
    assert reason(int(np.argmax(k))).endswith("NUTS drew the frame")
