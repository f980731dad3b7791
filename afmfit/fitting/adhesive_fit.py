"""The adhesive fit of the retract (``afmfit fit --adhesion``): :func:`fit_adhesive`.

The retract is fitted with an adhesive force model (:mod:`afmfit.fitting.adhesive`: jkr at
t = 0, jkr_tension with surface tension), started from the approach fit; w is held or
deduced; a w or t the curve does not determine becomes a bound (a likelihood-ratio bound for
w, as for t in the approach fit). The result is the row's adhesion fields
(:data:`afmfit.fitting.schema.ADHESION_KEYS`). Method: docs/method/fitting-engine.md
("Adhesive fits"). SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from afmfit.errors import AfmfitError, InputError
from afmfit.fitting import adhesive, modelfit
from afmfit.fitting import data as curvedata

__all__ = ["ADHESION_DEPTH_SHARE", "ADHESION_UNDETERMINED", "fit_adhesive"]

#: an interval of w or t wider than this factor (high/low) means "not determined" (as for t
#: in the approach fit: :data:`afmfit.fitting.row.UNDETERMINED_FACTOR` squared)
ADHESION_UNDETERMINED = 100.0
#: the adhesive fit uses the provider's contact radii up to this share of its deepest δ
ADHESION_DEPTH_SHARE = 0.95


@dataclass
class _Job:
    """One retract's adhesive fit: the data, the held values and the fit so far."""

    d: Any
    r: float
    nu: float
    k: float | None
    w: float | None
    w0: float
    pull: float
    delta_max: float | None
    delta_min: float | None
    interval: str
    level: float
    model: Any = None
    t_free: bool = False
    fit: Any = None
    dmax: float | None = None

    def run(self, E0: float, t: float, contact_start_m) -> None:
        """Fit the current model (t held, or its start with `t_free`)."""
        self.fit, self.dmax = _adhesive_once(
            self.d, self.model, self.r, self.nu, E0, t, self.t_free, self.w, self.w0, self.k,
            contact_start_m, self.delta_max, self.delta_min, self.interval, self.level)


def fit_adhesive(retract, *, r: float, nu: float, E: float, t: float | None = None,
                 t_free: bool = False, w: float | None = None, k: float | None = None,
                 contact_start_m: float | None = None, delta_max: float | None = None,
                 delta_min: float | None = None, interval: str = "jacobian",
                 level: float = 0.95, table=None) -> dict[str, Any]:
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
    table : str, optional
        The force table holding the adhesive contact functions (``--table``; None: the
        default), for jkr_tension.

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
    d = curvedata._data(retract)
    warnings: list[str] = []
    pull = float(min(0.0, np.min(d.f)))
    t_free = bool(t_free)
    with_t = t_free or (t not in (None, 0, 0.0))
    model = adhesive.jkr_tension_model.for_table(table) if with_t else adhesive.jkr_model
    why = model.available()
    if why:
        raise InputError(why)
    w0 = w if w is not None else adhesive.start_w(pull, r)
    if w0 is None:
        w0 = 1e-6 * _e_star(E, nu) * r  # no pull-off: w far below E* r
        warnings.append("adhesive fit: the retract has no negative force (no pull-off); w "
                        "started far below E* r")
    job = _Job(d, r, nu, k, w, w0, pull, delta_max, delta_min, interval, level, model, t_free)
    job.run(E, t if with_t else 0.0, contact_start_m)
    bound = _t_check(job, warnings) if t_free else None
    if w is None and bound is None:
        bound = _w_check(job, warnings)
    return _fields(job, bound, warnings)


def _t_check(job: _Job, warnings: list) -> dict | None:
    """t not determined: its bound, and the fit redone with jkr (t = 0)."""
    fit = job.fit
    why_t = _undetermined(fit, "t")
    if not why_t:
        return None
    ub = fit.intervals["t"][1]
    bound = _adh_bound("t", ub if np.isfinite(ub) else None, "N/m", why_t + (
        "; at small ω tension barely moves the pull-off, so one retract curve does not "
        "separate t from E and w"))
    warnings.append(f"adhesive fit: {bound['reason']}; t reported as 0 (jkr)")
    job.model, job.t_free, job.w0 = adhesive.jkr_model, False, fit.params["w"]
    job.run(fit.values["E"], 0.0, fit.contact_point_m)
    return bound


