"""Least-squares IK of a 3D kinematic tree, batched over frames.

Minimises ``sum_k w_k |observed_k - marker_k(q)|^2`` per frame, over the
markers present (a NaN row is missing), with marker weights ``w_k`` as
OpenSim's ``IKMarkerTask`` weights: damped Gauss-Newton (Levenberg-Marquardt)
on the analytic Jacobian of :mod:`bayesik.kinematics.tree`, every frame and
start in one jitted JAX batch (:func:`solve_batch`).

Starts, against the segment flips users of frame-by-frame IK report
(opensim-core #3360), which come from starting a frame at the last one's
solution; no start here uses another frame's, so a frame's estimate does not
depend on its neighbours or on the batch:

1. the **cluster start**: each segment's pose fitted alone from its own
   markers (Soderkvist & Wedin's SVD, :func:`bayesik.ls.rigid3d.svd_fit`, where
   three or more are present), each joint's coordinates read off the relative
   pose of a segment and its parent (a segment without three markers starts at
   its joint's zero): each segment starts at the global optimum of its own
   markers;
2. the **neutral start**: the root from its cluster, every other joint at zero.

By default (``starts="auto"``) every frame is fitted from the cluster start,
and a frame where some segment's cluster fixed nothing from the neutral start
too; the fit of lower RSS is kept. Where two starts converge to minima whose
RSS differ by more than :data:`MINIMA_RTOL`, :attr:`TreeLSResult.minima` says
so (``fit`` flags it). On frames whose clusters are complete the neutral start
found no better minimum in any of 300 wide poses (tested), and running it
there costs a third of the time.

``sigma_hat = sqrt(RSS / (3 n_present - n_q))`` (of unit weight) and the
Laplace covariance ``sigma_hat^2 (J^T W J)^-1``, NaN where ``J^T W J`` is
singular (a segment the markers present do not fix).

Joint-range bounds (``bounded=True``, from the segments' ``ranges``): frames
whose unbounded optimum leaves a range are refitted by SciPy's trust-region
reflective ``least_squares`` within the bounds, from the optimum clipped into
them; their covariance is that of the coordinates off their bounds (a
coordinate on a bound has no Gaussian spread).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from bayesik.kinematics import so3
from bayesik.kinematics.tree import TreeModel, canonical, tree_markers_and_jacobian
from bayesik.ls.laplace import laplace_covariance
from bayesik.ls.result import LSResult
from bayesik.ls.rigid3d import svd_fit

MINIMA_RTOL = 1e-6
"""Two starts whose converged RSS differ by more than this fraction found two
different minima."""

STARTS = ("cluster", "neutral")


@dataclass(frozen=True, eq=False)
class TreeLSResult(LSResult):
    """:class:`~bayesik.ls.result.LSResult` of a tree, with what the starts found.

    ``start`` (n_frames,): index into :data:`STARTS` of the start kept;
    ``minima`` (n_frames,): the starts converged to different minima;
    ``on_bound`` (n_frames, n_q): a coordinate rests on its range's bound
    (all False unless ``bounded``); ``n_present`` (n_frames,): markers present;
    ``jtj`` (n_frames, n_q, n_q): ``J^T W J`` at ``q`` (what the Laplace
    covariance inverts; singular where the markers leave coordinates undetermined).
    """

    start: np.ndarray = None
    minima: np.ndarray = None
    on_bound: np.ndarray = None
    n_present: np.ndarray = None
    jtj: np.ndarray = None


def _marker_weights(weights, model: TreeModel, n_frames: int) -> np.ndarray:
    if weights is None:
        return np.ones((n_frames, model.n_markers))
    w = np.asarray(weights, dtype=float)
    w = np.broadcast_to(w, (n_frames, model.n_markers)) if w.ndim <= 1 else w
    if w.shape != (n_frames, model.n_markers) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(
            f"marker weights: finite, non-negative, shape ({model.n_markers},) or "
            f"({n_frames}, {model.n_markers}); got {np.shape(weights)}"
        )
    return np.array(w)


def _joint_coordinates(model: TreeModel, rotations, origins, known) -> np.ndarray:
    """Each joint's coordinates from segment frames fitted alone, (n, n_q).

    ``known`` (n, S): the segment's frame was fitted; a joint whose segment or
    parent is not known starts at zero.
    """
    n = rotations.shape[0]
    q = np.zeros((n, model.n_params))
    d = 0
    for k, (s, parent) in enumerate(zip(model.segments, model.parent_index, strict=True)):
        offset_r, offset_p = np.array(s.offset_rotation), np.array(s.offset_m)
        if parent < 0:
            base_r = np.broadcast_to(offset_r, (n, 3, 3))
            base_p = np.broadcast_to(offset_p, (n, 3))
            ok = known[:, k]
        else:
            base_r = rotations[:, parent] @ offset_r
            base_p = origins[:, parent] + np.einsum("nij,j->ni", rotations[:, parent], offset_p)
            ok = known[:, k] & known[:, parent]
        rel_r = np.swapaxes(base_r, -1, -2) @ rotations[:, k]
        rel_p = np.einsum("nji,nj->ni", base_r, origins[:, k] - base_p)
        values = [rel_p[:, "XYZ".index(a)] for a in s.translations]
        if s.rotations:
            values += list(_joint_angles(rel_r, s.rotations).T)
        for v in values:
            q[:, d] = np.where(ok, v, 0.0)
            d += 1
    return q


def _joint_angles(relative: np.ndarray, rotations: str) -> np.ndarray:
    """The angles (n, k) of a joint of ``k`` rotation axes nearest a relative
    rotation: of the two angle triples of the sequence the axes start (completed
    by the axes missing), the one whose extra angles are nearer zero."""
    rest = "".join(a for a in "XYZ" if a not in rotations)
    sequence = (rotations + rest + rotations)[:3]
    relative = np.where(np.isfinite(relative), relative, np.eye(3))
    a, b, c = np.moveaxis(so3.euler_from_matrix(relative, sequence), -1, 0)
    middle = np.pi - b if sequence[0] != sequence[2] else -b
    other = np.stack([a + np.pi, middle, c + np.pi], axis=-1)
    other = (other + np.pi) % (2 * np.pi) - np.pi
    first = np.stack([a, b, c], axis=-1)
    k = len(rotations)
    if k == 3:
        return first
    dropped = lambda t: np.sum(np.abs(t[..., k:]), axis=-1)  # noqa: E731
    keep = dropped(first) <= dropped(other)
    return np.where(keep[:, None], first, other)[:, :k]


def _cluster_frames(model: TreeModel, markers: np.ndarray):
    """Every segment's frame fitted from its own markers: rotations (n, S, 3, 3),
    origins (n, S, 3), and whether three non-collinear markers fixed it (n, S).

    One SVD call for every segment of every frame: clusters are padded to the
    largest with missing markers."""
    n, n_seg = markers.shape[0], len(model.segments)
    members = [np.flatnonzero(model.marker_segment == k) for k in range(n_seg)]
    fitted = [k for k in range(n_seg) if members[k].size >= 3]
    rotations = np.broadcast_to(np.eye(3), (n, n_seg, 3, 3)).copy()
    origins = np.zeros((n, n_seg, 3))
    known = np.zeros((n, n_seg), dtype=bool)
    if not fitted:
        return rotations, origins, known
    width = max(members[k].size for k in fitted)
    local = np.zeros((len(fitted), width, 3))
    seen = np.full((n, len(fitted), width, 3), np.nan)
    for j, k in enumerate(fitted):
        local[j, : members[k].size] = model.local_m[members[k]]
        seen[:, j, : members[k].size] = markers[:, members[k]]
    local = np.broadcast_to(local, seen.shape).reshape(-1, width, 3)
    fit = svd_fit(local, seen.reshape(-1, width, 3))
    rotation = fit.rotation.reshape(n, len(fitted), 3, 3)
    ok = np.all(np.isfinite(rotation), axis=(-1, -2))
    rotations[:, fitted] = np.where(ok[..., None, None], rotation, np.eye(3))
    origins[:, fitted] = np.where(ok[..., None], fit.translation.reshape(n, len(fitted), 3), 0.0)
    known[:, fitted] = ok
    return rotations, origins, known


def tree_starts(model: TreeModel, markers: np.ndarray):
    """The starts of :data:`STARTS` for every frame, (n_starts, n, n_q), and whether
    every segment's own cluster fixed its start (n,)."""
    rotations, origins, known = _cluster_frames(model, markers)
    cluster = _joint_coordinates(model, rotations, origins, known)
    neutral = np.zeros_like(cluster)
    root = model.dof_segment == 0
    neutral[:, root] = cluster[:, root]
    return np.stack([cluster, neutral]), known.all(axis=-1)


