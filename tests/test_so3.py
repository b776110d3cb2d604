"""SO(3) maps of bayesik.kinematics.so3 against scipy.spatial.transform.Rotation,
in NumPy and in JAX."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesik.kinematics import so3

CARDAN = ["".join(p) for p in itertools.permutations("XYZ")]
EULER = ["XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ"]
SEQUENCES = CARDAN + EULER + [s.lower() for s in CARDAN + EULER]


def random_rotations(n, seed=0):
    """Haar-uniform rotations, with the identity, tiny, half-turn and near-half-turn
    cases that break naive formulas appended."""
    rng = np.random.default_rng(seed)
    axes = rng.standard_normal((6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    special = np.concatenate(
        [
            np.zeros((1, 3)),
            1e-9 * axes[:1],
            1e-5 * axes[1:2],
            np.pi * axes[2:3],
            (np.pi - 1e-7) * axes[3:4],
            np.pi * np.eye(3),
        ]
    )
    vectors = np.concatenate([Rotation.random(n, random_state=rng).as_rotvec(), special])
    return vectors, Rotation.from_rotvec(vectors).as_matrix()


def same_rotation_vector(found, expected):
    """Equal, or both half-turns about opposite axes (the same rotation)."""
    flipped = np.isclose(np.linalg.norm(expected, axis=-1), np.pi, atol=1e-6)
    error = np.linalg.norm(found - expected, axis=-1)
    error_flipped = np.linalg.norm(found + expected, axis=-1)
    return np.where(flipped, np.minimum(error, error_flipped), error)


def test_exp_and_log_are_scipys_and_inverse_to_each_other():
    vectors, matrices = random_rotations(500)
    np.testing.assert_allclose(so3.exp(vectors), matrices, rtol=0, atol=2e-15)
    logs = so3.log(matrices)
    assert np.all(np.linalg.norm(logs, axis=-1) <= np.pi + 1e-15)
    assert same_rotation_vector(logs, vectors).max() < 1e-13
    # the tiny angles keep their relative accuracy (arccos of the trace would not)
    np.testing.assert_allclose(
        so3.angle(matrices[500:503]), np.linalg.norm(vectors[500:503], axis=1), rtol=1e-10, atol=0
    )


def test_quaternions_are_scipys_scalar_first_with_w_non_negative():
    vectors, matrices = random_rotations(500, seed=1)
    theirs = Rotation.from_matrix(matrices).as_quat(scalar_first=True, canonical=True)
    ours = so3.quaternion_from_matrix(matrices)
    assert np.all(ours[:, 0] >= 0)
    # at w = 0 (half turns) q and -q both have w = 0: compare up to sign there
    sign = np.where(np.sum(ours * theirs, axis=1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(ours, sign * theirs, rtol=0, atol=1e-15)
    np.testing.assert_allclose(so3.matrix_from_quaternion(ours), matrices, rtol=0, atol=2e-15)
    from_vectors = so3.quaternion_from_rotation_vector(vectors)
    sign = np.where(np.sum(from_vectors * theirs, axis=1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(from_vectors, sign * theirs, rtol=0, atol=1e-15)
    back = so3.rotation_vector_from_quaternion(-ours)  # either sign of q
    assert same_rotation_vector(back, vectors).max() < 1e-13


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_euler_angles_are_scipys(sequence):
    _, matrices = random_rotations(300, seed=2)
    matrices = matrices[:300]  # the half-turns about axes sit at gimbal lock of some sequences
    theirs = Rotation.from_matrix(matrices).as_euler(sequence)
    ours = so3.euler_from_matrix(matrices, sequence)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-11)
    np.testing.assert_allclose(so3.matrix_from_euler(ours, sequence), matrices, rtol=0, atol=1e-14)
    np.testing.assert_allclose(
        so3.matrix_from_euler(theirs, sequence),
        Rotation.from_euler(sequence, theirs).as_matrix(),
        rtol=0,
        atol=1e-15,
    )


def test_the_gimbal_margin_is_zero_at_lock_and_the_matrix_is_still_exact_there():
    locked = so3.matrix_from_euler(np.array([[0.3, np.pi / 2, -0.2]]), "ZXY")
    assert abs(so3.gimbal_margin(locked, "ZXY")[0]) < 1e-7
    angles = so3.euler_from_matrix(locked, "ZXY")
    np.testing.assert_allclose(so3.matrix_from_euler(angles, "ZXY"), locked, atol=1e-7)
    assert so3.gimbal_margin(so3.exp(np.array([[0.1, 0.0, 0.0]])), "ZXY")[0] > 1.4


@pytest.mark.parametrize("bad", ["ZX", "ZZY", "XyZ", "ABC", 3])
def test_a_bad_sequence_is_refused_with_its_name(bad):
    with pytest.raises(ValueError, match="sequence"):
        so3.parse_sequence(bad)


@pytest.mark.usefixtures("x64")
def test_the_jax_maps_equal_the_numpy_maps_and_exp_differentiates_at_zero():
    vectors, matrices = random_rotations(100, seed=3)
    np.testing.assert_allclose(so3.exp(jnp.asarray(vectors), xp=jnp), so3.exp(vectors), atol=1e-15)
    np.testing.assert_allclose(
        so3.log(jnp.asarray(matrices), xp=jnp), so3.log(matrices), atol=1e-13
    )
    for sequence in ("ZXY", "zyz"):
        np.testing.assert_allclose(
            so3.euler_from_matrix(jnp.asarray(matrices[:100]), sequence, xp=jnp),
            so3.euler_from_matrix(matrices[:100], sequence),
            atol=1e-12,
        )
    # d exp(w) / dw at w = 0 is the skew generators; finite, no NaN from the series
    jacobian = jax.jacfwd(lambda w: so3.exp(w, xp=jnp))(jnp.zeros(3))
    np.testing.assert_allclose(
        np.moveaxis(np.asarray(jacobian), -1, 0), so3.hat(np.eye(3)), atol=1e-15
    )
    # and the gradient of a smooth function through exp agrees with finite differences
    x = np.array([0.3, -0.1, 0.2])

    def f(w):
        return jnp.sum(so3.exp(w, xp=jnp) @ jnp.asarray(x))

    w0 = jnp.array([1e-6, 2e-6, -1e-6])
    step = 1e-6
    numerical = [(f(w0 + step * e) - f(w0 - step * e)) / (2 * step) for e in jnp.eye(3)]
    np.testing.assert_allclose(jax.grad(f)(w0), numerical, atol=1e-8)


def test_hat_and_vee_are_the_cross_product():
    rng = np.random.default_rng(4)
    w, v = rng.standard_normal((2, 50, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", so3.hat(w), v), np.cross(w, v), atol=1e-15)
    np.testing.assert_array_equal(so3.vee(so3.hat(w)), w)


def test_the_angular_distance_is_the_angle_of_the_relative_rotation():
    r1 = Rotation.random(200, random_state=5)
    r2 = Rotation.random(200, random_state=6)
    expected = (r1 * r2.inv()).magnitude()
    found = so3.angular_distance(r1.as_matrix(), r2.as_matrix())
    np.testing.assert_allclose(found, expected, atol=1e-13)


def test_small_angles_keep_full_relative_accuracy_up_to_the_series_cut():
    # just under the 1e-4 rad switch to the series, where a wrong series term
    # would show as a relative error of about angle^2 / 6 (1.6e-9 here)
    axis = np.array([0.6, -0.48, 0.64])
    for angle in (9e-5, 2e-5, 1e-4 * (1 + 1e-9)):
        vector = angle * axis
        q = so3.quaternion_from_rotation_vector(vector)
        np.testing.assert_allclose(so3.rotation_vector_from_quaternion(q), vector, rtol=1e-13)
        np.testing.assert_allclose(so3.log(so3.exp(vector)), vector, rtol=1e-9)
