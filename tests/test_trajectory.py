"""Whole-trajectory posteriors: the banded algebra, the prior, the Laplace fit
against a Kalman/RTS smoother and a dense Gaussian, the sampler against NUTS."""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, linalg, stats
from scipy.special import ndtri

from bayesik.kinematics import chain_jacobian, chain_markers
from bayesik.models import paper_chain
from bayesik.observation import ChainObservation
from bayesik.trajectory import banded
from bayesik.trajectory.baselines import kalman_smoother, lowpass_ls
from bayesik.trajectory.fit import (
    ChainObserve,
    SegmentwiseObserve,
    fit_trajectory,
    start_from_ls,
    usable_frames,
)
from bayesik.trajectory.laplace import (
    Problem,
    Spec,
    _evidence,
    laplace_at,
    neg_log_posterior,
    posterior_mode,
)
from bayesik.trajectory.prior import SmoothnessPrior, initial_sd, scaled_density, transition
from bayesik.trajectory.sample import sample_trajectory
from bayesik.trajectory.threads import THREADS_VARIABLE

# Tests marked with the same programs run together; the conftest releases each
# group's compiled programs before the next group's (together they passed 2 GB)
LINEAR = pytest.mark.jax_programs("linear model, 12 frames")
CHAIN = pytest.mark.jax_programs("2-link chain, 60 frames")
SHORT = pytest.mark.jax_programs("1-link chain, 8 frames")

# ---------------------------------------------------------------------------
# The banded algebra against dense linear algebra


def random_block_tridiagonal(rng, n_frames=7, size=3):
    dense = np.zeros((n_frames * size, n_frames * size))
    for t in range(n_frames):
        for s in (t - 1, t, t + 1):
            if 0 <= s < n_frames:
                dense[t * size : (t + 1) * size, s * size : (s + 1) * size] = rng.normal(
                    size=(size, size)
                )
    dense = dense @ dense.T  # block pentadiagonal: keep only the tridiagonal part, made PD
    mask = np.kron(
        np.abs(np.subtract.outer(range(n_frames), range(n_frames))) <= 1, np.ones((size, size))
    )
    dense = dense * mask + n_frames * size * 4 * np.eye(n_frames * size)
    diagonal = np.stack(
        [dense[t * size : (t + 1) * size, t * size : (t + 1) * size] for t in range(n_frames)]
    )
    below = np.zeros_like(diagonal)
    for t in range(1, n_frames):
        below[t] = dense[t * size : (t + 1) * size, (t - 1) * size : t * size]
    return dense, diagonal, below


def test_the_block_cholesky_solves_inverts_and_draws_as_dense_algebra_does(x64):
    rng = np.random.default_rng(0)
    dense, diagonal, below = random_block_tridiagonal(rng)
    n_frames, size = diagonal.shape[:2]
    factors, unders = banded.cholesky(jnp.asarray(diagonal), jnp.asarray(below))
    rhs = rng.normal(size=(n_frames, size))
    np.testing.assert_allclose(
        np.asarray(banded.solve(factors, unders, jnp.asarray(rhs))).ravel(),
        np.linalg.solve(dense, rhs.ravel()),
        rtol=1e-10,
    )
    np.testing.assert_allclose(
        float(banded.log_det(factors)), np.linalg.slogdet(dense)[1], rtol=1e-12
    )
    inverse = np.linalg.inv(dense)
    blocks = np.stack(
        [inverse[t * size : (t + 1) * size, t * size : (t + 1) * size] for t in range(n_frames)]
    )
    np.testing.assert_allclose(
        np.asarray(banded.marginal_covariances(factors, unders)), blocks, rtol=1e-10, atol=1e-14
    )
    # draws: mean + L^-T z has covariance dense^-1 exactly (as a linear map of z)
    z = np.eye(n_frames * size).reshape(n_frames * size, n_frames, size).transpose(1, 2, 0)
    columns = np.asarray(banded.draw(factors, unders, jnp.zeros((n_frames, size)), jnp.asarray(z)))
    m = columns.reshape(n_frames * size, -1).T  # the map L^-T as a matrix
    np.testing.assert_allclose(m @ m.T, inverse, rtol=1e-10, atol=1e-14)
    operators = banded.draw_operators(factors, unders)
    np.testing.assert_allclose(
        np.asarray(banded.draw_with(operators, jnp.zeros((n_frames, size)), jnp.asarray(z))),
        columns,
        rtol=1e-12,
        atol=1e-15,
    )


