"""One curve's row of ``afmfit fit``: what to solve for, the fit, t's identifiability, the row.

:func:`fit_one` fits one loaded curve with a :class:`~afmfit.fitting.settings.FitSettings`
and always returns a row (keys: :mod:`afmfit.fitting.schema`), an error row when the curve
cannot be fitted. Steps, in order: resolve, preprocess, model, start r, fit (iterated over
the fit range when r is solved for), table depth, tension (identifiability of t), E bound,
calibration, quality, the row; docs/method/pipeline.md describes them. SI units.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from afmfit import __version__
from afmfit.errors import AfmfitError, InputError
from afmfit.fitting import diagnostics, fits, intervals, models, pipeline, problem
from afmfit.fitting.quality import fit_quality
from afmfit.fitting.refits import RefitRequest
from afmfit.fitting.result import FitResult, _jsonable
from afmfit.fitting.schema import ADHESION_KEYS, PARAM_KEY, STABLE_KEYS
from afmfit.fitting.settings import FitSettings, Resolved
from afmfit.fitting.stages import run_stage, run_stage_steps
from afmfit.fitting.tension import UNDETERMINED_FACTOR, e_bound, tension_test_steps
from afmfit.forcetable import TIP

__all__ = ["UNDETERMINED_FACTOR", "error_row", "fit_one"]

#: δ/r beyond which a fit without a depth cap (Sneddon, Hertz at t = 0) is said to go deeper
#: than the force table, which the fits with tension are capped at
SPHERE_DEPTH = 0.5


def base_row(settings: FitSettings, file: str, curve: int | None) -> dict[str, Any]:
    """The keys every row starts with: the stable ones (None), where it comes from, the
    settings."""
    row = {k: None for k in STABLE_KEYS}
    row.update(file=file, curve=curve, source_path=str(Path(file).resolve()) if file else None,
               afmfit_version=__version__)
    row["settings"] = settings.row_settings()
    return row


def error_row(settings: FitSettings, file, curve, msg: str, stage: str) -> dict[str, Any]:
    """The row of a curve (or file: `curve` None) that could not be fitted.

    Parameters
    ----------
    settings : FitSettings
    file : str
    curve : int or None
    msg : str
        Why (one line, shown to the user).
    stage : str
        Where it stopped (``load``, ``settings``, ``internal`` or a stage of the fit).

    Returns
    -------
    dict
        The base row with `error`, `error_stage`, quality "failed" and no warnings.
    """
    row = base_row(settings, file, curve)
    row["error"] = msg
    row["error_stage"] = stage
    row["warnings"] = []
    # as a curve whose fit stopped: quality "failed" (a load or settings error was None)
    row["quality"] = "failed"
    row["quality_reasons"] = [f"stopped at {stage}: {msg}"]
    return row


def fit_one(curve, settings: FitSettings) -> dict[str, Any]:
    """Fit one loaded curve with the batch settings.

    Parameters
    ----------
    curve : afmfit.curves.Curve
    settings : FitSettings
        Checked, with the table resolved (:meth:`FitSettings.with_table`).

    Returns
    -------
    dict
        The row (JSON-plain, SI); an error row when the curve cannot be fitted, never an
        exception, whatever went wrong.
    """
    from afmfit.fitting.many import fit_many

    return fit_many([curve], settings)[0]


@dataclass
class _Curve:
    """One curve on its way to a row: inputs, model, the result (replaced, never mutated)."""

    curve: Any
    settings: FitSettings
    how: Resolved
    row: dict
    warnings: list
    errors: dict = field(default_factory=dict)
    prepared: Any = None
    retract: Any = None
    model: Any = None
    model_name: str = ""
    model_kwargs: dict = field(default_factory=dict)
    cap: float | None = None
    res: FitResult | None = None
    dmax: float | None = None
    dmin: float | None = None
    fixed: dict = field(default_factory=dict)
    bound: dict | None = None
    deepest: float = 0.0
    t0_contact: float | None = None  # the contact point of a bonded row's t = 0 fit

    @property
    def window(self) -> dict:
        return {"delta_max": self.dmax, "delta_min": self.dmin}


def _fit_one(curve, settings: FitSettings, how: Resolved, row: dict
             ) -> Generator[RefitRequest, Any, dict[str, Any]]:
    """One curve's row, as steps: pauses at its onset-held re-fits (see :func:`fit_many`)."""
    c = _Curve(curve, settings, how, row, list(how.notes))
    _preprocess(c)
    _choose_model(c)
    yield from _fit(c)
    if c.res.error:  # a stage the answer needs failed: the row keeps what the others found
        return _failed_row(c)
    _depth_warning(c)
    _held(c)
    if "t" in how.solve:
        c.bound = yield from run_stage_steps(c.errors, "tension", tension_test_steps(c))
        if "tension" in c.errors:
            c.warnings.append(f"identifiability of t not tested: {c.errors['tension']}")
    if _sensitivity_after_tension(c):
        yield from _sensitivity(c)
    e_bound(c)
    _interval_note(c)
    cal = run_stage(c.errors, "calibration", lambda: _calibration(c))
    if "calibration" in c.errors:
        c.warnings.append(f"calibration uncertainty not propagated: {c.errors['calibration']}")
    _verdict(c)
    _model_validity(c)
    row = _row(c, cal)
    _adhesive(c, row)
    return row


