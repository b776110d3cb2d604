"""Fixtures shared by the test modules."""

import jax
import pytest


@pytest.fixture
def x64():
    """JAX's 64-bit floats for a test calling JAX directly (``fit_posterior`` turns
    them on itself, for its own call only)."""
    with jax.enable_x64(True):
        yield
