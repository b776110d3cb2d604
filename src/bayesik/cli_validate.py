"""``bayesik validate``: run the statistical-validity checks and write ``validate.md``.

A thin layer over :func:`bayesik.validate.report.run_validation`; bad arguments
exit 2 with one line (through the CLI's ``_Parser``), an unwritable folder too
(``StudyInputError``), and nothing is written unless every check ran.
"""

from __future__ import annotations

import argparse
import sys


def add_validate_command(subparsers) -> argparse.ArgumentParser:
    """Add the ``validate`` subcommand to the ``bayesik`` parser's ``subparsers``."""
    from bayesik.cli import _positive_int

    validate = subparsers.add_parser(
        "validate",
        help="check that the numbers are right: efficiency, calibration, SBC, samplers, geometry",
        description="Run every validation check; write DIR/validate.md with tables and figures.",
    )
    validate.add_argument("--out", required=True, help="output folder (created if needed)")
    validate.add_argument(
        "--n",
        type=_positive_int,
        default=None,
        help="simulations per model for calibration, SBC and priors (default 1000; quick 40)",
    )
    validate.add_argument("--seed", type=int, default=0)
    validate.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    validate.add_argument("--quiet", action="store_true", help="no progress messages")
    validate.set_defaults(run=run_validate)
    return validate


def run_validate(args) -> int:
    """Run ``bayesik validate``; prints the summary table."""
    from bayesik.study.files import markdown_table, read_csv
    from bayesik.validate.report import run_validation

    from_shell = sys.argv[1:2] == ["validate"]
    command = "bayesik " + " ".join(sys.argv[1:]) if from_shell else "bayesik validate"

    def log(message):
        print(message, file=sys.stderr)

    written = run_validation(
        args.out,
        n=args.n,
        seed=args.seed,
        quick=args.quick,
        progress=not args.quiet,
        command=command,
        log=log,
    )
    verdicts = read_csv(written["verdicts.csv"])
    print(markdown_table(verdicts[["check", "result", "passed"]]))
    print(f"wrote {written['report']} and its figures and tables")
    return 0
