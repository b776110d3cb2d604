"""Reading C3D points: ezc3d against the ``c3d`` package, on the same real files.

For each file, both libraries decode the points into (n_frames, n_points, 3)
in the file's units, a point missing where its residual is negative, a
coordinate is not finite or all three are zero (the rule of
:func:`bayesik.io.c3d.read_c3d`). Prints per file:

- the median time of each over the repeats, and their ratio, measured in
  this run;
- whether they agree: the same missing points, and the largest absolute
  difference of the positions both have.

``c3d`` is not a dependency of bayesik; install it to run this
(``pip install c3d``). Files default to the C3D files of ``tests/data``;
``--synthetic-frames N`` adds a file written by ezc3d with N frames of 40
points and no analogs (a long recording).

Run: ``python benchmarks/bench_c3d.py [FILE ...] [--repeats 7] [--synthetic-frames 50000]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"


def _missing(xyz: np.ndarray, residual: np.ndarray) -> np.ndarray:
    return ~np.isfinite(xyz).all(axis=-1) | (xyz == 0).all(axis=-1) | (residual < 0)


def read_ezc3d(path: Path) -> np.ndarray:
    """Points of ``path`` through ezc3d, (n_frames, n_points, 3), NaN where missing."""
    import ezc3d

    c3d = ezc3d.c3d(str(path))
    xyz = np.ascontiguousarray(c3d["data"]["points"][:3].transpose(2, 1, 0))
    residual = c3d["data"]["meta_points"]["residuals"][0].T
    xyz[_missing(xyz, residual)] = np.nan
    return xyz


def read_c3d_package(path: Path) -> np.ndarray:
    """Points of ``path`` through the ``c3d`` package, as :func:`read_ezc3d` gives them."""
    import c3d

    with open(path, "rb") as handle:
        reader = c3d.Reader(handle)
        frames = [points[:, :4].copy() for _, points, _ in reader.read_frames(copy=False)]
    data = np.stack(frames).astype(float)  # (n_frames, n_points, 4)
    xyz = np.ascontiguousarray(data[..., :3])
    xyz[_missing(xyz, data[..., 3])] = np.nan
    return xyz


def write_synthetic(path: Path, n_frames: int, n_points: int = 40, seed: int = 0) -> Path:
    """A C3D file of random points in mm at 100 Hz, 1 % of them missing, written by ezc3d."""
    import ezc3d

    rng = np.random.default_rng(seed)
    points = np.ones((4, n_points, n_frames))
    points[:3] = rng.normal(0.0, 500.0, (3, n_points, n_frames))
    points[:3, rng.random((n_points, n_frames)) < 0.01] = np.nan
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [f"M{k}" for k in range(n_points)]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["data"]["points"] = points
    c3d.write(str(path))
    return path


def _median_time(read, path: Path, repeats: int) -> tuple[float, np.ndarray]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = read(path)
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--synthetic-frames", type=int, default=0)
    args = parser.parse_args()
    files = args.files or sorted(DATA.rglob("*.c3d"))
    with tempfile.TemporaryDirectory() as folder:
        if args.synthetic_frames:
            files.append(write_synthetic(Path(folder) / "synthetic.c3d", args.synthetic_frames))
        compare(files, args.repeats)


def compare(files: list[Path], repeats: int) -> None:
    """Print, for each file, both readers' median times and whether they agree."""
    # c3d's notes: a file without analogs; ezc3d's writer padding its last block
    warnings.filterwarnings("ignore", "No analog data found", UserWarning)
    warnings.filterwarnings("ignore", "incomplete reading of data blocks", UserWarning)
    import c3d
    import ezc3d

    print(f"ezc3d {ezc3d.__version__}, c3d {getattr(c3d, '__version__', '?')}")
    print(f"median of {repeats} reads of each file")
    for path in files:
        ez_s, ez = _median_time(read_ezc3d, path, repeats)
        pkg_s, pkg = _median_time(read_c3d_package, path, repeats)
        same_shape = ez.shape == pkg.shape
        same_missing = same_shape and np.array_equal(np.isnan(ez), np.isnan(pkg))
        both = ~np.isnan(ez) & ~np.isnan(pkg) if same_shape else None
        diff = float(np.max(np.abs(ez[both] - pkg[both]), initial=0.0)) if same_shape else np.nan
        print(
            f"{path.name}: {ez.shape[0]} frames x {ez.shape[1]} points, "
            f"{path.stat().st_size / 1e6:.2f} MB\n"
            f"  ezc3d {ez_s * 1e3:8.1f} ms   c3d {pkg_s * 1e3:8.1f} ms   "
            f"c3d/ezc3d {pkg_s / ez_s:5.1f}x\n"
            f"  same shape {same_shape}, same missing points {same_missing}, "
            f"max |difference| {diff:.3g} (file units)"
        )


if __name__ == "__main__":
    main()
