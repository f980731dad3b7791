"""Batch fitting behind ``afmfit fit``: files, globs, folders and force maps -> one row per curve.

:func:`fit_paths` expands the paths, loads every curve, decides what to solve for, fits each
curve with :func:`afmfit.fitting.fit_curve` and returns one plain dict per curve (SI units).
A file that cannot be read, or a curve that cannot be fitted, gives an *error row* (`error`
set, the fitted keys None) and the batch goes on.

What is solved for (``r``: ``--r``, else the file's ``# tip radius``)
    ============================  ==================================================
    given                         solved for
    ============================  ==================================================
    r and t                       E (Sneddon when t = 0, else the force table)
    r and E                       t (force table)
    E and t (no ``--r``)          r (force table; the file's radius, if any, is only
                                  the start value)
    r only                        E and t jointly when the data determine t, else
                                  E at t = 0 (Sneddon; Hertz E beside it) with an
                                  upper bound on t
    ============================  ==================================================

Identifiability of t (``r and E`` and ``r only``)
    The fit with t is compared with the same fit at t = 0 (a likelihood-ratio test in least
    squares): when ``RSS(t = 0) − RSS_min < q² s²`` (q the two-sided Student quantile of the
    interval level, s² = RSS_min/(n − p)), the tension changes the force by less than the
    noise. Then no number is given for t: `bound` holds the upper bound the data support —
    the t where the profile ``RSS(t) − RSS_min`` (E and the contact re-fitted at each t)
    reaches ``q² s²``, scanned on a log grid of τ. E (solved for) gets the same treatment in
    the membrane limit: when its interval spans more than a factor 10, `bound` holds its
    upper end instead of a number.

Calibration uncertainties (``k_err``, ``invols_err``, ``r_err``; relative, 1 σ)
    The force scales with k·InvOLS, so a relative force-scale error ε_F = sqrt(k_err² +
    invols_err²) (InvOLS matters only for deflections in volts; it is applied as given). For
    each solved parameter p the sensitivities S_F = ∂ln p/∂ln F and S_r = ∂ln p/∂ln r are
    measured by re-fitting (contact held) with the force scaled by 1 % and, when r is held,
    with r scaled by 1 %. The calibration error ``sqrt((S_F ε_F)² + (S_r ε_r)²)`` is added in
    quadrature to the statistical standard error of ln p (taken from the interval), and the
    interval is widened by that factor in log space (its asymmetry is kept). The effect of k
    on the tip position (z = h + F/k) is not propagated (second order for the usual stiff
    cantilever). Row key `calibration` records the sensitivities and contributions.

Fit range (``fit_range``: ``"0:12nm"``, ``"0:0.25r"``, ``"2nm:0.25r"``)
    Indentations up to the upper limit are fitted; a lower limit > 0 leaves the contact
    points shallower than it out of the model fits (the pre-contact part, fitted as zero
    force, and the free contact point stay; the power law keeps its own 0 < δ ≤ r/4);
    a fraction of r uses r, or, when r is solved for, the current estimate (iterated up to
    three times). Table models are capped at the table's deepest δ/r.

Stages, errors and quality
    A row is built stage by stage: load, settings, preprocess, onset, hertz, sneddon, model
    (the asked-for fit), intervals, power_law, sensitivity, apparent_E, adhesion, quality,
    tension (identifiability of t), calibration. A failed stage is recorded in ``errors``
    (stage -> message) and the others keep their results; only load, settings, preprocess,
    onset and model (sneddon when it is the model) make the row an error (``error``,
    ``error_stage``; Hertz and Sneddon E stay when they were found). ``quality`` is "good"
    or "poor" with ``quality_reasons`` (:func:`afmfit.fitting.fit_quality`); every fit
    parameter stays within :data:`afmfit.fitting.PHYSICAL_BOUNDS` (``fit_bounds``), and a
    fit that runs to a bound says which and what the data ask for (``bound_message``).
    When t is not determined, E is the Sneddon fit's with its interval
    (``sneddon_interval_E_Pa``) and ``bound`` holds t's upper bound.

Parallel: ``jobs > 1`` fits in a process pool with one BLAS thread per process
(:mod:`afmfit.parallel`). With many files (at least 4 per job) each worker loads and fits
whole files, so only paths cross processes; with few files (e.g. one force map) the files are
loaded here and their curves spread over the workers. Rows keep the order of the paths. A tqdm
bar on stderr when there are more than a few files or curves.
"""

