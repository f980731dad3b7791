"""The identifiability of t in a row (``r and E``, ``r only``): a likelihood-ratio test
against t = 0, t's upper bound when the data do not determine it (with E free, E reported at
t = 0), t's profile-likelihood interval where the linearised one means nothing, and E's bound
in the membrane limit. docs/method/pipeline.md ("Identifiability of t") describes them.

Each function takes the row's ``_Curve`` (:mod:`afmfit.fitting.row`) and replaces its result.
"""

from __future__ import annotations

import math

from afmfit.errors import InputError
from afmfit.fitting import intervals, tprofile
from afmfit.fitting.result import FitResult

#: an interval wider than this factor (high/low) means "not determined"
UNDETERMINED_FACTOR = 10.0
#: a t that rejects t = 0 by less than this likelihood ratio [σ²] (t̂ within ~10 standard
#: errors of 0) gets the profile-likelihood interval: its likelihood is far from the parabola
#: of the linearised one, whose interval held the true t of 68 % of the curves with a ratio of
#: 10–25 at tau = 0.1, the profile's of 95 % (benchmarks/joint_coverage.py)
PROFILE_LR = 100.0


def _quantile(c) -> float:
    """Two-sided 95 % Student quantile at the main fit's degrees of freedom."""
    onset_held = c.settings.onset != "fit"
    dof = (c.res.n_points or 0) - len(c.how.solve) - (0 if onset_held else 1)
    return intervals._tq(max(dof, 1), 0.95)


def tension_test_steps(c):
    """Whether the data determine t (likelihood ratio against t = 0, interval width); when
    not, t's upper bound (returned, else None) and, with E free, E reported at t = 0
    (Sneddon). Written as steps (:mod:`afmfit.fitting.steps`): yields the solves of its
    profile fits (t = 0, t's bound), so that :func:`afmfit.fitting.many.fit_many` solves
    those of many curves as batches (the row's fit, alone or in a batch, runs it so)."""
    res, how, fixed, window = c.res, c.how, c.fixed, c.window
    solve, E = how.solve, how.E
    onset_held = c.settings.onset != "fit"
    q = _quantile(c)
    s2 = res.rms_N ** 2 * res.n_points / max(res.n_points - len(solve) - 1, 1)
    # the likelihood ratio's threshold widened as t's variance is by the correlated, uneven
    # residuals (never narrowed): with independent errors assumed, the ratios of correlated
    # residuals are several times larger than the χ² they are compared with
    infl = t_inflation(c)
    s2 *= infl
    thresh = q * q * s2
    rss_min = res.rms_N ** 2 * res.n_points
    fixed0 = dict(fixed, t=0.0)
    free_E = "E" in solve
    E0 = res.sneddon_E_Pa if free_E else E
    if E0 is None:
        raise InputError("no t = 0 reference (the Sneddon fit failed)")
    e_bounds = {"E": tuple(res.fit_bounds["E"])} if "E" in (res.fit_bounds or {}) else None
    # every profile point per point, times the main fit's points: a fit whose contact moved
    # has its own window (the table's depth cap, --range), and sums over more or fewer
    # points do not compare (at tau = 100 the Sneddon fit's 14 points fewer hid a t that
    # the data determine, and the bound walk started above its threshold)
    n_ref = res.n_points
    if free_E and not onset_held and res.sneddon_rms_N is not None and not c.dmin \
            and not own_t0_force(c):
        # the t = 0 profile point (E and the contact re-fitted) is the Sneddon fit already
        # made: the table at t = 0 is Sneddon (to 4e-10); not with --range's lower end, where
        # the profile's points are the main fit's (tprofile._fixed_points) and Sneddon's
        # are its own
        rss0 = res.sneddon_rms_N ** 2 * n_ref
    else:
        rss0 = yield from tprofile.profile_rss_steps(
            c.prepared, c.model, fixed0 if free_E else dict(fixed0, E=E), free_E, onset_held,
            res.contact_point_m, window, E0, e_bounds, n_ref=n_ref)
    rss_min = min(rss_min, rss0)
    lr = rss0 - rss_min
    c.row["tension_lr"] = {"delta_rss_over_s2": lr / s2, "threshold": q * q,
                           "variance_inflation": infl}
    iv = res.interval_t_N_per_m
    wide = bool(iv and iv[0] > 0 and iv[1] / iv[0] > UNDETERMINED_FACTOR ** 2)
    if lr >= thresh and not wide and lr / s2 >= PROFILE_LR:
        return None
    if lr >= thresh:  # t = 0 is rejected: t is determined, its linearised interval is not
        why = ((f"but its linearised interval spans more than a factor "
                f"{UNDETERMINED_FACTOR ** 2:g}"
                + (" (E and t trade along a valley)" if "E" in solve else "")) if wide else
               f"by less than {PROFILE_LR:g} σ², where its likelihood is far from a parabola")
        if infl > 1.0:
            why += f" (σ² the residual variance × {infl:.3g}, t's variance inflation)"
        _t_profile(c, rss_min, thresh, lr / s2, q * q, onset_held, e_bounds, n_ref, why)
        return None
    failed: list[str] = []
    solutions: dict = {}  # the bound's profile fits: the one at the bound gives E's lower end
    ub = yield from tprofile.t_upper_bound_steps(
        c.prepared, c.model, {k: v for k, v in fixed.items() if k != "t"}, free_E=free_E,
        E0=E0, r=res.r_m, nu=how.nu, onset_held=onset_held, z0=res.contact_point_m,
        window=window, rss_min=rss_min, thresh=thresh, e_bounds=e_bounds, failed=failed,
        n_ref=n_ref, solutions=solutions)
    # here lr < thresh: a wide interval with t = 0 rejected went to _t_profile above
    why = (f"t is not determined: tension changes the force by less than the noise "
           f"(RSS(t = 0) − RSS_min = {lr / s2:.2g} σ² < {q * q:.2g} σ², σ² the residual "
           "variance" + (f" × {infl:.3g}, t's variance inflation by residuals correlated "
                         "from point to point and uneven: noise, or a misfit"
                         if infl > 1.0 else "") + ")")
    c.warnings.append(why + (f"; t ≤ {ub:.3g} N/m (95 %)" if ub else
                             f"; no upper bound: {failed[0]}" if failed else
                             "; no upper bound found within the table"))
    joint_E = res.interval_E_Pa  # the joint fit's (t free), before E goes to t = 0
    c.res = _without_t(c, free_E)
    if free_E and ub:
        _e_interval_with_t(c, ub, onset_held, e_bounds, joint_E, solutions.get(ub))
    return {"parameter": "t", "side": "upper", "value": ub, "unit": "N/m", "level": 0.95,
            "reason": why}