def _residual_function(model: TreeModel, observed: np.ndarray, root_w: np.ndarray):
    """``f(q, index) -> (residual, jacobian, None)`` in NumPy for the frames
    ``index``: weighted residuals, zero rows where a marker is missing (the
    bounded refit's)."""

    def residual_and_jacobian(q, index):
        predicted, jacobian = tree_markers_and_jacobian(q, model)
        w = root_w[index][..., None]
        residual = (observed[index] - predicted) * w
        jacobian = jacobian * w[..., None]
        b = q.shape[0]
        return residual.reshape(b, -1), jacobian.reshape(b, -1, model.n_params), None

    return residual_and_jacobian


def fit_tree_ls(
    model: TreeModel,
    markers,
    weights=None,
    *,
    bounded: bool = False,
    max_iter: int = 100,
    starts="auto",
) -> TreeLSResult:
    """LS IK of every frame of ``markers`` (n_frames, n_markers, 3) (m; NaN missing).

    ``weights`` (n_markers,) or (n_frames, n_markers): marker weights (default
    1). ``starts``: ``"auto"`` (the default: see the module doc) or a subset of
    :data:`STARTS`, each run on every frame.

    Examples
    --------
    >>> from bayesik.kinematics.tree import Segment, TreeModel, tree_markers
    >>> cluster = (("a", (0.1, 0, 0)), ("b", (0, 0.1, 0)), ("c", (0, 0, 0.1)))
    >>> shank = (("d", (0.05, -0.2, 0)), ("e", (0, -0.3, 0.05)), ("f", (0, -0.1, 0.04)))
    >>> tree = TreeModel((Segment("thigh", None, "free", markers=cluster),
    ...                   Segment("shank", "thigh", "hinge", "Z", offset_m=(0, -0.4, 0),
    ...                           markers=shank)))
    >>> q = np.array([[0.1, 0.9, 0.0, 0.2, 0.1, -0.1, -0.8]])
    >>> fit = fit_tree_ls(tree, tree_markers(q, tree))
    >>> bool(np.allclose(fit.q, q)), fit.param_names[-1]
    (True, 'shank_rz')
    """
    began = time.perf_counter()
    observed = np.asarray(markers, dtype=float)
    if observed.ndim == 2:
        observed = observed[None]
    if observed.shape[1:] != (model.n_markers, 3):
        raise ValueError(
            f"markers: shape (n_frames, {model.n_markers}, 3) in the model's marker order "
            f"{model.marker_names}, got {observed.shape}"
        )
    if starts != "auto" and (not starts or any(s not in STARTS for s in starts)):
        raise ValueError(f"starts: 'auto' or a non-empty subset of {STARTS}, got {starts}")
    n = observed.shape[0]
    w = _marker_weights(weights, model, n)
    present = np.all(np.isfinite(observed), axis=-1)
    w = np.where(present, w, 0.0)
    clean = np.where(present[..., None], observed, 0.0)
    f = _residual_function(model, clean, np.sqrt(w))
    every, complete = tree_starts(model, np.where(present[..., None], observed, np.nan))
    if starts == "auto":  # the neutral start where some segment's cluster fixed nothing
        runs = [(0, np.arange(n)), (1, np.flatnonzero(~complete))]
    else:
        runs = [(STARTS.index(s), np.arange(n)) for s in starts]
    frames = np.concatenate([rows for _, rows in runs])
    q0 = np.concatenate([every[k][rows] for k, rows in runs])
    # every start of every frame is one problem of one batch
    q_all, rss_all, jtj_all, conv_all, it_all = solve_batch(
        model, q0, clean[frames], np.sqrt(w[frames]), max_iter
    )
    rss_all = np.where(np.isfinite(rss_all), rss_all, np.inf)
    # per frame: the run of lowest RSS (the first on ties), and the spread of its runs' RSS
    order = np.lexsort((np.arange(len(frames)), rss_all, frames))
    first = np.r_[True, frames[order][1:] != frames[order][:-1]]
    take = order[first]  # frames in order 0..n-1
    low = rss_all[take]
    high = np.zeros(n)
    np.maximum.at(high, frames, rss_all)
    minima = high - low > MINIMA_RTOL * np.maximum(low, 1e-300)
    n_iter = np.bincount(frames, weights=it_all, minlength=n).astype(int)
    start = np.concatenate([np.full(rows.size, k) for k, rows in runs])[take]
    # the angles on the branch reported (the same markers), J^T W J there
    q = canonical(q_all[take], model)
    _, rss, jtj, _, _ = solve_batch(model, q, clean, np.sqrt(w), max_iter=0)
    converged = conv_all[take]
    on_bound = np.zeros((n, model.n_params), dtype=bool)
    if bounded:
        q, rss, jtj, on_bound = _within_ranges(model, f, q, rss, jtj)
    n_present = present.sum(axis=-1)
    dof = 3 * n_present - model.n_params
    sigma_hat, cov = laplace_covariance(_free(jtj, on_bound), rss, dof)
    cov = np.where(on_bound[:, :, None] | on_bound[:, None, :], 0.0, cov)
    return TreeLSResult(
        method="ls",
        q=q,
        param_names=model.param_names,
        rss=rss,
        sigma_hat_m=sigma_hat,
        cov=cov,
        converged=converged,
        n_iter=n_iter,
        duration_s=time.perf_counter() - began,
        start=start,
        minima=minima,
        on_bound=on_bound,
        n_present=n_present,
        jtj=jtj,
    )