# ---------------------------------------------------------------------------
# The prior


@pytest.mark.parametrize("order", [1, 2])
def test_the_process_covariance_is_the_integral_of_the_sde(order):
    # dx = F x dt + L dW: Q(dt) = int_0^dt expm(F s) L L^T expm(F s)^T ds
    size = order + 1
    f = np.diag(np.ones(order), 1)
    l_vec = np.zeros(size)
    l_vec[-1] = 1.0
    dt = 0.01

    def integrand(s, i, k):
        e = linalg.expm(f * s) @ l_vec
        return e[i] * e[k]

    exact = np.array(
        [
            [integrate.quad(integrand, 0, dt, args=(i, k))[0] for k in range(size)]
            for i in range(size)
        ]
    )
    a1, q1 = transition(order)
    scale = np.diag(dt ** np.arange(size))  # the scaled state (q, dt q', ...)
    np.testing.assert_allclose(scale @ linalg.expm(f * dt) @ np.linalg.inv(scale), a1, rtol=1e-12)
    np.testing.assert_allclose(
        scale @ exact @ scale, scaled_density(1.0, order, dt) * q1, rtol=1e-8
    )


def test_the_prior_refuses_an_order_it_does_not_have():
    with pytest.raises(ValueError, match="order must be"):
        SmoothnessPrior(3)
    assert "integrated Wiener process" in SmoothnessPrior("evidence").statement()


# ---------------------------------------------------------------------------
# Linear observations: the Laplace fit is exact, and equals the Kalman/RTS smoother


class LinearObserve:
    """Markers that are a fixed linear map of the pose: a linear-Gaussian model."""

    def __init__(self, matrix):
        self.matrix = np.asarray(matrix)

    def __call__(self, q):
        return jnp.einsum("mkd,d->mk", jnp.asarray(self.matrix), q)

    def with_jacobian(self, q):
        return np.einsum("mkd,d->mk", self.matrix, q), self.matrix

    def __hash__(self):
        return hash(self.matrix.tobytes())

    def __eq__(self, other):
        return isinstance(other, LinearObserve) and np.array_equal(self.matrix, other.matrix)


def linear_problem(order, n_frames=15, seed=0):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(3, 2, 2))
    observe = LinearObserve(matrix)
    t = np.arange(n_frames) * 0.01
    q = np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)
    markers = np.einsum("mkd,td->tmk", matrix, q) + 0.05 * rng.normal(size=(n_frames, 3, 2))
    markers[4, 1] = np.nan  # one marker missing
    markers[7:10] = np.nan  # three frames missing altogether
    spec = Spec(observe, 0.01, order, 2)
    # densities that make the two orders about as smooth over a frame, so
    # that the problem stays well conditioned (its condition number < 1e8)
    density = np.array([3.0, 0.5]) / 0.01 ** (2 * (order - 1))
    hyper = np.append(np.log(density), np.log(0.05))
    return Problem(spec, markers), hyper, observe


@LINEAR
@pytest.mark.parametrize("order", [1, 2])
def test_a_linear_model_s_laplace_fit_is_the_kalman_rts_smoother(order, x64):
    problem, hyper, observe = linear_problem(order, n_frames=12)  # the shapes of the next test
    start = np.zeros((problem.n_frames, problem.spec.state_size))
    state, _, converged = posterior_mode(problem, start, hyper)
    assert converged
    fit = laplace_at(problem, state, hyper)
    kalman = kalman_smoother(
        observe.with_jacobian,
        problem.markers,
        100.0,
        np.exp(hyper[:-1]),
        float(np.exp(hyper[-1])),
        first_q=np.zeros(2),  # the Laplace fit's first-state prior mean
        order=order,
    )
    np.testing.assert_allclose(fit.state, kalman.state, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fit.covariance, kalman.covariance, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fit.derivative_sd(1), kalman.velocity_sd, rtol=1e-6)


