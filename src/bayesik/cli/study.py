"""``bayesik study`` and ``bayesik reproduce``: the Monte Carlo studies and the paper's report."""

from __future__ import annotations

from bayesik.cli._common import (
    UsageError,
    add_overwrite,
    add_quiet,
    add_seed,
    count_up_to,
    out_path,
    positive_int,
)
from bayesik.models import MODEL_NAMES
from bayesik.study.configs import CONFIG_NAMES

ROTATION3D = "rotation3d"
"""The 3D study (:mod:`bayesik.study.rotation3d`), beside the planar models."""

ROTATION3D_ONLY = ("serrien-2020",)

TRAJECTORY = "trajectory"
"""The trajectory study (:mod:`bayesik.study.trajectory`): one real stride."""
LIMB3D = "limb3d"
"""The 3D lower-limb study (:mod:`bayesik.study.limb3d`)."""
TRAJECTORY_N = 100


def _add_study_options(parser, config_help: str, config_default) -> None:
    parser.add_argument("--out", required=True, type=out_path, help="output folder")
    parser.add_argument(
        "--n",
        type=count_up_to(100_000),
        default=None,
        help="simulations per model (per sigma in 3D, per design for the trajectory), 1 to "
        f"100000 (default 1000; trajectory {TRAJECTORY_N})",
    )
    add_seed(parser)
    parser.add_argument(
        "--config", choices=CONFIG_NAMES + ROTATION3D_ONLY, default=config_default, help=config_help
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue a killed run in the same folder"
    )
    add_overwrite(parser)
    add_quiet(parser)


def add_commands(subparsers) -> None:
    study = subparsers.add_parser("study", help="Monte Carlo study of one model: LS-IK vs B-IK")
    study.add_argument(
        "--model", choices=MODEL_NAMES + (ROTATION3D, TRAJECTORY, LIMB3D), required=True
    )
    _add_study_options(study, "what the estimators may take from the truth", "truth-blind")
    study.set_defaults(run=run_study)
    reproduce = subparsers.add_parser(
        "reproduce", help="every model under every configuration: the paper's tables and figures"
    )
    _add_study_options(reproduce, "run only this configuration (default: all three)", None)
    reproduce.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="studies run at once, one process each (default: one per core, at most 2)",
    )
    reproduce.set_defaults(run=run_reproduce)


def _resume_or_overwrite(args) -> None:
    if args.resume and args.overwrite:
        raise UsageError(f"bayesik {args.command}: --resume and --overwrite exclude each other")


def run_study(args) -> int:
    from bayesik.io.output import folder_lock

    _resume_or_overwrite(args)
    with folder_lock(args.out, "study"):
        return _run_study(args)


def _run_study(args) -> int:
    from bayesik.study.runner import run_study as study

    if args.model == TRAJECTORY:
        return _run_trajectory(args)
    args.n = 1000 if args.n is None else args.n
    if args.model == ROTATION3D:
        return _run_rotation3d(args)
    if args.model == LIMB3D:
        return _run_limb3d(args)
    if args.config in ROTATION3D_ONLY:
        raise UsageError(f"bayesik study: --config {args.config} is for --model {ROTATION3D}")
    written = study(
        args.model,
        args.config,
        args.n,
        args.seed,
        args.out,
        resume=args.resume,
        progress=not args.quiet,
        overwrite=args.overwrite,
    )
    print(written["table1"].with_suffix(".md").read_text(), end="")
    print(f"wrote {', '.join(path.name for path in written.values())} in {args.out}")
    return 0


def _run_rotation3d(args) -> int:
    from bayesik.study import rotation3d

    if args.config not in rotation3d.CONFIGS:
        raise UsageError(
            f"bayesik study: --model {ROTATION3D} takes --config "
            f"{' or '.join(rotation3d.CONFIGS)}, not {args.config}"
        )
    if args.resume:
        raise UsageError(
            f"bayesik study: --model {ROTATION3D} does not resume (it runs in about a minute): "
            "run it again"
        )
    written = rotation3d.run_rotation3d_study(
        args.out, configs=(args.config,), n=args.n, seed=args.seed,
        progress=not args.quiet, overwrite=args.overwrite,
    )  # fmt: skip
    print(written["markdown"].read_text(), end="")
    print(f"wrote {', '.join(path.name for path in written.values())} in {args.out}")
    return 0


def _run_limb3d(args) -> int:
    from pathlib import Path

    from bayesik.study.limb3d import run_limb3d_study

    if args.config != "truth-blind":
        raise UsageError(f"bayesik study: --model {LIMB3D} is truth-blind only")
    if args.resume:
        raise UsageError(f"bayesik study: --model {LIMB3D} does not resume: run it again")
    if (Path(args.out) / "limb3d_estimates.csv").exists() and not args.overwrite:
        raise UsageError(
            f"bayesik study: {args.out} holds a limb3d study: pass --overwrite to replace it"
        )
    written = run_limb3d_study(args.out, n=args.n, seed=args.seed, progress=not args.quiet)
    print(written["markdown"].read_text(), end="")
    print(f"wrote {', '.join(path.name for path in written.values())} in {args.out}")
    return 0


def _run_trajectory(args) -> int:
    from pathlib import Path

    from bayesik.study import trajectory

    if args.config != "truth-blind":
        raise UsageError(f"bayesik study: --model {TRAJECTORY} is truth-blind only")
    if (
        not args.resume
        and (Path(args.out) / "trajectory_scores.csv").exists()
        and not args.overwrite
    ):
        raise UsageError(
            f"bayesik study: {args.out} holds a trajectory study: pass --resume to go on "
            "with it or --overwrite to replace it"
        )
    try:
        written = trajectory.run_trajectory_study(
            args.out,
            n=TRAJECTORY_N if args.n is None else args.n,
            seed=args.seed,
            progress=not args.quiet,
            resume=args.resume,
        )
    except ValueError as error:  # nothing to resume, or another seed's, designs' or code's run
        raise UsageError(f"bayesik study: {error}") from None
    print(written["markdown"].read_text(), end="")
    print(f"wrote {', '.join(path.name for path in written.values())} in {args.out}")
    return 0


def run_reproduce(args) -> int:
    from bayesik.io.output import folder_lock

    _resume_or_overwrite(args)
    with folder_lock(args.out, "reproduce"):
        return _run_reproduce(args)


def _run_reproduce(args) -> int:
    from bayesik.report import write_report
    from bayesik.study import rotation3d
    from bayesik.study.reproduce import run_reproduction

    if args.config in ROTATION3D_ONLY:
        raise UsageError(
            f"bayesik reproduce: --config {args.config} is the 3D study's alone: "
            f"bayesik study --model {ROTATION3D} --config {args.config}"
        )
    run_reproduction(
        args.out,
        n=1000 if args.n is None else args.n,
        seed=args.seed,
        configs=(args.config,) if args.config else CONFIG_NAMES,
        rotation3d_configs=() if args.config else rotation3d.CONFIGS,
        limb3d=not args.config,
        resume=args.resume,
        progress=not args.quiet,
        workers=args.workers,
        overwrite=args.overwrite,
    )
    written = write_report(args.out)
    print(f"wrote {written['report']} and its tables and figures")
    return 0
