"""Make the trajectory study's truth: one real stride of OpenSim's subject01 walk.

The leg (``leg_template.toml``) calibrated on ``subject01_static.trc``; the
walk (``subject01_walk1.trc``, 60 Hz) fitted frame by frame by multi-start LS;
each coordinate low-passed (4th-order zero-lag Butterworth, 6 Hz); one stride
cut from one minimum of the thigh angle to the next. Writes, into
``src/bayesik/study/data/``, ``walk_stride.csv`` (time in s from the stride's
start, then ``rx, ry`` in m and ``phi1, phi2, phi3`` in rad, at 60 Hz) and
``walk_leg.toml`` (the calibrated model). The data are OpenSim's
(tests/data/opensim-core, Apache-2.0; see its README).

Run: ``python examples/lab/stride_truth.py``
"""

from __future__ import annotations

import pathlib
import tempfile

import numpy as np
import pandas as pd

from bayesik.calibration import write_calibrated_model
from bayesik.io import load_recording
from bayesik.ls import fit_multistart
from bayesik.trajectory.baselines import lowpass_ls

HERE = pathlib.Path(__file__).parent
ROOT = HERE.parents[1]
DATA = ROOT / "tests" / "data" / "opensim-core"
OUT = ROOT / "src" / "bayesik" / "study" / "data"


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        model_path = pathlib.Path(folder) / "leg.toml"
        write_calibrated_model(
            HERE / "leg_template.toml", DATA / "subject01_static.trc", model_path, overwrite=True
        )
        recording = load_recording(model_path, DATA / "subject01_walk1.trc")
        text = model_path.read_text().replace(str(ROOT) + "/", "")
        (OUT / "walk_leg.toml").write_text(text)
    obs = recording.observation(np.arange(recording.n_frames))
    model = recording.model
    q = fit_multistart(obs).result.q.copy()
    q[:, model.angle_mask] = np.unwrap(q[:, model.angle_mask], axis=0)
    rate = recording.data.rate_hz
    smooth = lowpass_ls(q, rate, angle_mask=model.angle_mask)
    thigh = smooth[:, 2]
    # the thigh's deepest extension, once per stride (its small dips in swing are
    # above the lowest quartile)
    interior = np.arange(1, len(thigh) - 1)
    low = thigh[interior] < np.quantile(thigh, 0.25)
    local = (thigh[interior] < thigh[interior - 1]) & (thigh[interior] <= thigh[interior + 1])
    first, second = interior[local & low][:2]
    stride = smooth[first : second + 1]
    table = pd.DataFrame(stride, columns=list(model.param_names))
    table.insert(0, "time", np.arange(len(stride)) / rate)
    table.to_csv(OUT / "walk_stride.csv", index=False, float_format="%.10g")
    print(f"stride: frames {first} to {second} ({len(stride)} at {rate:g} Hz)")
    print(f"wrote {OUT / 'walk_stride.csv'} and {OUT / 'walk_leg.toml'}")


if __name__ == "__main__":
    main()
