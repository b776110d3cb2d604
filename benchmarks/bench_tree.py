"""The 12-DoF lower limb: bayesik's LS and B-IK against biorbd's IK, in one run.

The same as ``bayesik bench --model limb3d`` (:func:`bayesik.bench_tree.run_bench_tree`),
with the frames and repeats open. Run:
``python benchmarks/bench_tree.py [--frames 1000] [--repeats 3] [--biorbd-frames 200]``
"""

from __future__ import annotations

import argparse

from bayesik.bench_tree import format_bench_tree, run_bench_tree


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--biorbd-frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-bayes", action="store_true", help="LS and biorbd only")
    args = parser.parse_args()
    table = run_bench_tree(
        args.frames,
        args.repeats,
        args.seed,
        args.biorbd_frames,
        bayes=not args.no_bayes,
        progress=print,
    )
    print(format_bench_tree(table))


if __name__ == "__main__":
    main()
