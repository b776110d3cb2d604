"""The ``bayesik`` command: thin subcommands over the library.

Exit codes: 0 on success; 2 on bad usage or input, with a one-line message on
stderr and no traceback.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bayesik.models import MODEL_NAMES


class UsageError(Exception):
    """Bad arguments or input: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _demo(args) -> int:
    from bayesik import ls
    from bayesik.models import model_by_name
    from bayesik.simulate import simulate
    from bayesik.study.scoring import errors

    model = model_by_name(args.model)
    truth, obs = simulate(model, "code-2021", args.n, seed=args.seed)
    methods = ls.METHODS[model.kind]
    names = model.param_names
    print(f"{args.model}: {args.n} simulated poses (design code-2021, seed {args.seed})")
    print("median |error| per parameter (mm for positions, deg for angles):")
    print(f"{'method':<12}" + "".join(f"{n:>10}" for n in names) + f"{'per pose':>12}")
    for method in methods:
        result = ls.estimate(method, obs)
        error = np.median(np.abs(errors(result.q, truth.q, model.angle_mask)), axis=0)
        shown = np.where(model.angle_mask, np.degrees(error), error * 1e3)
        print(
            f"{method:<12}"
            + "".join(f"{x:>10.4f}" for x in shown)
            + f"{result.duration_per_pose_s * 1e3:>10.4f}ms"
        )
    return 0


def _study(args) -> int:
    from bayesik.study.runner import run_study

    written = run_study(
        args.model,
        args.config,
        args.n,
        args.seed,
        args.out,
        resume=args.resume,
        progress=not args.quiet,
    )
    print(written["table1"].with_suffix(".md").read_text(), end="")
    print(f"wrote {', '.join(path.name for path in written.values())} in {args.out}")
    return 0


def _reproduce(args) -> int:
    from bayesik.report import write_report
    from bayesik.study.configs import CONFIG_NAMES
    from bayesik.study.reproduce import run_reproduction

    run_reproduction(
        args.out,
        n=args.n,
        seed=args.seed,
        configs=(args.config,) if args.config else CONFIG_NAMES,
        resume=args.resume,
        progress=not args.quiet,
        workers=args.workers,
    )
    written = write_report(args.out)
    print(f"wrote {written['report']} and its tables and figures")
    return 0


def _add_study_options(parser, config_help: str, config_default) -> None:
    from bayesik.study.configs import CONFIG_NAMES

    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--n", type=_positive_int, default=1000, help="simulations per model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", choices=CONFIG_NAMES, default=config_default, help=config_help)
    parser.add_argument(
        "--resume", action="store_true", help="continue a killed run in the same folder"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="bayesik", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="LS-IK on simulated poses: estimates and their errors")
    demo.add_argument("--model", choices=MODEL_NAMES, default="chain3")
    demo.add_argument("--n", type=_positive_int, default=1000)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(run=_demo)
    study = sub.add_parser("study", help="Monte Carlo study of one model: LS-IK vs B-IK")
    study.add_argument("--model", choices=MODEL_NAMES, required=True)
    _add_study_options(study, "what the estimators may take from the truth", "truth-blind")
    study.set_defaults(run=_study)
    reproduce = sub.add_parser(
        "reproduce", help="every model under every configuration: the paper's tables and figures"
    )
    _add_study_options(reproduce, "run only this configuration (default: all three)", None)
    reproduce.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="studies run at once, one process each (default: one per core, at most 2)",
    )
    reproduce.set_defaults(run=_reproduce)
    from bayesik.cli_fit import add_fit_command

    add_fit_command(sub)
    from bayesik.cli_bench import add_bench_command

    add_bench_command(sub)
    from bayesik.cli_validate import add_validate_command

    add_validate_command(sub)
    return parser


INTERRUPTED = {
    "study": "interrupted; rerun with --resume to continue where it stopped",
    "reproduce": "interrupted; rerun with --resume to continue where it stopped",
    "fit": "interrupted; nothing was written (fit writes its outputs all at once, at the end)",
}
"""What Ctrl-C leaves behind, by command (others: just ``interrupted``)."""


def main(argv: list[str] | None = None) -> int:
    from bayesik.study.files import StudyInputError

    args = None
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as problem:
        print(str(problem).splitlines()[0], file=sys.stderr)
        return 2
    except StudyInputError as problem:
        print(f"bayesik: {str(problem).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(INTERRUPTED.get(getattr(args, "command", None), "interrupted"), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
