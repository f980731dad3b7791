"""The stages of one curve's fit, in order: :func:`fit_curve`.

preprocess, onset, hertz, sneddon, model, intervals, bound_check, power_law, sensitivity,
apparent_E, adhesion, quality: each a named step building a frozen
:class:`~afmfit.fitting.result.FitResult` by replacement. The batch's steps for one curve
(what to solve for, the fit range, the identifiability of t, the calibration, the row) are
:mod:`afmfit.fitting.row`; docs/method/pipeline.md describes the method. SI units.
"""

from __future__ import annotations

from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from afmfit.curves import contact_point
from afmfit.errors import AfmfitError, InputError
from afmfit.fitting import data as curvedata
from afmfit.fitting import diagnostics, fits, modelfit, models
from afmfit.fitting.powerlaw_many import PowerLawRequest
from afmfit.fitting.quality import _contact_residuals, fit_quality, residual_stats
from afmfit.fitting.result import FitResult
from afmfit.fitting.schema import PARAM_KEY
from afmfit.fitting.stages import StageFailed, bound_message, on_lower, run_stage, run_stage_steps
from afmfit.fitting.steps import answer_alone
from afmfit.forcetable import TIP

__all__ = ["fit_curve"]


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
    as_steps: bool = False,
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
    as_steps : bool
        Return the fit as steps instead: a generator that yields its onset-held re-fits
        (:class:`~afmfit.fitting.refits.RefitRequest`, sent back their answer) and returns
        the FitResult, so that the re-fits of many curves are solved as one batch
        (:func:`afmfit.fitting.many.fit_many`).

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
    steps = _fit_curve_steps(data, on_error, label, solve_for, dict(
        r=r, nu=nu, model=model, model_name=model_name, model_kwargs=model_kwargs, E=E, t=t,
        onset=onset, interval=interval, level=level, delta_max=delta_max,
        delta_min=delta_min, powerlaw_delta_max=powerlaw_delta_max,
        sensitivity_shifts=sensitivity_shifts, sensitivity_shift_m=sensitivity_shift_m,
        retract=retract,
        spring_constant=spring_constant if spring_constant is not None else getattr(
            data, "spring_constant", None)))
    return steps if as_steps else answer_alone(steps)


def _fit_curve_steps(data, on_error, label, solve_for, kw):
    try:
        res = yield from _fit_curve(data, solve_for=solve_for, label=label, **kw)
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
        self.res = self.res.with_changes(**changes)

    def stage(self, name: str, fn, required: bool = False):
        """``fn(changes)`` as stage `name`; what it put in `changes` goes into the result
        even when it then failed (the parts found before the failure are kept)."""
        changes: dict[str, Any] = {}
        try:
            return run_stage(self.errors, name, lambda: fn(changes), required=required)
        finally:
            if changes:
                self.update(**changes)

    def stage_steps(self, name: str, fn):
        """:meth:`stage` of a stage written as steps (``fn(changes)`` a generator)."""
        changes: dict[str, Any] = {}
        try:
            return (yield from run_stage_steps(self.errors, name, fn(changes)))
        finally:
            if changes:
                self.update(**changes)


def _fit_curve(data, *, r, nu, solve_for, model, model_name, model_kwargs, E, t, onset,
               interval, level, delta_max, delta_min, powerlaw_delta_max, sensitivity_shifts,
               sensitivity_shift_m, retract, label, spring_constant=None
               ) -> Generator[Any, Any, FitResult]:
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
        _onset(run)
        yield from _references(run)  # these pause at their fits (see fit_curve's as_steps)
        yield from _main_fit(run)
        yield from _power_law(run)  # and this at its power law
        yield from _sensitivity(run)  # and this at its re-fits
        for step in (_apparent_E, _adhesion, _quality):
            step(run)
    except StageFailed as exc:
        # the stage's message may start with the label already ("x.csv: model: x.csv: ...")
        why = str(exc).removeprefix(f"{label}: ")
        run.update(error=f"{label}: {exc.stage}: {why}", error_stage=exc.stage,
                   quality="failed", quality_reasons=[f"stopped at {exc.stage}: {why}"])
        return run.res.with_changes(warnings=run.warnings)
    quality, reasons = fit_quality(run.res)
    return run.res.with_changes(warnings=run.warnings, quality=quality, quality_reasons=reasons)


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
    if method not in ("fit", "given"):
        _onset_check(run, method, contact_kw["contact_point_m"])
    contact_kw["delta_min"] = run.delta_min
    run.contact_kw = contact_kw


