"""Trajectory residuals that are not independent: AR(1) series per marker coordinate.

Checked against dense linear algebra on a linear-Gaussian model (where the
Laplace fit is exact): the mode, the marginal covariances and the evidence.
"""

import numpy as np
import pytest
from scipy import linalg

from bayesik.trajectory.laplace import Problem, Spec, laplace_at, posterior_mode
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


def test_an_ar1_linear_model_s_laplace_fit_is_its_exact_posterior_and_evidence(x64):
    # order 2 only: the residual model is the same at either order, and order 1's
    # prior is checked against the Kalman/RTS smoother in test_trajectory
    problem, hyper = ar1_problem(2)
    cov, h, y, noise = dense_model(problem, hyper)
    start = np.zeros((problem.n_frames, problem.spec.state_size))
    state, _, converged = posterior_mode(problem, start, hyper)
    assert converged
    fit = laplace_at(problem, state, hyper)
    # the exact Gaussian posterior of the stacked states
    gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + noise)
    mean = gain @ y
    # Joseph's form: symmetric, and free of the cancellation the vague first state
    # brings to cov - gain h cov
    keep = np.eye(len(cov)) - gain @ h
    posterior_cov = keep @ cov @ keep.T + gain @ noise @ gain.T
    size = problem.spec.state_size
    np.testing.assert_allclose(fit.state.ravel(), mean, rtol=1e-7, atol=1e-9)
    blocks = np.stack(
        [posterior_cov[t * size : (t + 1) * size, t * size : (t + 1) * size] for t in range(15)]
    )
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
