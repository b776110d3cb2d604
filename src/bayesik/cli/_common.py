"""What every subcommand shares: argument types, the usage error, and the one error path.

Exit codes: 0 on success; 2 on bad usage or input, with a one-line message on
stderr and no traceback; 130 on Ctrl-C, with a line saying what it left.
"""

from __future__ import annotations

import argparse
import shlex
import sys


class UsageError(Exception):
    """Bad arguments: reported in one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`UsageError` (one line, exit 2)."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def add_quiet(parser, what: str = "no progress bar") -> None:
    parser.add_argument("--quiet", action="store_true", help=what)


def add_overwrite(parser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an output folder that already holds files (otherwise it is refused)",
    )


INTERRUPTED = {
    "study": "interrupted; rerun with --resume to continue where it stopped",
    "reproduce": "interrupted; rerun with --resume to continue where it stopped",
    "fit": "interrupted; nothing was written (fit writes its outputs all at once, at the end)",
}
"""What Ctrl-C leaves behind, by command (others: just ``interrupted``)."""


def run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse ``argv`` and run its subcommand through the one error path."""
    from bayesik.io.errors import BadInput, bad_input_message

    args = None
    try:
        args = parser.parse_args(argv)
        args.command_line = shlex.join(["bayesik", *(sys.argv[1:] if argv is None else argv)])
        return args.run(args)
    except UsageError as problem:
        print(str(problem).splitlines()[0], file=sys.stderr)
        return 2
    except BadInput as problem:
        command = getattr(args, "command", None)
        prefix = f"bayesik {command}" if command else "bayesik"
        print(f"{prefix}: {bad_input_message(problem)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(INTERRUPTED.get(getattr(args, "command", None), "interrupted"), file=sys.stderr)
        return 130
