"""The generic fit: :func:`fit_model` of any force model with a free (or held) contact point,
and its result :class:`ModelFit`. Method: docs/method/fitting-engine.md."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from afmfit.errors import AfmfitError, InputError

from .data import CurveLike, _data, fit_window
from .engine import _NonFinite
from .intervals import _profile_interval, _tq, sandwich_covariance
from .problem import POSITIVE_PARAMS, _bounds, _final_jacobian, _Problem, _si_bounds, _to_si
from .start import (
    _hertz_profile,
    _hertz_scan,
    _initial_values,
    _quick_start,
    _start_steps,
    grid_candidates,
    grid_cannot_improve,
)
from .steps import answer_alone

INTERVAL_METHODS = ("jacobian", "profile")


@dataclass
class ModelFit:
    """Result of :func:`fit_model`. SI values; `contact_point_m` is the tip position z0.

    `names` lists the free model parameters, then ``"contact_point_m"`` when the contact
    point was free; `corr` is their correlation matrix (in that order, fitted space; the
    correlation is the same in SI to first order). `intervals` maps each name to
    ``(low, high)``; `interval_method` says how each was obtained.
    """

    names: list[str]
    values: dict[str, float]
    se: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    interval_method: dict[str, str]
    level: float
    corr: np.ndarray
    fixed: dict[str, Any]
    contact_point_m: float
    contact_free: bool
    rms_N: float
    r2: float
    sigma_N: float  # residual standard deviation sqrt(RSS/(n-p))
    n_points: int
    dof: int
    delta_max_m: float  # deepest fitted indentation
    success: bool
    message: str
    nfev: int
    warnings: list[str] = field(default_factory=list)
    log_params: tuple[str, ...] = ()
    #: SI bounds of the free model parameters (re-fits from this fit stay within them)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: free parameters that ended on a bound (not a minimum inside the range)
    at_bound: list[str] = field(default_factory=list)
    #: why the profile interval was not computed (the Jacobian one is kept), else None
    interval_error: str | None = None
    #: the quick fit was kept without the grid for `accept_rss` alone (:func:`fit_model`)
    accepted: bool = False
    #: per name, its variance over the one of independent, equal errors (the correlated and
    #: uneven noise; :func:`~afmfit.fitting.intervals.sandwich_covariance`)
    variance_inflation: dict[str, float] = field(default_factory=dict)

    @property
    def params(self) -> dict[str, Any]:
        """Model keyword arguments at the optimum (free and fixed, without the contact)."""
        out = dict(self.fixed)
        out.update({k: v for k, v in self.values.items() if k != "contact_point_m"})
        return out

    def corr_of(self, a: str, b: str) -> float:
        if a not in self.names or b not in self.names:
            return float("nan")
        return float(self.corr[self.names.index(a), self.names.index(b)])


    def to_dict(self) -> dict[str, Any]:
        """Plain-Python, JSON-serialisable record (NaN/inf as None)."""
        from afmfit.fitting.result import _is_plain, _jsonable  # result imports this module

        return _jsonable(
            {
                "names": self.names,
                "values": self.values,
                "se": self.se,
                "intervals": {k: list(v) for k, v in self.intervals.items()},
                "interval_method": self.interval_method,
                "level": self.level,
                "corr": self.corr,
                "fixed": {k: v for k, v in self.fixed.items() if _is_plain(v)},
                "contact_point_m": self.contact_point_m,
                "contact_free": self.contact_free,
                "rms_N": self.rms_N,
                "r2": self.r2,
                "sigma_N": self.sigma_N,
                "n_points": self.n_points,
                "dof": self.dof,
                "delta_max_m": self.delta_max_m,
                "success": self.success,
                "message": self.message,
                "warnings": self.warnings,
            }
        )


def _check_args(params, fixed, contact_point_m, interval, level) -> list[str]:
    if interval not in INTERVAL_METHODS:
        raise InputError(
            f"unknown interval method '{interval}': choose one of {', '.join(INTERVAL_METHODS)}"
        )
    if not 0 < level < 1:
        raise InputError(f"interval level must be between 0 and 1, got {level}")
    names = list(params)
    overlap = set(names) & set(fixed)
    if overlap:
        raise InputError(f"parameters both free and fixed: {sorted(overlap)}")
    if not names and contact_point_m is not None:
        raise InputError("nothing to fit: no free parameter and the contact point is held")
    return names


@dataclass
class _Setup:
    """What the window iterations of :func:`fit_model` share."""

    d: Any
    model: Any
    names: list[str]
    fixed: dict[str, Any]
    log_set: set
    values0: dict[str, float]
    z0h: float
    contact_point_m: float | None
    delta_max: float | None
    delta_min: float | None
    precontact_m: float | None
    bounds: Mapping[str, tuple[float, float]] | None
    n_grid: int
    start_contact_m: float | None
    accept_rss: float | None = None
    quick_only: bool = False
    statistics: bool = True
    accepted: bool = False  # set by _first_solve

    def select(self, z0):
        keep = fit_window(self.d.z, z0, self.delta_max, self.delta_min)
        if self.precontact_m is not None:
            keep &= (self.d.z - z0) <= self.precontact_m
        return keep

    def problem(self, keep, zref) -> _Problem:
        z, f = self.d.z[keep], self.d.f[keep]
        if z.size < 3 + len(self.names):
            raise InputError(
                f"{self.d.label}: {z.size} points in the fit window; need more (increase "
                "delta_max)"
            )
        names, v0 = self.names, self.values0
        return _Problem(
            z, f, self.model, names, [n in self.log_set for n in names],
            [1.0 if n in self.log_set else (abs(v0[n]) or 1.0) for n in names],
            self.fixed, None if self.contact_point_m is None else float(self.contact_point_m),
            zref=zref, L=max(float(np.ptp(z)), 1e-12), w=self.d.noise,
        )


def _first_solve(st: _Setup, prob: _Problem, lb, ub, z0_start):
    """The fit on the first window: quick start, else the grid of contact points. Steps."""
    extra = [st.start_contact_m] if st.start_contact_m is not None else []
    cands, quick = None, None
    if prob.contact_free and st.n_grid > 1:
        # Hertz at the scan's contact point, on this window: the bar for "good"
        rss_h = float(_hertz_profile(prob.z, prob.f, np.array([st.z0h]))[0][0])
        z_quick = extra[0] if extra else z0_start
        quick = yield from _quick_start(prob, st.values0, z_quick, lb, ub, rss_h,
                                        st.accept_rss)
        if quick is not None:  # the quick start is already the full fit on this window
            theta, res, good, rss = quick
            if good:
                st.accepted = good == "accepted"
                return theta, res
            if st.quick_only:  # the caller takes it as a tentative verdict (fit_model)
                return theta, res
            cands = grid_candidates(prob, st.values0, z0_start, st.d, st.n_grid, extra)
            if grid_cannot_improve(prob, st.values0, cands, rss):
                return theta, res
    theta = yield from _start_steps(prob, st.values0, z0_start, lb, ub, st.d, st.n_grid, extra,
                                    cands)
    if quick is not None and theta[-1] == prob.to_theta(st.values0, z_quick)[-1]:
        # the grid's best start is the quick fit's own contact point: the full fit from it
        # is the quick fit again (the same basin; only E's start differs), already made
        return quick[0], quick[1]
    return (yield from _solve(st, prob, theta, lb, ub))


def _solve(st: _Setup, prob: _Problem, theta, lb, ub):
    """The fit from `theta`: (θ, solver result). Steps."""
    try:
        theta, _cost, res = yield from prob.solve_steps(theta, lb, ub)
    except _NonFinite as exc:
        raise InputError(f"{st.d.label}: {exc}") from None
    return theta, res


def _fit_windows(st: _Setup, z0_start: float):
    """Fit, re-select the window around the fitted contact, re-fit, until the window is
    stable (at most 4 times). Returns (prob, θ, lb, ub, solver result). Steps."""
    keep = st.select(z0_start)
    prev = None
    for _iteration in range(4):
        prob = st.problem(keep, z0_start)
        lb, ub = _bounds(prob, st.values0, st.bounds, prob.z)
        if prev is None:
            theta, res = yield from _first_solve(st, prob, lb, ub, z0_start)
        else:
            theta, res = yield from _solve(st, prob, np.clip(prob.to_theta(*prev), lb, ub),
                                           lb, ub)
        prev = prob.from_theta(theta)
        new_keep = st.select(prev[1])
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
        z0_start = prev[1]
    return prob, theta, lb, ub, res


def _near_bound(th: float, bound: float) -> bool:
    """θ within 1e-6·max(1, |bound|) of `bound` (``np.isclose(th, bound, rtol=0, atol=…)``
    on two floats: an infinite bound only equals itself)."""
    th, bound = float(th), float(bound)
    if not (math.isfinite(th) and math.isfinite(bound)):
        return th == bound
    return abs(th - bound) <= 1e-6 * max(1.0, abs(bound))


def _wald(prob: _Problem, theta, lb, ub, se_th, q, all_names, values, warnings):
    """Standard errors and Wald intervals in SI of every fitted name; names on a bound."""
    se, intervals, methods, at_bound = {}, {}, {}, []
    for i, name in enumerate(all_names):
        lo_th, hi_th = theta[i] - q * se_th[i], theta[i] + q * se_th[i]
        se[name], intervals[name] = _to_si(prob, i, theta[i], se_th[i], lo_th, hi_th)
        if i < len(prob.names):  # an interval never extends beyond the parameter's bounds
            b_lo, b_hi = _to_si(prob, i, 0.0, 0.0, lb[i], ub[i])[1]
            intervals[name] = (max(intervals[name][0], b_lo), min(intervals[name][1], b_hi))
        methods[name] = "jacobian"
        if _near_bound(theta[i], lb[i]) or _near_bound(theta[i], ub[i]):
            warnings.append(f"'{name}' ended on its bound ({values[name]:.4g}): not a minimum")
            at_bound.append(name)
    return se, intervals, methods, at_bound


def _profile(prob, theta, lb, ub, target, all_names, rss_scaled, q, s2, se_th, intervals,
             methods, warnings) -> str | None:
    """Replace `target`'s interval by its profile-likelihood one; the error message if not."""
    if target not in all_names:
        raise InputError(f"cannot profile '{target}': free parameters are {all_names}")
    j = all_names.index(target)
    try:
        with np.errstate(all="ignore"):
            lo_th, hi_th, notes = _profile_interval(prob, theta, j, lb, ub, rss_scaled,
                                                    q * q * s2, max(se_th[j], 1e-6))
    except (_NonFinite, AfmfitError, ArithmeticError, ValueError) as exc:
        from afmfit.fitting.stages import stage_message  # stages imports this module

        msg = (f"profile interval of {target} not computed ({stage_message(exc)}); the "
               "Jacobian interval is kept")
        warnings.append(msg)
        return msg
    warnings.extend(notes)
    _, intervals[target] = _to_si(prob, j, theta[j], se_th[j], lo_th, hi_th)
    methods[target] = "profile"
    return None