#: a held onset further than this many indentation depths from where the force rises like a
#: contact (the Hertz scan's contact point) is questioned on the row
ONSET_SCAN_FACTOR = 1.0


def _onset_check(run: _Run, method: str, z_onset: float) -> None:
    """Question an onset method's contact point that lies far from where the force rises
    like a contact (the Hertz scan of the approach, as the fits start from): a long-range
    force or a drifting baseline before the contact (the flipsign JPK curve: ``baseline``
    2.7 µm before a rise 0.25 µm deep, E 35 Pa against 5 kPa with the contact fitted)."""
    from .start import _hertz_scan

    prepared = run.d.prepared
    z, f = prepared.tip_position_m, prepared.force_N
    try:
        z0, _ = _hertz_scan(z, f, owner=prepared)
    except Exception:  # noqa: BLE001 - a check only: no scan, no question
        return
    depth = float(z0 - np.min(z))
    gap = float(z_onset - z0)
    if depth > 0 and abs(gap) > ONSET_SCAN_FACTOR * depth:
        where = "before" if gap > 0 else "after"
        run.warnings.append(
            f"onset {method}: its contact point lies {abs(gap):.3g} m {where} the one where the "
            f"force rises like a contact ({z0:.4g} m, the Hertz scan), {abs(gap) / depth:.2g} "
            f"times the indentation depth: a long-range force or a drifting baseline precedes "
            f"the contact, and E fitted from this onset is biased (--onset fit fits it)")


def _references(run: _Run):
    """The t = 0 references: Hertz (what nanite / JPK DP report), Sneddon (the t = 0
    answer; required when it is the model). Steps: yields their fits."""
    prepared, r, nu, kw = run.d.prepared, run.r, run.nu, run.contact_kw
    # its E, contact and depth are all the row takes: no covariance (statistics=False)
    hz = yield from run_stage_steps(run.errors, "hertz", fits.hertz_E_Pa(
        prepared, r, nu, delta_max=run.delta_max, statistics=False, as_steps=True, **kw))
    sn_start, start_contact = None, None
    if hz is not None:
        run.update(hertz_E_Pa=hz.values["E"])
        depth = 0.5 * hz.delta_max_m  # where the starts below match the previous fit's force
        sn_start = fits._matched_E(models.sneddon_model, {"r": r, "nu": nu}, hz.values["E"],
                                    models.hertz_model(depth, r, hz.values["E"], nu), depth,
                                    steps=1)
        start_contact = hz.contact_point_m
    sn = yield from run_stage_steps(run.errors, "sneddon", fits.sneddon_E_Pa(
        prepared, r, nu, delta_max=run.delta_max, start_contact_m=start_contact,
        start_E=sn_start, as_steps=True, **kw), required=_sneddon_is_main(run))
    if sn is not None:
        run.update(sneddon_E_Pa=sn.values["E"], sneddon_interval_E_Pa=list(sn.intervals["E"]),
                   sneddon_se_E_Pa=sn.se["E"], sneddon_rms_N=sn.rms_N,
                   sneddon_n_points=sn.n_points, sneddon_contact_point_m=sn.contact_point_m)
    run.hz, run.sn = hz, sn


def _sneddon_is_main(run: _Run) -> bool:
    return run.model is models.sneddon_model and run.solve_for == ["E"]


def _held_and_start(run: _Run, *, need_start: bool = True
                    ) -> tuple[dict, dict | None, float | None]:
    """(held parameters, start values, start contact) of the main fit; the start values
    are None when not `need_start` (the main fit is the Sneddon reference, already done)."""
    r, E, t, nu, solve_for = run.r, run.E, run.t, run.nu, run.solve_for
    held = {"r": r, "E": E, "t": 0.0 if t is None else t}
    fixed = {k: v for k, v in held.items() if k not in solve_for}
    if fixed.get("E") is None and "E" not in solve_for:
        raise InputError("E is neither solved for nor given")
    fixed["nu"] = nu
    fixed.update(run.model_kwargs or {})
    ref = run.sn if run.sn is not None else run.hz
    if not need_start:
        return fixed, None, ref.contact_point_m if ref is not None else None
    start = {k: (r if k == "r" else (E if k == "E" else t)) for k in solve_for}
    if "E" in start and start["E"] is None and ref is not None:
        start["E"] = ref.values["E"]
        if solve_for == ["E"]:  # the E at which the model matches the Sneddon fit's force
            depth = 0.5 * ref.delta_max_m
            f_ref = float(models.sneddon_model(depth, r, ref.values["E"], nu))
            start["E"] = fits._matched_E(run.model, fixed, ref.values["E"], f_ref, depth)
    return fixed, start, ref.contact_point_m if ref is not None else None


