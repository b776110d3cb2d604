"""Pure, batch-first forward kinematics (SI units).

Every function takes arrays whose leading dimensions are batch dimensions and
returns new arrays; nothing stores a pose. The chain functions accept an array
namespace ``xp`` (NumPy by default, ``jax.numpy`` for the samplers), so one
formula serves both the least-squares and the Bayesian code.
"""

from bayesik.kinematics.angles import (
    angle_difference,
    branch_shift,
    nearest_branch,
    wrap_angle,
    wrap_angles,
)
from bayesik.kinematics.chain import (
    chain_jacobian,
    chain_markers,
    clustered_markers,
    joint_positions,
)
from bayesik.kinematics.rotation import (
    cor_from_translation,
    rotate_about,
    rotation_matrix,
    translation_from_cor,
    translation_jacobian,
)

__all__ = [
    "angle_difference",
    "branch_shift",
    "chain_jacobian",
    "chain_markers",
    "clustered_markers",
    "cor_from_translation",
    "joint_positions",
    "nearest_branch",
    "rotate_about",
    "rotation_matrix",
    "translation_from_cor",
    "translation_jacobian",
    "wrap_angle",
    "wrap_angles",
]