def _w_check(job: _Job, warnings: list) -> dict | None:
    """w not determined: its likelihood-ratio upper bound (the Wald interval of an
    undetermined w is no bound) and, at its lower end with a clear pull-off, why."""
    fit = job.fit
    why_w = _undetermined(fit, "w")
    if not why_w:
        return None
    ub = _w_upper_bound(job.d, job.model, fit, job.w0, job.delta_min, job.level)
    if "w" in fit.at_bound:
        why_w += _not_jkr_like(job.d, job.model, fit, job.pull, job.r, job.nu, job.k)
    warnings.append(f"adhesive fit: {why_w}" + (f"; w <= {ub:.3g} J/m^2 (95 %)" if ub else ""))
    return _adh_bound("w", ub, "J/m^2", why_w)


def _fields(job: _Job, bound, warnings: list) -> dict[str, Any]:
    """The row's adhesion fields of the final fit."""
    fit, model, r, nu, k = job.fit, job.model, job.r, job.nu, job.k
    warnings += [f"adhesive fit ({model.name}): {m}" for m in fit.warnings]
    p = fit.params
    t_fit = float(p.get("t") or 0.0)  # jkr holds t = 0
    po_F, po_d = model.pull_off(r, p["E"], p["w"], t=t_fit, nu=nu, k=k)
    jo_F, jo_d = model.jump_off(r, p["E"], p["w"], t=t_fit, nu=nu, k=k)
    c_tw = fit.corr_of("t", "w") if (job.t_free and job.w is None) else None
    if c_tw is not None and abs(c_tw) > 0.95:
        from afmfit import reference_adhesion

        om = float(reference_adhesion.hui_omega(t_fit, p["E"] / (2 * (1 + nu)), r, p["w"]))
        warnings.append(f"adhesive fit: t and w strongly correlated (corr = {c_tw:.3f}; "
                        f"ω = {om:.3g}): this retract hardly separates them")
    names = [n for n in fit.names if n != "contact_point_m"]
    out = {
        "adhesion_model": model.name, "adhesion_solved_for": names,
        "w_J_per_m2": p["w"], "interval_w_J_per_m2": _iv(fit, "w"),
        "se_w_J_per_m2": fit.se.get("w"),
        "adhesion_E_Pa": p["E"], "interval_adhesion_E_Pa": _iv(fit, "E"),
        "adhesion_t_N_per_m": t_fit, "interval_adhesion_t_N_per_m": _iv(fit, "t"),
        "corr_E_w": fit.corr_of("E", "w") if "w" in names else None,
        "corr_t_w": c_tw, "adhesion_corr_E_t": fit.corr_of("E", "t") if job.t_free else None,
        "pull_off_model_N": po_F, "pull_off_measured_N": job.pull,
        "adhesion_k_N_per_m": k, "adhesion_contact_point_m": fit.contact_point_m,
        "adhesion_rms_N": fit.rms_N, "adhesion_r2": fit.r2, "adhesion_n_points": fit.n_points,
        "adhesion_bound": bound,
        "adhesion_fit": {"model": model.name, "params": {"r": r, "E": p["E"], "t": t_fit,
                                                          "w": p["w"], "nu": nu, "k": k},
                         "contact_point_m": fit.contact_point_m,
                         "delta_max_m": fit.delta_max_m, "delta_cap_m": job.dmax,
                         "pull_off_N": po_F, "pull_off_delta_m": po_d, "jump_off_N": jo_F,
                         "jump_off_delta_m": jo_d, "segment": "retract"},
        "warnings": warnings,
    }
    if bound is not None and bound["parameter"] == "w":  # the fit's w is no value of w
        out.update(w_J_per_m2=None, interval_w_J_per_m2=None, se_w_J_per_m2=None,
                   pull_off_model_N=None)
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
    bounds = None
    if t_free:  # within the provider's τ at the start's E* (the model checks τ at each E)
        lr = _e_star(E0, nu) * r
        lo, hi = model.provider(nu).tau_range
        bounds = {"t": (max(lo * lr, 1e-9), hi * lr)}
    fit = modelfit.fit_model(
        d.prepared, model, start, fixed, delta_max=dmax, delta_min=delta_min,
        log_params=("E", "t", "w"), interval=interval,
        profile_param="w" if w is None else "E", level=level, n_grid=5,
        start_contact_m=contact_start_m, bounds=bounds)
    return fit, dmax


def _w_upper_bound(d, model, fit, w_ref, delta_min, level) -> float | None:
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