def _adhesive(c: _Curve, row: dict) -> None:
    """The adhesion keys (null), and with ``--adhesion`` the retract fitted with the adhesive
    model, started from this fit (:func:`~afmfit.fitting.adhesive_fit.fit_adhesive`); a failure
    is a failed side stage."""
    import numpy as np

    from afmfit.fitting import adhesive_fit

    row.update(dict.fromkeys(ADHESION_KEYS))
    res, s = c.res, c.settings
    if not s.adhesion:
        return
    # the adhesion check's advice is taken: say where its answer is instead
    row["warnings"] = [w.replace("(fit --adhesion fits the retract with it)",
                                 "(the adhesion_* fields: the retract fitted with it)")
                       for w in row.get("warnings") or []]
    ret = c.prepared if s.segment == "retract" else c.retract
    try:
        if ret is None:
            raise InputError(f"{c.curve.label}: no retract segment to fit with adhesion")
        E0 = res.E_Pa or res.sneddon_E_Pa or res.hertz_E_Pa
        if not E0:
            raise InputError("no E from the approach fit to start from")
        t_free = "t" in c.how.solve and res.t_N_per_m is not None
        t = res.t_N_per_m if t_free else c.how.t
        with np.errstate(all="ignore"):
            out = adhesive_fit.fit_adhesive(
                ret, r=res.r_m, nu=c.how.nu, E=E0, t=t, t_free=t_free, w=s.w,
                k=c.curve.spring_constant, contact_start_m=res.contact_point_m,
                delta_max=c.dmax, delta_min=c.dmin, interval=s.interval, table=s.table)
    except AfmfitError as exc:
        row["errors"] = {**(row.get("errors") or {}), "adhesive": str(exc)}
        row["warnings"] = list(row.get("warnings") or []) + [f"adhesive fit not made: {exc}"]
        return
    except Exception as exc:  # noqa: BLE001 - a bug in a side stage must not cost the row
        msg = f"an internal error stopped the adhesive fit ({str(exc)[:200]}); please report it"
        row["errors"] = {**(row.get("errors") or {}), "adhesive": msg}
        row["warnings"] = list(row.get("warnings") or []) + [msg]
        return
    row["warnings"] = list(row.get("warnings") or []) + out.pop("warnings")
    row.update(_jsonable(out))


def _preprocess(c: _Curve) -> None:
    """The fitted segment (required) and, when fitting the approach, the retract."""
    from afmfit.curves import prepare

    curve, segment = c.curve, c.settings.segment
    c.prepared = run_stage(c.errors, "preprocess", lambda: prepare(curve, segment),
                           required=True)
    if segment == "approach" and curve.retract is not None and len(curve.retract):
        try:
            c.retract = prepare(curve, "retract", approach=c.prepared)
        except AfmfitError:
            c.retract = None


def _choose_model(c: _Curve) -> None:
    """The ``--model``; without it Sneddon when E alone is solved for at t = 0 (unless the
    contact is bonded with ν < 0.5, whose t = 0 force is not Sneddon's: 1.7 % above it at
    ν = 0.3), else the force table (capped at its deepest δ/r)."""
    name = c.settings.model
    sneddon_t0 = (c.how.t == 0 and c.how.solve == ["E"]
                  and (c.settings.contact != "bonded" or c.how.nu >= 0.5))
    if name not in (None, "table"):
        from afmfit.fitting.modelchoice import force_model

        c.model, c.model_kwargs = force_model(name, c.settings.contact)
        c.model_name = name
        c.row.update(table_path=None, table_hash=None, table_accuracy=None)
    elif name == "table" or (name is None and not sneddon_t0):
        from afmfit.forcetable import load_table

        tab = load_table(c.settings.table)
        c.model, c.model_name = tab.force, "table"
        c.model_kwargs = {"contact": c.settings.contact}
        c.cap = float(tab.delta[-1]) * (1 - 1e-3)
        c.row.update(table_path=tab.path, table_hash=tab.content_hash,
                     table_accuracy=tab.accuracy)
    else:
        c.model, c.model_name, c.model_kwargs = models.sneddon_model, "sneddon", {}
        c.row.update(table_path=None, table_hash=None, table_accuracy=None)