@LINEAR
@pytest.mark.parametrize("order", [1, 2])
def test_a_linear_model_s_laplace_evidence_is_its_exact_marginal_likelihood(order, x64):
    problem, hyper, observe = linear_problem(order, n_frames=12)
    spec = problem.spec
    n_frames, size, d = problem.n_frames, spec.state_size, spec.n_coords
    a1, q1 = transition(order)
    a = np.kron(a1, np.eye(d))
    process = np.kron(q1, np.diag(scaled_density(np.exp(hyper[:-1]), order, spec.dt_s)))
    # the prior covariance of the stacked states, built frame by frame
    cov = np.zeros((n_frames * size, n_frames * size))
    propagate = [np.linalg.matrix_power(a, k) for k in range(n_frames)]
    marginal = [np.diag(initial_sd(order, spec.dt_s, d) ** 2)]
    for _ in range(1, n_frames):
        marginal.append(a @ marginal[-1] @ a.T + process)
    for t in range(n_frames):
        for s in range(t + 1):
            block = propagate[t - s] @ marginal[s]
            cov[t * size : (t + 1) * size, s * size : (s + 1) * size] = block
            cov[s * size : (s + 1) * size, t * size : (t + 1) * size] = block.T
    seen = problem.mask
    rows = []
    for t in range(n_frames):
        for m in np.flatnonzero(seen[t]):
            for k in range(2):
                row = np.zeros(n_frames * size)
                row[t * size : t * size + d] = observe.matrix[m, k]
                rows.append(row)
    h = np.array(rows)
    y = problem.markers[seen].ravel()
    sigma = np.exp(hyper[-1])
    exact = stats.multivariate_normal(
        np.zeros(len(y)), h @ cov @ h.T + sigma**2 * np.eye(len(y))
    ).logpdf(y)
    state, _, _ = posterior_mode(problem, np.zeros((n_frames, size)), hyper)
    assert laplace_at(problem, state, hyper).log_evidence == pytest.approx(exact, rel=1e-10)


# ---------------------------------------------------------------------------
# A chain


def walking_like(n_frames=60, rate_hz=100.0, sigma_m=2e-3, seed=1, n_links=2):
    t = np.arange(n_frames) / rate_hz
    model = paper_chain(n_links)
    columns = [
        0.01 * np.sin(2 * np.pi * t),
        0.02 * np.cos(2 * np.pi * t),
        1.2 + 0.4 * np.sin(2 * np.pi * t),
    ]
    columns += [-0.8 + 0.5 * np.sin(2 * np.pi * t + 1)] * (n_links >= 2)
    columns += [0.3 * np.cos(4 * np.pi * t)] * (n_links >= 3)
    q = np.stack(columns, axis=1)
    markers = chain_markers(q, model) + sigma_m * np.random.default_rng(seed).normal(
        size=(n_frames, model.n_markers, 2)
    )
    return model, q, markers


@pytest.fixture(scope="module")
def chain_fit():
    model, q, markers = walking_like()
    segment = np.asarray(model.marker_segment)
    markers[25:35, segment == 1] = np.nan  # the distal segment hidden for 10 frames
    obs = ChainObservation(model, markers)
    return obs, q, fit_trajectory(obs, 100.0)


@CHAIN
def test_a_hidden_segment_is_bridged_by_the_prior_with_intervals_that_widen(chain_fit):
    obs, q, fit = chain_fit
    assert fit.laplace.converged
    assert np.array_equal(np.flatnonzero(~usable_frames(obs)), np.arange(25, 35))
    seen_sd = np.median(fit.q_sd[np.r_[10:20, 40:50], 3])
    # the sd grows into the gap and is largest in its middle
    assert np.all(fit.q_sd[28:32, 3] > 2 * seen_sd)
    assert 28 <= 5 + np.argmax(fit.q_sd[5:55, 3]) <= 31
    # the proximal segment keeps its markers, so its angle stays as sharp
    assert np.median(fit.q_sd[25:35, 2]) < 1.5 * np.median(fit.q_sd[np.r_[10:20, 40:50], 2])
    # the interval holds the truth across the gap (not a check of coverage: one trajectory)
    assert np.all(np.abs(fit.q - q)[25:35, 3] < 4 * fit.q_sd[25:35, 3])