from __future__ import annotations

import glob as _glob
import math
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

from . import __version__
from .errors import AfmfitError, InputError
from .parallel import one_blas_thread, pin_blas_threads, single_blas_thread_env

__all__ = ["STABLE_KEYS", "expand_paths", "fit_one", "fit_paths", "iter_fit_paths", "load_file",
           "parse_range"]

#: keys every row has, first in every CSV (SI; docs/user-guide.md, "Output columns")
STABLE_KEYS = (
    "file", "curve", "solved_for", "r_m", "E_Pa", "t_N_per_m", "interval_E_Pa",
    "interval_t_N_per_m", "interval_r_m", "corr_E_t", "bound", "hertz_E_Pa", "sneddon_E_Pa",
    "a", "b", "tau", "contact_point_m", "error",
)
#: curves above which a progress bar is shown
PROGRESS_MIN = 5
#: an interval wider than this factor (high/low) means "not determined"
UNDETERMINED_FACTOR = 10.0
_PARAM_KEY = {"E": "E_Pa", "t": "t_N_per_m", "r": "r_m"}


# --------------------------------------------------------------------------------------
# paths and options
# --------------------------------------------------------------------------------------
def expand_paths(paths: list[str]) -> list[tuple[str, str | None]]:
    """(path, problem) pairs: globs and folders expanded (folders: supported files, sorted,
    recursively); a pattern matching nothing gives (pattern, 'no such file ...'). Items that
    are not strings (curves loaded by the Python API) pass through as (curve, None)."""
    from .curves.io import SUPPORTED_SUFFIXES

    out: list[tuple[str, str | None]] = []
    for p in paths:
        if not isinstance(p, str):  # a curve loaded already (the Python API)
            out.append((p, None))
            continue
        if any(c in p for c in "*?[") and not os.path.exists(p):
            hits = sorted(_glob.glob(p, recursive=True))
            if not hits:
                out.append((p, f"{p}: no file matches this pattern"))
            for h in hits:
                out.extend(expand_paths([h]) if os.path.isdir(h) else [(h, None)])
        elif os.path.isdir(p):
            hits = sorted(str(q) for q in Path(p).rglob("*")
                          if q.is_file() and q.suffix.lower() in SUPPORTED_SUFFIXES
                          and not q.name.startswith("."))
            if not hits:
                out.append((p, f"{p}: folder holds no force-curve file "
                               f"({', '.join(SUPPORTED_SUFFIXES)})"))
            out.extend((h, None) for h in hits)
        elif not os.path.exists(p):
            out.append((p, f"{p}: no such file"))
        else:
            out.append((p, None))
    return out


_LEN_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "pm": 1e-12}
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"


def _parse_end(text: str) -> tuple[float, str]:
    s = text.strip().replace(" ", "")
    m = re.fullmatch(rf"({_NUM})(r|m|mm|um|µm|nm|pm)?", s)
    if not m:
        raise InputError(f"--range: cannot read {text!r}: give a length with a unit (12nm) or "
                         "a fraction of r (0.25r)")
    v, u = float(m.group(1)), m.group(2) or ""
    if u == "r":
        return v, "r"
    if u == "":
        if v == 0:
            return 0.0, "m"
        raise InputError(f"--range: {text!r} needs a unit: a length (nm, um, m) or r (a "
                         "fraction of the tip radius)")
    return v * _LEN_UNITS[u], "m"


class FitRange(NamedTuple):
    """``--range LOW:HIGH``: each end a length (kind 'm', in m) or a fraction of r ('r')."""

    low: float
    low_kind: str
    high: float
    high_kind: str


