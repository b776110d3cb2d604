"""Per-plate sufficient statistics give the same RSS as the plain sum, periodically."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesik.bayes import likelihood
from bayesik.models import RotationModel, paper_chain
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.simulate import simulate

pytestmark = pytest.mark.usefixtures("x64")  # these tests call JAX directly


def chain_rss_batch(q, obs):
    stats = likelihood.chain_plate_stats(obs)
    lengths = jnp.asarray(obs.model.lengths_m)
    return np.asarray(jax.vmap(lambda x, s: likelihood.chain_rss(x, s, lengths))(q, stats))


@pytest.mark.parametrize("n_links", [1, 2, 3])
def test_chain_rss_matches_the_direct_sum(n_links, direct_rss):
    truth, obs = simulate(paper_chain(n_links), "paper-2019", 30, seed=n_links)
    q = truth.q + np.random.default_rng(0).normal(0, 0.02, truth.q.shape)
    direct = direct_rss["chain"](q, obs)
    np.testing.assert_allclose(chain_rss_batch(q, obs), direct, rtol=1e-12)


def test_missing_markers_drop_out_of_the_statistics(direct_rss):
    truth, obs = simulate(paper_chain(2), "code-2021", 10, seed=0)
    markers = np.array(obs.markers_m)
    markers[:, [1, 6]] = np.nan
    holed = ChainObservation(obs.model, markers)
    q = truth.q + 0.01
    np.testing.assert_allclose(chain_rss_batch(q, holed), direct_rss["chain"](q, holed), rtol=1e-12)
    assert np.all(likelihood.chain_plate_stats(holed).n_coords == 12)


def test_chain_rss_is_periodic_in_every_angle():
    truth, obs = simulate(paper_chain(3), "code-2021", 5, seed=1)
    base = chain_rss_batch(truth.q, obs)
    for j in range(2, 5):
        shifted = truth.q.copy()
        shifted[:, j] += 2 * np.pi
        np.testing.assert_allclose(chain_rss_batch(shifted, obs), base, rtol=1e-9)


def test_rotation_rss_matches_the_direct_sum(direct_rss):
    truth, obs = simulate(RotationModel(), "code-2021", 30, seed=2)
    q = truth.q + np.random.default_rng(1).normal(0, 0.02, truth.q.shape)
    stats = likelihood.rotation_plate_stats(obs)
    fast = np.asarray(jax.vmap(likelihood.rotation_rss)(q, stats))
    np.testing.assert_allclose(fast, direct_rss["rotation"](q, obs), rtol=1e-12)
    before = np.array(obs.markers_before_m)
    before[:, 0] = np.nan  # missing in one frame: the pair drops out
    holed = RotationObservation(obs.model, before, obs.markers_after_m)
    stats = likelihood.rotation_plate_stats(holed)
    fast = np.asarray(jax.vmap(likelihood.rotation_rss)(q, stats))
    np.testing.assert_allclose(fast, direct_rss["rotation"](q, holed), rtol=1e-12)


@pytest.mark.parametrize("n_links", [1, 3])
def test_the_marker_offset_is_the_present_markers_centroid_less_the_root(n_links):
    from bayesik.kinematics import chain_markers

    truth, obs = simulate(paper_chain(n_links), "code-2021", 6, seed=n_links)
    markers = np.array(obs.markers_m)
    markers[:, 1] = np.nan  # a missing marker drops out of the centroid
    holed = ChainObservation(obs.model, markers)
    stats = likelihood.chain_plate_stats(holed)
    lengths = jnp.asarray(obs.model.lengths_m)
    q = truth.q + 0.3
    ours = jax.vmap(lambda x, s: jnp.stack(likelihood.chain_marker_offset(x[2:], s, lengths)))(
        q, stats
    )
    placed = chain_markers(q, obs.model)  # (n, markers, 2)
    present = np.all(np.isfinite(markers), axis=-1)
    expected = np.array([placed[i][present[i]].mean(axis=0) - q[i, :2] for i in range(len(q))])
    np.testing.assert_allclose(np.asarray(ours), expected, rtol=0, atol=1e-12)


def test_the_centroid_coordinates_preserve_volume_and_the_mode():
    # theta -> curved_root(theta): the identity at the mode and to first order
    # there, triangular with a unit diagonal everywhere (no Jacobian term)
    from bayesik.bayes.program import centroid_line, curved_root

    truth, obs = simulate(paper_chain(3), "code-2021", 1, seed=4)
    stats = jax.tree.map(lambda x: x[0], likelihood.chain_plate_stats(obs))
    lengths = jnp.asarray(obs.model.lengths_m)
    mode = jnp.concatenate([jnp.asarray(truth.q[0]), jnp.array([-4.0])])

    line = centroid_line(mode[2:5], stats, lengths)

    def move(theta):
        return curved_root(theta, line, stats, lengths)

    np.testing.assert_allclose(np.asarray(move(mode)), np.asarray(mode), atol=1e-15)
    np.testing.assert_allclose(np.asarray(jax.jacfwd(move)(mode)), np.eye(6), atol=1e-12)
    far = mode + jnp.array([0.01, -0.02, 0.4, -0.3, 0.5, 0.2])
    jacobian = np.asarray(jax.jacfwd(move)(far))
    assert abs(np.linalg.det(jacobian) - 1) < 1e-12
    assert np.abs(jacobian[:2, 2:5]).max() > 1e-3  # it does move the root there
    # batched points, components first, move alike
    points = jnp.stack([mode, far], axis=1)
    np.testing.assert_allclose(
        np.asarray(move(points)), np.stack([move(mode), move(far)], axis=1), atol=1e-15
    )