@CHAIN
def test_the_noise_sd_is_learned_from_the_markers(chain_fit):
    obs, _, fit = chain_fit
    # 60 frames x 8 markers x 2 coordinates, less the hidden ones: the sd is
    # known to about 1 / sqrt(2 n) = 2.7%; the trajectory's own dof take a little
    assert fit.sigma_m == pytest.approx(2e-3, rel=0.1)
    assert fit.evidence_by_order.keys() == {1}


@CHAIN
def test_the_trajectory_beats_per_frame_ls_where_the_movement_is_smooth():
    from bayesik.ls import fit_chain_ls

    # 60 frames, as chain_fit's (its compiled programs are reused): the ratio
    # is up to 0.41 here (0.29 over 100 frames; 0.48 at most over seeds 0-6)
    model, q, markers = walking_like(sigma_m=5e-3, seed=3)
    obs = ChainObservation(model, markers)
    fit = fit_trajectory(obs, 100.0)
    rmse_trajectory = np.sqrt(np.mean((fit.q - q) ** 2, axis=0))
    rmse_ls = np.sqrt(np.mean((fit_chain_ls(obs).q - q) ** 2, axis=0))
    assert np.all(rmse_trajectory < 0.6 * rmse_ls)


@CHAIN
def test_high_noise_does_not_hold_the_fit_in_the_per_frame_noise():
    from bayesik.ls import fit_chain_ls

    # 50 mm: started from per-frame LS alone, the distal angle followed the
    # LS noise (0.83 rad RMS, 44 sd off); the smoother start finds the optimum
    model, q, markers = walking_like(sigma_m=0.05, seed=2)
    obs = ChainObservation(model, markers)
    fit = fit_trajectory(obs, 100.0)
    q_ls = fit_chain_ls(obs).q
    q_ls[:, 2:] = np.unwrap(q_ls[:, 2:], axis=0)
    rmse = np.sqrt(np.mean((fit.q - q) ** 2, axis=0))
    assert np.all(rmse < 0.5 * np.sqrt(np.mean((q_ls - q) ** 2, axis=0)))
    assert np.max(np.abs(fit.q - q) / fit.q_sd) < 5


@CHAIN
def test_orders_are_compared_on_the_frames_after_the_first_observed_ones():
    model, _, markers = walking_like(seed=5)
    markers[:15] = np.nan  # nothing seen for the first 15 frames
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither order's evidence may be lost
        fit = fit_trajectory(ChainObservation(model, markers), 100.0, SmoothnessPrior("evidence"))
    assert fit.evidence_by_order.keys() == {1, 2}
    assert all(np.isfinite(v) for v in fit.evidence_by_order.values())
    laplace = fit_trajectory(ChainObservation(model, markers), 100.0).laplace  # order 1
    # the frames from 25 on given 15-24 (the first ten seen): the same number
    # whether the head is cut out or masked in the whole recording (order 1:
    # order 2's masked tail loses precision, which is why the head is cut)
    with jax.enable_x64(True):
        markers_j, mask = laplace.problem.arrays()
        hyper, state = jnp.asarray(laplace.hyper), jnp.asarray(laplace.state)
        head = mask & (jnp.arange(len(mask)) < 25)[:, None]
        masked = laplace.log_evidence - float(
            _evidence(laplace.spec, hyper, state, markers_j, head)
        )
    assert laplace.conditional_log_evidence == pytest.approx(masked, abs=1e-3)


