"""The stages of one curve's fit, in order: :func:`fit_curve`.

preprocess, onset, hertz, sneddon, model, intervals, bound_check, power_law, sensitivity,
apparent_E, adhesion, quality: each a named step building a frozen
:class:`~afmfit.fitting.result.FitResult` by replacement. The batch's steps for one curve
(what to solve for, the fit range, the identifiability of t, the calibration, the row) are
:mod:`afmfit.fitting.row`; docs/method/pipeline.md describes the method. SI units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from afmfit.curves import contact_point
from afmfit.errors import AfmfitError, InputError
from afmfit.fitting import data as curvedata
from afmfit.fitting import diagnostics, fits, modelfit, models
from afmfit.fitting.quality import _contact_residuals, fit_quality, residual_stats
from afmfit.fitting.result import FitResult
from afmfit.fitting.schema import PARAM_KEY
from afmfit.fitting.stages import StageFailed, bound_message, on_lower, run_stage
from afmfit.forcetable import TIP

__all__ = ["fit_adhesive", "fit_curve"]


def fit_curve(
    data,
    *,
    r: float,
    nu: float = 0.5,
    solve_for: Sequence[str] = ("E",),
    model=None,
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
    sensitivity_shifts: Sequence[float] = diagnostics.DEFAULT_SHIFTS,
    sensitivity_shift_m: float | None = None,
    retract=None,
    label: str | None = None,
    on_error: str = "raise",
    spring_constant: float | None = None,
) -> FitResult:
    """Everything ``afmfit fit`` reports for one curve.

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The curve (tip position in m, force in N).
    r : float
        Tip radius (m); the start value when r is solved for.
    nu : float
        Poisson's ratio.
    solve_for : sequence of {"E", "t", "r"}
        Fitted with `model`; the others are held at `r`, `E`, `t` (t default 0).
    model : callable, optional
        ``model(delta, r, E, t, nu, **model_kwargs)`` (e.g. a force table's ``force``);
        None: Sneddon (t = 0).
    model_name : str, optional
    model_kwargs : mapping, optional
        Extra keyword arguments of `model` (e.g. ``contact``).
    E, t : float, optional
        Held values (Pa, N/m).
    onset : str or float
        ``'fit'`` (contact point free in each fit), a method of
        :func:`afmfit.curves.contact_point`, or a tip position (m), held.
    interval : {"jacobian", "profile"}
    level : float
        Confidence level of the intervals.
    delta_max, delta_min : float, optional
        Deepest and shallowest indentation fitted (m); contact points above `delta_min`
        are left out of the model fits (not of the power law, whose range is its own).
    powerlaw_delta_max : float, optional
        Range of the power law (m; default r/4).
    sensitivity_shifts : sequence of float
        Onset shifts in noise widths; () skips the onset sensitivity.
    sensitivity_shift_m : float, optional
        The noise width (m; default from the fit).
    retract : curve, optional
        The retract segment, for the adhesion check.
    label : str, optional
    on_error : {"raise", "record"}
        ``'record'``: a result with `error` set instead of an exception.
    spring_constant : float, optional
        The cantilever's (N/m), for the expected contact noise (default: the curve's).

    Returns
    -------
    FitResult
        A failed side stage is in `errors`; only preprocess, onset, model (and sneddon when
        it is the model) stop the fit (`error`, `error_stage`), the others' results kept.

    Raises
    ------
    InputError
        Bad arguments or, with ``on_error='raise'``, a stage the answer needs failed.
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


@dataclass
class _Run:
    """One curve's stages: the inputs, the result so far (replaced, never mutated), the
    failed stages and the warnings."""

    res: FitResult
    d: Any
    data: Any
    r: float
    nu: float
    solve_for: list
    model: Any
    model_name: str
    model_kwargs: Mapping[str, Any] | None
    E: float | None
    t: float | None
    onset: Any
    interval: str
    level: float
    delta_max: float | None
    delta_min: float | None
    powerlaw_delta_max: float | None
    sensitivity_shifts: Sequence[float]
    sensitivity_shift_m: float | None
    retract: Any
    spring_constant: float | None
    errors: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    hz: Any = None
    sn: Any = None
    main: Any = None
    fixed: dict = field(default_factory=dict)
    contact_kw: dict = field(default_factory=dict)

    def update(self, **changes) -> None:
        self.res = replace(self.res, **changes)

    def stage(self, name: str, fn, required: bool = False):
        """``fn(changes)`` as stage `name`; what it put in `changes` goes into the result
        even when it then failed (the parts found before the failure are kept)."""
        changes: dict[str, Any] = {}
        try:
            return run_stage(self.errors, name, lambda: fn(changes), required=required)
        finally:
            if changes:
                self.update(**changes)