def _start_r(c: _Curve) -> float:
    """r to start from: given, the file's, or (solving r without a start) from Hertz with E
    known (the small-depth E ∝ r^-(2-n): :meth:`afmfit.tip.Tip.length_for_modulus`)."""
    if c.how.r is not None:
        return c.how.r
    E, nu = c.how.E, c.how.nu
    hz1 = run_stage(c.errors, "start", lambda: fits.hertz_E_Pa(c.prepared, 1.0, nu),
                    required=True)
    r = TIP.length_for_modulus(hz1.values["E"], E)
    lo_r, hi_r = problem.PHYSICAL_BOUNDS["r"]
    if not lo_r <= r <= hi_r:
        raise InputError(f"{c.curve.label}: with E = {E:.3g} Pa the Hertz fit asks for "
                         f"r ≈ {r:.3g} m, outside [{lo_r:g}, {hi_r:g}] m: check E and "
                         "the units of the file")
    return r


def _fit(c: _Curve):
    """:func:`~afmfit.fitting.pipeline.fit_curve` on the fit range; when r is solved for and
    the range depends on it, repeated (up to 3 times) with the range of the new r. Steps."""
    s, how = c.settings, c.how
    r_cur = _start_r(c)
    for _ in range(3 if "r" in how.solve and (s.range or c.cap) else 1):
        c.dmax = s.delta_max(r_cur, c.cap)
        c.dmin = s.delta_min(r_cur)
        if c.dmin is not None and c.dmax is not None and c.dmin >= c.dmax:
            raise InputError(f"--range: the lower end {c.dmin:.3g} m is not below the upper "
                             f"end {c.dmax:.3g} m (with r = {r_cur:.3g} m and the table's "
                             "depth)")
        res = yield from pipeline.fit_curve(
            c.prepared, r=r_cur, nu=how.nu, solve_for=how.solve, model=c.model,
            model_name=c.model_name, model_kwargs=c.model_kwargs, E=how.E, t=how.t,
            onset=s.onset, interval=s.interval, delta_max=c.dmax, delta_min=c.dmin,
            sensitivity_shifts=(diagnostics.DEFAULT_SHIFTS if s.sensitivity
                                and not _sensitivity_after_tension(c) else ()),
            retract=c.retract, label=c.curve.label, on_error="record",
            spring_constant=c.curve.spring_constant, as_steps=True)
        if res.error or "r" not in how.solve or abs(res.r_m / r_cur - 1) < 1e-3:
            break
        r_cur = res.r_m
    c.errors.update(res.errors or {})
    c.res = res.with_changes(errors=c.errors)


def _sensitivity_after_tension(c: _Curve) -> bool:
    """E and t both deduced: the onset sensitivity waits for the test of t, so that it is of
    the fit the row reports (the joint one, or Sneddon's when t is not determined)."""
    return bool(c.settings.sensitivity and {"E", "t"} <= set(c.how.solve))