def _free(jtj: np.ndarray, on_bound: np.ndarray) -> np.ndarray:
    """``J^T J`` with the bound coordinates' rows and columns replaced by identity."""
    if not on_bound.any():
        return jtj
    keep = ~on_bound
    out = jtj * keep[:, :, None] * keep[:, None, :]
    return out + np.eye(jtj.shape[-1]) * on_bound[:, :, None]


def _within_ranges(model: TreeModel, f, q, rss, jtj):
    """Refit the frames whose optimum leaves a range, within the ranges (see module doc)."""
    from scipy.optimize import least_squares

    ranges = model.ranges()
    low, high = ranges[:, 0], ranges[:, 1]
    outside = np.flatnonzero(np.any((q < low) | (q > high), axis=-1))
    on_bound = np.zeros(q.shape, dtype=bool)
    q, rss, jtj = q.copy(), rss.copy(), jtj.copy()
    inner = np.where(np.isfinite(high - low), 1e-9 * (high - low), 0.0)
    for i in outside:
        index = np.array([i])

        def residual(x, index=index):
            return f(x[None], index)[0][0]

        def jacobian(x, index=index):
            return f(x[None], index)[1][0]

        x0 = np.clip(q[i], low + inner, high - inner)
        solution = least_squares(
            residual, x0, jac=jacobian, bounds=(low, high), method="trf", xtol=1e-15, ftol=1e-15
        )
        q[i] = solution.x
        r, j, _ = f(solution.x[None], index)
        rss[i] = float(r[0] @ r[0])
        jtj[i] = j[0].T @ j[0]
        span = np.where(np.isfinite(high - low), high - low, 1.0)
        on_bound[i] = (np.abs(solution.x - low) < 1e-7 * span) | (
            np.abs(solution.x - high) < 1e-7 * span
        )
    return q, rss, jtj, on_bound