def _fit_curve(data, *, r, nu, solve_for, model, model_name, model_kwargs, E, t, onset,
               interval, level, delta_max, delta_min, powerlaw_delta_max, sensitivity_shifts,
               sensitivity_shift_m, retract, label, spring_constant=None) -> FitResult:
    solve_for = list(dict.fromkeys(solve_for))
    bad = [s for s in solve_for if s not in PARAM_KEY]
    if bad or not solve_for:
        raise InputError(f"solve_for must be a non-empty subset of E, t, r; got {solve_for}")
    if not r or r <= 0:
        raise InputError(f"tip radius must be > 0, got {r}")
    if model is None:
        if "t" in solve_for or (t not in (None, 0, 0.0)):
            raise InputError("fitting or using a surface tension needs a force table (model)")
        model, model_name = models.sneddon_model, model_name or "sneddon"
    model_name = model_name or getattr(model, "__name__", "model")
    errors: dict[str, str] = {}
    d = run_stage(errors, "preprocess", lambda: curvedata._data(data), required=True)
    label = label or d.label
    run = _Run(FitResult(label=label, solved_for=solve_for, model=model_name, nu=nu,
                         errors=errors), d, data, r, nu, solve_for, model, model_name,
               model_kwargs, E, t, onset, interval, level, delta_max, delta_min,
               powerlaw_delta_max, sensitivity_shifts, sensitivity_shift_m, retract,
               spring_constant, errors=errors)
    try:
        for step in (_onset, _references, _main_fit, _power_law, _sensitivity, _apparent_E,
                     _adhesion, _quality):
            step(run)
    except StageFailed as exc:
        run.update(error=f"{label}: {exc.stage}: {exc}", error_stage=exc.stage,
                   quality="failed", quality_reasons=[f"stopped at {exc.stage}: {exc}"])
        return replace(run.res, warnings=run.warnings)
    quality, reasons = fit_quality(run.res)
    return replace(run.res, warnings=run.warnings, quality=quality, quality_reasons=reasons)


def _onset(run: _Run) -> None:
    """The contact point: free in every fit, or found first and held."""
    prepared, onset = run.d.prepared, run.onset

    def onset_kw():
        if onset == "fit":
            return {}, "fit"
        if isinstance(onset, str):
            return {"contact_point_m": contact_point(prepared, onset).contact_m}, onset
        return {"contact_point_m": float(onset)}, "given"

    contact_kw, method = run_stage(run.errors, "onset", onset_kw, required=True)
    run.update(contact_method=method)
    contact_kw["delta_min"] = run.delta_min
    run.contact_kw = contact_kw


def _references(run: _Run) -> None:
    """The t = 0 references: Hertz (what nanite / JPK DP report), Sneddon (the t = 0
    answer; required when it is the model)."""
    prepared, r, nu, kw = run.d.prepared, run.r, run.nu, run.contact_kw
    hz = run_stage(run.errors, "hertz", lambda: fits.hertz_E_Pa(
        prepared, r, nu, delta_max=run.delta_max, **kw))
    sn_start, start_contact = None, None
    if hz is not None:
        run.update(hertz_E_Pa=hz.values["E"])
        depth = 0.5 * hz.delta_max_m  # where the starts below match the previous fit's force
        sn_start = fits._matched_E(models.sneddon_model, {"r": r, "nu": nu}, hz.values["E"],
                                    models.hertz_model(depth, r, hz.values["E"], nu), depth,
                                    steps=1)
        start_contact = hz.contact_point_m
    sn = run_stage(run.errors, "sneddon", lambda: fits.sneddon_E_Pa(
        prepared, r, nu, delta_max=run.delta_max, start_contact_m=start_contact,
        start_E=sn_start, **kw), required=_sneddon_is_main(run))
    if sn is not None:
        run.update(sneddon_E_Pa=sn.values["E"], sneddon_interval_E_Pa=list(sn.intervals["E"]),
                   sneddon_se_E_Pa=sn.se["E"], sneddon_rms_N=sn.rms_N,
                   sneddon_n_points=sn.n_points)
    run.hz, run.sn = hz, sn


