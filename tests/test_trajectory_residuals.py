"""Trajectory residuals beyond independent noise of one sd: AR(1) series per marker
coordinate, and a noise sd varying over time (log sigma_t linear between knots).

Checked against dense linear algebra on a linear-Gaussian model (where the
Laplace fit is exact): the mode, the marginal covariances and the evidence;
and on a chain whose simulated noise sd swings over the recording: the fitted
sd follows it, and the evidence (with Schwarz's term for the extra
hyperparameters) prefers it there and not where the sd is constant.
"""

import warnings

import numpy as np
import pytest
from scipy import linalg

from bayesik.kinematics import chain_markers
from bayesik.models import paper_chain
from bayesik.observation import ChainObservation
from bayesik.trajectory import fit_trajectory
from bayesik.trajectory.laplace import Problem, Spec, laplace_at, noise_basis, posterior_mode
from bayesik.trajectory.prior import initial_sd, scaled_density, transition


class LinearObserve:
    """Markers linear in the pose: ``y[m, k] = matrix[m, k] @ q``."""

    def __init__(self, matrix):
        self.matrix = np.asarray(matrix)

    def __call__(self, q):
        import jax.numpy as jnp

        return jnp.einsum("mkd,d->mk", jnp.asarray(self.matrix), q)

    def __hash__(self):
        return hash(self.matrix.tobytes())

    def __eq__(self, other):
        return isinstance(other, LinearObserve) and np.array_equal(self.matrix, other.matrix)


RHO = 0.8


def ar1_problem(order, n_frames=15, seed=0):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(3, 2, 2))
    t = np.arange(n_frames) * 0.01
    q = np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)
    noise = np.zeros((n_frames, 3, 2))
    noise[0] = rng.normal(size=(3, 2))
    for i in range(1, n_frames):
        noise[i] = RHO * noise[i - 1] + np.sqrt(1 - RHO**2) * rng.normal(size=(3, 2))
    markers = np.einsum("mkd,td->tmk", matrix, q) + 0.05 * noise
    markers[4, 1] = np.nan  # one marker missing: its series starts again after
    markers[7:10] = np.nan  # three frames missing altogether
    spec = Spec(LinearObserve(matrix), 0.01, order, 2, "ar1")
    density = np.array([3.0, 0.5]) / 0.01 ** (2 * (order - 1))
    hyper = np.concatenate([np.log(density), [np.log(0.05), np.arctanh(RHO)]])
    return Problem(spec, markers), hyper


def dense_model(problem, hyper):
    """The stacked states' prior covariance, the observation matrix of the seen cells,
    their values and their AR(1) noise covariance (a series restarting after each
    frame where its marker is missing)."""
    spec = problem.spec
    n_frames, size, d = problem.n_frames, spec.state_size, spec.n_coords
    a1, q1 = transition(spec.order)
    a = np.kron(a1, np.eye(d))
    process = np.kron(q1, np.diag(scaled_density(np.exp(hyper[:d]), spec.order, spec.dt_s)))
    cov = np.zeros((n_frames * size, n_frames * size))
    marginal = [np.diag(initial_sd(spec.order, spec.dt_s, d) ** 2)]
    for _ in range(1, n_frames):
        marginal.append(a @ marginal[-1] @ a.T + process)
    for t in range(n_frames):
        for s in range(t + 1):
            block = np.linalg.matrix_power(a, t - s) @ marginal[s]
            cov[t * size : (t + 1) * size, s * size : (s + 1) * size] = block
            cov[s * size : (s + 1) * size, t * size : (t + 1) * size] = block.T
    seen = problem.mask
    cells, rows = [], []
    for t in range(n_frames):
        for m in np.flatnonzero(seen[t]):
            for k in range(2):
                row = np.zeros(n_frames * size)
                row[t * size : t * size + d] = spec.observe.matrix[m, k]
                rows.append(row)
                cells.append((t, m, k))
    sigma, rho = np.exp(hyper[d]), np.tanh(hyper[d + 1])
    run_start = {}
    for t in range(n_frames):
        for m in range(seen.shape[1]):
            if seen[t, m]:
                run_start[t, m] = run_start.get((t - 1, m), t) if t and seen[t - 1, m] else t
    noise = np.zeros((len(cells), len(cells)))
    for i, (t, m, k) in enumerate(cells):
        for j, (s, n, c) in enumerate(cells):
            if (m, k) == (n, c) and run_start[t, m] == run_start[s, n]:
                noise[i, j] = sigma**2 * rho ** abs(t - s)
    y = problem.markers[seen].ravel()
    return cov, np.array(rows), y, noise