STEP_TOLERANCE = 1e-12
"""A frame has converged when a step is below this times ``1 + |q|`` in every
coordinate (or promises an RSS decrease below :data:`RSS_DECREASE` of it), as in
:func:`bayesik.ls.levenberg_marquardt.levenberg_marquardt`."""

RSS_DECREASE = 1e-12
"""... or when the step it takes promises to lower the RSS by less than this
fraction of it. Measured on 1000 limb frames: 4.8 steps a start against 5.45 at
1e-14, the estimates within 1.8e-8 rad of those at 1e-14 (RSS 1.6e-13 higher,
relative), a millionth of their sd at 0.2-2 mm of noise."""

BATCH_SIZES = (512,)
"""A compiled call takes a batch of one of these sizes (a larger batch is cut
into calls of the largest, the last padded): the solver is compiled once per
model (about 10 s, then kept in the persistent compilation cache,
:func:`bayesik.jax_cache.configure_compilation_cache`), not once per batch
size; a step of 512 problems costs about 3 ms."""


def _cholesky_solve(a, b):
    """``a^-1 b`` for symmetric positive definite ``a`` (..., p, p), ``b`` (..., p).

    The Cholesky factorisation unrolled over the (small, static) ``p`` and
    vectorised over the batch. Measured for p = 12 on 512 systems, per system:
    0.8 us, against 7.6 us for ``jnp.linalg.solve`` (one LAPACK call per
    system) and 3.8 us for the same factorisation as a ``fori_loop`` over
    columns; the unrolled one costs about 3.6 s more to compile. Tested against
    ``numpy.linalg.solve`` (``tests/test_tree.py``).
    """
    p = a.shape[-1]
    factor = [[None] * p for _ in range(p)]
    for j in range(p):
        diagonal = jnp.sqrt(a[..., j, j] - sum((factor[j][k] ** 2 for k in range(j)), 0.0))
        factor[j][j] = diagonal
        for i in range(j + 1, p):
            dot = sum((factor[i][k] * factor[j][k] for k in range(j)), 0.0)
            factor[i][j] = (a[..., i, j] - dot) / diagonal
    y = [None] * p
    for i in range(p):
        y[i] = (b[..., i] - sum((factor[i][k] * y[k] for k in range(i)), 0.0)) / factor[i][i]
    x = [None] * p
    for i in reversed(range(p)):
        x[i] = (y[i] - sum((factor[k][i] * x[k] for k in range(i + 1, p)), 0.0)) / factor[i][i]
    return jnp.stack(x, axis=-1)