def _sneddon_is_main(run: _Run) -> bool:
    return run.model is models.sneddon_model and run.solve_for == ["E"]


def _held_and_start(run: _Run) -> tuple[dict, dict, float | None]:
    """(held parameters, start values, start contact) of the main fit."""
    r, E, t, nu, solve_for = run.r, run.E, run.t, run.nu, run.solve_for
    held = {"r": r, "E": E, "t": 0.0 if t is None else t}
    fixed = {k: v for k, v in held.items() if k not in solve_for}
    if fixed.get("E") is None and "E" not in solve_for:
        raise InputError("E is neither solved for nor given")
    fixed["nu"] = nu
    fixed.update(run.model_kwargs or {})
    start = {k: (r if k == "r" else (E if k == "E" else t)) for k in solve_for}
    ref = run.sn if run.sn is not None else run.hz
    if "E" in start and start["E"] is None and ref is not None:
        start["E"] = ref.values["E"]
        if solve_for == ["E"]:  # the E at which the model matches the Sneddon fit's force
            depth = 0.5 * ref.delta_max_m
            f_ref = float(models.sneddon_model(depth, r, ref.values["E"], nu))
            start["E"] = fits._matched_E(run.model, fixed, ref.values["E"], f_ref, depth)
    return fixed, start, ref.contact_point_m if ref is not None else None


def _main_fit(run: _Run) -> None:
    """The asked-for fit, its intervals, and what a bound it ran to says."""
    fixed, start, start_contact = _held_and_start(run)
    solve_for = run.solve_for

    def main_fit():
        if _sneddon_is_main(run) and run.interval != "profile":
            return run.sn
        return modelfit.fit_model(run.d.prepared, run.model, start, fixed,
                               delta_max=run.delta_max, interval=run.interval,
                               level=run.level, start_contact_m=start_contact,
                               **run.contact_kw)

    main = run_stage(run.errors, "model", main_fit, required=True)
    run.main, run.fixed = main, fixed
    if main.interval_error:
        run.errors["intervals"] = main.interval_error
    run.warnings += [f"{run.model_name} fit: {w}" for w in main.warnings]
    vals = main.params
    upd: dict[str, Any] = dict(r_m=float(vals.get("r", run.r)), E_Pa=vals.get("E"),
                               t_N_per_m=vals.get("t", run.t))
    for k in solve_for:
        upd["se_" + PARAM_KEY[k]] = main.se[k]
        upd["interval_" + PARAM_KEY[k]] = list(main.intervals[k])
    corr_E_t = main.corr_of("E", "t") if {"E", "t"} <= set(solve_for) else None
    # t on its lower end is the t = 0 answer (tested by the batch's likelihood ratio), not a
    # failed fit; any other parameter on a bound is
    at_bound = [p for p in main.at_bound if p in solve_for and not (
        p == "t" and "E" in solve_for and on_lower(main, "t"))]
    run.update(**upd, interval_method=dict(main.interval_method), interval_level=run.level,
               corr_E_t=corr_E_t, corr={"names": main.names, "matrix": main.corr},
               contact_point_m=main.contact_point_m,
               se_contact_point_m=main.se.get("contact_point_m"), rms_N=main.rms_N,
               r2=main.r2, n_points=main.n_points, at_bound=at_bound,
               fit_bounds={k: list(v) for k, v in main.bounds.items()})
    res = run.res
    if res.E_Pa and res.t_N_per_m is not None:
        from afmfit import reference

        run.update(tau=float(TIP.tau(res.t_N_per_m, reference.reduced_modulus(
            res.E_Pa, run.nu), res.r_m)))
    if corr_E_t is not None and abs(corr_E_t) > 0.95:
        run.warnings.append(f"E and t are strongly correlated (corr = {corr_E_t:.3f})")
    if at_bound:
        window = {"delta_max": run.delta_max, "delta_min": run.delta_min}
        msg = run_stage(run.errors, "bound_check", lambda: bound_message(
            run.d, run.model, main, fixed, solve_for, window, res.sneddon_E_Pa))
        if msg:
            run.warnings.append(msg)
            run.update(bound_message=msg)


