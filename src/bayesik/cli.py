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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="bayesik", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="LS-IK on simulated poses: estimates and their errors")
    demo.add_argument("--model", choices=MODEL_NAMES, default="chain3")
    demo.add_argument("--n", type=_positive_int, default=1000)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(run=_demo)
    from bayesik.cli_fit import add_fit_command

    add_fit_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as problem:
        print(str(problem).splitlines()[0], file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
