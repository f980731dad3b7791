"""Fitting force curves: force models, bounded engine, intervals, diagnostics, stages of a curve.

Modules, one concept each: :mod:`.models` (the ForceModel protocol, its registry, the built-in
laws), :mod:`.problem` (residuals in scaled, bounded parameters), :mod:`.engine` (the one
Gauss–Newton / least-squares engine), :mod:`.start` (Hertz scan, start values),
:mod:`.modelfit` (:func:`fit_model`), :mod:`.intervals`, :mod:`.refits` (onset-held re-fits),
:mod:`.diagnostics`, :mod:`.fits` (convenience fits), :mod:`.data` (curves as fit input);
:mod:`.settings` (:class:`FitSettings`), :mod:`.schema` (the row's fields), :mod:`.pipeline`
(:func:`fit_curve`, the stages of one curve), :mod:`.row` (its row), :mod:`.result`,
:mod:`.quality`, :mod:`.stages`. Method: docs/method/fitting-engine.md, docs/method/pipeline.md.
"""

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
from .pipeline import fit_curve
from .problem import PHYSICAL_BOUNDS, POSITIVE_PARAMS
from .quality import (
    QUALITY_AUTOCORR_EXCESS,
    QUALITY_CHI2_MAX,
    QUALITY_CONTACT_SE_MAX,
    QUALITY_ONSET_FACTOR,
    QUALITY_R2_MIN,
    fit_quality,
    residual_stats,
)
from .result import FitResult
from .settings import FitSettings
from .stages import STAGE_EXCEPTIONS, run_stage, stage_message

__all__ = [
    "POSITIVE_PARAMS", "PHYSICAL_BOUNDS", "INTERVAL_METHODS", "ADHESION_WARN_FRACTION",
    "DEFAULT_SHIFTS", "STAGE_EXCEPTIONS", "QUALITY_AUTOCORR_EXCESS", "QUALITY_CHI2_MAX",
    "QUALITY_CONTACT_SE_MAX", "QUALITY_ONSET_FACTOR", "QUALITY_R2_MIN",
    "ModelFit", "FitResult", "FitSettings", "Eq3Check", "ForceModel",
    "register_model", "get_model", "available_models", "as_force_model", "model_gradient",
    "hertz_model", "sneddon_model", "tension_first_order_model",
    "powerlaw", "hertz_E_Pa", "sneddon_E_Pa", "fit_model", "fit_window", "noise_shift_m",
    "onset_sensitivity", "apparent_E", "adhesion_check", "seed_eq3_crosscheck",
    "fit_curve", "fit_quality", "residual_stats", "run_stage", "stage_message",
]
