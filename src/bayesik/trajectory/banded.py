"""Gaussians whose precision is block tridiagonal: a trajectory's posterior.

A Markov prior over frames and one likelihood term per frame give the
trajectory's (Gauss–Newton) posterior precision ``Lambda`` blocks on the
diagonal (frame with itself) and next to it (frame with the next): everything
a Kalman/Rauch–Tung–Striebel smoother computes, in information form. Its block
Cholesky factor ``L`` (lower block bidiagonal: ``L[t]`` on the diagonal, ``B[t]``
under it) gives, each in one pass over the frames:

- the mode's step, ``Lambda^-1 b`` (:func:`solve`);
- exact draws, ``mean + L^-T z`` with ``z`` standard normal, and their log
  density (:func:`draw`, :func:`log_det`);
- every frame's marginal covariance, the diagonal blocks of ``Lambda^-1``
  (:func:`marginal_covariances`).

Arrays: ``diagonal`` (T, D, D), ``below`` (T, D, D) with ``below[t]`` the block
``Lambda[t, t - 1]`` (``below[0]`` unused). JAX, traced once per shape.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.linalg import solve_triangular


def cholesky(diagonal, below):
    """Block Cholesky factor of a block-tridiagonal positive definite matrix.

    Returns ``(L, B)``: ``L`` (T, D, D) lower-triangular diagonal blocks and ``B``
    (T, D, D) the blocks under them (``B[0]`` zero), ``Lambda = L_full L_full^T``.
    A matrix that is not positive definite gives NaN.
    """
    first = jnp.linalg.cholesky(diagonal[0])

    def step(previous, blocks):
        block, lower = blocks
        # B L_prev^T = lower  <=>  L_prev B^T = lower^T
        b = solve_triangular(previous, lower.T, lower=True).T
        factor = jnp.linalg.cholesky(block - b @ b.T)
        return factor, (factor, b)

    _, (factors, unders) = jax.lax.scan(step, first, (diagonal[1:], below[1:]))
    factors = jnp.concatenate([first[None], factors])
    unders = jnp.concatenate([jnp.zeros_like(first)[None], unders])
    return factors, unders


def _forward(factors, unders, rhs):
    """``L_full^-1 rhs`` for ``rhs`` of shape (T, D) or (T, D, n)."""
    first = solve_triangular(factors[0], rhs[0], lower=True)

    def step(previous, blocks):
        factor, under, b = blocks
        w = solve_triangular(factor, b - under @ previous, lower=True)
        return w, w

    _, rest = jax.lax.scan(step, first, (factors[1:], unders[1:], rhs[1:]))
    return jnp.concatenate([first[None], rest])


def backward(factors, unders, rhs):
    """``L_full^-T rhs`` for ``rhs`` of shape (T, D) or (T, D, n)."""
    last = solve_triangular(factors[-1].T, rhs[-1], lower=False)

    def step(following, blocks):
        factor, under_next, w = blocks
        x = solve_triangular(factor.T, w - under_next.T @ following, lower=False)
        return x, x

    _, rest = jax.lax.scan(step, last, (factors[:-1], unders[1:], rhs[:-1]), reverse=True)
    return jnp.concatenate([rest, last[None]])


def solve(factors, unders, rhs):
    """``Lambda^-1 rhs``, shape of ``rhs``."""
    return backward(factors, unders, _forward(factors, unders, rhs))


def log_det(factors):
    """``log det Lambda``."""
    return 2.0 * jnp.sum(jnp.log(jnp.diagonal(factors, axis1=-2, axis2=-1)))


def draw(factors, unders, mean, z):
    """Draws of ``N(mean, Lambda^-1)`` from standard normals ``z`` (T, D, n): (n, T, D)."""
    return mean[None] + jnp.moveaxis(backward(factors, unders, z), -1, 0)


def draw_operators(factors, unders):
    """``(M, N)``, (T, D, D) each, with ``x[t] = M[t] z[t] - N[t] x[t+1]`` the backward
    pass of :func:`backward` (``M[t] = L[t]^-T``, ``N[t] = L[t]^-T B[t+1]^T``,
    ``N[T-1] = 0``): matrix products in place of triangular solves, for many draws."""
    eye = jnp.eye(factors.shape[-1])
    inverse_t = jnp.swapaxes(
        jax.vmap(lambda f: solve_triangular(f, eye, lower=True))(factors), -1, -2
    )
    following = jnp.concatenate([jnp.swapaxes(unders[1:], -1, -2), jnp.zeros_like(unders[:1])])
    return inverse_t, inverse_t @ following


def draw_with(operators, mean, z):
    """As :func:`draw`, from :func:`draw_operators`: draws (n, T, D) from ``z`` (T, D, n)."""
    inverse_t, coupling = operators
    last = inverse_t[-1] @ z[-1]

    def step(following, blocks):
        m, n, w = blocks
        x = m @ w - n @ following
        return x, x

    _, rest = jax.lax.scan(step, last, (inverse_t[:-1], coupling[:-1], z[:-1]), reverse=True)
    return mean[None] + jnp.moveaxis(jnp.concatenate([rest, last[None]]), -1, 0)


def marginal_covariances(factors, unders):
    """The diagonal blocks of ``Lambda^-1``, (T, D, D).

    With ``x = L_full^-T w``: ``x[t] = L[t]^-T (w[t] - B[t+1]^T x[t+1])``, and
    ``w[t]`` is independent of ``x[t+1]``.
    """
    eye = jnp.eye(factors.shape[-1])
    inverse_last = solve_triangular(factors[-1], eye, lower=True)
    last = inverse_last.T @ inverse_last

    def step(following, blocks):
        factor, under_next = blocks
        inverse = solve_triangular(factor, eye, lower=True)
        inner = eye + under_next.T @ following @ under_next
        cov = inverse.T @ inner @ inverse
        return cov, cov

    _, rest = jax.lax.scan(step, last, (factors[:-1], unders[1:]), reverse=True)
    return jnp.concatenate([rest, last[None]])
