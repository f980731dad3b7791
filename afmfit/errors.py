"""Exceptions that the CLI turns into one clear line and a non-zero exit code."""

import functools


class AfmfitError(Exception):
    """Base class: a problem the user can fix; the message says what, where and how."""

    exit_code = 2


class InputError(AfmfitError):
    """Bad or missing input: a file that cannot be read, a missing quantity, a bad option."""


class OutOfRangeError(AfmfitError):
    """A request outside the range a model or table covers; the message names the range."""


class TableError(AfmfitError):
    """A force table that is truncated, corrupted, foreign or of a newer schema."""


def friendly_errors(func):
    """Decorator for CLI commands: AfmfitError (and Ctrl-C) become one line on stderr and the
    error's exit code (130 for Ctrl-C), never a traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        import sys

        import click

        try:
            return func(*args, **kwargs)
        except AfmfitError as exc:
            click.echo(f"afmfit: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("afmfit: interrupted", err=True)
            sys.exit(130)

    return wrapper