#: the lowest tension, as tau, at which :func:`t_inflation` takes t's column ∂F/∂t (first
#: order below it: the column is the t = 0 one to this share)
T_COLUMN_MIN_TAU = 1e-6


def t_inflation(c) -> float:
    """t's variance inflation by the residuals' correlation and unevenness: the sandwich
    covariance (:func:`~afmfit.fitting.intervals.sandwich_covariance`) of the joint fit's
    residuals with the columns ∂F/∂t in t itself (at t no lower than tau =
    :data:`T_COLUMN_MIN_TAU`), ∂F/∂E when E is free and ∂F/∂z0 when the contact is, over its
    independent-error variance; 1 where that is smaller or cannot be computed.

    The joint fit's own inflation, in ln t, is no measure of it where t ends on its lower
    bound, as it does where the data do not determine t: its Jacobian is singular there, and
    the inflation came out as E's (flipsign: 1605.73 against 1605.73). The t = 0 fit's
    residuals would carry the tension's signal where there is one, a misfit that inflated
    t's variance 59 times on the white-noise sample soft_gel.csv."""
    import numpy as np

    from afmfit.fitting.data import fit_window
    from afmfit.fitting.models import as_force_model

    res, how = c.res, c.how
    free_E = "E" in how.solve
    E0 = res.E_Pa if free_E else how.E
    z0 = res.contact_point_m
    r = res.r_m
    try:
        z, f = c.prepared.tip_position_m, c.prepared.force_N
        keep = fit_window(z, z0, c.window.get("delta_max"), c.window.get("delta_min"))
        d, f = z0 - z[keep], f[keep]
        inside = d > 0
        base = {k: v for k, v in c.fixed.items() if k not in ("E", "t", "r")}
        t_probe = max(T_COLUMN_MIN_TAU * r * E0 / (1.0 - how.nu ** 2), res.t_N_per_m or 0.0)
        names = ("E", "t") if free_E else ("t",)
        F, Fd, parts = as_force_model(c.model).contact_grad(d[inside], names, r=r, E=E0,
                                                           t=t_probe, **base)
        cols = [parts[n] for n in names] + ([] if c.settings.onset != "fit" else [Fd])
        J = np.zeros((d.size, len(cols)))
        for j, col in enumerate(cols):
            J[inside, j] = col
        resid = np.where(inside, 0.0, -f)
        resid[inside] = F - f[inside]
        _, _, infl = intervals.sandwich_covariance(J, resid, d.size,
                                                   max(d.size - len(cols), 1))
        v = float(infl[names.index("t")])
    except Exception:  # noqa: BLE001 - a measure of the noise only: none, no widening
        return 1.0
    return v if math.isfinite(v) and v > 1.0 else 1.0


