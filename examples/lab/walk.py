"""The walk the trajectory examples share: the leg calibrated, the walk loaded.

OpenSim's subject01 (tests/data/opensim-core, Apache-2.0, see its README):
``leg_template.toml`` calibrated on ``subject01_static.trc``, then
``subject01_walk1.trc`` read with that model.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from bayesik.calibration import write_calibrated_model
from bayesik.io.recording import load_recording

HERE = pathlib.Path(__file__).parent
DATA = HERE.parents[1] / "tests" / "data" / "opensim-core"


def load_walk(description: str):
    """Parse ``--out`` (default ``examples/lab/out``), calibrate into it, read the walk.

    Returns ``(out, recording, obs)``: the output folder, the
    :class:`~bayesik.io.recording.Recording` and its observation of every frame.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", default=str(HERE / "out"))
    out = pathlib.Path(parser.parse_args().out)
    out.mkdir(parents=True, exist_ok=True)
    model_path = out / "leg.toml"
    write_calibrated_model(
        HERE / "leg_template.toml", DATA / "subject01_static.trc", model_path, overwrite=True
    )
    recording = load_recording(model_path, DATA / "subject01_walk1.trc")
    return out, recording, recording.observation(np.arange(recording.n_frames))