def parse_range(text: str | None) -> FitRange | None:
    """``'0:12nm'`` -> FitRange(0, 'm', 12e-9, 'm'); ``'2nm:0.25r'`` -> (2e-9, 'm', 0.25, 'r');
    None -> None. 0 <= LOW < HIGH; a LOW > 0 leaves the shallow contact points out of the
    model fits (the non-contact part and the fitted contact point stay)."""
    if text is None or not str(text).strip():
        return None
    parts = str(text).split(":")
    if len(parts) != 2:
        raise InputError(f"--range takes LOW:HIGH, e.g. 0:12nm or 0:0.25r; got {text!r}")
    lo, hi = _parse_end(parts[0]), _parse_end(parts[1])
    if not lo[0] >= 0 or not math.isfinite(lo[0]):
        raise InputError(f"--range {text}: the lower end must be >= 0")
    if not hi[0] > 0 or not math.isfinite(hi[0]):
        raise InputError(f"--range {text}: the upper end must be > 0")
    if lo[1] == hi[1] and lo[0] >= hi[0]:
        raise InputError(f"--range {text}: the lower end must be below the upper end")
    return FitRange(lo[0], lo[1], hi[0], hi[1])


def _check_positive(name: str, v, allow_zero=False):
    if v is None:
        return None
    v = float(v)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} "
                         f"number, got {v}")
    return v


# --------------------------------------------------------------------------------------
# one curve
# --------------------------------------------------------------------------------------
def _base_row(settings: dict, file: str, curve: int | None) -> dict[str, Any]:
    row = {k: None for k in STABLE_KEYS}
    row.update(file=file, curve=curve, source_path=str(Path(file).resolve()) if file else None,
               afmfit_version=__version__)
    row["settings"] = {k: settings.get(k) for k in (
        "r", "E", "t", "nu", "contact", "onset", "fit_range", "segment", "k", "invols",
        "units", "interval", "k_err", "invols_err", "r_err", "sensitivity")}
    return row


def _error_row(settings, file, curve, msg, stage):
    row = _base_row(settings, file, curve)
    row["error"] = msg
    row["error_stage"] = stage
    row["warnings"] = []
    return row


def _resolve(settings: dict, curve) -> dict[str, Any]:
    """What to solve for, r (value or start), nu, for this curve. InputError if impossible."""
    r, E, t = settings["r"], settings["E"], settings["t"]
    r_file = curve.tip_radius
    nu = settings["nu"]
    if nu is None:
        nu = float(curve.metadata.get("poisson_ratio") or 0.5)
    notes = []
    if r is not None and E is not None and t is not None:
        raise InputError("--r, --E and --t are all given: nothing to solve for; leave out the "
                         "one to deduce")
    if r is None and E is not None and t is not None:
        if r_file:
            notes.append(f"solving for r: the file's tip radius {r_file:.4g} m is only the start")
        return {"solve": ["r"], "r": r_file, "E": E, "t": t, "nu": nu, "notes": notes,
                "r_source": "solved"}
    if r is None:
        if not r_file:
            label = curve.label
            how = " or add '# tip radius: 5 um' to the file header" if curve.is_table else ""
            raise InputError(f"{label}: needs the tip radius: pass --r (m){how}")
        r = float(r_file)
        r_source = "file"
    else:
        r_source = "option --r"
    if E is not None and t is None:
        solve = ["t"]
    elif t is not None and E is None:
        solve = ["E"]
    elif E is None and t is None:
        solve = ["E", "t"]
    else:  # r from the file, E and t given
        solve = ["r"]
    return {"solve": solve, "r": r, "E": E, "t": t, "nu": nu, "notes": notes,
            "r_source": r_source}


def _table_model(settings):
    from .table import load_table

    return load_table(settings["table"]).force


def _delta_max_for(fit_range, r, cap_over_r):
    dm = None
    if fit_range is not None:
        v, kind = fit_range.high, fit_range.high_kind
        dm = v * r if kind == "r" else v
    if cap_over_r is not None:
        cap = cap_over_r * r
        dm = cap if dm is None else min(dm, cap)
    return dm


def _delta_min_for(fit_range, r):
    if fit_range is None or not fit_range.low:
        return None
    return fit_range.low * r if fit_range.low_kind == "r" else fit_range.low


