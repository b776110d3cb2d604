"""JAX's persistent compilation cache, turned on once by the code that compiles.

:func:`configure_compilation_cache` lives below every layer that compiles
programs (``ls/tree.py``, ``bayes/``, ``trajectory/``), so each can turn the
cache on without importing the others; ``bayesik.bayes.program`` re-exports it.
"""

from __future__ import annotations

import functools
import os
import pathlib

import jax

CACHE_VARIABLE = "BAYESIK_JAX_CACHE"
"""Names the folder of the persistent compilation cache, or ``off``."""


@functools.cache
def configure_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache in ``~/.cache/bayesik/jax``, once.

    ``BAYESIK_JAX_CACHE`` names another folder, or ``off`` (also ``0``,
    ``none``, empty); a cache JAX already has (``JAX_COMPILATION_CACHE_DIR``,
    or set by the caller) is left as it is. Returns the folder in use, if any.
    Called by :func:`bayesik.bayes.fit_posterior`, not at import: importing
    bayesik changes no JAX setting.
    """
    folder = os.environ.get(CACHE_VARIABLE, str(pathlib.Path.home() / ".cache/bayesik/jax"))
    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    if folder.lower() in ("", "0", "off", "none"):
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return folder
