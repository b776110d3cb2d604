"""``bayesik validate``: run the statistical-validity checks and write ``validate.md``.

A thin layer over :func:`bayesik.validate.report.run_validation`: nothing is
written unless every check ran.
"""

from __future__ import annotations

import sys

from bayesik.cli._common import add_overwrite, add_quiet, add_seed, count_up_to, out_path


def add_command(subparsers) -> None:
    validate = subparsers.add_parser(
        "validate",
        help="check that the numbers are right: efficiency, calibration, SBC, samplers, geometry",
        description="Run every validation check; write DIR/validate.md with tables and figures.",
    )
    validate.add_argument(
        "--out", required=True, type=out_path, help="output folder (created if needed)"
    )
    validate.add_argument(
        "--n",
        type=count_up_to(100_000),
        default=None,
        help="simulations per model for calibration, SBC and priors, 1 to 100000 (default "
        "1000; quick 40)",
    )
    add_seed(validate)
    validate.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    add_overwrite(validate)
    add_quiet(validate, "no progress messages")
    validate.set_defaults(run=run)


def run(args) -> int:
    from bayesik.io.output import folder_lock
    from bayesik.io.tables import markdown_table, read_csv
    from bayesik.validate.report import run_validation

    with folder_lock(args.out, "validate"):
        written = run_validation(
            args.out,
            n=args.n,
            seed=args.seed,
            quick=args.quick,
            progress=not args.quiet,
            command=args.command_line,
            overwrite=args.overwrite,
            log=lambda message: print(message, file=sys.stderr),
        )
    verdicts = read_csv(written["verdicts.csv"])
    print(markdown_table(verdicts[["check", "result", "passed"]]))
    print(f"wrote {written['report']} and its figures and tables")
    return 0
