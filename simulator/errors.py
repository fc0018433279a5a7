"""Expected failures and how the command line reports them (``docs/reliability.md``).

An expected failure is bad input, not a bug: an invalid argument, a file that is missing, corrupt or not
what it claims to be, a folder that holds other results. Every ``doublespot`` command reports one as a
single line ``doublespot COMMAND: error: MESSAGE`` on stderr and exits with status 2
(:func:`simulator.cli.main`, which calls :func:`report`); ``doublespot --debug COMMAND ...`` adds the
traceback. The message names the argument, option, field or file at fault.

The classes below derive from :class:`ValueError` as well, so code that catches ``ValueError`` (as
the library did before these existed) keeps working.
"""
from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path
from typing import TextIO

__all__ = ["DoublespotError", "UsageError", "InputError", "ChecksumError", "RefusedError", "EXPECTED",
           "EXIT_ERROR", "check_output_folder", "format_error", "report"]

EXIT_ERROR = 2
"""Exit status of every expected failure (the status argparse uses for a bad command line)."""


class DoublespotError(Exception):
    """Base class of the expected failures of this package."""


class UsageError(DoublespotError, ValueError):
    """An argument, option or configuration field is invalid or contradicts another."""


class InputError(DoublespotError, ValueError):
    """An input file or folder is missing, unreadable, incomplete, corrupt or of another kind."""


class ChecksumError(InputError):
    """A file's content differs from the SHA-256 its manifest records (changed, truncated or stale)."""


class RefusedError(DoublespotError, ValueError):
    """The operation would overwrite or mix with results already on disk; nothing was changed."""


EXPECTED: tuple[type[BaseException], ...] = (DoublespotError, ValueError, OSError)
"""What :func:`simulator.cli.main` reports as one line: this package's errors, the ``ValueError`` of every
argument and input check, and the ``OSError`` family (missing file, permission, a folder where a file
was expected, a full disk)."""


def check_output_folder(path: str | os.PathLike, option: str = "--out") -> None:
    """Raise :class:`UsageError` naming ``option`` when ``path`` cannot become a folder (it, or the nearest
    part of it that exists, is a file); creates nothing, so a command can check before its long work."""
    path = Path(path)
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        what = "is a file" if probe == path else f"lies below {str(probe)!r}, which is a file"
        raise UsageError(f"{option} {str(path)!r} {what}, not a folder")


def format_error(command: str, error: BaseException) -> str:
    """``doublespot COMMAND: error: MESSAGE``, on one line (line breaks of the message become spaces)."""
    message = " ".join(str(error).split()) or type(error).__name__
    prefix = f"doublespot {command}" if command else "doublespot"
    return f"{prefix}: error: {message}"


def report(command: str, error: BaseException, debug: bool = False, stream: TextIO | None = None) -> int:
    """Print ``error`` for ``doublespot COMMAND`` (with its traceback when ``debug``); return :data:`EXIT_ERROR`."""
    stream = sys.stderr if stream is None else stream
    if debug:
        traceback.print_exception(error, file=stream)
    print(format_error(command, error), file=stream)
    return EXIT_ERROR
