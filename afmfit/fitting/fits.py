"""Convenience fits: the power law ``F = a δ^b`` and E from Hertz or Sneddon."""

from __future__ import annotations

import math

import numpy as np

from afmfit import reference
from afmfit.errors import AfmfitError, InputError

from .data import CurveLike, _data
from .modelfit import ModelFit, fit_model
from .models import as_force_model, hertz_model, sneddon_model


def powerlaw(data: CurveLike, contact_point_m: float, *, r: float | None = None,
             delta_max: float | None = None, contact_se_m: float | None = None):
    """Power law ``F = a δ^b`` on 0 < δ ≤ δ_max (default r/4), unweighted on F.

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The curve.
    contact_point_m : float
        Contact point [m] (held).
    r : float, optional
        Tip radius [m] (for the default δ_max = r/4).
    delta_max : float, optional
        Deepest δ fitted [m].
    contact_se_m : float, optional
        The contact point's standard error [m]: a and b re-fitted with the contact one
        standard error either side, half their change added in quadrature to their errors
        (the contact is held in the power law, but comes from a fit).

    Returns
    -------
    fit : afmfit.reference.PowerLawFit
    delta_max_m : float
        Deepest δ used [m].

    Raises
    ------
    InputError
        Neither `r` nor `delta_max`, or fewer than 3 (positive) points in the range.
    """
    if delta_max is None:
        if r is None:
            raise InputError("power law: give delta_max or the tip radius r (δ_max = r/4)")
        delta_max = 0.25 * float(r)
    d = _data(data)
    delta = contact_point_m - d.z
    m = (delta > 0) & (delta <= delta_max)
    if int(m.sum()) < 3:
        raise InputError(
            f"{d.label}: only {int(m.sum())} points with 0 < δ ≤ {delta_max:.3g} m for the power "
            "law; need at least 3"
        )
    if int(np.sum(m & (d.f > 0))) < 3:
        raise InputError(f"{d.label}: fewer than 3 points with a positive force in 0 < δ ≤ "
                         f"{delta_max:.3g} m for the power law")
    fit = _robust_errors(reference.powerlaw_fit(delta[m], d.f[m]), delta[m], d.f[m])
    if contact_se_m is not None and math.isfinite(contact_se_m) and contact_se_m > 0:
        fit = _with_contact_error(fit, d, contact_point_m, contact_se_m, delta_max)
    return fit, float(np.max(delta[m]))


def _with_contact_error(fit, d, z0: float, se: float, delta_max: float):
    """`fit` with the contact point's error in a's and b's: each re-fitted at z0 ± se, half
    the change added in quadrature (with E and t found, b scattered 1.58 times its error
    over white-noise curves, its contact point held: benchmarks/correlated_noise.py)."""
    got = []
    for z in (z0 - se, z0 + se):
        delta = z - d.z
        m = (delta > 0) & (delta <= delta_max)
        if int(np.sum(m & (d.f > 0))) < 3:
            return fit
        # started from the fit's b: the same optimum as a fresh fit, at a quarter of its cost
        ab = reference.powerlaw_refit(delta[m], d.f[m], fit.b)
        if ab is None:
            try:
                ab = reference.powerlaw_fit(delta[m], d.f[m])[:2]
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                return fit
        got.append(ab)
    da, db = 0.5 * (got[1][0] - got[0][0]), 0.5 * (got[1][1] - got[0][1])
    if not (math.isfinite(da) and math.isfinite(db)):
        return fit
    return fit._replace(se_a=math.hypot(fit.se_a, da), se_b=math.hypot(fit.se_b, db))


def _robust_errors(fit, delta, f):
    """The power law's standard errors from the sandwich covariance of its residuals, in the
    order measured (:func:`~afmfit.fitting.intervals.sandwich_covariance`: uneven and
    correlated residuals, as the model fits' intervals), instead of the independent-error
    ones of the reference fit (flipsign's b = 1.709 ± 0.058, its residuals' lag-1
    autocorrelation near 1, was called above the range (1, 1.5])."""
    from .intervals import sandwich_covariance

    if not (np.isfinite(fit.a) and np.isfinite(fit.b) and fit.a > 0):
        return fit
    with np.errstate(all="ignore"):
        xb = delta ** fit.b
        J = np.column_stack([xb, fit.a * xb * np.log(delta)])
        cov, _, _ = sandwich_covariance(J, fit.a * xb - f, delta.size, max(delta.size - 2, 1))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if not np.all(np.isfinite(se)):
        return fit
    return fit._replace(se_a=float(se[0]), se_b=float(se[1]))


def hertz_E_Pa(data: CurveLike, r: float, nu: float = 0.5, **kw) -> ModelFit:
    """Hertz (paraboloid) fit of E, contact point free unless `contact_point_m` is given.

    ``F = 4/3 E/(1−ν²) sqrt(r) δ^1.5`` — what nanite / JPK DP report.

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The curve.
    r : float
        Tip radius [m].
    nu : float
        Poisson's ratio.
    **kw
        Further :func:`fit_model` arguments.

    Returns
    -------
    ModelFit
    """
    return fit_model(data, hertz_model, {"E": None}, {"r": r, "nu": nu}, **kw)


def sneddon_E_Pa(data: CurveLike, r: float, nu: float = 0.5, start_E: float | None = None,
                 **kw) -> ModelFit:
    """Sneddon (exact rigid sphere) fit of E, contact point free unless given.

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The curve.
    r : float
        Tip radius [m].
    nu : float
        Poisson's ratio.
    start_E : float, optional
        A first guess of E [Pa] (default: from the Hertz scan).
    **kw
        Further :func:`fit_model` arguments.

    Returns
    -------
    ModelFit
    """
    return fit_model(data, sneddon_model, {"E": start_E}, {"r": r, "nu": nu}, **kw)


def _matched_E(model, fixed, E0: float, f_ref: float, depth: float, steps: int = 2) -> float:
    """E at which ``model(depth, E=E, **fixed)`` equals `f_ref` (a start value): `steps`
    fixed-point steps E <- E f_ref/F(E), the first exact for a force proportional to E, the
    next ones closing in when tension makes it sub-linear. E0 if that fails."""
    E = float(E0)
    force = as_force_model(model).force
    if not (depth > 0 and f_ref > 0 and E > 0):
        return E0
    try:
        for _ in range(steps):
            with np.errstate(all="ignore"):
                f = float(np.asarray(force(np.array([depth]), E=E, **fixed))[0])
            if not (f > 0 and math.isfinite(f)):
                return E0
            E *= f_ref / f
    except AfmfitError:
        return E0
    return E if E > 0 and math.isfinite(E) else E0


