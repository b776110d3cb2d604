"""``bayesik demo``: every LS method on simulated poses, with median errors and times."""

from __future__ import annotations

from bayesik.cli._common import add_seed, count_up_to
from bayesik.models import MODEL_NAMES


def add_command(subparsers) -> None:
    demo = subparsers.add_parser(
        "demo", help="LS-IK on simulated poses: estimates and their errors"
    )
    demo.add_argument("--model", choices=MODEL_NAMES, default="chain3")
    demo.add_argument(
        "--n", type=count_up_to(1_000_000), default=1000, help="poses, 1 to 1000000 (default 1000)"
    )
    add_seed(demo)
    demo.set_defaults(run=run)


def run(args) -> int:
    from bayesik.demo import demo_rows, format_demo

    print(format_demo(args.model, args.n, args.seed, demo_rows(args.model, args.n, args.seed)))
    return 0