def _t_profile(c, rss_min, thresh, lr_s2, q2, onset_held, e_bounds, n_ref, why) -> None:
    """t's interval as the profile likelihood's, where t = 0 is rejected but the Jacobian
    interval spans the box (the membrane limit: E runs to its lower bound and the
    linearisation along the E–t valley means nothing), or t = 0 is rejected by less than
    :data:`PROFILE_LR` (`why` says which)."""
    res = c.res
    box = tuple(res.fit_bounds["t"])
    lo, hi = tprofile.t_profile_interval(
        c.prepared, c.model, {k: v for k, v in c.fixed.items() if k != "t"},
        t_hat=res.t_N_per_m, E0=res.E_Pa, onset_held=onset_held, z0=res.contact_point_m,
        window=c.window, rss_min=rss_min, thresh=thresh, t_max=box[1], e_bounds=e_bounds,
        n_ref=n_ref, free_E="E" in c.how.solve)
    c.res = res.with_changes(
        interval_t_N_per_m=[box[0] if lo is None else lo, box[1] if hi is None else hi],
        interval_method={**(res.interval_method or {}), "t": "profile"})
    c.warnings.append(
        f"t is determined (RSS(t = 0) − RSS_min = {lr_s2:.3g} σ² > {q2:.3g} σ²), {why}: its "
        "interval is the profile-likelihood one"
        + ("" if hi is not None else "; it has no upper end within the fit's bound"))


def _without_t(c, free_E: bool) -> FitResult:
    """The result with t not determined: no t; with E free, E at t = 0 (Sneddon)."""
    res = c.res.with_changes(t_N_per_m=None, interval_t_N_per_m=None, se_t_N_per_m=None)
    if not free_E:
        return res
    # the joint fit is discarded: its warnings (t on its bound, a singular Jacobian,
    # corr(E, t) = 1) describe the t = 0 limit reported instead
    kept = [w for w in res.warnings if not (
        w.startswith(f"{c.model_name} fit:") or w.startswith("E and t are strongly"))]
    if own_t0_force(c):
        return _table_at_t0(c, res, kept)
    c.warnings.append("E reported at t = 0 (Sneddon, with its interval; Hertz E beside it)")
    return res.with_changes(solved_for=["E"], E_Pa=res.sneddon_E_Pa,
                   interval_E_Pa=res.sneddon_interval_E_Pa, se_E_Pa=res.sneddon_se_E_Pa,
                   interval_method={"E": "jacobian"}, corr_E_t=None, model="sneddon (t = 0)",
                   at_bound=[p for p in res.at_bound if p != "E"], warnings=kept, tau=None)


def _e_interval_with_t(c, t_bound, onset_held, e_bounds, joint=None, at_bound=None) -> None:
    """E's interval of a row whose t is not determined: from the lowest of the E of the fit
    at t's bound (a tension up to it fits within the threshold, and E and t trade along a
    valley), the joint fit's lower end (`joint`: t free) and the t = 0 fit's, to the t = 0
    fit's upper end (a tension only stiffens the contact). The t = 0 fit's interval alone
    assumes t = 0: it held the true E of none of the curves at tau = 0.1 whose t was not
    determined (benchmarks/joint_coverage.py). Where the fit at the bound runs E to its
    floor the curve does not bound E from below: the lower end is 0. `at_bound`: the bound's
    own profile fit (E, at_floor), the fit :func:`~afmfit.fitting.tprofile.e_at_t_bound`
    would make again."""
    res = c.res
    iv = res.interval_E_Pa
    if not iv or res.E_Pa is None:
        return
    base = {k: v for k, v in c.fixed.items() if k not in ("t", "E")}
    if at_bound is not None:
        got = at_bound["E"], at_bound["at_floor"]
    else:
        got = tprofile.e_at_t_bound(c.prepared, c.model, base, t_bound=t_bound, E0=res.E_Pa,
                                     e_bounds=e_bounds, onset_held=onset_held,
                                     z0=res.contact_point_m, window=c.window)
    if got is None:
        c.warnings.append("E's interval is the t = 0 fit's: the fit at t's bound failed")
        return
    e_lo, floor = got
    lows = [e_lo] + ([float(joint[0])] if joint and joint[0] is not None else [])
    lo = 0.0 if floor else min(lows)
    if lo >= iv[0]:
        return  # within the t = 0 fit's own interval: nothing to widen
    if floor:
        note = (f"its interval reaching down to 0: with t at its bound {t_bound:.3g} N/m the "
                f"fit runs E to its floor, so the curve bounds E only from above, "
                f"E ≤ {iv[1]:.4g} Pa")
    elif lo < e_lo:
        note = (f"its interval reaching down to {lo:.4g} Pa, the lower end of the fit with t "
                "free")
    else:
        note = (f"its interval reaching down to {lo:.4g} Pa, the E of the fit at t's bound "
                f"{t_bound:.3g} N/m")
    c.res = res.with_changes(interval_E_Pa=[lo, iv[1]],
                             interval_method={"E": "t = 0 fit; lower end: t up to its bound"})
    c.warnings[:] = [w.replace("with its interval", note) if w.startswith("E reported at t = 0")
                     else w for w in c.warnings]


