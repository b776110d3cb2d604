"""``bayesik demo``: every LS method on simulated poses, with median errors and times."""

from __future__ import annotations

from bayesik.cli._common import positive_int
from bayesik.models import MODEL_NAMES


def add_command(subparsers) -> None:
    demo = subparsers.add_parser(
        "demo", help="LS-IK on simulated poses: estimates and their errors"
    )
    demo.add_argument("--model", choices=MODEL_NAMES, default="chain3")
    demo.add_argument("--n", type=positive_int, default=1000)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(run=run)


def run(args) -> int:
    from bayesik.demo import demo_rows, format_demo

    print(format_demo(args.model, args.n, args.seed, demo_rows(args.model, args.n, args.seed)))
    return 0
