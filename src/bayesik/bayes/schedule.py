"""Running a compiled program over many poses: batches, padding and pipelining.

:func:`run_sampler` cuts the poses into batches of a few sizes (so few
programs are compiled), pads the last one, and dispatches each batch before
collecting the one before it: compiled calls run asynchronously, so the work
done on each batch's draws (e.g. the diagnostics) overlaps the sampling of the
next. A pose's draws do not depend on the batch it ran in (tested).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import numpy as np

from bayesik.bayes.program import ProgramSpec, build_program, compiled
from bayesik.bayes.standardise import Standardisation

PIPELINE_CHUNKS = 4
"""A call runs in about this many batches (at most ``chunk_size`` poses each), so
that the work on one overlaps the sampling of the next."""


class SamplerInputs(NamedTuple):
    """Every per-pose input of a program, poses first.

    ``stats``: the likelihood's per-plate statistics (:class:`~bayesik.plates.PlateStats`);
    ``prior_rows``: :class:`~bayesik.bayes.priors.PriorArrays`; ``standard``:
    :class:`~bayesik.bayes.standardise.Standardisation`; ``n_coords`` (n,):
    observed coordinates; ``keys`` (n, 2): each pose's random key.
    """

    stats: object
    prior_rows: object
    standard: Standardisation
    n_coords: np.ndarray
    keys: object

    @property
    def n_poses(self) -> int:
        return len(self.n_coords)

    def subset(self, index) -> SamplerInputs:
        """The inputs of poses ``index`` (an index array)."""
        return jax.tree.map(lambda x: np.asarray(x)[index], self)

    def program_args(self, index: slice, folded: bool = False) -> tuple:
        """The program's arguments for poses ``index``, in its order; with ``folded``,
        the planes of the poses' bounds last (see :class:`~bayesik.bayes.program.ProgramSpec`)."""
        rows = self.subset(index)
        standard = rows.standard
        fold = standard.fold_plane() if folded else ()
        return (
            rows.keys,
            rows.stats,
            rows.prior_rows,
            standard.mu,
            standard.chol,
            rows.n_coords,
            standard.anchor,
            standard.coupling,
            standard.shift,
            standard.noise_shape,
            standard.centroid,
            *fold,
        )


def pad_rows(tree, size: int):
    """Every array of ``tree`` padded to ``size`` rows by repeating its last row."""

    def pad(x):
        x = np.asarray(x)
        if len(x) == size:
            return x
        return np.concatenate([x, np.repeat(x[-1:], size - len(x), axis=0)])

    return jax.tree.map(pad, tree)


def batch_size(n: int, smallest: int, largest: int) -> int:
    """The batch size for ``n`` poses: a power of two from ``smallest`` to ``largest``."""
    return min(largest, max(smallest, 1 << max(n - 1, 0).bit_length()))


def run_sampler(
    spec: ProgramSpec,
    inputs: SamplerInputs,
    chunk_size: int,
    progress: bool = False,
    fixed_batch: int | None = None,
    finish=None,
):
    """Every pose's draws from the program of ``spec``.

    Parameters
    ----------
    spec : ProgramSpec
    inputs : SamplerInputs
    chunk_size : int
        The largest batch (memory is proportional to it).
    progress : bool
        A progress bar over the batches.
    fixed_batch : int, optional
        Run every batch at exactly this size (padded), whatever the number of poses.
    finish : callable, optional
        ``finish(draws, index)`` turns a batch's draws (poses ``index``) into
        what is returned for them; it runs on this thread while the sampler
        runs the next batch.

    Returns
    -------
    draws : ndarray, shape (n, p + 1, n_chains, n_draws)
    stats : dict of str to ndarray
    duration_s : float
        Wall time, compile time excluded.
    compile_s : float
    """
    program = build_program(spec)
    n = inputs.n_poses
    target = -(-n // PIPELINE_CHUNKS) if finish is not None else n
    size = fixed_batch or batch_size(target, 8, chunk_size)
    draw_parts, stat_parts = [], []
    compile_s = 0.0
    batches = range(0, n, size)
    if progress:
        from tqdm.auto import tqdm

        batches = tqdm(batches, desc=f"B-IK {spec.sampler}", unit="batch", leave=False)

    def collect(pending) -> None:
        draws, chain_stats, index = pending
        count = index.stop - index.start
        theta = np.asarray(draws)[:count]  # waits for the batch
        draw_parts.append(theta if finish is None else finish(theta, index))
        stat_parts.append({k: np.asarray(v)[:count] for k, v in chain_stats.items()})

    pending = None
    start = time.perf_counter()
    for lo in batches:
        index = slice(lo, min(lo + size, n))
        args = pad_rows(inputs.program_args(index, spec.folded), size)
        executable, seconds = compiled(program, args)
        compile_s += seconds
        dispatched = (*executable(*args), index)  # returns at once; the work runs behind
        if pending is not None:
            collect(pending)
        pending = dispatched
    collect(pending)
    duration = time.perf_counter() - start - compile_s
    stats_all = {k: np.concatenate([part[k] for part in stat_parts]) for k in stat_parts[0]}
    return np.concatenate(draw_parts), stats_all, duration, compile_s