@CHAIN
def test_a_fit_without_noise_warns_that_its_intervals_mean_nothing():
    model, _, markers = walking_like(sigma_m=0.0)
    with pytest.warns(RuntimeWarning, match="noise sd came out"):
        fit_trajectory(ChainObservation(model, markers), 100.0)


@CHAIN
def test_the_start_only_sets_where_gauss_newton_begins(chain_fit, x64):
    obs, _, fit = chain_fit
    problem = fit.laplace.problem
    state, hyper = start_from_ls(obs, 0.01, 1)
    moved = state + 0.05 * np.random.default_rng(0).normal(size=state.shape)
    mode_a, _, ok_a = posterior_mode(problem, state, fit.laplace.hyper)
    mode_b, _, ok_b = posterior_mode(problem, moved, fit.laplace.hyper)
    assert ok_a and ok_b
    np.testing.assert_allclose(mode_a, mode_b, atol=1e-9)


def test_a_trajectory_needs_frames_it_can_start_from():
    model, _, markers = walking_like(n_frames=20)
    markers[:, np.asarray(model.marker_segment) == 1] = np.nan
    with pytest.raises(ValueError, match="at least 3 frames"):
        fit_trajectory(ChainObservation(model, markers), 100.0)
    with pytest.raises(ValueError, match="rate_hz"):
        fit_trajectory(ChainObservation(model, markers), 0.0)


# ---------------------------------------------------------------------------
# Baselines


def test_the_lowpass_baseline_leaves_gaps_as_gaps():
    rate = 100.0
    t = np.arange(300) / rate
    q = np.stack([np.sin(2 * np.pi * t), 3.0 + np.cos(2 * np.pi * t)], axis=1)
    noisy = q + 0.01 * np.random.default_rng(0).normal(size=q.shape)
    noisy[100:120] = np.nan
    smooth = lowpass_ls(noisy, rate, angle_mask=np.array([False, True]))
    assert np.all(np.isnan(smooth[100:120])) and np.all(np.isfinite(smooth[:100]))
    inner = np.r_[20:80, 140:280]
    assert np.abs(smooth - q)[inner].max() < 0.01
    # wrapped angles are unwrapped before filtering, so a wrap does not ring
    wrapped = np.angle(np.exp(1j * noisy[:, 1]))
    np.testing.assert_allclose(
        np.angle(
            np.exp(
                1j
                * lowpass_ls(
                    np.stack([noisy[:, 0], wrapped], 1), rate, angle_mask=np.array([False, True])
                )[:, 1]
            )
        ),
        np.angle(np.exp(1j * smooth[:, 1])),
        atol=1e-9,
        equal_nan=True,
    )
    with pytest.raises(ValueError, match="Nyquist"):
        lowpass_ls(noisy, rate, cutoff_hz=60.0)


@CHAIN
def test_the_kalman_baseline_runs_on_a_chain_and_is_near_the_trajectory_mode(chain_fit):
    obs, q, fit = chain_fit
    model = obs.model
    kalman = kalman_smoother(
        lambda pose: chain_jacobian(pose, model),
        obs.markers_m,
        100.0,
        fit.density,
        fit.sigma_m,
        first_q=fit.q[0],
    )
    # linearised at the prediction rather than at the mode: close, not equal
    assert np.max(np.abs(kalman.q - fit.q) / fit.q_sd) < 0.5
    assert math.isfinite(kalman.velocity_sd.sum())


# ---------------------------------------------------------------------------
# Held-out markers (bayesik.recording.heldout)


@CHAIN
def test_a_held_out_marker_is_predicted_at_about_its_rate_and_a_drift_is_caught():
    from bayesik.recording.heldout import heldout_marker_coverage

    model, _, markers = walking_like()  # the chain_fit shapes: its programs are reused
    obs = ChainObservation(model, markers)
    table = heldout_marker_coverage(
        obs, 100.0, methods=("trajectory",), markers=[1, 6], n_draws=250
    )
    assert list(table["cells"]) == [120, 120]
    # 60 frames x 2 coordinates, correlated over frames: a loose band about 95%
    assert np.all((table["coverage"] > 0.85) & (table["coverage"] <= 1.0)), table
    # a slow 10 mm drift of marker 6 (5 sigma), as soft tissue moves a skin
    # marker: the model cannot see it, and the prediction misses it
    drifted = np.array(markers)
    drifted[:, 6, 0] += 10e-3 * np.sin(np.linspace(0, np.pi, len(drifted)))
    missed = heldout_marker_coverage(
        ChainObservation(model, drifted), 100.0, methods=("trajectory",), markers=[6], n_draws=250
    )
    assert missed["coverage"].iloc[0] < 0.75, missed
    with pytest.raises(ValueError, match="methods must be"):
        heldout_marker_coverage(obs, 100.0, methods=("kalman",))