def fit_model(
    data: CurveLike,
    model,
    params: Mapping[str, float | None],
    fixed: Mapping[str, Any] | None = None,
    *,
    contact_point_m: float | None = None,
    delta_max: float | None = None,
    delta_min: float | None = None,
    precontact_m: float | None = None,
    log_params: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    interval: str = "jacobian",
    profile_param: str | None = None,
    level: float = 0.95,
    n_grid: int = 9,
    start_contact_m: float | None = None,
    accept_rss: float | None = None,
    quick_only: bool = False,
    statistics: bool = True,
    as_steps: bool = False,
) -> ModelFit:
    """Least-squares fit of ``F = model(z0 − z, **params, **fixed)`` with a free contact z0.

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
    model : ForceModel, str or callable
        A force model, a registered name, a force table's ``force`` or a callable
        ``model(delta, **params)`` (then without analytic gradient).
    params : dict
        Free model parameters and their initial values (None: estimated from the Hertz scan
        for ``E``, ``E_star``, ``t``).
    fixed : dict, optional
        Further keyword arguments of the model (e.g. ``r``, ``nu``, a table's ``contact``).
    contact_point_m : float, optional
        Hold the contact point there [m] (default: free, fitted).
    delta_max, delta_min : float, optional
        Fit only points with δ ≤ `delta_max`; leave out contact points with
        0 < δ < `delta_min` (the non-contact part stays); both relative to the fitted
        contact, iterated until the selection is stable [m].
    precontact_m : float, optional
        Keep only this length of the non-contact part [m] (default: all of it).
    log_params : sequence of str, optional
        Names fitted as logarithms (default: those in :data:`POSITIVE_PARAMS`).
    bounds : dict, optional
        SI bounds per parameter (default: a factor 10⁶ around the start for log parameters,
        unbounded otherwise; always within :data:`PHYSICAL_BOUNDS`; the contact point within
        the z range).
    interval : {'jacobian', 'profile'}
        Interval method; 'profile' for `profile_param` (default: the first free parameter),
        the others get Jacobian intervals.
    profile_param : str, optional
    level : float
        Confidence level of the intervals, in (0, 1).
    n_grid : int
        Starting contact points of the grid (1: the Hertz scan's only).
    start_contact_m : float, optional
        A first guess of the contact point added to the automatic ones [m].
    accept_rss : float, optional
        A quick fit (from the best single guess of the contact point) whose residual sum of
        squares on the first window is at most this [N²] is kept without the grid of
        starting contact points (the result's `accepted` says so): for the points of a
        profile, where a fit at or below the threshold is all the verdict needs.
    quick_only : bool
        Keep the quick fit even when it is not good, without the grid: a local optimum from
        the start given, for a caller that only needs a tentative verdict and makes the fit
        again without this where the verdict matters (t's bound: an above-threshold point
        that the walk may not need). The grid still runs where the quick fit cannot be made.
    statistics : bool
        False: the optimum, its RSS and bounds without the covariance (``se``, ``corr``,
        ``intervals`` and ``variance_inflation`` NaN, ``interval_method`` "not computed"),
        for a caller that uses only those: the pipeline's Hertz reference, the points of
        t's profile. The same optimum, to the last bit.
    as_steps : bool
        Return the fit as steps instead (:mod:`afmfit.fitting.steps`): a generator that
        yields its Gauss–Newton fits (:class:`~afmfit.fitting.engine.FitRequest`) and
        returns the ModelFit, so that the fits of many curves are solved as one batch.

    Returns
    -------
    ModelFit

    Raises
    ------
    InputError
        Bad arguments, too few points in the window, a model that cannot be evaluated.
    """
    if not statistics and interval == "profile":
        raise InputError("a profile interval needs the fit's statistics (statistics=True)")
    steps = _fit_model_steps(data, model, params, fixed, dict(
        contact_point_m=contact_point_m, delta_max=delta_max, delta_min=delta_min,
        precontact_m=precontact_m, log_params=log_params, bounds=bounds, interval=interval,
        profile_param=profile_param, level=level, n_grid=n_grid,
        start_contact_m=start_contact_m, accept_rss=accept_rss, quick_only=quick_only,
        statistics=statistics))
    return steps if as_steps else answer_alone(steps)