def fit_one(curve, settings: dict) -> dict[str, Any]:
    """Fit one loaded curve with the batch settings; always returns a row (maybe an error)."""
    from . import fitting as F
    from .curves import prepare

    file = str(curve.source)
    row = _base_row(settings, file, curve.index)
    try:
        how = _resolve(settings, curve)
    except AfmfitError as exc:
        return _error_row(settings, file, curve.index, str(exc), "settings")
    try:
        import numpy as np

        with np.errstate(all="ignore"):
            return _fit_one(curve, settings, how, row, F, prepare)
    except AfmfitError as exc:
        return _error_row(settings, file, curve.index, str(exc), getattr(exc, "stage", "fit"))
    except Exception as exc:  # noqa: BLE001 - a bug must not cost the batch its other rows
        return _error_row(settings, file, curve.index,
                          f"{curve.label}: an internal error stopped the fit "
                          f"({str(exc)[:200] or 'no message'}); please report it with the file",
                          "internal")


def _fit_one(curve, settings, how, row, F, prepare):
    import numpy as np

    from . import reference

    solve, r, nu = how["solve"], how["r"], how["nu"]
    E, t = how["E"], how["t"]
    contact = settings["contact"]
    warnings = list(how["notes"])
    errors: dict[str, str] = {}
    prepared = F.run_stage(errors, "preprocess", lambda: prepare(curve, settings["segment"]),
                           required=True)
    retract = None
    if settings["segment"] == "approach" and curve.retract is not None and len(curve.retract):
        try:
            retract = prepare(curve, "retract")
        except AfmfitError:
            retract = None
    use_table = not (t == 0 and solve == ["E"])
    if use_table:
        from .table import load_table

        tab = load_table(settings["table"])
        model, model_name = tab.force, "table"
        model_kwargs = {"contact": contact}
        cap = float(tab.delta[-1]) * (1 - 1e-3)
        row.update(table_path=tab.path, table_hash=tab.content_hash,
                   table_accuracy=tab.accuracy)
    else:
        model, model_name, model_kwargs, cap = F.sneddon_model, "sneddon", {}, None
        row.update(table_path=None, table_hash=None, table_accuracy=None)
    onset = settings["onset"]
    fit_range = settings["fit_range"]

    if r is None:  # solving r without a start: from Hertz with E known (E_h ∝ r^-1/2)
        hz1 = F.run_stage(errors, "start", lambda: F.hertz_E_Pa(prepared, 1.0, nu),
                          required=True)
        r = (hz1.values["E"] / E) ** 2
        lo_r, hi_r = F.PHYSICAL_BOUNDS["r"]
        if not lo_r <= r <= hi_r:
            raise InputError(f"{curve.label}: with E = {E:.3g} Pa the Hertz fit asks for "
                             f"r ≈ {r:.3g} m, outside [{lo_r:g}, {hi_r:g}] m: check E and "
                             "the units of the file")
    r_cur = r
    for _ in range(3 if "r" in solve and (fit_range or cap) else 1):
        dmax = _delta_max_for(fit_range, r_cur, cap)
        dmin = _delta_min_for(fit_range, r_cur)
        if dmin is not None and dmax is not None and dmin >= dmax:
            raise InputError(f"--range: the lower end {dmin:.3g} m is not below the upper "
                             f"end {dmax:.3g} m (with r = {r_cur:.3g} m and the table's depth)")
        res = F.fit_curve(prepared, r=r_cur, nu=nu, solve_for=solve, model=model,
                          model_name=model_name, model_kwargs=model_kwargs, E=E, t=t,
                          onset=onset, interval=settings["interval"], delta_max=dmax,
                          delta_min=dmin,
                          sensitivity_shifts=F.DEFAULT_SHIFTS if settings.get(
                              "sensitivity", True) else (),
                          retract=retract, label=curve.label, on_error="record",
                          spring_constant=curve.spring_constant)
        if res.error or "r" not in solve or abs(res.r_m / r_cur - 1) < 1e-3:
            break
        r_cur = res.r_m
    errors.update(res.errors or {})
    res.errors = errors
    if res.error:  # a stage the answer needs failed: the row keeps what the others found
        d = {k: getattr(res, k) for k in res.__dataclass_fields__}
        d.pop("label", None)
        d["warnings"] = warnings + list(d.get("warnings") or [])
        row.update(d)
        row.update(model=res.model or model_name, nu=nu, contact=contact,
                   r_source=how["r_source"])
        return F._jsonable(row)
    res_r = res.r_m
    window = {"delta_max": dmax, "delta_min": dmin}
    deepest = float(np.max(res.contact_point_m - prepared.tip_position_m))
    if cap is not None and deepest > cap * res_r and (
            fit_range is None or _delta_max_for(fit_range, res_r, None) > cap * res_r):
        warnings.append(f"the curve reaches δ/r = {deepest / res_r:.3g}; fitted only up to the "
                        f"table's δ/r = {cap:.3g}")
    fixed = {"nu": nu, **model_kwargs}
    for p, v in (("r", res_r), ("E", E), ("t", t)):
        if p not in solve:
            fixed[p] = v if v is not None else 0.0
    onset_held = onset != "fit"
    bound = None
    q = F._tq(max((res.n_points or 0) - len(solve) - (0 if onset_held else 1), 1), 0.95)

    # identifiability of t
    def tension_test():
        s2 = res.rms_N ** 2 * res.n_points / max(res.n_points - len(solve) - 1, 1)
        thresh = q * q * s2
        rss_min = res.rms_N ** 2 * res.n_points
        fixed0 = dict(fixed, t=0.0)
        free_E = "E" in solve
        E0 = res.sneddon_E_Pa if free_E else E
        if E0 is None:
            raise InputError("no t = 0 reference (the Sneddon fit failed)")
        e_bounds = {"E": tuple(res.fit_bounds["E"])} if "E" in (res.fit_bounds or {}) \
            else None
        if free_E and not onset_held and res.sneddon_rms_N is not None:
            # the t = 0 profile point (E and the contact re-fitted) is the Sneddon fit
            # already made: the table at t = 0 is Sneddon (to 4e-10)
            rss0 = res.sneddon_rms_N ** 2 * res.sneddon_n_points
        else:
            rss0 = F.intervals.profile_rss(
                prepared, model, fixed0 if free_E else dict(fixed0, E=E), free_E,
                onset_held, res.contact_point_m, window, E0, e_bounds)
        rss_min = min(rss_min, rss0)
        lr = rss0 - rss_min
        row["tension_lr"] = {"delta_rss_over_s2": lr / s2, "threshold": q * q}
        iv = res.interval_t_N_per_m
        wide = bool(iv and iv[0] > 0 and iv[1] / iv[0] > UNDETERMINED_FACTOR ** 2)
        if not (lr < thresh or wide):
            return None
        ub = F.intervals.t_upper_bound(
            prepared, model, {k: v for k, v in fixed.items() if k != "t"}, free_E=free_E,
            E0=E0, r=res_r, nu=nu, onset_held=onset_held, z0=res.contact_point_m,
            window=window, rss_min=rss_min, thresh=thresh, e_bounds=e_bounds)
        why = (f"t is not determined: tension changes the force by less than the noise "
               f"(RSS(t = 0) − RSS_min = {lr / s2:.2g} s² < {q * q:.2g} s²)"
               if lr < thresh else "t is not determined: its interval spans more than a "
               f"factor {UNDETERMINED_FACTOR ** 2:g}")
        warnings.append(why + (f"; t ≤ {ub:.3g} N/m (95 %)" if ub else
                               "; no upper bound found within the table"))
        res.t_N_per_m = None
        res.interval_t_N_per_m = None
        res.se_t_N_per_m = None
        if free_E:  # report E at t = 0: the Sneddon fit, with its own interval
            res.solved_for = ["E"]
            res.E_Pa = res.sneddon_E_Pa
            res.interval_E_Pa = res.sneddon_interval_E_Pa
            res.se_E_Pa = res.sneddon_se_E_Pa
            res.interval_method = {"E": "jacobian"}
            res.corr_E_t = None
            res.model = "sneddon (t = 0)"
            res.at_bound = [p for p in res.at_bound if p != "E"]
            # the joint fit is discarded: its warnings (t on its bound, a singular
            # Jacobian, corr(E, t) = 1) describe the t = 0 limit just reported
            res.warnings = [w for w in res.warnings if not (
                w.startswith(f"{model_name} fit:") or w.startswith("E and t are strongly"))]
            warnings.append("E reported at t = 0 (Sneddon, with its interval; Hertz E "
                            "beside it)")
            res.tau = None
        return {"parameter": "t", "side": "upper", "value": ub, "unit": "N/m",
                "level": 0.95, "reason": why}

    if "t" in solve:
        bound = F.run_stage(errors, "tension", tension_test)
        if "tension" in errors:
            warnings.append(f"identifiability of t not tested: {errors['tension']}")
    # E in the membrane limit
    if "E" in res.solved_for and bound is None and res.interval_E_Pa:
        lo, hi = res.interval_E_Pa
        if lo > 0 and hi / lo > UNDETERMINED_FACTOR:
            why = (f"E is not determined (its 95 % interval spans a factor {hi / lo:.3g}): "
                   "tension dominates the force")
            bound = {"parameter": "E", "side": "upper", "value": hi, "unit": "Pa",
                     "level": 0.95, "reason": why}
            warnings.append(why + f"; E ≤ {hi:.3g} Pa (95 %)")
            res.E_Pa = None
            res.interval_E_Pa = None

    def calibration():
        solved = [p for p in res.solved_for if getattr(res, _PARAM_KEY[p]) is not None]
        cal_model, cal_fixed = model, fixed
        if res.model == "sneddon (t = 0)":
            cal_fixed = dict(fixed, t=0.0)
        return F.intervals.calibration_intervals(prepared, cal_model, res, solved, cal_fixed,
                                                 settings, window)

    cal = F.run_stage(errors, "calibration", calibration)
    if "calibration" in errors:
        warnings.append(f"calibration uncertainty not propagated: {errors['calibration']}")
    res.errors = errors
    res.quality, res.quality_reasons = F.fit_quality(res)
    if (cap is not None and deepest > 2.0 * cap * res_r and res.quality == "poor"
            and "r" not in solve):
        # a curve much deeper than the table, badly fitted on the part kept: r is too small
        msg = (f"the tip radius may be wrong: with r = {res_r:.3g} m the curve reaches "
               f"δ/r = {deepest / res_r:.3g}, beyond the table's {cap:.3g}, and the part "
               f"kept is not described (R² = {res.r2:.3g}); the data ask for r ≥ "
               f"{deepest / cap:.3g} m to stay within the table")
        warnings.append(msg)
        res.bound_message = res.bound_message or msg

    if res.E_Pa and res.t_N_per_m is not None and res.r_m:
        res.tau = float(res.t_N_per_m / (res.r_m * reference.reduced_modulus(res.E_Pa, nu)))
    d = {k: getattr(res, k) for k in res.__dataclass_fields__}  # made plain once, below
    d.pop("label", None)
    d["warnings"] = warnings + list(d.get("warnings") or [])
    row.update(d)
    acc = row.get("table_accuracy") or 1e-3
    tau = row.get("tau")
    regime = None
    if tau is not None:
        # share of tension in the force at δ = r/4, first order: τ·S1 with S1 ~ 2π c0·sqrt(r/δ)
        regime = ("Hertz/Sneddon within accuracy" if tau < acc / 10
                  else "tension matters: Hertz would be biased")
    row.update(
        bound=bound, calibration=cal, regime=regime,
        onset_method=res.contact_method, onset_value_m=res.contact_point_m,
        fit_range=settings.get("fit_range_text"), fit_delta_max_m=dmax, fit_delta_min_m=dmin,
        nu=nu, contact=contact, model=res.model, r_source=how["r_source"],
        preprocessing=prepared.describe(curve),
        error=None, error_stage=None,
    )
    return F._jsonable(row)


