"""Exceptions for bad user input. Command-line entry points print them as one line and exit 2."""

from __future__ import annotations

__all__ = ["ConfigError", "DatasetFormatError", "UserInputError"]


class UserInputError(ValueError):
    """Bad input from the user: the message names what is wrong and how to fix it."""


class ConfigError(UserInputError):
    """An invalid configuration value (unknown task, impossible size, ...)."""


class DatasetFormatError(UserInputError):
    """A dataset file that is missing, not HDF5, or not in robomimic's layout."""
