"""What every subcommand shares: argument types, the usage error, and the one error path.

Exit codes: 0 on success; 2 on bad usage or input (or a file system or memory
that refuses), with a one-line message on stderr and no traceback; 1 on an
unexpected error, one line too (the traceback with ``--debug``); 130 on Ctrl-C
or SIGTERM, with a line saying what it left.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import shlex
import signal
import sys
import threading


class UsageError(Exception):
    """Bad arguments: reported in one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`UsageError` (one line, exit 2)."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


INT_MAX = 2**31 - 1
"""The largest count or index any argument takes."""

SEED_MAX = 2**32 - 1
"""Seeds are 0 to this (what every random generator here takes whole)."""


def _whole(text: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"must be {low} to {high}, got {value}")
    return value


def positive_int(text: str) -> int:
    """A count: 1 to :data:`INT_MAX`."""
    return _whole(text, 1, INT_MAX)


def non_negative_int(text: str) -> int:
    """An index or a count that may be 0: 0 to :data:`INT_MAX`."""
    return _whole(text, 0, INT_MAX)


def seed_int(text: str) -> int:
    """A seed: 0 to :data:`SEED_MAX`."""
    return _whole(text, 0, SEED_MAX)


positive_int.limits = f"1 to {INT_MAX}"
non_negative_int.limits = f"0 to {INT_MAX}"
seed_int.limits = f"0 to {SEED_MAX}"


def count_up_to(high: int):
    """An argument type for a count of 1 to ``high`` (a size that must fit in memory
    and time: ``--n``)."""

    def count(text: str) -> int:
        return _whole(text, 1, high)

    count.__name__ = f"count_up_to_{high}"
    count.limits = f"1 to {high}"
    return count


def positive_up_to(high: float):
    """An argument type: a number more than 0 and at most ``high`` (NaN and infinities
    refused), its limits stated as ``limits``."""
    limits = f"more than 0, at most {high:.0f}"

    def number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not 0 < value <= high:  # NaN fails too
            raise argparse.ArgumentTypeError(f"must be {limits}")
        return value

    number.limits = limits
    return number


LENGTH_MAX_MM = 1e6
"""The longest length in mm an argument takes (a kilometre)."""

RATE_MAX_HZ = 1e5
"""The highest frame rate an argument takes (motion capture runs to a few kHz)."""

length_mm = positive_up_to(LENGTH_MAX_MM)
"""A length in mm."""
rate_hz = positive_up_to(RATE_MAX_HZ)
"""A frame rate in Hz."""


def state_limits(parser: argparse.ArgumentParser) -> None:
    """Put each bounded argument's limits in its ``--help`` text, in every subcommand
    (the types carry them as ``limits``), where the help does not state them yet."""
    for action in parser._actions:
        limits = getattr(action.type, "limits", None)
        if limits and limits not in (action.help or ""):
            action.help = f"{action.help}; {limits}" if action.help else limits
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                state_limits(sub)


def out_path(text: str) -> str:
    """An output path: not empty (an empty one would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; name a folder (. for this one)")
    return text


def add_seed(parser, what: str = "seed") -> None:
    parser.add_argument("--seed", type=seed_int, default=0, help=f"{what} (default 0)")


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


DEBUG_VARIABLE = "BAYESIK_DEBUG"
"""``BAYESIK_DEBUG=1`` (or ``--debug``) lets an unexpected error's traceback through."""


class _Interrupts:
    """SIGINT and SIGTERM as KeyboardInterrupt, delivered until one lands.

    Python drops an exception raised in a signal handler that runs inside a
    callback (JAX's garbage-collection callback is one), so a single Ctrl-C
    could be swallowed and the run go on to exit 0. After the first signal a
    thread sends it again every 0.2 s until the interrupt is handled.
    """

    def __init__(self):
        self.pending = threading.Event()
        self.handled = threading.Event()
        self.thread = None

    def handler(self, signum, frame):
        if self.handled.is_set():
            return
        if not self.pending.is_set():
            self.pending.set()
            self.thread = threading.Thread(target=self._resend, args=(signum,), daemon=True)
            self.thread.start()
        raise KeyboardInterrupt

    def _resend(self, signum) -> None:
        while not self.handled.wait(0.2):
            os.kill(os.getpid(), signum)

    def done(self) -> None:
        self.handled.set()
        if self.thread is not None:
            self.thread.join()


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM (what a scheduler or ``kill`` sends) handled as Ctrl-C, and either
    delivered until it lands (:class:`_Interrupts`): the same clean-up runs and
    the same line is printed. Only in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    interrupts = _Interrupts()
    previous = {
        signum: signal.signal(signum, interrupts.handler)
        for signum in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield
    finally:
        interrupts.done()
        for signum, handler in previous.items():
            signal.signal(signum, handler)


_WRITE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}
"""Errors only writing raises: without a file name, the output folder is named."""


def _os_message(problem: OSError, out=None) -> str:
    if problem.filename:
        where = f" ({problem.filename})"
    elif problem.errno in _WRITE_ERRORS and out:
        where = f" (writing to {out})"
    else:
        where = ""
    reason = problem.strerror or str(problem) or type(problem).__name__
    return f"{reason}{where}"


def run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse ``argv`` and run its subcommand through the one error path.

    Bad usage or input, a file system that refuses (full, read-only, a name
    too long), memory that runs out or input nested too deeply: one line on
    stderr, exit 2. Anything else: one line, exit 1, and its traceback only
    under ``--debug`` or ``BAYESIK_DEBUG=1``. Ctrl-C or SIGTERM: exit 130.
    """
    from bayesik.io.errors import BadInput, bad_input_message

    args = None
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv or os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")
    argv = [arg for arg in argv if arg != "--debug"]  # taken anywhere on the line

    def prefix() -> str:
        command = getattr(args, "command", None)
        return f"bayesik {command}" if command else "bayesik"

    try:
        with sigterm_as_interrupt():
            args = parser.parse_args(argv)
            args.command_line = shlex.join(["bayesik", *argv])
            return args.run(args)
    except UsageError as problem:
        print(str(problem).splitlines()[0], file=sys.stderr)
        return 2
    except BadInput as problem:
        print(f"{prefix()}: {bad_input_message(problem)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(INTERRUPTED.get(getattr(args, "command", None), "interrupted"), file=sys.stderr)
        return 130
    except OSError as problem:  # the disk is full, read-only, a name too long...
        if debug:
            raise
        print(f"{prefix()}: {_os_message(problem, getattr(args, 'out', None))}", file=sys.stderr)
        return 2
    except MemoryError:
        if debug:
            raise
        print(f"{prefix()}: out of memory; try a smaller --n or --chunk-frames", file=sys.stderr)
        return 2
    except RecursionError:
        if debug:
            raise
        print(f"{prefix()}: input nested too deeply to read", file=sys.stderr)
        return 2
    except Exception as problem:
        if debug:
            raise
        text = str(problem).strip().splitlines()
        detail = f": {text[0]}" if text else ""
        print(
            f"{prefix()}: internal error, {type(problem).__name__}{detail} (rerun with "
            f"--debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1