# ---------------------------------------------------------------------------
# The sampler


@CHAIN
def test_a_longer_run_begins_with_the_draws_of_a_shorter_one(chain_fit):
    _, _, fit = chain_fit
    short = sample_trajectory(fit, seed=4, n_chains=2, n_draws=40, sampler="imh")
    long = sample_trajectory(fit, seed=4, n_chains=2, n_draws=120, sampler="imh")  # three blocks
    np.testing.assert_array_equal(short.q, long.q[:, :40])
    np.testing.assert_array_equal(short.velocity, long.velocity[:, :40])
    other = sample_trajectory(fit, seed=5, n_chains=2, n_draws=40, sampler="imh")
    assert not np.array_equal(short.q, other.q)


@CHAIN
def test_the_draws_do_not_depend_on_how_many_threads_run_the_chains(chain_fit, monkeypatch):
    _, _, fit = chain_fit
    monkeypatch.setenv(THREADS_VARIABLE, "1")
    alone = sample_trajectory(fit, seed=4, n_chains=3, n_draws=60, sampler="imh")
    monkeypatch.setenv(THREADS_VARIABLE, "3")
    side_by_side = sample_trajectory(fit, seed=4, n_chains=3, n_draws=60, sampler="imh")
    for name in ("q", "velocity", "acceptance"):
        np.testing.assert_array_equal(getattr(alone, name), getattr(side_by_side, name))
    assert alone.pareto_k == side_by_side.pareto_k
    for name, value in alone.per_frame.items():
        np.testing.assert_array_equal(value, side_by_side.per_frame[name])


@pytest.mark.parametrize("n_links", [1, 2, 3])
def test_the_segmentwise_observe_gives_the_chain_s_markers_to_the_bit(n_links, x64):
    model = paper_chain(n_links)
    q = np.random.default_rng(n_links).normal(size=(40, 6, n_links + 2)) * 2.0
    whole, segmentwise = ChainObserve(model), SegmentwiseObserve(model)
    assert segmentwise != whole and segmentwise == SegmentwiseObserve(model)
    # the likelihood's form (one pose at a time, vectorised) and many poses at once
    for form in (lambda f: jnp.vectorize(f, signature="(d)->(m,k)"), lambda f: f):
        expected = jax.jit(form(whole))(jnp.asarray(q))
        np.testing.assert_array_equal(jax.jit(form(segmentwise))(jnp.asarray(q)), expected)
    np.testing.assert_allclose(expected, chain_markers(q, model), rtol=0, atol=1e-14)


@CHAIN
def test_the_independence_chain_fits_and_mixes_where_the_laplace_is_close(chain_fit):
    _, q, fit = chain_fit
    posterior = sample_trajectory(fit, seed=0, n_chains=4, n_draws=250, sampler="imh")
    assert posterior.proposal_fits and posterior.pareto_k < 0.5
    assert np.all(posterior.acceptance > 0.7)
    assert posterior.rhat_max < 1.02
    # draws' spread against the Laplace sd: the posterior is near Gaussian here
    sd = posterior.q.reshape((-1,) + q.shape).std(axis=0)
    assert np.median(sd / fit.q_sd) == pytest.approx(1.0, abs=0.05)