def assert_exact(fit, size, cov, h, y, noise):
    """``fit`` (a Laplace fit of a linear-Gaussian model) is the exact posterior of
    the stacked states (prior ``cov``, observations ``y = h x + e``, ``e ~ N(0,
    noise)``): its mode, every frame's marginal covariance and its evidence."""
    gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + noise)
    # Joseph's form: symmetric, and free of the cancellation the vague first state
    # brings to cov - gain h cov
    keep = np.eye(len(cov)) - gain @ h
    posterior_cov = keep @ cov @ keep.T + gain @ noise @ gain.T
    np.testing.assert_allclose(fit.state.ravel(), gain @ y, rtol=1e-7, atol=1e-9)
    n_frames = len(cov) // size
    blocks = np.stack(
        [posterior_cov[t * size : (t + 1) * size, t * size : (t + 1) * size]
         for t in range(n_frames)]
    )  # fmt: skip
    np.testing.assert_allclose(fit.covariance, blocks, rtol=1e-6, atol=1e-12)
    # the exact marginal likelihood, by Cholesky: scipy's eigendecomposition differs
    # from it by 1e-9 (relative) at order 2, whose vague first state leaves the
    # covariance a condition number of 5e8
    factor = linalg.cho_factor(h @ cov @ h.T + noise)
    exact = -0.5 * (
        y @ linalg.cho_solve(factor, y)
        + 2 * np.sum(np.log(np.diag(factor[0])))
        + len(y) * np.log(2 * np.pi)
    )
    assert fit.log_evidence == pytest.approx(exact, rel=1e-9)


def test_an_ar1_linear_model_s_laplace_fit_is_its_exact_posterior_and_evidence(x64):
    # order 2 only: the residual model is the same at either order, and order 1's
    # prior is checked against the Kalman/RTS smoother in test_trajectory
    problem, hyper = ar1_problem(2)
    cov, h, y, noise = dense_model(problem, hyper)
    start = np.zeros((problem.n_frames, problem.spec.state_size))
    state, _, converged = posterior_mode(problem, start, hyper)
    assert converged
    fit = laplace_at(problem, state, hyper)
    assert_exact(fit, problem.spec.state_size, cov, h, y, noise)
    assert fit.rho == pytest.approx(RHO)


def test_ar1_residuals_with_zero_correlation_are_the_independent_model(x64):
    problem, hyper = ar1_problem(2)
    hyper[-1] = 0.0  # atanh(0)
    independent = Problem(Spec(problem.spec.observe, 0.01, 2, 2, "independent"), problem.markers)
    start = np.zeros((problem.n_frames, problem.spec.state_size))
    ar1 = laplace_at(problem, posterior_mode(problem, start, hyper)[0], hyper)
    plain = laplace_at(independent, posterior_mode(independent, start, hyper[:-1])[0], hyper[:-1])
    np.testing.assert_allclose(ar1.state, plain.state, rtol=1e-10, atol=1e-12)
    assert ar1.log_evidence == pytest.approx(plain.log_evidence, rel=1e-12)


# ---------------------------------------------------------------------------
# A noise sd varying over time

KNOT_FRAMES = 4


def varying_problem(order=1, n_frames=15, seed=0):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(3, 2, 2))
    t = np.arange(n_frames) * 0.01
    q = np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)
    spec = Spec(LinearObserve(matrix), 0.01, order, 2, "independent", KNOT_FRAMES)
    knots = np.log([0.02, 0.08, 0.03, 0.05, 0.01])  # 5 knots: frames 0, 4, ..., 16
    assert spec.n_noise(n_frames) == len(knots)
    sigma_t = np.exp(noise_basis(n_frames, len(knots), KNOT_FRAMES) @ knots)
    markers = np.einsum("mkd,td->tmk", matrix, q)
    markers = markers + sigma_t[:, None, None] * rng.normal(size=markers.shape)
    markers[4, 1] = np.nan
    markers[7:10] = np.nan
    density = np.array([3.0, 0.5]) / 0.01 ** (2 * (order - 1))
    return Problem(spec, markers), np.concatenate([np.log(density), knots]), sigma_t