#: a main fit with t free whose quick fit ends at or below the Sneddon fit's RSS (the t = 0
#: optimum, which no starting contact point improves) keeps it without its grid
JOINT_ACCEPT = True


def _main_fit(run: _Run):
    """The asked-for fit, its intervals, and what a bound it ran to says. Steps: yields
    its fits."""
    reuse = _sneddon_is_main(run) and run.interval != "profile"
    fixed, start, start_contact = _held_and_start(run, need_start=not reuse)
    solve_for = run.solve_for

    accept = None
    if JOINT_ACCEPT and "t" in solve_for and run.sn is not None:
        accept = run.sn.rms_N ** 2 * run.sn.n_points * (1.0 + 1e-6)

    def main_fit():
        if reuse:
            return run.sn
        return (yield from modelfit.fit_model(
            run.d.prepared, run.model, start, fixed, delta_max=run.delta_max,
            interval=run.interval, level=run.level, start_contact_m=start_contact,
            accept_rss=accept, as_steps=True, **run.contact_kw))

    main = yield from run_stage_steps(run.errors, "model", main_fit(), required=True)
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
               variance_inflation=dict(main.variance_inflation),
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


def _power_law(run: _Run):
    """F = a δ^b on 0 < δ ≤ r/4 and the seed's eq. 3 τ from b. Steps: yields the fit
    (:class:`~afmfit.fitting.powerlaw_many.PowerLawRequest`: the curves of a batch are
    fitted together)."""
    def power_law(upd):
        r_m = run.res.r_m
        d = run.d
        dmax = run.powerlaw_delta_max if run.powerlaw_delta_max is not None else 0.25 * r_m
        pl, dmax_pl = yield PowerLawRequest(run.main.contact_point_m - d.z, d.f, dmax,
                                            run.main.se.get("contact_point_m"), d.label)
        upd.update(a=pl.a, b=pl.b, se_a=pl.se_a, se_b=pl.se_b, powerlaw_delta_max_m=dmax_pl)
        want = run.powerlaw_delta_max or 0.25 * r_m
        if dmax_pl < 0.95 * want:
            run.warnings.append(f"power law: the curve reaches only δ = {dmax_pl:.3g} m < "
                                f"{want:.3g} m; a, b are not the canonical [0, r/4] values")
        eq3 = diagnostics.seed_eq3_crosscheck(pl.b, pl.se_b)
        upd["tau_eq3"] = eq3.tau
        held = [n for n, v in (("E", run.E), ("t", run.t)) if v is not None]
        verdict = diagnostics.powerlaw_verdict(pl.b, pl.se_b, run.level, held)
        if verdict.kind == "undetermined":  # the row does not carry a τ it says means nothing
            upd["tau_eq3"] = float("nan")
        if verdict.message:  # b outside the physical range or undetermined: eq. 3's word
            run.warnings.append(verdict.message)  # would mislead
        elif eq3.message:
            run.warnings.append(eq3.message)

    yield from run.stage_steps("power_law", power_law)
    if "power_law" in run.errors:
        run.warnings.append(f"power law not fitted: {run.errors['power_law']}")


def _sensitivity(run: _Run):
    """The first solved parameter with the contact point held at shifted positions (the
    others re-fitted, same bounds); ``sensitivity_shifts=()`` skips it. Steps: yields its
    re-fits."""
    if not len(run.sensitivity_shifts):
        return
    main, solve_for = run.main, run.solve_for

    def sensitivity(upd):
        par = solve_for[0]
        shift = run.sensitivity_shift_m
        if shift is None:
            shift = diagnostics.noise_shift_m(main, run.model, run.d.noise)
        s, v = yield from diagnostics.onset_sensitivity_steps(
            run.d.prepared, run.model, {k: main.values[k] for k in solve_for}, run.fixed,
            contact_point_m=main.contact_point_m, parameter=par, shift_m=shift,
            shifts=run.sensitivity_shifts, delta_max=run.delta_max, delta_min=run.delta_min,
            value_at_zero=main.values[par], bounds=main.bounds,
        )
        upd["onset_sensitivity"] = {"parameter": par, "unit_shift_m": shift, "shift_m": s,
                                    "value": v}

    yield from run.stage_steps("sensitivity", sensitivity)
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
