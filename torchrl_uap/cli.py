"""Shared plumbing for the entry points: one-line errors for bad input, progress lines as they happen."""

from __future__ import annotations

import functools
import sys

from torchrl_uap.errors import UserInputError

__all__ = ["one_line_errors"]


def one_line_errors(fn):
    """Turn :class:`~torchrl_uap.errors.UserInputError` into ``error: <message>`` on stderr and exit 2.

    Standard output is line-buffered for the call, so a log file (``... > run.log``) shows each
    progress line (a finished cell, an attack epoch) when it is printed, not a block later.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if hasattr(sys.stdout, "reconfigure"):
            sys.stdout.reconfigure(line_buffering=True)
        try:
            return fn(*args, **kwargs)
        except UserInputError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)

    return wrapper