def _power_law(run: _Run) -> None:
    """F = a δ^b on 0 < δ ≤ r/4 and the seed's eq. 3 τ from b."""
    def power_law(upd):
        r_m = run.res.r_m
        pl, dmax_pl = fits.powerlaw(run.d.prepared, run.main.contact_point_m, r=r_m,
                                     delta_max=run.powerlaw_delta_max)
        upd.update(a=pl.a, b=pl.b, se_a=pl.se_a, se_b=pl.se_b, powerlaw_delta_max_m=dmax_pl)
        want = run.powerlaw_delta_max or 0.25 * r_m
        if dmax_pl < 0.95 * want:
            run.warnings.append(f"power law: the curve reaches only δ = {dmax_pl:.3g} m < "
                                f"{want:.3g} m; a, b are not the canonical [0, r/4] values")
        eq3 = diagnostics.seed_eq3_crosscheck(pl.b, pl.se_b)
        upd["tau_eq3"] = eq3.tau
        if eq3.message:
            run.warnings.append(eq3.message)

    run.stage("power_law", power_law)
    if "power_law" in run.errors:
        run.warnings.append(f"power law not fitted: {run.errors['power_law']}")


def _sensitivity(run: _Run) -> None:
    """The first solved parameter with the contact point held at shifted positions (the
    others re-fitted, same bounds); ``sensitivity_shifts=()`` skips it."""
    if not len(run.sensitivity_shifts):
        return
    main, solve_for = run.main, run.solve_for

    def sensitivity(upd):
        par = solve_for[0]
        shift = run.sensitivity_shift_m
        if shift is None:
            shift = diagnostics.noise_shift_m(main, run.model, run.d.noise)
        s, v = diagnostics.onset_sensitivity(
            run.d.prepared, run.model, {k: main.values[k] for k in solve_for}, run.fixed,
            contact_point_m=main.contact_point_m, parameter=par, shift_m=shift,
            shifts=run.sensitivity_shifts, delta_max=run.delta_max, delta_min=run.delta_min,
            value_at_zero=main.values[par], bounds=main.bounds,
        )
        upd["onset_sensitivity"] = {"parameter": par, "unit_shift_m": shift, "shift_m": s,
                                    "value": v}

    run.stage("sensitivity", sensitivity)
    if "sensitivity" in run.errors:
        run.warnings.append(f"onset sensitivity not computed: {run.errors['sensitivity']}")


def _apparent_E(run: _Run) -> None:
    """Hertz E of the data against depth."""
    def app_E(upd):
        dep, e_app = diagnostics.apparent_E(run.d.prepared, run.main.contact_point_m, run.res.r_m,
                                      run.nu)
        upd["apparent_E"] = {"depth_m": dep, "E_app_Pa": e_app}

    run.stage("apparent_E", app_E)
    if "apparent_E" in run.errors:
        run.warnings.append(f"apparent E not computed: {run.errors['apparent_E']}")


def _adhesion(run: _Run) -> None:
    """Snap-in and pull-off of the approach and retract."""
    def adhesion(upd):
        ret = run.retract if run.retract is not None else curvedata._retract_of(run.data)
        upd["adhesion"] = diagnostics.adhesion_check(run.d.prepared, ret,
                                               contact_point_m=run.main.contact_point_m)
        if upd["adhesion"]["warning"]:
            run.warnings.append(upd["adhesion"]["warning"])

    run.stage("adhesion", adhesion)


def _quality(run: _Run) -> None:
    """Residual statistics of the main fit (the verdict is made from the whole result)."""
    main = run.main

    def quality(upd):
        rc, rf, S = _contact_residuals(run.d, run.model, main.params, main.contact_point_m,
                                       run.delta_max, run.delta_min)
        upd["residual_stats"] = residual_stats(rc, rf, run.d.noise, len(main.names), S,
                                               run.spring_constant)

    run.stage("quality", quality)


