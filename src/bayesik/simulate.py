"""Simulated studies: the only place where truth is born.

:func:`simulate` draws ``(Truth, Observation)`` pairs under a named
:class:`Design`. Simulation ``i`` of a study draws from its own stream,
``SeedSequence(seed, spawn_key=(stream, i))``, so its numbers do not depend on
how many simulations are drawn, in what order or in what chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesik.kinematics import chain_markers, rotate_about, rotation_matrix
from bayesik.models import ChainModel, RotationModel
from bayesik.observation import ChainObservation, RotationObservation
from bayesik.truth import Truth
from bayesik.units import DEG, MM


@dataclass(frozen=True)
class Design:
    """How a study draws its poses and noise.

    Parameters
    ----------
    name : str
    sigma_range_m : (float, float)
        Marker noise sd drawn uniformly from this range per simulation (m).
    angle_range_rad : (float, float)
        Each chain angle ``phi_i`` drawn uniformly from this range (rad).
    r_true_m : (float, float)
        True proximal joint of the chain (m).
    dphi_range_rad : (float, float)
        Rotation angle drawn uniformly from this range (rad).
    cor_true_m : (float, float)
        True centre of rotation (m).
    phi0_rad : float
        Orientation of the rotating segment in the first frame (rad); its
        proximal end sits at the CoR.
    """

    name: str
    sigma_range_m: tuple[float, float]
    angle_range_rad: tuple[float, float]
    r_true_m: tuple[float, float] = (0.0, 0.0)
    dphi_range_rad: tuple[float, float] = (30 * DEG, 60 * DEG)
    cor_true_m: tuple[float, float] = (0.0, 0.0)
    phi0_rad: float = 30 * DEG


DESIGNS = {
    # As the 2019 paper's text states it: sigma ~ U[0.1, 2] mm, angles over
    # the full circle. The text gives no rotation design; the code's is used.
    "paper-2019": Design(
        name="paper-2019",
        sigma_range_m=(0.1 * MM, 2.0 * MM),
        angle_range_rad=(0.0, 2 * np.pi),
    ),
    # As the corrected 2021 code runs it: sigma ~ U[0.2, 2] mm, angles
    # U(-90, 90) deg, r at the origin; rotation dphi ~ U[30, 60] deg about a
    # CoR at the origin, the segment starting at 30 deg.
    "code-2021": Design(
        name="code-2021",
        sigma_range_m=(0.2 * MM, 2.0 * MM),
        angle_range_rad=(-90 * DEG, 90 * DEG),
    ),
    # The design of the authors' Table 1 rotation run (sim_twoframe.py: first
    # frame at 30 deg, second at 60 deg, so dphi = 30 deg in every
    # simulation, CoR at the origin). Their Table 1 run also fixed sigma at
    # 2 mm; it is drawn as in code-2021 here, since the Table 1 percentages
    # hardly depend on sigma (errors scale with it) and Fig 6 needs it to vary.
    # Chains as in code-2021.
    "code-2021-table1": Design(
        name="code-2021-table1",
        sigma_range_m=(0.2 * MM, 2.0 * MM),
        angle_range_rad=(-90 * DEG, 90 * DEG),
        dphi_range_rad=(30 * DEG, 30 * DEG),
    ),
}


def simulation_rng(seed: int, stream: int, sim: int) -> np.random.Generator:
    """The independent random stream of simulation ``sim`` in stream ``stream``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream, sim)))


def simulate(
    model: ChainModel | RotationModel,
    design: Design | str,
    sims,
    seed: int = 0,
    stream: int = 0,
) -> tuple[Truth, ChainObservation | RotationObservation]:
    """Draw simulated poses and their noisy markers.

    Parameters
    ----------
    model : ChainModel or RotationModel
    design : Design or str
        A :class:`Design` or a key of :data:`DESIGNS`.
    sims : int or sequence of int
        Number of simulations (``range(sims)``) or the indices to draw.
    seed : int
        Study seed.
    stream : int
        Separates studies that share a seed (e.g. one per model).

    Returns
    -------
    truth : Truth
    observation : ChainObservation or RotationObservation

    Examples
    --------
    >>> from bayesik.models import paper_chain
    >>> truth, obs = simulate(paper_chain(2), "code-2021", 3, seed=1)
    >>> obs.markers_m.shape, truth.q.shape
    ((3, 8, 2), (3, 4))
    """
    design = DESIGNS[design] if isinstance(design, str) else design
    sim_index = np.arange(sims) if np.isscalar(sims) else np.asarray(sims, dtype=int)
    if sim_index.ndim != 1 or len(sim_index) == 0 or np.any(sim_index < 0):
        raise ValueError("sims must be a positive count or a non-empty sequence of indices >= 0")
    draw = _draw_chain if model.kind == "chain" else _draw_rotation
    rows = [draw(model, design, simulation_rng(seed, stream, int(i))) for i in sim_index]
    q = np.stack([row[0] for row in rows])
    sigma = np.array([row[1] for row in rows])
    truth = Truth(q=q, sigma_m=sigma, param_names=model.param_names, sim=sim_index)
    frames = [np.stack([row[2][f] for row in rows]) for f in range(len(rows[0][2]))]
    if model.kind == "chain":
        return truth, ChainObservation(model, frames[0])
    return truth, RotationObservation(model, frames[0], frames[1])


