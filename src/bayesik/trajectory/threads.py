"""How many threads a trajectory's independent pieces run on.

The independence chains (:mod:`.sample`) and the fits from each
hyperparameter start (:mod:`.fit`) do not depend on each other, and JAX
releases the GIL while it computes: on more than one core they run side by
side. Each thread computes exactly what it would alone (same programs, same
inputs), so the numbers do not depend on how many there are.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

import jax

from bayesik.bayes.diagnostics import THREADS_VARIABLE, usable_cores  # noqa: F401


def n_threads(n_tasks: int) -> int:
    """The cores this process may use, at most ``n_tasks`` and :data:`THREADS_VARIABLE`."""
    return usable_cores(n_tasks)


def map_x64(function: Callable, items: Iterable) -> list:
    """``[function(item) for item in items]``, on :func:`n_threads` threads, each in
    JAX's 64-bit mode (a thread-local setting: a new thread would compute in
    32 bits). A task's error is raised here."""
    items = list(items)

    def task(item):
        with jax.enable_x64(True):
            return function(item)

    workers = n_threads(len(items))
    if workers == 1:
        return [task(item) for item in items]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(task, items))