# --------------------------------------------------------------------------------------
# the batch
# --------------------------------------------------------------------------------------
def _work(args):
    curve, settings = args
    return fit_one(curve, settings)


def load_file(path: str, *, k=None, invols=None, units=None) -> tuple[list, str | None]:
    """(curves, None) or ([], message) for one file: never raises for a bad file."""
    from .curves import load_curves

    try:
        return load_curves(path, k=k, invols=invols, units=units), None
    except AfmfitError as exc:
        return [], str(exc)
    except Exception as exc:  # noqa: BLE001 - vendor readers raise anything
        why = str(exc)[:200] or "the reader gave no reason"
        return [], (f"{path}: cannot read the file ({why}); check that it is a force-curve "
                    "export")


def _load(path, settings: dict) -> tuple[list, dict | None]:
    """(curves, None) or ([], error row) for one file; an already loaded curve is itself."""
    if not isinstance(path, str):
        return [path], None
    curves, err = load_file(path, k=settings["k"], invols=settings["invols"],
                            units=settings["units"])
    if err is not None:
        return [], _error_row(settings, path, None, err, "load")
    return curves, None


def _work_file(args) -> list[dict]:
    """Load one file and fit all its curves (in a worker: only the path crosses over)."""
    path, settings = args
    curves, err = _load(path, settings)
    if err is not None:
        return [err]
    return [fit_one(c, settings) for c in curves]


