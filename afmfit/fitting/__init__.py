"""Fitting force curves: force models, bounded engine, intervals, diagnostics, stages of a curve.

The stages of one curve are :mod:`~afmfit.fitting.pipeline` (:func:`fit_curve`) and
:mod:`~afmfit.fitting.row` (its row), with :mod:`~afmfit.fitting.result`,
:mod:`~afmfit.fitting.quality`, :mod:`~afmfit.fitting.stages`; the options are
:mod:`~afmfit.fitting.settings`, the row's fields :mod:`~afmfit.fitting.schema`.
Transitional: the rest still lives in :mod:`afmfit.fitting.core` and is reached through here.
"""

from . import core as _core
from .core import *  # noqa: F401,F403  (transitional)
from .core import __all__ as _core_all
from .pipeline import fit_curve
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

__all__ = [*_core_all, "FitResult", "FitSettings", "fit_curve", "fit_quality",
           "residual_stats", "run_stage", "stage_message", "STAGE_EXCEPTIONS",
           "QUALITY_AUTOCORR_EXCESS", "QUALITY_CHI2_MAX", "QUALITY_CONTACT_SE_MAX",
           "QUALITY_ONSET_FACTOR", "QUALITY_R2_MIN"]


def __getattr__(name):  # transitional: any other name of core, private ones included
    try:
        return getattr(_core, name)
    except AttributeError:
        raise AttributeError(f"module 'afmfit.fitting' has no attribute {name!r}") from None
