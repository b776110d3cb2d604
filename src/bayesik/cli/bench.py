"""``bayesik bench``: every LS method and B-IK sampler side by side on the same poses."""

from __future__ import annotations

import sys

from bayesik.cli._common import (
    add_overwrite,
    add_quiet,
    add_seed,
    count_up_to,
    out_path,
    positive_int,
)
from bayesik.models import MODEL_NAMES


def add_command(subparsers) -> None:
    bench = subparsers.add_parser(
        "bench",
        help="time every LS method and B-IK sampler on the same simulated poses",
        description="Time every method on the same simulated data. --model trajectory: "
        "one 3-link trajectory of --n frames (200 Hz, sigma 2 mm) by per-frame LS, LS + "
        "Butterworth, the Kalman/RTS smoother and the trajectory posterior. --model limb3d: "
        "--n postures of the 12-DoF lower limb by LS and B-IK, and biorbd's IK where "
        "installed (on --subset of them).",
    )
    bench.add_argument(
        "--model", choices=MODEL_NAMES + ("rotation3d", "trajectory", "limb3d"), required=True
    )
    bench.add_argument(
        "--n",
        type=count_up_to(1_000_000),
        default=1000,
        help="poses, 1 to 1000000 (trajectory: frames, at least 20)",
    )
    bench.add_argument("--out", required=True, type=out_path, help="output folder (gets bench.csv)")
    bench.add_argument("--repeats", type=positive_int, default=3, help="timed repeats (median)")
    bench.add_argument(
        "--subset",
        type=positive_int,
        default=100,
        help=(
            "poses for the slow samplers: bayes-nuts, bayes-metropolis-paper "
            "(limb3d: biorbd-ik); ls-bfgs and ls-bfgs-from-truth run on all --n poses"
        ),
    )
    add_seed(bench)
    add_overwrite(bench)
    add_quiet(bench, "no progress messages")
    bench.set_defaults(run=run)


def run(args) -> int:
    from pathlib import Path

    from bayesik.bench import format_bench, run_bench
    from bayesik.io.output import folder_lock, staged_output

    say = None if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    if args.model == "trajectory":
        return _run_trajectory(args, say)
    if args.model == "limb3d":
        from bayesik.bench_tree import format_bench_tree, run_bench_tree

        return _write_table(
            args,
            lambda: run_bench_tree(args.n, args.repeats, args.seed, args.subset, progress=say),
            format_bench_tree,
        )
    with folder_lock(args.out, "bench"), staged_output(args.out, args.overwrite) as staging:
        table = run_bench(
            args.model,
            args.n,
            repeats=args.repeats,
            subset=args.subset,
            seed=args.seed,
            progress=say,
        )
        (staging / "bench.csv").write_text(table.to_csv(index=False, float_format="%.6g"))
    print(format_bench(table))
    print(f"wrote {Path(args.out).absolute() / 'bench.csv'}")
    return 0


def _run_trajectory(args, say) -> int:
    from bayesik.bench import format_bench_trajectory, run_bench_trajectory
    from bayesik.io import BadInput

    if args.n < 20:
        raise BadInput(f"a trajectory bench needs at least 20 frames, got {args.n}", argument="n")
    return _write_table(
        args,
        lambda: run_bench_trajectory(args.n, repeats=args.repeats, seed=args.seed, progress=say),
        format_bench_trajectory,
    )


def _write_table(args, make_table, format_table) -> int:
    """``make_table()`` written as ``bench.csv`` in ``--out``, and printed."""
    from pathlib import Path

    from bayesik.io.output import folder_lock, staged_output

    with folder_lock(args.out, "bench"), staged_output(args.out, args.overwrite) as staging:
        table = make_table()
        (staging / "bench.csv").write_text(table.to_csv(index=False, float_format="%.6g"))
    print(format_table(table))
    print(f"wrote {Path(args.out).absolute() / 'bench.csv'}")
    return 0