def _fingerprint(settings: dict, entries) -> dict:
    """What a journal must match to be resumed: the settings and the paths, JSON-plain."""
    plain = {k: (list(v) if isinstance(v, tuple) else v) for k, v in settings.items()}
    return {"settings": plain, "paths": [str(p) for p, _ in entries],
            "afmfit_version": __version__}


def fit_paths(paths: list, **options) -> list[dict]:
    """One row per curve of every file in `paths` (see the module docstring). SI units.

    The keyword options are those of :func:`iter_fit_paths`; this is its list.

    Raises InputError/TableError only for bad settings (a usage error for the whole batch);
    problems with one file or curve become error rows.
    """
    return list(iter_fit_paths(paths, **options))


def iter_fit_paths(
    paths: list, *, r=None, E=None, t=None, nu=0.5, contact="frictionless", onset="fit",
    fit_range=None, segment="approach", k=None, invols=None, units=None, table=None,
    interval="jacobian", k_err=None, invols_err=None, r_err=None, sensitivity=True, jobs=1,
    progress=True, client=None, journal=None, resume=False,
) -> Iterator[dict]:
    """The rows of :func:`fit_paths` one at a time, in the order of `paths`, as they are done.

    A row is handed on as soon as it and every row before it are done and then dropped, so
    the caller's memory does not grow with the number of curves (files are planned up front;
    with few files and ``jobs > 1`` their curves are loaded up front to be shared out).
    Settings are checked before this returns (InputError, TableError).

    `client`: a ``distributed.Client``: files are fitted on its workers
    (:mod:`afmfit.distributed`) instead of `jobs` local processes. `journal`: a path; every
    finished file (or curve) is appended to it as it completes (:mod:`afmfit.journal`), and
    with `resume` a journal left by an interrupted run of the same batch is read back and
    only what is missing is fitted.
    """
    from .curves import METHODS

    r = _check_positive("--r", r)
    E = _check_positive("--E", E)
    t = _check_positive("--t", t, allow_zero=True)
    for name, v in (("--k-err", k_err), ("--invols-err", invols_err), ("--r-err", r_err)):
        _check_positive(name, v, allow_zero=True)
    if nu is not None and not (-1 < float(nu) <= 0.5):
        raise InputError(f"--nu must be in (-1, 0.5], got {nu}")
    if onset != "fit" and onset not in METHODS:
        raise InputError(f"--onset must be fit or one of {', '.join(METHODS)}; got {onset!r}")
    if segment not in ("approach", "retract"):
        raise InputError(f"--segment must be approach or retract, got {segment!r}")
    if r is not None and E is not None and t is not None:
        raise InputError("--r, --E and --t are all given: nothing to solve for; leave out the "
                         "one to deduce")
    rng = parse_range(fit_range)
    settings = dict(r=r, E=E, t=t, nu=nu, contact=contact, onset=onset, fit_range=rng,
                    fit_range_text=fit_range, segment=segment, k=k, invols=invols, units=units,
                    table=table, interval=interval, k_err=k_err, invols_err=invols_err,
                    r_err=r_err, sensitivity=bool(sensitivity))
    if t != 0 or E is not None:  # a table model may be needed: fail early and once
        from .table import load_table

        tab = load_table(table)
        tab._slices_for(0.5 if nu is None else float(nu), contact)
        settings["table"] = tab.path
    entries = expand_paths(list(paths))
    jrn = None
    if journal is not None:
        from .journal import Journal

        jrn = Journal(journal, _fingerprint(settings, entries), resume=resume)
    files = [p for p, problem in entries if not problem]
    parallel = bool(jobs and jobs > 1)
    # many files: each worker loads and fits whole files (only paths cross processes);
    # few files (e.g. one force map): load here and spread the curves over the workers;
    # on a Dask cluster, always whole files (the workers read them)
    by_file = client is not None or (parallel and len(files) >= 4 * int(jobs))
    slots: list[Any] = []       # per entry: a row list, or None (filled by the workers)
    tasks = []                  # (slot, path or curve, journal unit)
    for path, problem in entries:
        if problem:
            slots.append([_error_row(settings, path, None, problem, "load")])
        elif by_file:
            slots.append(jrn.get(path) if jrn else None)
            if slots[-1] is None:
                tasks.append((len(slots) - 1, path, path))
        else:
            curves, err = _load(path, settings)
            if err is not None:
                slots.append([err])
                continue
            for c in curves:
                unit = f"{c.source}#{c.index}"
                rows = jrn.get(unit) if jrn else None
                slots.append(None if rows is None else rows)
                if rows is None:
                    tasks.append((len(slots) - 1, c, unit))
    return _run(slots, tasks, settings, jrn, by_file, parallel, jobs, client, progress)


