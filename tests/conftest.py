"""Fixtures shared by the test modules."""

import ctypes
import gc
import sys

import jax
import pytest

from bayesik.jax_cache import configure_compilation_cache

try:  # glibc: fewer malloc arenas, so the many threads of XLA fragment the heap less
    _LIBC = ctypes.CDLL("libc.so.6")
    _LIBC.mallopt(-8, 2)  # M_ARENA_MAX
except (OSError, AttributeError):
    _LIBC = None

# The persistent compilation cache from the first test on, not from the first
# fit_posterior (tests calling JAX directly, tests/test_samplers.py, compiled
# without it), and for every program, not only those taking over 0.5 s to
# compile: the suite compiles ~2500 small programs (50 ms each), again in each
# module after release_memory (and again in the next run) without this; with
# it they are read back. The executables read back are those compiled (the
# same numbers); BAYESIK_JAX_CACHE=off still turns the cache off.
if configure_compilation_cache() is not None:
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def release_memory():
    """Forget every compiled program and give freed heap back to the system."""
    if "bayesik.bayes.program" in sys.modules:
        sys.modules["bayesik.bayes.program"].clear_compiled()
    jax.clear_caches()
    gc.collect()
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


@pytest.fixture(autouse=True, scope="module")
def _release_memory_after_each_module():
    """After each test module: forget its compiled programs and give freed heap back.

    One process runs the whole suite, and every module compiles programs of its
    own shapes (reloaded from the persistent cache if met again); without this
    the process keeps every module's programs and freed heap to the end.
    """
    yield
    release_memory()


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "jax_programs(name): the test compiles (or reuses) the JAX programs of the shapes "
        "`name`; before a test marked with another name they are released",
    )


_held_programs = None
"""The name of the last marked test's programs, until they are released."""


def _programs(item):
    marker = None if item is None else item.get_closest_marker("jax_programs")
    return None if marker is None else marker.args[0]


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item, nextitem):
    """Within a module too: one group of tests' compiled programs go before the next's.

    Compiled executables are what a module's memory grows by; tests/test_trajectory.py,
    whose tests compile programs of several shapes, held them all at once (2.4 GB)
    without this. Unmarked tests (compiling little) neither hold nor release them.
    """
    global _held_programs
    name = _programs(item)
    if name is not None:
        _held_programs = name
    following = _programs(nextitem)
    same_module = nextitem is not None and nextitem.path == item.path
    if not same_module:
        _held_programs = None  # released by the module's own fixture
    elif _held_programs is not None and following not in (None, _held_programs):
        release_memory()
        _held_programs = None


@pytest.fixture
def x64():
    """JAX's 64-bit floats for a test calling JAX directly (``fit_posterior`` turns
    them on itself, for its own call only)."""
    with jax.enable_x64(True):
        yield


def _direct_rss_chain(q, obs):
    """The plain sum of squared marker residuals of chain poses ``q`` (n_poses,)."""
    import numpy as np

    from bayesik.kinematics import chain_markers

    residual = obs.markers_m - chain_markers(q, obs.model)
    return np.nansum(residual**2, axis=(-2, -1))


def _direct_rss_rotation(q, obs):
    """The plain sum for rotations ``q = (rx, ry, dphi)``, pairs missing in a frame dropped."""
    import numpy as np

    from bayesik.kinematics import rotate_about

    predicted = rotate_about(obs.markers_before_m, q[:, :2], q[:, 2])
    return np.nansum((obs.markers_after_m - predicted) ** 2, axis=(-2, -1))


@pytest.fixture
def direct_rss():
    """The residual sums over markers, computed plainly: what the per-plate forms must equal."""
    return {"chain": _direct_rss_chain, "rotation": _direct_rss_rotation}