def _draw_chain(model: ChainModel, design: Design, rng: np.random.Generator):
    sigma = rng.uniform(*design.sigma_range_m)
    angles = rng.uniform(*design.angle_range_rad, size=model.n_links)
    q = np.concatenate([design.r_true_m, angles])
    markers = chain_markers(q, model) + sigma * rng.standard_normal((model.n_markers, 2))
    return q, sigma, (markers,)


def _draw_rotation(model: RotationModel, design: Design, rng: np.random.Generator):
    sigma = rng.uniform(*design.sigma_range_m)
    dphi = rng.uniform(*design.dphi_range_rad)
    cor = np.asarray(design.cor_true_m, dtype=float)
    before = cor + model.plate_m @ rotation_matrix(design.phi0_rad).T
    after = rotate_about(before, cor, dphi)
    noise = sigma * rng.standard_normal((2, model.n_markers, 2))
    q = np.array([cor[0], cor[1], dphi])
    return q, sigma, (before + noise[0], after + noise[1])


LIMB_RANGES_DEG = {
    "pelvis_tilt": (-10.0, 10.0),
    "pelvis_list": (-8.0, 8.0),
    "pelvis_rotation": (-15.0, 15.0),
    "hip_flexion": (-20.0, 40.0),
    "hip_adduction": (-12.0, 12.0),
    "hip_rotation": (-15.0, 15.0),
    "knee_flexion": (-70.0, 0.0),
    "ankle_dorsiflexion": (-20.0, 20.0),
    "ankle_inversion": (-12.0, 12.0),
}
"""Gait-like ranges of :func:`bayesik.models.lower_limb`'s angles (deg), each drawn
uniformly (a knee flexes to negative angles about its Z)."""

LIMB_PELVIS_M = ((-0.5, 0.5), (0.85, 0.95), (-0.1, 0.1))
"""The pelvis origin's ranges (m): a metre of walkway, standing height."""

LIMB_SIGMA_RANGE_M = (0.2 * MM, 2.0 * MM)
"""The 3D study's marker noise sd, U[0.2, 2] mm per simulation (issue 17)."""


def simulate_limb(model, sims, seed: int = 0, stream: int = 17, sigma_range_m=LIMB_SIGMA_RANGE_M):
    """Gait-like postures of a :func:`~bayesik.models.lower_limb` tree and their
    noisy markers: ``(Truth, markers (n, M, 3))``, one stream per simulation.

    Angles uniform over :data:`LIMB_RANGES_DEG`, the pelvis over
    :data:`LIMB_PELVIS_M`, sigma uniform over ``sigma_range_m``; noise
    independent N(0, sigma^2) on every coordinate of every marker.

    Examples
    --------
    >>> from bayesik.models import lower_limb
    >>> truth, markers = simulate_limb(lower_limb(), 3)
    >>> markers.shape, truth.q.shape
    ((3, 14, 3), (3, 12))
    """
    from bayesik.kinematics.tree import tree_markers

    sim_index = np.arange(sims) if np.isscalar(sims) else np.asarray(sims, dtype=int)
    if sim_index.ndim != 1 or len(sim_index) == 0 or np.any(sim_index < 0):
        raise ValueError("sims must be a positive count or a non-empty sequence of indices >= 0")
    unknown = set(LIMB_RANGES_DEG) - set(model.param_names)
    if unknown:
        raise ValueError(f"simulate_limb needs a lower_limb model; it lacks {sorted(unknown)}")
    q = np.zeros((len(sim_index), model.n_params))
    sigma = np.zeros(len(sim_index))
    noise = np.zeros((len(sim_index), model.n_markers, 3))
    for row, i in enumerate(sim_index):
        rng = simulation_rng(seed, stream, int(i))
        for k, (low, high) in enumerate(LIMB_PELVIS_M):
            q[row, k] = rng.uniform(low, high)
        for name, (low, high) in LIMB_RANGES_DEG.items():
            q[row, model.param_names.index(name)] = rng.uniform(low, high) * DEG
        sigma[row] = rng.uniform(*sigma_range_m)
        noise[row] = rng.normal(0.0, sigma[row], (model.n_markers, 3))
    truth = Truth(q=q, sigma_m=sigma, param_names=model.param_names, sim=sim_index)
    return truth, tree_markers(q, model) + noise