def test_the_noise_basis_interpolates_its_knots_and_a_longer_one_extends_a_shorter():
    basis = noise_basis(17, 5, 4)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0)  # equal knots: a constant sd
    np.testing.assert_allclose(basis[::4], np.eye(5))
    np.testing.assert_array_equal(noise_basis(9, 5, 4), basis[:9])
    spec = Spec(None, 0.01, 1, 2, "independent", 4)
    assert [spec.n_noise(n) for n in (2, 5, 6, 17, 18)] == [2, 2, 3, 5, 6]
    with pytest.raises(ValueError, match="independent residuals only"):
        Spec(None, 0.01, 1, 2, "ar1", 4)
    with pytest.raises(ValueError, match="at least 2"):
        Spec(None, 0.01, 1, 2, "independent", 1)


def test_a_linear_model_with_a_varying_sd_is_fitted_to_its_exact_posterior(x64):
    problem, hyper, sigma_t = varying_problem()
    spec = problem.spec
    cov, h, y, _ = dense_model(problem, np.append(hyper[:2], [0.0, 0.0]))  # its noise unused
    seen_frames = np.nonzero(problem.mask)[0]  # each seen marker's frame, in y's order
    noise = np.diag(np.repeat(sigma_t[seen_frames] ** 2, 2))
    start = np.zeros((problem.n_frames, spec.state_size))
    state, _, converged = posterior_mode(problem, start, hyper)
    assert converged
    fit = laplace_at(problem, state, hyper)
    np.testing.assert_allclose(fit.sigma_t, sigma_t, rtol=1e-12)
    assert_exact(fit, spec.state_size, cov, h, y, noise)


def test_equal_knots_are_the_constant_sd_model(x64):
    problem, hyper, _ = varying_problem()
    equal = np.append(hyper[:2], np.full(5, np.log(0.04)))
    constant = Problem(Spec(problem.spec.observe, 0.01, 1, 2), problem.markers)
    start = np.zeros((problem.n_frames, problem.spec.state_size))
    varying = laplace_at(problem, posterior_mode(problem, start, equal)[0], equal)
    plain_hyper = np.append(hyper[:2], np.log(0.04))
    plain = laplace_at(constant, posterior_mode(constant, start, plain_hyper)[0], plain_hyper)
    np.testing.assert_allclose(varying.state, plain.state, rtol=1e-10, atol=1e-12)
    assert varying.log_evidence == pytest.approx(plain.log_evidence, rel=1e-12)
    assert varying.conditional_log_evidence == pytest.approx(
        plain.conditional_log_evidence, rel=1e-10
    )


def swinging_noise(sd_of_t, seed):
    """A 2-link chain swinging for 200 frames at 100 Hz, its noise sd ``sd_of_t(t)``."""
    model = paper_chain(2)
    t = np.arange(200) / 100.0
    q = np.stack(
        [0.01 * np.sin(2 * np.pi * t), 0.02 * np.cos(2 * np.pi * t),
         1.2 + 0.4 * np.sin(2 * np.pi * t), -0.8 + 0.5 * np.sin(2 * np.pi * t + 1)],
        axis=1,
    )  # fmt: skip
    sd = sd_of_t(t)
    rng = np.random.default_rng(seed)
    markers = chain_markers(q, model) + sd[:, None, None] * rng.normal(size=(200, 8, 2))
    return ChainObservation(model, markers), q, sd


