"""The record of one fitted curve (:class:`FitResult`) and the plain-JSON conversion of values.

SI units throughout. A :class:`FitResult` is frozen: the stages of
:mod:`afmfit.fitting.pipeline` build it by replacement (:meth:`FitResult.with_changes`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["FitResult"]


def _is_plain(v) -> bool:
    return isinstance(v, str | int | float | bool | type(None) | np.floating | np.integer)


def _jsonable(obj):
    """Plain-Python, JSON-serialisable copy (NaN/inf -> None, arrays -> lists)."""
    kind = type(obj)  # the common plain cases first: a row holds a few hundred values
    if kind is float:
        return obj if math.isfinite(obj) else None
    if kind is str or obj is None:
        return obj
    if kind is dict:
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f" and obj.ndim == 1:
            return [v if math.isfinite(v) else None for v in obj.tolist()]
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj



@dataclass(frozen=True)
class FitResult:
    """What ``afmfit fit`` reports for one curve (SI). ``to_dict()`` has stable keys.

    `interval_*` are ``[low, high]`` at `interval_level` of the kind `interval_method`
    (see the module docstring); `corr_E_t` the correlation of E and t in the fit; `tau` =
    t/(r E*); `a`, `b`, `se_a`, `se_b` the power law on 0 < δ ≤ `powerlaw_delta_max_m`;
    `error` is None when the curve was fitted, else the message of the stage that stopped
    it (`error_stage`; the stages before it keep their results). `errors` maps every failed
    stage to its message (a failed side stage does not set `error`). `quality` is "good",
    "poor" (reasons in `quality_reasons`, from `residual_stats`, the adhesion, the onset
    sensitivity and `at_bound`) or "failed"; `sneddon_interval_E_Pa` the Sneddon fit's
    interval; `fit_bounds` the SI bounds of the main fit; `bound_message` what a fit that
    ran to a bound suggests.
    """

    label: str = ""
    solved_for: list[str] = field(default_factory=list)
    model: str = ""
    r_m: float | None = None
    nu: float | None = None
    E_Pa: float | None = None
    t_N_per_m: float | None = None
    se_E_Pa: float | None = None
    se_t_N_per_m: float | None = None
    se_r_m: float | None = None
    interval_E_Pa: list[float] | None = None
    interval_t_N_per_m: list[float] | None = None
    interval_r_m: list[float] | None = None
    interval_method: dict[str, str] = field(default_factory=dict)
    interval_level: float | None = None
    corr_E_t: float | None = None
    corr: dict[str, Any] = field(default_factory=dict)
    variance_inflation: dict[str, float] = field(default_factory=dict)
    hertz_E_Pa: float | None = None
    sneddon_E_Pa: float | None = None
    a: float | None = None
    b: float | None = None
    se_a: float | None = None
    se_b: float | None = None
    powerlaw_delta_max_m: float | None = None
    tau: float | None = None
    tau_eq3: float | None = None
    contact_point_m: float | None = None
    se_contact_point_m: float | None = None
    contact_method: str = "fit"
    rms_N: float | None = None
    r2: float | None = None
    n_points: int | None = None
    warnings: list[str] = field(default_factory=list)
    onset_sensitivity: dict[str, Any] = field(default_factory=dict)
    apparent_E: dict[str, Any] = field(default_factory=dict)
    adhesion: dict[str, Any] = field(default_factory=dict)
    sneddon_interval_E_Pa: list[float] | None = None
    sneddon_se_E_Pa: float | None = None
    sneddon_rms_N: float | None = None
    sneddon_n_points: int | None = None
    sneddon_contact_point_m: float | None = None
    quality: str | None = None
    quality_reasons: list[str] = field(default_factory=list)
    residual_stats: dict[str, Any] = field(default_factory=dict)
    at_bound: list[str] = field(default_factory=list)
    fit_bounds: dict[str, Any] = field(default_factory=dict)
    bound_message: str | None = None
    errors: dict[str, str] = field(default_factory=dict)
    error: str | None = None
    error_stage: str | None = None

    def with_changes(self, **changes) -> FitResult:
        """A copy with `changes` (what :func:`dataclasses.replace` returns, without running
        ``__init__`` over all its fields: the stages replace the result a dozen times a
        curve)."""
        unknown = changes.keys() - self.__dataclass_fields__.keys()
        if unknown:
            raise TypeError(f"FitResult has no field {', '.join(sorted(unknown))}")
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new

    def to_dict(self) -> dict[str, Any]:
        """Every field, plain and JSON-able (NaN and inf as None)."""
        return _jsonable({k: getattr(self, k) for k in self.__dataclass_fields__})

