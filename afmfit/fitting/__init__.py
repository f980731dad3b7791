"""Fitting force curves: force models, bounded engine, intervals, diagnostics, stages of a curve.

Transitional layout (issue 12): everything still lives in :mod:`afmfit.fitting.core` and is
reached through here; the refactor moves it into one module per concept, empties ``core`` and
replaces the fall-back below by explicit exports.
"""

from . import core as _core
from .core import *  # noqa: F401,F403  (transitional)
from .core import __all__  # noqa: F401


def __getattr__(name):  # transitional: any other name of core, private ones included
    try:
        return getattr(_core, name)
    except AttributeError:
        raise AttributeError(f"module 'afmfit.fitting' has no attribute {name!r}") from None