#: an interval of w or t wider than this factor (high/low) means "not determined" (as for t
#: in the approach fit: :data:`afmfit.fitting.row.UNDETERMINED_FACTOR` squared)
ADHESION_UNDETERMINED = 100.0
#: the adhesive fit uses the provider's contact radii up to this share of its deepest δ
ADHESION_DEPTH_SHARE = 0.95


def fit_adhesive(retract, *, r: float, nu: float, E: float, t: float | None = None,
                 t_free: bool = False, w: float | None = None, k: float | None = None,
                 contact_start_m: float | None = None, delta_max: float | None = None,
                 delta_min: float | None = None, interval: str = "jacobian",
                 level: float = 0.95) -> dict[str, Any]:
    """The adhesive fit of a retract segment (``afmfit fit --adhesion``): the row's fields.

    The model is :data:`afmfit.fitting.adhesive.jkr_model` when t is 0 or not known, else
    ``jkr_tension`` (t held, or fitted with `t_free`); the contact point is free, started at
    `contact_start_m` (the approach's). w is held when given, else deduced (log space, started
    from the measured pull-off: :func:`afmfit.fitting.adhesive.start_w`). A w or t whose
    interval spans more than :data:`ADHESION_UNDETERMINED`, or that ran to a bound, is not
    determined: ``adhesion_bound`` says so, and an undetermined t is dropped (re-fitted at
    t = 0, jkr).

    Parameters
    ----------
    retract : Prepared, Curve or (z, F) arrays
        The retract segment (tip position m, force N).
    r, nu : float
        Tip radius (m, held) and Poisson's ratio.
    E : float
        Start value of E (Pa; the approach fit's).
    t : float, optional
        Surface tension (N/m): held, or the start with `t_free`; None or 0: jkr.
    t_free : bool
        Deduce t too (jkr_tension).
    w : float, optional
        Work of adhesion held (J/m²); None: deduced.
    k : float, optional
        Cantilever stiffness (N/m) of the jump-off; None: displacement control.
    contact_start_m : float, optional
        Start of the contact point (m).
    delta_max, delta_min : float, optional
        Fit window (m), as in :func:`afmfit.fitting.modelfit.fit_model`; δ is capped within
        the provider's contact radii.
    interval : {"jacobian", "profile"}
        Profile: for w when deduced, else E.
    level : float

    Returns
    -------
    dict
        The ``adhesion_*``, ``w_*``, ``corr_*_w``, ``pull_off_*`` fields of the row (SI) and
        ``warnings`` (a list, for the row's).

    Raises
    ------
    InputError
        No adhesive provider for the model (e.g. no adhesive table with t ≠ 0), too few
        points, a fit that cannot be evaluated.
    """
    from afmfit.fitting import adhesive

    d = curvedata._data(retract)
    warnings: list[str] = []
    pull = float(min(0.0, np.min(d.f)))
    with_t = bool(t_free or (t not in (None, 0, 0.0)))
    model = adhesive.jkr_tension_model if with_t else adhesive.jkr_model
    why = model.available()
    if why:
        raise InputError(why)
    w0 = w if w is not None else adhesive.start_w(pull, r)
    if w0 is None:
        w0 = 1e-6 * _e_star(E, nu) * r  # no pull-off: w far below E* r
        warnings.append("adhesive fit: the retract has no negative force (no pull-off); w "
                        "started far below E* r")
    fit, dmax = _adhesive_once(d, model, r, nu, E, t if with_t else 0.0, t_free, w, w0, k,
                               contact_start_m, delta_max, delta_min, interval, level)
    bound = None
    if t_free:
        why_t = _undetermined(fit, "t")
        if why_t:  # t not separable from E and w here: the jkr answer, t bounded
            ub = fit.intervals["t"][1]
            bound = _adh_bound("t", ub if np.isfinite(ub) else None, "N/m", why_t + (
                "; at small ω tension barely moves the pull-off, so one retract curve does "
                "not separate t from E and w"))
            warnings.append(f"adhesive fit: {bound['reason']}; t reported as 0 (jkr)")
            model, t_free, with_t = adhesive.jkr_model, False, False
            fit, dmax = _adhesive_once(d, model, r, nu, fit.values["E"], 0.0, False, w,
                                       fit.params["w"], k, fit.contact_point_m, delta_max,
                                       delta_min, interval, level)
    if w is None:
        why_w = _undetermined(fit, "w")
        if why_w and bound is None:
            # the likelihood-ratio bound: the Wald interval of an undetermined w is no bound
            ub = _w_upper_bound(d, model, fit, w0, k, delta_max, delta_min, level)
            if "w" in fit.at_bound:
                why_w += _not_jkr_like(d, model, fit, pull, r, nu, k)
            bound = _adh_bound("w", ub, "J/m^2", why_w)
            warnings.append(f"adhesive fit: {bound['reason']}"
                            + (f"; w <= {ub:.3g} J/m^2 (95 %)" if ub else ""))
    warnings += [f"adhesive fit ({model.name}): {m}" for m in fit.warnings]
    p = fit.params
    t_fit = float(p.get("t", 0.0)) if with_t else 0.0
    po_F, po_d = model.pull_off(r, p["E"], p["w"], t=t_fit, nu=nu, k=k)
    jo_F, jo_d = model.jump_off(r, p["E"], p["w"], t=t_fit, nu=nu, k=k)
    c_tw = fit.corr_of("t", "w") if (t_free and w is None) else None
    if c_tw is not None and abs(c_tw) > 0.95:
        from afmfit import reference_adhesion

        om = float(reference_adhesion.hui_omega(t_fit, p["E"] / (2 * (1 + nu)), r, p["w"]))
        warnings.append(f"adhesive fit: t and w strongly correlated (corr = {c_tw:.3f}; "
                        f"ω = {om:.3g}): this retract hardly separates them")
    names = [n for n in fit.names if n != "contact_point_m"]
    out = {
        "adhesion_model": model.name, "adhesion_solved_for": names,
        "w_J_per_m2": p["w"], "interval_w_J_per_m2": _iv(fit, "w"), "se_w_J_per_m2":
            fit.se.get("w"),
        "adhesion_E_Pa": p["E"], "interval_adhesion_E_Pa": _iv(fit, "E"),
        "adhesion_t_N_per_m": t_fit, "interval_adhesion_t_N_per_m": _iv(fit, "t"),
        "corr_E_w": fit.corr_of("E", "w") if "w" in names else None,
        "corr_t_w": c_tw, "adhesion_corr_E_t": fit.corr_of("E", "t") if t_free else None,
        "pull_off_model_N": po_F, "pull_off_measured_N": pull,
        "adhesion_k_N_per_m": k, "adhesion_contact_point_m": fit.contact_point_m,
        "adhesion_rms_N": fit.rms_N, "adhesion_r2": fit.r2, "adhesion_n_points": fit.n_points,
        "adhesion_bound": bound,
        "adhesion_fit": {"model": model.name, "params": {"r": r, "E": p["E"], "t": t_fit,
                                                          "w": p["w"], "nu": nu, "k": k},
                         "contact_point_m": fit.contact_point_m,
                         "delta_max_m": fit.delta_max_m, "delta_cap_m": dmax,
                         "pull_off_N": po_F, "pull_off_delta_m": po_d, "jump_off_N": jo_F,
                         "jump_off_delta_m": jo_d, "segment": "retract"},
        "warnings": warnings,
    }
    if bound is not None and bound["parameter"] == "w":
        out.update(w_J_per_m2=None, interval_w_J_per_m2=None, se_w_J_per_m2=None)
    return out


