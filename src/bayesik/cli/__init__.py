"""The ``bayesik`` command: thin subcommands over the library.

One module per subcommand (``demo``, ``study`` and ``reproduce``, ``fit``,
``batch``, ``calibrate``, ``bench``, ``validate``), each adding its parser and running one library
call; :mod:`._common` holds the argument types and the one error path (exit 2
with one line on bad usage or input). Only argument parsing happens at
import: each subcommand loads what it needs when it runs, so ``bayesik
--help`` loads no JAX, pandas or SciPy.
"""

from __future__ import annotations

from bayesik.cli import batch, bench, calibrate, demo, fit, study, validate
from bayesik.cli._common import Parser, UsageError, run, state_limits

__all__ = ["UsageError", "build_parser", "console_main", "main"]


def build_parser() -> Parser:
    parser = Parser(prog="bayesik", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--debug",
        action="store_true",
        help="anywhere on the line: let an unexpected error's traceback through (also "
        "BAYESIK_DEBUG=1)",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    demo.add_command(sub)
    study.add_commands(sub)
    fit.add_command(sub)
    batch.add_command(sub)
    calibrate.add_command(sub)
    bench.add_command(sub)
    validate.add_command(sub)
    state_limits(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``bayesik`` with ``argv`` (default: the process's arguments); returns the exit code."""
    return run(build_parser(), argv)


def console_main() -> None:
    """The ``bayesik`` command: :func:`main`, then exit. After Ctrl-C or SIGTERM
    (exit 130) the process ends at once, without the interpreter's teardown: JAX's
    threads may still be running a computation there, and tearing them down crashed
    the process (SIGSEGV) after the interrupted line was printed."""
    import os
    import sys

    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
