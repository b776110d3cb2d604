"""Fixtures shared by the test modules."""

import jax
import pytest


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