def _sensitivity(c: _Curve):
    """The onset sensitivity of the reported E: of the joint E, t fit (as the pipeline makes
    it), or of the Sneddon fit when E is reported at t = 0 (the joint re-fits would describe
    a fit the row no longer reports, and wander along the E–t valley). Steps."""
    import numpy as np

    from afmfit.fitting.data import _data, fit_window
    from afmfit.fitting.start import _noise_depth

    res, nu = c.res, c.how.nu
    d = c.prepared
    dd = _data(d)

    def sensitivity():
        if res.model == "sneddon (t = 0)":
            if res.sneddon_contact_point_m is None:
                raise InputError("no Sneddon fit to re-fit")
            model = models.sneddon_model
            params = {"E": res.sneddon_E_Pa}
            fixed = {"r": res.r_m, "nu": nu, "t": 0.0}
            z0, bounds = res.sneddon_contact_point_m, None
        else:
            model = c.model
            params = {p: getattr(res, PARAM_KEY[p]) for p in res.solved_for}
            # a bonded contact's E at t = 0 (tension.own_t0_force): the table, t held at 0,
            # around that fit's own contact point (as Sneddon's around its own)
            at_t0 = res.model == "table (t = 0)"
            fixed = dict(c.fixed, t=0.0) if at_t0 else c.fixed
            z0 = c.t0_contact if at_t0 and c.t0_contact is not None else res.contact_point_m
            bounds = {k: tuple(v) for k, v in (res.fit_bounds or {}).items()}
        # the noise width as a distance, on the fitted range (as noise_shift_m of the fit)
        keep = fit_window(dd.z, z0, c.dmax, c.dmin)
        deepest = float(np.max(z0 - dd.z[keep])) if keep.any() else 0.0
        shift = _noise_depth(model, {**fixed, **params}, dd.noise, max(deepest, 1e-12))
        par = next(iter(params))
        s, v = yield from diagnostics.onset_sensitivity_steps(
            d, model, params, fixed, contact_point_m=z0, parameter=par, shift_m=shift,
            shifts=diagnostics.DEFAULT_SHIFTS, delta_max=c.dmax, delta_min=c.dmin,
            value_at_zero=params[par], bounds=bounds)
        return {"parameter": par, "unit_shift_m": shift, "shift_m": s, "value": v}

    got = yield from run_stage_steps(c.errors, "sensitivity", sensitivity())
    c.res = res.with_changes(onset_sensitivity=got or {})
    if "sensitivity" in c.errors:
        c.warnings.append(f"onset sensitivity not computed: {c.errors['sensitivity']}")


def _result_keys(c: _Curve) -> dict[str, Any]:
    """The result's fields for the row (its label is the file's), warnings merged."""
    d = {f.name: getattr(c.res, f.name) for f in fields(c.res) if f.name != "label"}
    d["warnings"] = c.warnings + list(d.get("warnings") or [])
    return d


def _failed_row(c: _Curve) -> dict[str, Any]:
    c.row.update(_result_keys(c))
    c.row.update(model=c.res.model or c.model_name, nu=c.how.nu,
                 contact=c.settings.contact, r_source=c.how.r_source)
    return _jsonable(c.row)


def _depth_warning(c: _Curve) -> None:
    """The curve goes deeper than the table: say how much was left out."""
    import numpy as np

    res_r = c.res.r_m
    deepest = float(np.max(c.res.contact_point_m - c.prepared.tip_position_m))
    c.deepest = deepest
    s = c.settings
    if c.cap is not None and deepest > c.cap * res_r and (
            s.range is None or s.delta_max(res_r, None) > c.cap * res_r):
        c.warnings.append(f"the curve reaches δ/r = {deepest / res_r:.3g}; fitted only up "
                          f"to the table's δ/r = {c.cap:.3g}")
    fitted = deepest if c.dmax is None else min(deepest, c.dmax)
    if c.cap is None and res_r and fitted > SPHERE_DEPTH * res_r:
        # Sneddon and Hertz have no depth limit of their own: say what the table's cap
        # says for the fits with t (and the sphere past its equator, beyond δ = r)
        past = (" and past the sphere's equator (δ > r), where a real tip is no longer a "
                "sphere" if fitted > res_r else "")
        c.warnings.append(
            f"fitted to δ/r = {fitted / res_r:.3g}, deeper than the force table's δ/r = "
            f"{SPHERE_DEPTH:g} that the fits with tension use{past}: the tip radius may be "
            f"wrong; --range 0:{SPHERE_DEPTH:g}r fits the part a fit of t would")


def _held(c: _Curve) -> None:
    """The held parameters of the profile re-fits (the model's keywords included)."""
    how = c.how
    fixed = {"nu": how.nu, **c.model_kwargs}
    for p, v in (("r", c.res.r_m), ("E", how.E), ("t", how.t)):
        if p not in how.solve:
            fixed[p] = v if v is not None else 0.0
    c.fixed = fixed


