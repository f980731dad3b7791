"""Fitting force curves: the summary record of one curve and :func:`fit_curve`'s stages.

SI units throughout (m, N, Pa, N/m). The force models, the engine, the start values, the
intervals, the diagnostics and the convenience fits live in their own modules of
:mod:`afmfit.fitting` (method: docs/method/fitting-engine.md); this module holds the result
record, the stages of one curve and the quality verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from afmfit.curves import contact_point
from afmfit.errors import AfmfitError, InputError

from .data import CurveLike, _Data, _data, _retract_of, fit_window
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
from .fits import _matched_E, hertz_E_Pa, powerlaw, sneddon_E_Pa
from .modelfit import INTERVAL_METHODS, ModelFit, fit_model
from .models import hertz_model, sneddon_model, tension_first_order_model
from .problem import PHYSICAL_BOUNDS, POSITIVE_PARAMS

__all__ = [
    "POSITIVE_PARAMS",
    "INTERVAL_METHODS",
    "ModelFit",
    "FitResult",
    "Eq3Check",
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

ModelFn = Callable[..., np.ndarray]

# --------------------------------------------------------------------------------------
# the summary record and the one-call fit
# --------------------------------------------------------------------------------------
def _is_plain(v) -> bool:
    return isinstance(v, str | int | float | bool | type(None) | np.floating | np.integer)


def _jsonable(obj):
    """Plain-Python, JSON-serialisable copy (NaN/inf -> None, arrays -> lists)."""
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


@dataclass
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
    quality: str | None = None
    quality_reasons: list[str] = field(default_factory=list)
    residual_stats: dict[str, Any] = field(default_factory=dict)
    at_bound: list[str] = field(default_factory=list)
    fit_bounds: dict[str, Any] = field(default_factory=dict)
    bound_message: str | None = None
    errors: dict[str, str] = field(default_factory=dict)
    error: str | None = None
    error_stage: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return _jsonable({k: getattr(self, k) for k in self.__dataclass_fields__})


_SI_KEY = {"E": "E_Pa", "t": "t_N_per_m", "r": "r_m"}


def fit_curve(
    data: CurveLike,
    *,
    r: float,
    nu: float = 0.5,
    solve_for: Sequence[str] = ("E",),
    model: ModelFn | None = None,
    model_name: str | None = None,
    model_kwargs: Mapping[str, Any] | None = None,
    E: float | None = None,
    t: float | None = None,
    onset: str | float = "fit",
    interval: str = "jacobian",
    level: float = 0.95,
    delta_max: float | None = None,
    delta_min: float | None = None,
    powerlaw_delta_max: float | None = None,
    sensitivity_shifts: Sequence[float] = DEFAULT_SHIFTS,
    sensitivity_shift_m: float | None = None,
    retract: CurveLike | None = None,
    label: str | None = None,
    on_error: str = "raise",
    spring_constant: float | None = None,
) -> FitResult:
    """Everything ``afmfit fit`` reports for one curve, as a :class:`FitResult`.

    `solve_for`: subset of ``("E", "t", "r")`` fitted with `model` (signature
    ``model(delta, r, E, t, nu, **model_kwargs)``, e.g. a force table's ``force``); the
    others are held at `r`, `E`, `t` (t default 0). Without `model`, Sneddon (t = 0).
    `r` is also the start value when r is solved for. `onset`: ``'fit'`` (contact point a
    free parameter of each fit), a method of :func:`afmfit.curves.contact_point`, or a
    tip position in m (held). `delta_max`: deepest indentation fitted (default: all);
    `delta_min`: shallowest (contact points above it are left out of the model fits, not of
    the power law, whose range is its own).
    `on_error`: ``'raise'`` or ``'record'`` (return a FitResult with `error` set).
    `spring_constant` [N/m]: the cantilever's, for the expected contact noise of the
    quality verdict (default: a Curve's own, else unknown).

    Stages (:func:`run_stage`): preprocess, onset, hertz, sneddon, model, intervals,
    power_law, sensitivity, apparent_E, adhesion, quality; a failed one is recorded in
    `errors`; only preprocess, onset, model (and sneddon when it is the model) stop the
    fit (`error`, `error_stage`), the others' results kept.
    """
    try:
        res = _fit_curve(
            data, r=r, nu=nu, solve_for=solve_for, model=model, model_name=model_name,
            model_kwargs=model_kwargs, E=E, t=t, onset=onset, interval=interval, level=level,
            delta_max=delta_max, delta_min=delta_min, powerlaw_delta_max=powerlaw_delta_max,
            sensitivity_shifts=sensitivity_shifts, sensitivity_shift_m=sensitivity_shift_m,
            retract=retract, label=label,
            spring_constant=spring_constant if spring_constant is not None else getattr(
                data, "spring_constant", None),
        )
    except AfmfitError as exc:
        if on_error != "record":
            raise
        stage = getattr(exc, "stage", "settings")
        return FitResult(label=label or "", solved_for=list(solve_for), error=str(exc),
                         error_stage=stage, errors={stage: str(exc)}, quality="failed",
                         quality_reasons=[f"stopped at {stage}: {exc}"])
    if res.error and on_error != "record":
        raise InputError(res.error)
    return res


class _StageFailed(AfmfitError):
    """A stage the asked-for answer needs has failed (its message is in `errors`)."""

    def __init__(self, stage: str, message: str):
        super().__init__(message)
        self.stage = stage


#: exceptions a stage turns into its `errors` entry (anything else is a bug, left to the
#: batch's last-resort handler)
STAGE_EXCEPTIONS = (AfmfitError, ArithmeticError, ValueError, IndexError,
                    np.linalg.LinAlgError)


def stage_message(exc: BaseException) -> str:
    """One line for a failed stage: the message of an AfmfitError as it is, of anything
    else its text (never its type name: the row is read by users, not debuggers)."""
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, AfmfitError):
        return msg or "failed"
    if isinstance(exc, OverflowError | FloatingPointError | ZeroDivisionError):
        return "a value ran out of the floating-point range" + (f" ({msg})" if msg else "")
    if isinstance(exc, np.linalg.LinAlgError):
        return "the parameters are not determined by this curve (singular system)"
    return f"could not be computed ({msg[:200]})" if msg else "could not be computed"


def run_stage(errors: dict[str, str], name: str, fn: Callable[[], Any],
              required: bool = False) -> Any:
    """``fn()`` with numpy's floating-point warnings off; on failure record
    ``errors[name]`` and return None, or raise :class:`_StageFailed` when `required` (a
    required stage lets an unexpected exception, a bug, through to the caller)."""
    try:
        with np.errstate(all="ignore"):
            return fn()
    except STAGE_EXCEPTIONS as exc:
        errors[name] = stage_message(exc)
        if required:
            raise _StageFailed(name, errors[name]) from None
        return None
    except Exception as exc:  # noqa: BLE001 - a failing side stage never costs the result
        if required:
            raise
        errors[name] = stage_message(exc)
        return None


# --------------------------------------------------------------------------------------
# fit quality
# --------------------------------------------------------------------------------------
#: below this R² the model explains too little of the force to be trusted
QUALITY_R2_MIN = 0.95
#: above this reduced χ² (residuals in units of the baseline noise) the misfit is well
#: beyond the noise: in contact the noise is only (1 + S/k) ~ 1.2 x the baseline's
QUALITY_CHI2_MAX = 4.0
#: lag-1 autocorrelation of the contact residuals above the baseline's own by more than
#: this: the residuals have a shape (the model misses a feature), not just noise
QUALITY_AUTOCORR_EXCESS = 0.5
#: a parameter whose onset-sensitivity slope (±1 unit shift) times the contact point's
#: uncertainty exceeds this multiple of its interval half-width depends on the onset more
#: than its interval says (the interval's linearisation does not hold)
QUALITY_ONSET_FACTOR = 1.0
#: a fitted contact point whose standard error exceeds this many noise widths (the onset
#: sensitivity's unit shift) is not located by the curve
QUALITY_CONTACT_SE_MAX = 100.0


def _lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation of x (NaN for fewer than 8 values or a constant x)."""
    x = np.asarray(x, dtype=float)
    if x.size < 8:
        return float("nan")
    x = x - x.mean()
    den = float(x @ x)
    return float(x[1:] @ x[:-1]) / den if den > 0 else float("nan")


def _contact_residuals(data: _Data, model, params, z0, delta_max, delta_min):
    """(residuals in contact, residuals of the non-contact part [N], the model's contact
    stiffness dF/dδ at the contact points [N/m]) of the fit."""
    keep = fit_window(data.z, z0, delta_max, delta_min)
    z, f = data.z[keep], data.f[keep]
    delta = z0 - z
    m = delta > 0
    pred = np.zeros(z.size)
    if np.any(m):
        pred[m] = np.asarray(model(delta[m], **params), dtype=float)
    r = pred - f
    slope = np.zeros(int(m.sum()))
    if int(m.sum()) >= 2:
        o = np.argsort(delta[m])
        dd, pp = delta[m][o], pred[m][o]
        g = np.gradient(pp, dd) if np.all(np.diff(dd) > 0) else np.zeros(dd.size)
        slope[o] = np.where(np.isfinite(g), np.abs(g), 0.0)
    return r[m], r[~m], slope


def _or_empty(v):
    return [] if v is None else v


def residual_stats(resid_contact, resid_free, noise_N: float, n_free: int,
                   stiffness=None, spring_constant: float | None = None) -> dict:
    """Reduced χ² of the contact residuals against the baseline noise (`noise_N` [N]: the
    RMS of the non-contact residuals, or the given σ when there are fewer than 10), and the
    lag-1 autocorrelation of the residuals in contact and in the non-contact part (row key
    ``residual_stats``). `stiffness` dF/dδ [N/m] at the contact points and
    `spring_constant` [N/m] (None: unknown) scale the expected contact noise."""
    # the noise: the RMS of the fitted non-contact part itself when it has enough points
    # (the preprocessing's robust estimate reads low for correlated, filtered noise)
    if resid_free.size >= 10:
        noise_N = float(np.sqrt(np.mean(resid_free ** 2)))
    dof = max(resid_contact.size - n_free, 1)
    # in contact the deflection noise enters the tip position too: σ_i = σ (1 + S_i/k)
    # (see fit_model's sandwich covariance), S_i = dF/dδ, when the spring constant is known
    w = np.ones(resid_contact.size)
    if spring_constant and spring_constant > 0 and stiffness is not None:
        w = 1.0 + np.asarray(stiffness, dtype=float) / spring_constant
    rw = resid_contact / w
    chi2 = float(rw @ rw) / dof / noise_N ** 2 if noise_N > 0 else float("nan")
    return {"chi2_reduced": chi2, "noise_N": noise_N, "lag1_contact": _lag1(resid_contact),
            "lag1_baseline": _lag1(resid_free), "n_contact": int(resid_contact.size)}


def fit_quality(res: FitResult) -> tuple[str, list[str]]:
    """``("good" | "poor", reasons)`` for a fitted row (thresholds: the ``QUALITY_*``
    constants and :data:`ADHESION_WARN_FRACTION`). Each reason is one sentence with the
    measured value; a stage that failed is not itself a reason (it is in `errors`)."""
    reasons: list[str] = []
    if res.r2 is not None and math.isfinite(res.r2) and res.r2 < QUALITY_R2_MIN:
        reasons.append(f"R² = {res.r2:.3g} < {QUALITY_R2_MIN:g}: the model does not describe "
                       "the curve")
    st = res.residual_stats or {}
    chi2 = st.get("chi2_reduced")
    if chi2 is not None and math.isfinite(chi2) and chi2 > QUALITY_CHI2_MAX:
        reasons.append(f"reduced χ² = {chi2:.3g} against the baseline noise "
                       f"(> {QUALITY_CHI2_MAX:g}): misfit well beyond the noise")
    rc, rf = st.get("lag1_contact"), st.get("lag1_baseline")
    if rc is not None and math.isfinite(rc):
        ref = rf if rf is not None and math.isfinite(rf) else 0.0
        if rc - max(ref, 0.0) > QUALITY_AUTOCORR_EXCESS:
            reasons.append(f"structured residuals: lag-1 autocorrelation {rc:.2f} in contact "
                           f"against {ref:.2f} in the baseline")
    adh = res.adhesion or {}
    frac = adh.get("pull_off_fraction")
    if adh.get("warning") and frac is not None:
        reasons.append(f"adhesion: pull-off is {100 * frac:.0f} % of the maximum force "
                       f"(> {100 * ADHESION_WARN_FRACTION:.0f} %)")
    os_ = res.onset_sensitivity or {}
    par = os_.get("parameter")
    if par and par in _SI_KEY:
        iv = getattr(res, "interval_" + _SI_KEY[par])
        v0 = getattr(res, _SI_KEY[par])
        ks = np.asarray(_or_empty(os_.get("shift_m")), dtype=float)
        vs = np.asarray([np.nan if x is None else x for x in _or_empty(os_.get("value"))],
                        dtype=float)
        u = os_.get("unit_shift_m") or 0.0
        at0 = vs[np.isclose(ks, 0.0, rtol=0, atol=1e-3 * u)] if u > 0 else vs[:0]
        # the re-fits describe the reported value only when they are of its fit (not when
        # the batch reports the t = 0 Sneddon E instead of the joint fit's)
        same = at0.size and v0 and abs(float(at0[0]) / v0 - 1.0) < 1e-9
        if same and iv and u > 0 and ks.size == vs.size and ks.size:
            up = np.isclose(ks, u, rtol=1e-6, atol=0.0) & np.isfinite(vs)
            dn = np.isclose(ks, -u, rtol=1e-6, atol=0.0) & np.isfinite(vs)
            half = 0.5 * (iv[1] - iv[0])
            if np.any(up) and np.any(dn) and half > 0:
                slope = float((vs[up][0] - vs[dn][0]) / (2.0 * u))  # d p / d z0
                # the onset's own uncertainty: its standard error when fitted, else the
                # noise width (the unit shift)
                se0 = res.se_contact_point_m if res.se_contact_point_m else u
                move = abs(slope) * se0
                if not se0 <= QUALITY_CONTACT_SE_MAX * u:
                    reasons.append(f"the contact point is not determined: its standard "
                                   f"error {se0:.3g} m is more than "
                                   f"{QUALITY_CONTACT_SE_MAX:g} noise widths ({u:.3g} m)")
                elif move > QUALITY_ONSET_FACTOR * half:
                    reasons.append(f"onset-sensitive: moving the contact point by its "
                                   f"uncertainty ({se0:.3g} m) changes {par} by {move:.3g}, "
                                   f"more than its interval half-width {half:.3g}")
    for p in res.at_bound:
        reasons.append(f"{p} ran to its bound (see warnings)")
    return ("poor" if reasons else "good"), reasons


# --------------------------------------------------------------------------------------
# messages for wrong inputs
# --------------------------------------------------------------------------------------
def _bound_message(d: _Data, model, fit: ModelFit, fixed: Mapping[str, Any],
                   solve_for: Sequence[str], window: Mapping[str, Any],
                   sneddon_E: float | None = None) -> str | None:
    """What a fit that ran to a bound says: which parameter, which bound, and the r (or,
    when r is solved for, the t) the data ask for, from a re-fit with that one freed."""
    hit = [p for p in fit.at_bound if p in solve_for and not (
        p == "t" and "E" in solve_for and _on_lower(fit, p))]
    if not hit:
        return None
    p = hit[0]
    v = fit.values[p]
    side = "lower" if _on_lower(fit, p) else "upper"
    given = ", ".join(f"{k} = {fixed[k]:.3g} {_UNIT[k]}" for k in ("r", "E", "t")
                      if k in fixed and k not in solve_for)
    msg = (f"{p} ran to its {side} bound ({v:.3g} {_UNIT[p]}): the data cannot be fitted "
           f"with {given or 'these inputs'}")
    free = "r" if "r" in fixed else ("t" if "t" in fixed else None)
    if p == "t" and side == "lower" and sneddon_E:
        msg += f" (at t = 0 the data ask for E ≈ {sneddon_E:.3g} Pa)"
    if free is None or (free == "t" and not fixed.get("t")):
        return msg + "; check the inputs and the units of the file"
    start = {q: fit.values[q] for q in solve_for if q != p}
    start[p] = fit.values[p]
    start = {q: float(min(max(x, PHYSICAL_BOUNDS[q][0] * 10), PHYSICAL_BOUNDS[q][1] / 10))
             for q, x in start.items()}
    start[free] = float(fixed[free])
    fx = {k: v for k, v in fixed.items() if k != free}
    try:
        with np.errstate(all="ignore"):
            alt = fit_model(d.prepared, model, start, fx, n_grid=3, **window)
    except STAGE_EXCEPTIONS:
        alt = None
    if alt is None or alt.at_bound or any(
            not (b[0] * 1.01 < alt.values[q] < b[1] / 1.01)
            for q, b in alt.bounds.items() if q in alt.values):
        return msg + f"; freeing {free} does not help either: check the inputs and the units"
    held = ", ".join(f"{k} = {fx[k]:.3g} {_UNIT[k]}" for k in ("r", "E", "t") if k in fx)
    what = {"r": "the tip radius", "t": "the surface tension"}[free]
    return (msg + f"; {what} may be wrong: with {held or 'the rest free'} the data ask for "
            f"{free} ≈ {alt.values[free]:.3g} {_UNIT[free]}")


_UNIT = {"r": "m", "E": "Pa", "t": "N/m"}


def _on_lower(fit: ModelFit, p: str) -> bool:
    """Whether parameter p of `fit` ended nearer its lower bound than its upper one."""
    lo, hi = fit.bounds.get(p, (0.0, math.inf))
    v = fit.values[p]
    if lo <= 0 or not math.isfinite(hi):
        return v - lo < hi - v
    return abs(math.log(v / lo)) < abs(math.log(hi / v))


def _fit_curve(data, *, r, nu, solve_for, model, model_name, model_kwargs, E, t, onset,
               interval, level, delta_max, delta_min, powerlaw_delta_max, sensitivity_shifts,
               sensitivity_shift_m, retract, label, spring_constant=None) -> FitResult:
    solve_for = list(dict.fromkeys(solve_for))
    bad = [s for s in solve_for if s not in _SI_KEY]
    if bad or not solve_for:
        raise InputError(f"solve_for must be a non-empty subset of E, t, r; got {solve_for}")
    if not r or r <= 0:
        raise InputError(f"tip radius must be > 0, got {r}")
    if model is None:
        if "t" in solve_for or (t not in (None, 0, 0.0)):
            raise InputError("fitting or using a surface tension needs a force table (model)")
        model, model_name = sneddon_model, model_name or "sneddon"
    model_name = model_name or getattr(model, "__name__", "model")
    errors: dict[str, str] = {}
    d = run_stage(errors, "preprocess", lambda: _data(data), required=True)
    label = label or d.label
    prepared = d.prepared
    warnings: list[str] = []
    res = FitResult(label=label, solved_for=solve_for, model=model_name, nu=nu, errors=errors)
    try:
        _fit_stages(res, d, data, warnings, r=r, nu=nu, solve_for=solve_for, model=model,
                    model_name=model_name, model_kwargs=model_kwargs, E=E, t=t, onset=onset,
                    interval=interval, level=level, delta_max=delta_max, delta_min=delta_min,
                    powerlaw_delta_max=powerlaw_delta_max,
                    sensitivity_shifts=sensitivity_shifts,
                    sensitivity_shift_m=sensitivity_shift_m, retract=retract,
                    spring_constant=spring_constant)
    except _StageFailed as exc:
        res.error = f"{label}: {exc.stage}: {exc}"
        res.error_stage = exc.stage
        res.quality, res.quality_reasons = "failed", [f"stopped at {exc.stage}: {exc}"]
    res.warnings = warnings
    del prepared
    return res


def _fit_stages(res: FitResult, d: _Data, data, warnings, *, r, nu, solve_for, model,
                model_name, model_kwargs, E, t, onset, interval, level, delta_max, delta_min,
                powerlaw_delta_max, sensitivity_shifts, sensitivity_shift_m, retract,
                spring_constant=None) -> None:
    """The stages of :func:`fit_curve`, filling `res` as they go (see run_stage)."""
    errors = res.errors
    prepared = d.prepared
    sneddon_main = model is sneddon_model and solve_for == ["E"]

    def onset_kw():
        if onset == "fit":
            return {}, "fit"
        if isinstance(onset, str):
            return {"contact_point_m": contact_point(prepared, onset).contact_m}, onset
        return {"contact_point_m": float(onset)}, "given"

    contact_kw, method = run_stage(errors, "onset", onset_kw, required=True)
    res.contact_method = method
    contact_kw["delta_min"] = delta_min

    # t = 0 references: Hertz (what nanite / JPK DP report), Sneddon (the t = 0 answer)
    hz = run_stage(errors, "hertz", lambda: hertz_E_Pa(prepared, r, nu, delta_max=delta_max,
                                                       **contact_kw))
    sn_start, start_contact = None, None
    if hz is not None:
        res.hertz_E_Pa = hz.values["E"]
        depth = 0.5 * hz.delta_max_m  # where the starts below match the previous fit's force
        sn_start = _matched_E(sneddon_model, {"r": r, "nu": nu}, hz.values["E"],
                              hertz_model(depth, r, hz.values["E"], nu), depth, steps=1)
        start_contact = hz.contact_point_m
    sn = run_stage(errors, "sneddon", lambda: sneddon_E_Pa(
        prepared, r, nu, delta_max=delta_max, start_contact_m=start_contact, start_E=sn_start,
        **contact_kw), required=sneddon_main)
    if sn is not None:
        res.sneddon_E_Pa = sn.values["E"]
        res.sneddon_interval_E_Pa = list(sn.intervals["E"])
        res.sneddon_se_E_Pa = sn.se["E"]
        res.sneddon_rms_N, res.sneddon_n_points = sn.rms_N, sn.n_points

    # the main model
    held = {"r": r, "E": E, "t": 0.0 if t is None else t}
    fixed = {k: v for k, v in held.items() if k not in solve_for}
    if fixed.get("E") is None and "E" not in solve_for:
        raise InputError("E is neither solved for nor given")
    fixed["nu"] = nu
    fixed.update(model_kwargs or {})
    start = {k: (r if k == "r" else (E if k == "E" else t)) for k in solve_for}
    ref = sn if sn is not None else hz
    if "E" in start and start["E"] is None and ref is not None:
        start["E"] = ref.values["E"]
        if solve_for == ["E"]:  # the E at which the model matches the Sneddon fit's force
            depth = 0.5 * ref.delta_max_m
            f_ref = float(sneddon_model(depth, r, ref.values["E"], nu))
            start["E"] = _matched_E(model, fixed, ref.values["E"], f_ref, depth)
    start_contact = ref.contact_point_m if ref is not None else None

    def main_fit():
        if sneddon_main and interval != "profile":
            return sn
        return fit_model(prepared, model, start, fixed, delta_max=delta_max,
                         interval=interval, level=level, start_contact_m=start_contact,
                         **contact_kw)

    main = run_stage(errors, "model", main_fit, required=True)
    if main.interval_error:
        errors["intervals"] = main.interval_error
    warnings += [f"{model_name} fit: {w}" for w in main.warnings]
    contact = main.contact_point_m
    vals = main.params
    res.r_m = float(vals.get("r", r))
    res.E_Pa = vals.get("E")
    res.t_N_per_m = vals.get("t", t)
    for k in solve_for:
        key = _SI_KEY[k]
        setattr(res, "se_" + key, main.se[k])
        setattr(res, "interval_" + key, list(main.intervals[k]))
    res.interval_method = dict(main.interval_method)
    res.interval_level = level
    res.corr_E_t = main.corr_of("E", "t") if {"E", "t"} <= set(solve_for) else None
    res.corr = {"names": main.names, "matrix": main.corr}
    res.contact_point_m = contact
    res.se_contact_point_m = main.se.get("contact_point_m")
    res.rms_N, res.r2, res.n_points = main.rms_N, main.r2, main.n_points
    # t on its lower end is the t = 0 answer (tested by the batch's likelihood ratio), not a
    # failed fit; any other parameter on a bound is
    res.at_bound = [p for p in main.at_bound if p in solve_for and not (
        p == "t" and "E" in solve_for and _on_lower(main, "t"))]
    res.fit_bounds = {k: list(v) for k, v in main.bounds.items()}
    if res.E_Pa and res.t_N_per_m is not None:
        from afmfit import reference

        res.tau = float(res.t_N_per_m / (res.r_m * reference.reduced_modulus(res.E_Pa, nu)))
    if res.corr_E_t is not None and abs(res.corr_E_t) > 0.95:
        warnings.append(f"E and t are strongly correlated (corr = {res.corr_E_t:.3f})")
    window = {"delta_max": delta_max, "delta_min": delta_min}
    if res.at_bound:
        msg = run_stage(errors, "bound_check", lambda: _bound_message(
            d, model, main, fixed, solve_for, window, res.sneddon_E_Pa))
        if msg:
            warnings.append(msg)
            res.bound_message = msg

    # power law and eq. 3
    def power_law():
        pl, dmax_pl = powerlaw(prepared, contact, r=res.r_m, delta_max=powerlaw_delta_max)
        res.a, res.b, res.se_a, res.se_b = pl.a, pl.b, pl.se_a, pl.se_b
        res.powerlaw_delta_max_m = dmax_pl
        want = powerlaw_delta_max or 0.25 * res.r_m
        if dmax_pl < 0.95 * want:
            warnings.append(f"power law: the curve reaches only δ = {dmax_pl:.3g} m < "
                            f"{want:.3g} m; a, b are not the canonical [0, r/4] values")
        eq3 = seed_eq3_crosscheck(pl.b, pl.se_b)
        res.tau_eq3 = eq3.tau
        if eq3.message:
            warnings.append(eq3.message)

    run_stage(errors, "power_law", power_law)
    if "power_law" in errors:
        warnings.append(f"power law not fitted: {errors['power_law']}")

    # onset sensitivity (the first solved parameter, others re-fitted; same bounds)
    if len(sensitivity_shifts):  # () skips it (afmfit fit --no-sensitivity)
        def sensitivity():
            par = solve_for[0]
            shift = sensitivity_shift_m
            if shift is None:
                shift = noise_shift_m(main, model, d.noise)
            s, v = onset_sensitivity(
                prepared, model, {k: main.values[k] for k in solve_for}, fixed,
                contact_point_m=contact, parameter=par, shift_m=shift,
                shifts=sensitivity_shifts, delta_max=delta_max, delta_min=delta_min,
                value_at_zero=main.values[par], bounds=main.bounds,
            )
            res.onset_sensitivity = {"parameter": par, "unit_shift_m": shift,
                                     "shift_m": s, "value": v}

        run_stage(errors, "sensitivity", sensitivity)
        if "sensitivity" in errors:
            warnings.append(f"onset sensitivity not computed: {errors['sensitivity']}")

    def app_E():
        dep, e_app = apparent_E(prepared, contact, res.r_m, nu)
        res.apparent_E = {"depth_m": dep, "E_app_Pa": e_app}

    run_stage(errors, "apparent_E", app_E)
    if "apparent_E" in errors:
        warnings.append(f"apparent E not computed: {errors['apparent_E']}")

    def adhesion():
        ret = retract if retract is not None else _retract_of(data)
        res.adhesion = adhesion_check(prepared, ret, contact_point_m=contact)
        if res.adhesion["warning"]:
            warnings.append(res.adhesion["warning"])

    run_stage(errors, "adhesion", adhesion)

    def quality():
        rc, rf, S = _contact_residuals(d, model, main.params, contact, delta_max, delta_min)
        res.residual_stats = residual_stats(rc, rf, d.noise, len(main.names), S,
                                            spring_constant)

    run_stage(errors, "quality", quality)
    res.quality, res.quality_reasons = fit_quality(res)
