"""Exceptions that the CLI turns into one clear line and a non-zero exit code."""


class AfmfitError(Exception):
    """Base class: a problem the user can fix; the message says what, where and how."""

    exit_code = 2


class InputError(AfmfitError):
    """Bad or missing input: a file that cannot be read, a missing quantity, a bad option."""


class OutOfRangeError(AfmfitError):
    """A request outside the range a model or table covers; the message names the range."""


class TableError(AfmfitError):
    """A force table that is truncated, corrupted, foreign or of a newer schema."""