def _interval_note(c: _Curve) -> None:
    """With ``--interval profile``, say which deduced parameters kept the linearised
    interval: the profile is of the first one only (E when E and t are deduced)."""
    res = c.res
    methods = res.interval_method or {}
    kept = [p for p in res.solved_for if methods.get(p) == "jacobian"
            and getattr(res, "interval_" + PARAM_KEY[p], None)]
    upper = [p for p in res.solved_for if str(methods.get(p, "")).startswith("t = 0 fit")]
    if c.settings.interval == "profile" and upper:  # tension._e_interval_with_t's
        c.warnings.append(
            f"--interval profile: the upper end of {', '.join(upper)}'s interval is the "
            "linearised (Jacobian) one of the t = 0 fit reported; its lower end allows t up to "
            "its bound")
    if c.settings.interval != "profile" or not kept:
        return
    if any(v == "profile" for v in methods.values()):
        c.warnings.append(
            f"--interval profile profiles one parameter: the interval of {', '.join(kept)} "
            "is the linearised (Jacobian) one")
    else:  # the joint fit's profile went with it: E is the t = 0 fit's, with its interval
        c.warnings.append(
            f"--interval profile: the interval of {', '.join(kept)} is the linearised "
            "(Jacobian) one of the t = 0 fit reported")


#: the models of a row whose t was not determined: E reported at t = 0
_AT_T0 = ("sneddon (t = 0)", "table (t = 0)")


def _calibration(c: _Curve) -> dict | None:
    """The calibration errors' effect, with the widened intervals put in the result."""
    res = c.res
    solved = [p for p in res.solved_for if getattr(res, PARAM_KEY[p]) is not None]
    cal_fixed = dict(c.fixed, t=0.0) if res.model in _AT_T0 else c.fixed
    out, widened = intervals.calibration_intervals(c.prepared, c.model, res, solved, cal_fixed,
                                                   c.settings.as_dict(), c.window)
    c.res = res.with_changes(**widened)
    return out


def _verdict(c: _Curve) -> None:
    """The quality verdict, and the tip radius questioned when a much deeper curve than the
    table is fitted badly."""
    c.res = c.res.with_changes(errors=c.errors)
    quality, reasons = fit_quality(c.res)
    c.res = c.res.with_changes(quality=quality, quality_reasons=reasons)
    res, cap, deepest = c.res, c.cap, c.deepest
    if (cap is not None and deepest > 2.0 * cap * res.r_m and res.quality == "poor"
            and "r" not in c.how.solve):
        msg = (f"the tip radius may be wrong: with r = {res.r_m:.3g} m the curve reaches "
               f"δ/r = {deepest / res.r_m:.3g}, beyond the table's {cap:.3g}, and the part "
               f"kept is not described (R² = {res.r2:.3g}); the data ask for r ≥ "
               f"{deepest / cap:.3g} m to stay within the table")
        c.warnings.append(msg)
        c.res = res.with_changes(bound_message=res.bound_message or msg)
    if res.E_Pa and res.t_N_per_m is not None and res.r_m:
        from afmfit import reference

        c.res = c.res.with_changes(tau=float(TIP.tau(
            res.t_N_per_m, reference.reduced_modulus(res.E_Pa, c.how.nu), res.r_m)))


def _model_validity(c: _Curve) -> None:
    """Flag the row poor, and say why, where its fitted values lie outside the validity
    its force model declares (a registered model's optional ``validity``; only
    ``tension_first_order`` has one)."""
    res = c.res
    validity = getattr(c.model, "validity", None)
    if validity is None or res.E_Pa is None:
        return
    deepest = c.deepest if c.dmax is None else min(c.deepest, c.dmax)
    values = {"r": res.r_m, "E": res.E_Pa, "t": res.t_N_per_m, "nu": c.how.nu}
    msg = validity(values, deepest)
    if msg:
        c.warnings.append(msg)
        c.res = res.with_changes(quality="poor", quality_reasons=[*res.quality_reasons, msg])


def _row(c: _Curve, cal) -> dict[str, Any]:
    """The row: the base keys, the result's fields, then the batch's."""
    row = c.row
    row.update(_result_keys(c))
    acc = row.get("table_accuracy") or 1e-3
    tau = row.get("tau")
    regime = None
    if tau is not None:
        # share of tension in the force at δ = r/4, first order: τ·S1 with S1 ~ 2π c0·sqrt(r/δ)
        regime = ("Hertz/Sneddon within accuracy" if tau < acc / 10
                  else "tension matters: Hertz would be biased")
    row.update(
        bound=c.bound, calibration=cal, regime=regime, fit_range=c.settings.fit_range,
        fit_delta_max_m=c.dmax, fit_delta_min_m=c.dmin, nu=c.how.nu,
        contact=c.settings.contact, model=c.res.model, r_source=c.how.r_source,
        preprocessing=c.prepared.describe(c.curve), error=None, error_stage=None,
    )
    return _jsonable(row)
