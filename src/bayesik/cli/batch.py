"""``bayesik batch``: a session of trials (a manifest or a glob), serially or on Dask.

A thin layer over :func:`bayesik.batch.run_session`: each trial's folder is
written as ``bayesik fit`` writes one, all or nothing; a trial that fails is
reported in ``session.csv`` and the others go on.
"""

from __future__ import annotations

from bayesik.cli._common import (
    UsageError,
    add_overwrite,
    add_quiet,
    add_seed,
    length_mm,
    non_negative_int,
    out_path,
    positive_int,
)
from bayesik.units import LENGTH_UNITS

SOME_FAILED = 3
"""Exit code of a session in which some trial failed (the others are written)."""


def add_command(subparsers) -> None:
    batch = subparsers.add_parser(
        "batch",
        help="fit a session of trials (a manifest CSV or a glob) serially or on Dask",
        description="Fit every trial of a manifest (or every file of a glob with one model) "
        "into DIR/trials/<trial>/, with DIR/session.csv; see README, 'Many trials'.",
    )
    source = batch.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--manifest",
        help="a CSV, one row per trial: trial,markers,model (or static,template), paths "
        "relative to it, and optional per-trial units,prior,sampler,seed,bayes_every,"
        "reference_frame,misfit_mm",
    )
    source.add_argument(
        "--markers", metavar="GLOB", help="marker files (quote the glob), one trial each"
    )
    batch.add_argument("--model", help="with --markers: the model file every trial uses")
    batch.add_argument(
        "--out", required=True, type=out_path, help="the session's folder (created if needed)"
    )
    engine = batch.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="a local Dask cluster of N worker processes, one thread each (default: one per "
        "core); 0 runs serially in this process, without Dask",
    )
    engine.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (e.g. tcp://host:8786)"
    )
    batch.add_argument(
        "--task-frames",
        type=positive_int,
        default=None,
        metavar="N",
        help="frames per task (default 5000): a longer trial runs as parts joined in order",
    )
    batch.add_argument("--units", choices=tuple(LENGTH_UNITS), default=None, help="of a .csv")
    batch.add_argument("--prior", default="vague", help="vague (default), ls-normal or custom")
    batch.add_argument("--sampler", default="default", help="B-IK sampler (default: default)")
    add_seed(batch, "B-IK seed")
    batch.add_argument(
        "--bayes-every",
        type=non_negative_int,
        default=1,
        metavar="K",
        help="B-IK on every K-th frame only (default 1; 0: LS only)",
    )
    batch.add_argument(
        "--ls-only", action="store_true", help="skip B-IK (whatever the manifest says)"
    )
    batch.add_argument(
        "--reference-frame",
        type=non_negative_int,
        default=None,
        metavar="K",
        help="as for fit (a manifest's reference_frame column overrides it)",
    )
    batch.add_argument(
        "--chunk-frames", type=positive_int, default=None, metavar="N", help="as for fit"
    )
    batch.add_argument("--misfit-mm", type=length_mm, default=2.0, metavar="MM", help="as for fit")
    batch.add_argument(
        "--resume", action="store_true", help="skip the trials an earlier run finished"
    )
    add_overwrite(batch)
    add_quiet(batch)
    batch.set_defaults(run=run)


def run(args) -> int:
    """Run ``bayesik batch``; bad input raises :class:`~bayesik.io.BadInput` (exit 2)."""
    from bayesik.batch import SessionOptions, read_manifest, run_session, trials_from_glob
    from bayesik.batch.session import TASK_FRAMES

    if args.markers and not args.model:
        raise UsageError("bayesik batch: --markers GLOB needs --model MODEL.toml")
    if args.manifest and args.model:
        raise UsageError("bayesik batch: --model goes with --markers; a manifest names its own")
    if args.resume and args.overwrite:
        raise UsageError("bayesik batch: --resume keeps finished trials, --overwrite refits them")
    if args.manifest:
        trials = read_manifest(args.manifest)
    else:
        trials = trials_from_glob(args.markers, args.model)
    options = SessionOptions(
        units=args.units,
        prior=args.prior,
        sampler=args.sampler,
        seed=args.seed,
        bayes_every=args.bayes_every,
        ls_only=args.ls_only,
        reference_frame=args.reference_frame,
        chunk_frames=args.chunk_frames,
        misfit_mm=args.misfit_mm,
        task_frames=args.task_frames or TASK_FRAMES,
    )
    result = run_session(
        trials,
        args.out,
        options,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    table = result.table
    failed = table[table["status"] == "failed"]
    if not args.quiet:
        print(
            f"{len(table)} trials ({len(table) - len(failed)} fitted, {len(failed)} failed) in "
            f"{result.wall_s:.1f} s on {result.engine}; wrote {', '.join(result.files)} and "
            f"trials/ to {args.out}"
        )
        for _, row in failed.iterrows():
            print(f"  {row['trial']}: {row['error']}")
    return 0 if failed.empty else SOME_FAILED