@SHORT
@pytest.mark.slow
def test_the_sampler_agrees_with_long_nuts_on_a_short_nonlinear_trajectory(x64):
    import blackjax

    # one link, 10 mm noise, few frames: the likelihood is far from linear
    model, _, markers = walking_like(n_frames=8, sigma_m=10e-3, seed=7, n_links=1)
    obs = ChainObservation(model, markers)
    with pytest.warns(RuntimeWarning, match="only 8 frames"):
        fit = fit_trajectory(obs, 100.0)
    # the independence chain itself (its k-hat here, ~0.49, sits at the
    # default sampler's cut, which would otherwise decide what is tested)
    posterior = sample_trajectory(fit, seed=1, n_chains=4, n_draws=2000, sampler="imh")
    laplace = fit.laplace
    spec, hyper = laplace.spec, jnp.asarray(laplace.hyper)
    arrays = laplace.problem.arrays()
    shape = laplace.state.shape

    factors, unders = jnp.asarray(laplace.factors), jnp.asarray(laplace.unders)
    mode = jnp.asarray(laplace.state)

    def state_of(u):  # whitened by the Laplace factor: a constant Jacobian
        return banded.draw(factors, unders, mode, u.reshape(shape)[..., None])[0]

    def log_density(u):
        return -neg_log_posterior(spec, state_of(u), hyper, *arrays)

    # NUTS on the whitened state, step size adapted from the mode; 4 chains x 4000 draws
    key = jax.random.key(100)
    warm = blackjax.window_adaptation(blackjax.nuts, log_density)
    (state, parameters), _ = warm.run(key, jnp.zeros(mode.size), num_steps=500)
    kernel = blackjax.nuts(log_density, **parameters).step
    starts = jax.vmap(lambda _: state)(jnp.arange(4))

    def one(states, keys):
        states, _ = jax.vmap(kernel)(keys, states)
        return states, jax.vmap(state_of)(states.position)

    keys = jax.random.split(jax.random.fold_in(key, 1), (4000, 4))
    _, positions = jax.lax.scan(one, starts, keys)
    draws = [np.asarray(positions)]
    nuts_q = np.concatenate(draws).reshape((-1,) + shape)[..., : spec.n_coords]
    ours = posterior.q.reshape((-1,) + posterior.q.shape[2:])
    sd = nuts_q.std(axis=0)
    laplace_gaps = []
    for quantile in (0.025, 0.5, 0.975):
        gap = (np.quantile(ours, quantile, axis=0) - np.quantile(nuts_q, quantile, axis=0)) / sd
        # 8000 and 16000 draws: a 2.5% quantile's MC error is about 0.04 sd
        # here, the median's 0.02; the largest of 24 cells stays within 4 SE
        assert np.max(np.abs(gap)) < 0.16, (quantile, gap)
        laplace_gap = (
            fit.q + ndtri(quantile) * fit.q_sd - np.quantile(nuts_q, quantile, axis=0)
        ) / sd
        laplace_gaps.append(np.max(np.abs(laplace_gap)))
    # the check has power here: the Laplace approximation itself is off by more
    assert max(laplace_gaps) > 0.2, laplace_gaps
    assert posterior.rhat_max <= 1.01 and posterior.ess_tail_min >= 400


@SHORT
@pytest.mark.slow
def test_the_default_sampler_draws_by_nuts_where_the_independence_chain_does_not_mix():
    # 30 mm noise on 8 frames: the Laplace proposal's ratios have k-hat > 0.5
    model, _, markers = walking_like(n_frames=8, sigma_m=30e-3, seed=7, n_links=1)
    with pytest.warns(RuntimeWarning, match="only 8 frames"):
        fit = fit_trajectory(ChainObservation(model, markers), 100.0)
    posterior = sample_trajectory(fit, seed=1, n_chains=4, n_draws=300)
    assert posterior.sampler == "nuts"
    why = posterior.imh_diagnostics
    assert why["pareto_k"] > 0.5 or why["ess_tail_min"] < 400 or why["rhat_max"] > 1.01
    assert posterior.ok and posterior.divergences == 0
    assert np.isnan(posterior.pareto_k)
    with pytest.raises(ValueError, match="sampler must be"):
        sample_trajectory(fit, sampler="metropolis")