def e_bound(c) -> None:
    """E in the membrane limit: an interval over a factor UNDETERMINED_FACTOR is a bound,
    no higher than the upper end of the t = 0 fit's interval: a tension t ≥ 0 only stiffens
    the contact, so an E above the one the data give without it is not among the
    acceptable ones either (the linearised interval's end, a factor of thousands wide, can
    lie far above it: 26 kPa against a Sneddon E of 4.8 kPa on an AFM Workshop curve)."""
    res = c.res
    if "E" in res.solved_for and c.bound is None and res.interval_E_Pa:
        lo, hi = res.interval_E_Pa
        if lo > 0 and hi / lo > UNDETERMINED_FACTOR:
            tension = "t" in res.solved_for or (res.tau is not None and res.tau > 1.0)
            why = (f"E is not determined (its 95 % interval spans a factor {hi / lo:.3g}): "
                   + ("tension dominates the force" if tension else
                      "the curve does not determine it (a misfit, or residuals correlated "
                      "from point to point)"))
            sn = res.sneddon_interval_E_Pa
            if sn and sn[1] is not None and math.isfinite(sn[1]) and 0 < sn[1] < hi:
                hi = float(sn[1])
                why += "; the bound is the upper end of the t = 0 fit's interval"
            c.bound = {"parameter": "E", "side": "upper", "value": hi, "unit": "Pa",
                       "level": 0.95, "reason": why}
            c.warnings.append(why + f"; E ≤ {hi:.3g} Pa (95 %)")
            c.res = res.with_changes(E_Pa=None, interval_E_Pa=None)


def own_t0_force(c) -> bool:
    """Whether the row's t = 0 force is not Sneddon's: a bonded contact with ν < 0.5 (1.7 %
    above it at ν = 0.3), where the Sneddon fit is no t = 0 answer."""
    return c.settings.contact == "bonded" and c.how.nu < 0.5 and c.model_name == "table"


def _table_at_t0(c, res: FitResult, kept: list) -> FitResult:
    """E at t = 0 of a bonded contact: the table's fit with t held at 0 (E re-fitted, the
    contact too unless the onset is held), not the frictionless Sneddon fit. As for
    Sneddon's, E and its interval are the t = 0 fit's, and its contact point is the onset
    sensitivity's (``c.t0_contact``); the row's contact point, residuals and power law stay
    the joint fit's. Should that fit fail, E is Sneddon's, and the row says so."""
    from afmfit.errors import AfmfitError
    from afmfit.fitting import modelfit

    fixed = {k: v for k, v in c.fixed.items() if k != "t"}
    held = c.settings.onset != "fit"
    contact = ({"contact_point_m": res.contact_point_m} if held else
               {"start_contact_m": res.contact_point_m})
    try:
        fit = modelfit.fit_model(c.prepared, c.model, {"E": res.sneddon_E_Pa or res.E_Pa},
                                 dict(fixed, t=0.0), n_grid=3, **contact, **c.window)
    except AfmfitError as exc:
        c.warnings.append(f"the bonded contact's fit at t = 0 failed ({exc}): E reported at "
                          "t = 0 is Sneddon's, a frictionless contact's")
        return res.with_changes(
            solved_for=["E"], E_Pa=res.sneddon_E_Pa, interval_E_Pa=res.sneddon_interval_E_Pa,
            se_E_Pa=res.sneddon_se_E_Pa, interval_method={"E": "jacobian"}, corr_E_t=None,
            model="sneddon (t = 0)", at_bound=[p for p in res.at_bound if p != "E"],
            warnings=kept, tau=None)
    c.t0_contact = fit.contact_point_m
    c.warnings.append("E reported at t = 0 (the table's bonded contact, with its interval; "
                      "Hertz and Sneddon E, frictionless, beside it)")
    return res.with_changes(
        solved_for=["E"], E_Pa=fit.values["E"], interval_E_Pa=list(fit.intervals["E"]),
        se_E_Pa=fit.se["E"], interval_method={"E": "jacobian"}, corr_E_t=None,
        model="table (t = 0)", at_bound=list(fit.at_bound), warnings=kept, tau=None)