def _run(slots, tasks, settings, jrn, by_file, parallel, jobs, client, progress):
    """Generator behind :func:`iter_fit_paths`: fills `slots`, hands rows on in order."""
    import numpy as np

    emitted = 0

    def ready():
        nonlocal emitted
        while emitted < len(slots) and slots[emitted] is not None:
            rows, slots[emitted] = slots[emitted], ()  # handed on: drop our reference
            emitted += 1
            yield from rows

    def done(slot, unit, rows):
        slots[slot] = rows
        if jrn is not None:
            jrn.record(unit, rows)

    yield from ready()  # the rows known already: unreadable paths, a resumed journal
    if client is not None:
        from .distributed import fit_files_on_dask

        for slot, path, rows in fit_files_on_dask(
                client, [(i, p) for i, p, _ in tasks], settings,
                progress=progress and len(tasks) > PROGRESS_MIN):
            done(slot, path, rows)
            yield from ready()
        return
    n_bar = len(tasks)
    bar = None
    if progress and n_bar > PROGRESS_MIN:
        from tqdm import tqdm

        bar = tqdm(total=n_bar, file=sys.stderr, unit="file" if by_file else "curve",
                   desc="afmfit fit")
    if settings.get("table") is not None:  # splines built once, before the workers fork
        from .table import load_table

        load_table(settings["table"]).force(np.array([1e-9]), 1e-6, 1e4, 0.0)
    try:
        if parallel and len(tasks) > 1:
            from concurrent.futures import ProcessPoolExecutor

            fn = _work_file if by_file else _work
            with single_blas_thread_env(), ProcessPoolExecutor(
                    max_workers=int(jobs), initializer=pin_blas_threads) as ex:
                # small chunks: the last ones do not leave a worker idle for long
                chunk = max(1, min(16, len(tasks) // (8 * int(jobs))))
                results = ex.map(fn, [(x, settings) for _, x, _ in tasks], chunksize=chunk)
                for (i, _, unit), res in zip(tasks, results, strict=True):
                    done(i, unit, res if by_file else [res])
                    if bar:
                        bar.update(1)
                    yield from ready()
        else:
            with one_blas_thread():
                for i, c, unit in tasks:
                    done(i, unit,
                         _work_file((c, settings)) if by_file else [fit_one(c, settings)])
                    if bar:
                        bar.update(1)
                    yield from ready()
    finally:
        if bar:
            bar.close()
    yield from ready()
