"""Exact tier: forward kinematics on hand-worked poses, Jacobian vs finite differences."""

import numpy as np
import pytest

from bayesik.kinematics import (
    chain_jacobian,
    chain_markers,
    joint_positions,
    rotate_about,
    rotation_matrix,
    wrap_angle,
)
from bayesik.models import ChainModel, paper_chain


def test_one_link_at_zero_is_the_plate_shifted_by_r():
    model = paper_chain(1)
    markers = chain_markers(np.array([0.1, -0.2, 0.0]), model)
    expected = np.array([[0.265, -0.02], [0.365, -0.02], [0.365, 0.02], [0.265, 0.02]])
    np.testing.assert_allclose(markers, expected + [0.1, -0.2], atol=1e-15)


def test_two_link_right_angles_by_hand():
    # Segment 1 straight up (phi1 = 90 deg), segment 2 turned back to +x
    # (phi2 = -90 deg): the elbow is at (0, 0.45) and segment 2 points along x.
    model = ChainModel(
        lengths_m=(0.45, 0.35),
        plates_m=(np.array([[0.1, 0.0], [0.2, 0.01]]), np.array([[0.3, -0.02], [0.0, 0.0]])),
    )
    q = np.array([1.0, 2.0, np.pi / 2, -np.pi / 2])
    joints = joint_positions(q, model)
    np.testing.assert_allclose(joints, [[1.0, 2.0], [1.0, 2.45], [1.35, 2.45]], atol=1e-15)
    markers = chain_markers(q, model)
    expected = [[1.0, 2.1], [0.99, 2.2], [1.3, 2.43], [1.0, 2.45]]
    np.testing.assert_allclose(markers, expected, atol=1e-15)


def test_batch_dimensions_are_kept():
    model = paper_chain(3)
    q = np.zeros((4, 6, 5))
    assert chain_markers(q, model).shape == (4, 6, 12, 2)


@pytest.mark.parametrize("n_links", [1, 2, 3])
def test_jacobian_matches_central_differences(n_links):
    model = paper_chain(n_links)
    rng = np.random.default_rng(n_links)
    q = np.concatenate(
        [rng.uniform(-0.1, 0.1, (20, 2)), rng.uniform(-np.pi, np.pi, (20, n_links))], axis=-1
    )
    markers, jacobian = chain_jacobian(q, model)
    np.testing.assert_array_equal(markers, chain_markers(q, model))
    step = 1e-6
    for j in range(model.n_params):
        dq = np.zeros(model.n_params)
        dq[j] = step
        numeric = (chain_markers(q + dq, model) - chain_markers(q - dq, model)) / (2 * step)
        np.testing.assert_allclose(jacobian[..., j], numeric, atol=1e-9)


def test_rotate_about_a_point_away_from_the_origin():
    points = np.array([[3.0, 1.0], [2.0, 2.0]])
    rotated = rotate_about(points, np.array([2.0, 1.0]), np.pi / 2)
    np.testing.assert_allclose(rotated, [[2.0, 2.0], [1.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(
        rotation_matrix(np.pi / 6) @ rotation_matrix(-np.pi / 6), np.eye(2), atol=1e-15
    )


def test_wrap_angle_range():
    wrapped = wrap_angle(np.array([-np.pi, np.pi, 3 * np.pi, 0.5, -7.0]))
    np.testing.assert_allclose(wrapped, [-np.pi, -np.pi, -np.pi, 0.5, -7.0 + 2 * np.pi])
