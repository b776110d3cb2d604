"""Make the example recordings in this directory from their model files.

``chain2_markers.csv``: 200 frames (100 Hz) of the paper's 2-link chain
(``chain2.toml``) swinging like a leg, markers in millimetres with iid
Gaussian noise sigma = 0.5 mm, drawn by bayesik's forward kinematics as
``bayesik.simulate`` does. Marker ``shank2`` is occluded in frames 60-79 and
the whole shank in frames 150-152 (those frames are unidentifiable), so the
fit shows both missing-marker behaviours.

``rotation_markers.csv``: 41 frames of the plate of ``rotation.toml`` turning
from 0 to 50 deg about the centre (0.10, -0.05) m, in metres, sigma = 0.5 mm.

Run: ``python examples/make_examples.py`` (seeded: the files are reproducible).
Then, for instance::

    bayesik fit --model examples/chain2.toml --markers examples/chain2_markers.csv \\
        --units mm --out fit-chain2
    bayesik fit --model examples/rotation.toml --markers examples/rotation_markers.csv \\
        --out fit-rotation
"""

from __future__ import annotations

import pathlib

import numpy as np
import pandas as pd

from bayesik.io import read_model
from bayesik.kinematics import chain_markers, rotate_about, rotation_matrix

HERE = pathlib.Path(__file__).parent
SIGMA_M = 0.5e-3


def chain_recording(rng: np.random.Generator) -> pd.DataFrame:
    model = read_model(HERE / "chain2.toml").model
    time_s = np.arange(200) / 100.0
    phase = 2 * np.pi * 0.5 * time_s
    q = np.stack(
        [
            0.02 * np.sin(phase),  # rx (m): the hip sways a little
            0.90 + 0.01 * np.cos(2 * phase),  # ry (m)
            np.radians(-90 + 30 * np.sin(phase)),  # phi1: thigh pointing down, swinging
            np.radians(-35 - 30 * np.sin(phase + 0.8)),  # phi2: knee flexion
        ],
        axis=-1,
    )
    markers = chain_markers(q, model)
    markers = markers + SIGMA_M * rng.standard_normal(markers.shape)
    names = list(model.marker_names)
    markers[60:80, names.index("shank2")] = np.nan
    for name in ("shank1", "shank2", "shank3", "shank4"):
        markers[150:153, names.index(name)] = np.nan
    return _frame(time_s, markers * 1e3, names, decimals=3)  # mm


def rotation_recording(rng: np.random.Generator) -> pd.DataFrame:
    model = read_model(HERE / "rotation.toml").model
    cor = np.array([0.10, -0.05])
    plate = model.plate_m @ rotation_matrix(np.radians(20.0)).T + cor
    dphi = np.radians(np.linspace(0.0, 50.0, 41))
    markers = rotate_about(plate[None], cor[None], dphi)
    markers = markers + SIGMA_M * rng.standard_normal(markers.shape)
    return _frame(np.arange(41) / 20.0, markers, list(model.marker_names), decimals=6)


def _frame(time_s, markers, names, decimals) -> pd.DataFrame:
    columns = {"time": np.round(time_s, 4)}
    for k, name in enumerate(names):
        columns[f"{name}_x"] = np.round(markers[:, k, 0], decimals)
        columns[f"{name}_y"] = np.round(markers[:, k, 1], decimals)
    return pd.DataFrame(columns)


def main() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(2019))
    chain_rng, rotation_rng = (
        np.random.default_rng(s) for s in rng.bit_generator.seed_seq.spawn(2)
    )
    chain_recording(chain_rng).to_csv(HERE / "chain2_markers.csv", index=False)
    rotation_recording(rotation_rng).to_csv(HERE / "rotation_markers.csv", index=False)


if __name__ == "__main__":
    main()