def _fit_model_steps(data, model, params, fixed, kw):
    contact_point_m, delta_max, delta_min = (kw["contact_point_m"], kw["delta_max"],
                                             kw["delta_min"])
    interval, profile_param, level = kw["interval"], kw["profile_param"], kw["level"]
    fixed = dict(fixed or {})
    names = _check_args(params, fixed, contact_point_m, interval, level)
    d = _data(data)
    log_set = set(POSITIVE_PARAMS if kw["log_params"] is None else kw["log_params"])
    # starting contact point and amplitude from a global Hertz scan (not needed when the
    # contact is held and every initial value is given, e.g. the onset-sensitivity re-fits)
    if contact_point_m is None or any(params[n] is None for n in names):
        z0h, ch = _hertz_scan(d.z, d.f, owner=d.prepared)
    else:
        z0h, ch = float(contact_point_m), 0.0
    values0 = _initial_values(params, fixed, d, z0h, ch)
    for n in names:
        if n in log_set and not values0[n] > 0:
            raise InputError(f"initial value of '{n}' must be > 0 (fitted in log space)")
    st = _Setup(d, model, names, fixed, log_set, values0, z0h, contact_point_m, delta_max,
                delta_min, kw["precontact_m"], kw["bounds"], kw["n_grid"],
                kw["start_contact_m"], kw.get("accept_rss"), kw.get("quick_only", False),
                kw.get("statistics", True))
    prob, theta, lb, ub, res = yield from _fit_windows(
        st, float(contact_point_m) if contact_point_m is not None else z0h)
    return _result(st, prob, theta, lb, ub, res, interval, profile_param, level)