ROUND_STEPS = 3
"""Steps each compiled call takes before the problems still running are gathered
into a smaller batch (few frames need many steps: most converge in 4-8)."""


@functools.lru_cache(maxsize=16)
def _programs(model: TreeModel):
    """The jitted pieces of :func:`solve_batch` for ``model``: the normal equations
    at the starts, and :data:`ROUND_STEPS` damped Gauss-Newton steps."""
    p = model.n_params

    def normal_equations(q, observed, root_w):
        predicted, jacobian = tree_markers_and_jacobian(q, model, xp=jnp)
        residual = ((observed - predicted) * root_w[..., None]).reshape(q.shape[0], -1)
        jacobian = (jacobian * root_w[..., None, None]).reshape(q.shape[0], -1, p)
        rss = jnp.sum(residual**2, axis=-1)
        jtj = jnp.einsum("bmi,bmj->bij", jacobian, jacobian)
        jtr = jnp.einsum("bmi,bm->bi", jacobian, residual)
        return rss, jtj, jtr

    def step(_, state):
        q, rss, jtj, jtr, damping, done, n_iter, observed, root_w = state
        scale = jnp.diagonal(jtj, axis1=-2, axis2=-1)
        scale = jnp.where(scale > 0, scale, 1.0)
        damped = jtj + (damping[:, None] * scale)[..., None] * jnp.eye(p)
        move = _cholesky_solve(damped, jtr)
        predicted = 2 * jnp.sum(move * jtr, axis=-1)
        trial = q + move
        rss_t, jtj_t, jtr_t = normal_equations(trial, observed, root_w)
        active = ~done
        accept = active & (rss_t <= rss) & (predicted >= 0)
        small = jnp.all(jnp.abs(move) <= STEP_TOLERANCE * (1 + jnp.abs(q)), axis=-1)
        small = (small | (predicted <= RSS_DECREASE * rss)) & (predicted >= 0)
        q = jnp.where(accept[:, None], trial, q)
        rss = jnp.where(accept, rss_t, rss)
        jtj = jnp.where(accept[:, None, None], jtj_t, jtj)
        jtr = jnp.where(accept[:, None], jtr_t, jtr)
        refused = active & ~accept
        damping = jnp.where(accept, jnp.maximum(damping / 10, 1e-12), damping)
        damping = jnp.where(refused, damping * 10, damping)
        stop = (active & small) | (refused & (damping > 1e8)) | ~jnp.isfinite(damping)
        return q, rss, jtj, jtr, damping, done | stop, n_iter + active, observed, root_w

    def advance(*state):
        return jax.lax.fori_loop(0, ROUND_STEPS, step, state)[:7]

    return jax.jit(normal_equations), jax.jit(advance)