def _e_star(E: float, nu: float) -> float:
    """E* = E/(1 − ν²) [Pa]."""
    return float(E) / (1.0 - float(nu) ** 2)


def _adhesive_once(d, model, r, nu, E0, t, t_free, w, w0, k, contact_start_m, delta_max,
                   delta_min, interval, level):
    """One adhesive fit: (ModelFit, δ_max used)."""
    fixed = {"r": r, "nu": nu, "k": k}
    start = {"E": float(E0)}
    if t_free:
        start["t"] = float(t)
    else:
        fixed["t"] = float(t or 0.0)
    if w is None:
        start["w"] = float(w0)
    else:
        fixed["w"] = float(w)
    cap = ADHESION_DEPTH_SHARE * model.depth_range(r, E0, w0, t=float(t or 0.0), nu=nu)
    dmax = cap if delta_max is None else min(delta_max, cap)
    fit = modelfit.fit_model(
        d.prepared, model, start, fixed, delta_max=dmax, delta_min=delta_min,
        log_params=("E", "t", "w"), interval=interval,
        profile_param="w" if w is None else "E", level=level, n_grid=5,
        start_contact_m=contact_start_m)
    return fit, dmax


def _w_upper_bound(d, model, fit, w_ref, k, delta_max, delta_min, level) -> float | None:
    """The 95 % upper bound of w when the fit ran to w's lower end: the w (held, E and the
    contact re-fitted) at which the RSS exceeds its minimum by q² s² (a likelihood ratio,
    as t's bound), on a grid of w from 1e-3 to 10 times `w_ref` (log-interpolated); None
    when no w there crosses it."""
    from afmfit.fitting.intervals import _tq

    rss_min = fit.rms_N ** 2 * fit.n_points
    s2 = rss_min / max(fit.dof, 1)
    thresh = rss_min + _tq(max(fit.dof, 1), level) ** 2 * s2
    fixed = {k_: v for k_, v in fit.params.items() if k_ not in ("E", "w")}
    prev_w, prev_rss = None, rss_min
    for wk in w_ref * np.logspace(-3, 1, 13):
        try:
            f2 = modelfit.fit_model(d.prepared, model, {"E": fit.values["E"]},
                                    {**fixed, "w": float(wk)}, delta_max=fit.delta_max_m,
                                    delta_min=delta_min, n_grid=1,
                                    start_contact_m=fit.contact_point_m)
        except AfmfitError:
            return None
        rss = f2.rms_N ** 2 * f2.n_points
        if rss > thresh:
            if prev_w is None:
                return float(wk)
            u = (thresh - prev_rss) / max(rss - prev_rss, 1e-300)
            return float(np.exp(np.log(prev_w) + u * (np.log(wk) - np.log(prev_w))))
        prev_w, prev_rss = float(wk), rss
    return None