def _result(st: _Setup, prob: _Problem, theta, lb, ub, res, interval, profile_param,
            level) -> ModelFit:
    """The :class:`ModelFit` at the optimum θ: covariance, intervals, statistics."""
    names, warnings = st.names, []
    vals, z0 = prob.from_theta(theta)
    n, dof = prob.z.size, max(prob.z.size - prob.size, 1)
    try:
        rfit = prob.resid(theta)
    except _NonFinite as exc:
        raise InputError(f"{st.d.label}: the fit ended outside the model's range: {exc}") \
            from None
    rss_scaled = float(rfit @ rfit)
    s2 = rss_scaled / dof
    if st.statistics:
        cov, cond, inflation = sandwich_covariance(_final_jacobian(prob, theta, lb, ub), rfit,
                                                   n, dof)
        if not np.isfinite(cond) or cond > 1e14:
            warnings.append(
                "the parameters are not all determined by this curve (singular Jacobian): "
                "intervals are unreliable; fix a parameter or fit a deeper curve"
            )
        se_th = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = cov / np.outer(se_th, se_th)
        # |corr| <= 1 for a covariance; rounding in a near-singular one gave 1.0000000000012
        corr = np.where(np.isfinite(corr), np.clip(corr, -1.0, 1.0), np.nan)
    else:  # the optimum only (fit_model's `statistics`)
        se_th = inflation = np.full(prob.size, np.nan)
        corr = np.full((prob.size, prob.size), np.nan)
    q = _tq(dof, level)
    all_names = names + (["contact_point_m"] if prob.contact_free else [])
    values = dict(vals)
    if prob.contact_free:
        values["contact_point_m"] = z0
    se, intervals, methods, at_bound = _wald(prob, theta, lb, ub, se_th, q, all_names, values,
                                             warnings)
    if not st.statistics:
        methods = dict.fromkeys(all_names, "not computed")
        intervals = dict.fromkeys(all_names, (math.nan, math.nan))
    interval_error = None
    if interval == "profile" and all_names:
        target = profile_param or (names[0] if names else "contact_point_m")
        # the likelihood's threshold widened as the covariance is (never narrowed: the
        # independent-error likelihood is the most these points can tell)
        j = all_names.index(target) if target in all_names else 0
        s2_eff = s2 * max(float(inflation[j]), 1.0) if np.isfinite(inflation[j]) else s2
        interval_error = _profile(prob, theta, lb, ub, target, all_names, rss_scaled, q,
                                  s2_eff, se_th, intervals, methods, warnings)
    resid_si = rfit * prob.w  # = prediction - data, N
    rss = float(resid_si @ resid_si)
    tss = float(((prob.f - prob.f.mean()) ** 2).sum())
    return ModelFit(
        names=all_names, values={k: float(v) for k, v in values.items()}, se=se,
        intervals=intervals, interval_method=methods, level=level, corr=corr,
        fixed=st.fixed, contact_point_m=float(z0), contact_free=prob.contact_free,
        rms_N=math.sqrt(rss / n), r2=1.0 - rss / tss if tss > 0 else float("nan"),
        sigma_N=math.sqrt(rss / dof), n_points=n, dof=dof,
        delta_max_m=float((z0 - prob.z).max()) if n else 0.0,
        success=bool(res.success) if res is not None else True,
        message=str(res.message) if res is not None else "no free parameter",
        nfev=prob.nfev, warnings=warnings,
        log_params=tuple(n for n in names if n in st.log_set),
        bounds=_si_bounds(prob, lb, ub), at_bound=at_bound, interval_error=interval_error,
        accepted=st.accepted,
        variance_inflation={k: float(v) for k, v in zip(all_names, inflation, strict=True)},
    )
