"""Shared plumbing for the Hydra entry points: one-line errors for bad input."""

from __future__ import annotations

import functools
import sys

from torchrl_uap.errors import UserInputError

__all__ = ["one_line_errors"]


def one_line_errors(fn):
    """Turn :class:`~torchrl_uap.errors.UserInputError` into ``error: <message>`` on stderr and exit 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UserInputError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)

    return wrapper