@pytest.mark.slow
def test_a_swinging_noise_sd_is_followed_and_preferred_by_the_evidence():
    obs, q, sd = swinging_noise(lambda t: 1e-3 * (2.2 + 1.8 * np.sin(np.pi * t)), seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_trajectory(obs, 100.0, noise="evidence")
    assert fit.noise == "varying"
    scores = fit.score_by_model
    assert scores["order 1, independent, varying sd"] > scores["order 1, independent"] + 20
    # 16 coordinates a frame, a knot every 25 frames: each knot's sd is known to
    # about 1 / sqrt(2 * 16 * 25) = 3.5%; linear interpolation of the sine's log adds
    # a little between knots
    ratio = fit.sigma_t / sd
    assert np.all(np.abs(np.log(ratio[10:-10])) < 0.2), ratio.round(2)
    # the intervals follow: where the noise is 10x larger, the angles' sd is about
    # 10^(3/4) = 5.6x (a cubic-spline smoother's sd grows as sigma^(3/4): its
    # bandwidth widens as sigma^(1/2)); a constant sd would leave them alike
    noisy, quiet = np.argmax(sd), np.argmin(sd)
    assert 4 < fit.q_sd[noisy, 2] / fit.q_sd[quiet, 2] < 8
    assert np.mean(np.abs(fit.q - q)[:, 2:] < 1.96 * fit.q_sd[:, 2:]) > 0.85
    # the exact draws weigh every frame by its own sd: the independence chain on
    # the Laplace proposal fits (a per-frame sd it ignored would not)
    from bayesik.trajectory.sample import sample_trajectory

    posterior = sample_trajectory(fit, seed=0, n_draws=300, sampler="imh")
    assert posterior.pareto_k < 0.5 and posterior.ok
    draws_sd = posterior.q.std(axis=(0, 1))
    np.testing.assert_allclose(draws_sd[10:-10, 2:], fit.q_sd[10:-10, 2:], rtol=0.25)


@pytest.mark.slow
def test_a_constant_noise_sd_is_kept_by_the_evidence():
    obs, _, _ = swinging_noise(lambda t: np.full_like(t, 2e-3), seed=5)
    fit = fit_trajectory(obs, 100.0, noise="evidence")
    assert fit.noise == "constant"
    assert fit.sigma_m == pytest.approx(2e-3, rel=0.05)
    # both were fitted and scored
    assert set(fit.score_by_model) == {
        "order 1, independent",
        "order 1, independent, varying sd",
    }


def test_a_varying_sd_goes_with_independent_residuals_only():
    obs, _, _ = swinging_noise(lambda t: np.full_like(t, 2e-3), seed=5)
    with pytest.raises(ValueError, match="independent residuals only"):
        fit_trajectory(obs, 100.0, residual="ar1", noise="varying")
    with pytest.raises(ValueError, match="noise must be one of"):
        fit_trajectory(obs, 100.0, noise="heteroscedastic")


# ---------------------------------------------------------------------------
# Clusters that move on their segments (soft-tissue artefact)


def test_cluster_offsets_of_zero_are_the_chain_s_markers(x64):
    from bayesik.trajectory.fit import ChainObserve, ClusterObserve, cluster_names

    model = paper_chain(2)
    q = np.array([0.01, 0.02, 1.2, -0.8])
    observe = ClusterObserve(model)
    assert observe.n_coords == 8 and cluster_names(model)[:3] == (
        "offset1_x",
        "offset1_y",
        "offset2_x",
    )
    np.testing.assert_array_equal(
        np.asarray(observe(np.append(q, np.zeros(4)))), np.asarray(ChainObserve(model)(q))
    )
    # an offset moves only its own segment's markers, in that segment's frame
    moved = np.asarray(observe(np.append(q, [0.0, 0.0, 0.01, 0.0])))
    shift = moved - np.asarray(ChainObserve(model)(q))
    segment = np.asarray(model.marker_segment)
    np.testing.assert_allclose(shift[segment == 0], 0.0, atol=1e-15)
    along = 0.01 * np.array([np.cos(q[2] + q[3]), np.sin(q[2] + q[3])])
    np.testing.assert_allclose(
        shift[segment == 1], np.broadcast_to(along, shift[segment == 1].shape)
    )


@pytest.mark.slow
def test_cluster_offsets_restore_the_angles_coverage_under_soft_tissue_artefact():
    """The distal cluster slides along its segment with the joint's angle (8 mm at
    most): independent noise puts the distal angle's intervals off the truth, a
    drifting cluster offset covers it."""
    model = paper_chain(2)
    rate_hz, n_frames = 100.0, 120
    t = np.arange(n_frames) / rate_hz
    q = np.stack(
        [0.01 * np.sin(2 * np.pi * t), 0.02 * np.cos(2 * np.pi * t),
         1.2 + 0.4 * np.sin(2 * np.pi * t), -0.8 + 0.5 * np.sin(2 * np.pi * t + 1)],
        axis=1,
    )  # fmt: skip
    offsets = np.zeros((n_frames, 2, 2))
    swing = (q[:, 3] - q[:, 3].mean()) / np.ptp(q[:, 3])  # -0.5 .. 0.5 with the joint
    offsets[:, 1] = 0.016 * swing[:, None] * np.array([0.8, 0.6])
    rng = np.random.default_rng(3)
    markers = chain_markers(q, model, offsets=offsets) + 5e-4 * rng.normal(size=(n_frames, 8, 2))
    obs = ChainObservation(model, markers)
    covered = {}
    for residual in ("independent", "cluster"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            fit = fit_trajectory(obs, rate_hz, residual=residual)
        error = np.abs(fit.q[:, 2:4] - q[:, 2:4])
        covered[residual] = np.mean(error < 1.96 * fit.q_sd[:, 2:4], axis=0)
    assert fit.residual == "cluster" and fit.q.shape == (n_frames, 8)
    assert covered["independent"].min() < 0.5, covered
    assert covered["cluster"].min() > 0.8, covered
