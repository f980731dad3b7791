"""Fitting force curves: force models, bounded engine, intervals, diagnostics, stages of a curve.

Modules: :mod:`.models` (ForceModel protocol, registry, built-in laws), :mod:`.engine` (the
bounded Gauss–Newton / least-squares engine), :mod:`.problem` (residuals in scaled
parameters), :mod:`.start` (Hertz scan, start values), :mod:`.modelfit` (:func:`fit_model`),
:mod:`.intervals`, :mod:`.refits` (onset-held re-fits), :mod:`.diagnostics`, :mod:`.fits`
(convenience fits); the result record and the stages of one curve are still in :mod:`.core`
(reached through the transitional fall-back below).
"""

from . import core as _core
from .core import FitResult, fit_curve
from .data import fit_window
from .diagnostics import (
    ADHESION_WARN_FRACTION,
    DEFAULT_SHIFTS,
    Eq3Check,
    adhesion_check,
    apparent_E,
    noise_shift_m,
    onset_sensitivity,
    seed_eq3_crosscheck,
)
from .fits import hertz_E_Pa, powerlaw, sneddon_E_Pa
from .modelfit import INTERVAL_METHODS, ModelFit, fit_model
from .models import (
    ForceModel,
    as_force_model,
    available_models,
    get_model,
    hertz_model,
    model_gradient,
    register_model,
    sneddon_model,
    tension_first_order_model,
)
from .problem import PHYSICAL_BOUNDS, POSITIVE_PARAMS

__all__ = [
    "POSITIVE_PARAMS",
    "PHYSICAL_BOUNDS",
    "INTERVAL_METHODS",
    "ADHESION_WARN_FRACTION",
    "DEFAULT_SHIFTS",
    "ModelFit",
    "FitResult",
    "Eq3Check",
    "ForceModel",
    "register_model",
    "get_model",
    "available_models",
    "as_force_model",
    "model_gradient",
    "hertz_model",
    "sneddon_model",
    "tension_first_order_model",
    "powerlaw",
    "hertz_E_Pa",
    "sneddon_E_Pa",
    "fit_model",
    "fit_window",
    "noise_shift_m",
    "onset_sensitivity",
    "apparent_E",
    "adhesion_check",
    "seed_eq3_crosscheck",
    "fit_curve",
]

_PRIVATE_HOMES = ("core", "intervals", "problem", "engine", "data", "refits", "start")


def __getattr__(name):  # transitional: other names of core and the new modules, private too
    import importlib

    for mod in _PRIVATE_HOMES:
        m = _core if mod == "core" else importlib.import_module(f"{__name__}.{mod}")
        if hasattr(m, name):
            return getattr(m, name)
    raise AttributeError(f"module 'afmfit.fitting' has no attribute {name!r}")
