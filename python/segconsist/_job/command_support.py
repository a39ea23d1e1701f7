"""What the benchmark subcommands (``davis``, ``mots``) share: exit statuses, the threads
option, and how an error becomes one line on stderr and an exit status."""

from __future__ import annotations

import argparse
import sys

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

#: The errors a subcommand reports as one line rather than a traceback.
REPORTED = (KeyboardInterrupt, FileNotFoundError, ValueError, OSError, ImportError)


def positive_int(text: str) -> int:
    """An argparse type: an integer of 1 or more (the ``--threads`` option)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be 1 or more")
    return value


def add_threads_option(parser: argparse.ArgumentParser) -> None:
    """The ``--threads N`` option of the subcommands that decode and count frames."""
    parser.add_argument(
        "--threads",
        type=positive_int,
        metavar="N",
        help="threads for decoding and counting (default: every core)",
    )


def error_status(error: BaseException, *, interrupted: str = "interrupted") -> int:
    """Print ``error`` as one ``segconsist: ...`` line on stderr; return the exit status."""
    if isinstance(error, KeyboardInterrupt):
        print(f"\nsegconsist: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if isinstance(error, ImportError):
        print(f"segconsist: error: {error} (pip install 'segconsist[cli]')", file=sys.stderr)
    elif isinstance(error, OSError) and not isinstance(error, FileNotFoundError):
        where = f": {error.filename}" if error.filename else ""
        print(f"segconsist: error: {error.strerror or error}{where}", file=sys.stderr)
    else:
        print(f"segconsist: error: {error}", file=sys.stderr)
    return EXIT_ERROR