def _calls(rows: np.ndarray):
    """``rows`` cut into the index arrays of compiled calls, each padded (with
    copies of its first row) to a size of :data:`BATCH_SIZES`."""
    largest = BATCH_SIZES[-1]
    for begin in range(0, rows.size, largest):
        part = rows[begin : begin + largest]
        size = next(s for s in BATCH_SIZES if s >= part.size)
        yield part, np.concatenate([part, np.repeat(part[:1], size - part.size)])


def solve_batch(model: TreeModel, q0, observed, root_w, max_iter: int = 100):
    """Levenberg-Marquardt for every row of a batch at once, in JAX.

    ``q0`` (b, n_q) starts, ``observed`` (b, M, 3) markers with missing ones
    zero, ``root_w`` (b, M) the square roots of the weights (0 where missing).
    The damped Gauss-Newton of
    :func:`bayesik.ls.levenberg_marquardt.levenberg_marquardt` (its damping
    schedule and stopping rules): the problems still running take
    :data:`ROUND_STEPS` steps per compiled call, then those that converged
    leave the batch. A problem's steps are its own (the batch only stacks
    them), so its result does not depend on the batch it is in (tested).
    Returns NumPy ``q``, ``rss``, ``jtj``, ``converged``, ``n_iter``.
    """
    q0 = np.asarray(q0, dtype=float)
    observed, root_w = np.asarray(observed, dtype=float), np.asarray(root_w, dtype=float)
    from bayesik.jax_cache import configure_compilation_cache

    b, p = q0.shape
    configure_compilation_cache()
    normal_equations, advance = _programs(model)
    state = [q0.copy(), np.zeros(b), np.zeros((b, p, p)), np.zeros((b, p))]
    state += [np.full(b, 1e-6), np.zeros(b, dtype=bool), np.zeros(b, dtype=np.int32)]
    with jax.enable_x64(True):
        for part, index in _calls(np.arange(b)):
            first = normal_equations(q0[index], observed[index], root_w[index])
            for held, new in zip(state[1:4], first, strict=True):
                held[part] = np.asarray(new)[: part.size]
        while True:
            rows = np.flatnonzero(~state[5] & (state[6] < max_iter))
            if rows.size == 0:
                break
            for part, index in _calls(rows):
                out = advance(*(a[index] for a in state + [observed, root_w]))
                for held, new in zip(state, out, strict=True):
                    held[part] = np.asarray(new)[: part.size]
    q, rss, jtj, _, _, done, n_iter = state
    return q, rss, jtj, done, n_iter