def _not_jkr_like(d, model, fit, pull, r, nu, k) -> str:
    """Why a retract with a clear pull-off still gives no w: its adhesion reaches further than
    a JKR contact with that pull-off (a longer-ranged or tethered adhesion), said in numbers;
    '' when the pull-off is within the noise."""
    if not pull < -5.0 * d.noise:
        return ""
    i = int(np.argmin(d.f))
    reach = fit.contact_point_m - float(d.z[i])  # δ of the measured pull-off (< 0: beyond)
    w_po = abs(pull) / (1.5 * np.pi * r)
    try:
        _, d_jkr = model.pull_off(r, fit.values["E"], w_po, nu=nu, k=k)
    except AfmfitError:
        return ""
    return (f"; the measured pull-off ({pull:.3g} N) is at δ = {reach:.3g} m, where a JKR "
            f"contact with that pull-off (w = {w_po:.3g} J/m^2) has it at δ = {d_jkr:.3g} m: "
            "this adhesion is not JKR-like (longer-ranged), no short-range w describes it")


def _iv(fit, name):
    return list(fit.intervals[name]) if name in fit.intervals else None


def _undetermined(fit, name: str) -> str | None:
    """Why `name` is not determined by this fit (a bound, a too wide interval), else None."""
    if name not in fit.names:
        return None
    if name in fit.at_bound:
        return f"{name} ran to its bound ({fit.values[name]:.3g}): not determined by the retract"
    lo, hi = fit.intervals[name]
    if not (lo > 0 and np.isfinite(hi)) or hi / lo > ADHESION_UNDETERMINED:
        return (f"{name} is not determined: its 95 % interval [{lo:.3g}, {hi:.3g}] spans more "
                f"than a factor {ADHESION_UNDETERMINED:g}")
    return None


def _adh_bound(name: str, value, unit: str, reason: str) -> dict[str, Any]:
    return {"parameter": name, "side": "upper", "value": value, "unit": unit, "level": 0.95,
            "reason": reason}
