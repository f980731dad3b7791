"""The quality verdict of a fitted curve: residual statistics and the "good"/"poor" rules.

The thresholds are the ``QUALITY_*`` constants (and the adhesion's
``ADHESION_WARN_FRACTION``); docs/method/pipeline.md explains them.
"""

from __future__ import annotations

import math

import numpy as np

from afmfit.fitting.data import fit_window
from afmfit.fitting.diagnostics import ADHESION_WARN_FRACTION, percent
from afmfit.fitting.result import FitResult
from afmfit.fitting.schema import PARAM_KEY

#: SI unit of each fit parameter, for messages
_PARAM_UNIT = {"E": "Pa", "t": "N/m", "r": "m"}

__all__ = ["fit_quality", "residual_stats"]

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
#: the largest indentation force [N] of a curve must lie in this range: below, no AFM resolves
#: it (thermal noise of the softest cantilevers is ~1 pN); above, no AFM cantilever bends to
#: it. Outside, the force was calibrated in another unit (an NT-MDT InvOLS in m/A read as
#: m/V gave 1.7e-17 N)
QUALITY_FORCE_RANGE = (1e-13, 1e-3)


def _lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation of x (NaN for fewer than 8 values or a constant x)."""
    x = np.asarray(x, dtype=float)
    if x.size < 8:
        return float("nan")
    x = x - x.mean()
    den = float(x @ x)
    return float(x[1:] @ x[:-1]) / den if den > 0 else float("nan")


def _contact_residuals(data, model, params, z0, delta_max, delta_min):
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
    """Reduced χ² of the contact residuals against the baseline noise, and lag-1
    autocorrelations (row key ``residual_stats``).

    Parameters
    ----------
    resid_contact, resid_free : ndarray
        Residuals (N) in contact and of the non-contact part.
    noise_N : float
        The baseline noise σ (N), used when the non-contact part has fewer than 10 points
        (else its RMS is).
    n_free : int
        Free parameters of the fit.
    stiffness : ndarray, optional
        The model's dF/dδ (N/m) at the contact points.
    spring_constant : float, optional
        The cantilever's (N/m); with `stiffness` it scales the expected contact noise to
        σ(1 + S/k). None: unknown.

    Returns
    -------
    dict
        ``chi2_reduced``, ``noise_N`` (N), ``lag1_contact``, ``lag1_baseline``,
        ``n_contact``.
    """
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


def _near(a: np.ndarray, b: float, rtol: float, atol: float) -> np.ndarray:
    """``np.isclose(a, b, rtol, atol)`` for a finite `b`: the same test (``|a − b| <= atol +
    rtol·|b|``, NaN never close, an infinite `a` never close to a finite `b`) without its
    broadcasting and special-value bookkeeping, which was most of the call."""
    with np.errstate(invalid="ignore"):
        return np.abs(a - b) <= atol + rtol * abs(b)


def fit_quality(res: FitResult) -> tuple[str, list[str]]:
    """The quality verdict of a fitted curve.

    Parameters
    ----------
    res : FitResult
        Its R², residual statistics, adhesion, onset sensitivity, intervals and `at_bound`
        are read (thresholds: the ``QUALITY_*`` constants, ``ADHESION_WARN_FRACTION``).

    Returns
    -------
    tuple of (str, list of str)
        ``"good"`` or ``"poor"``, and the reasons, one sentence each with the measured value
        (a failed stage is not itself a reason: it is in `errors`).
    """
    reasons: list[str] = []
    fmax = (res.adhesion or {}).get("max_force_N")
    lo, hi = QUALITY_FORCE_RANGE
    if fmax is not None and math.isfinite(fmax) and not lo <= fmax <= hi:
        where = "below any AFM's force resolution" if fmax < lo else "beyond any cantilever's"
        reasons.append(f"the largest force is {fmax:.3g} N, {where} (an AFM measures {lo:g} "
                       f"to {hi:g} N): "
                       "check the calibration (--k, --invols) and the units")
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
        reasons.append(f"adhesion: pull-off is {percent(frac)} % of the maximum force "
                       f"(> {100 * ADHESION_WARN_FRACTION:.0f} %)")
    os_ = res.onset_sensitivity or {}
    par = os_.get("parameter")
    if par and par in PARAM_KEY:
        iv = getattr(res, "interval_" + PARAM_KEY[par])
        v0 = getattr(res, PARAM_KEY[par])
        ks = np.asarray(_or_empty(os_.get("shift_m")), dtype=float)
        vs = np.asarray([np.nan if x is None else x for x in _or_empty(os_.get("value"))],
                        dtype=float)
        u = os_.get("unit_shift_m") or 0.0
        at0 = vs[_near(ks, 0.0, 0.0, 1e-3 * u)] if u > 0 else vs[:0]
        # the re-fits describe the reported value only when they are of its fit (not when
        # the batch reports the t = 0 Sneddon E instead of the joint fit's)
        same = at0.size and v0 and abs(float(at0[0]) / v0 - 1.0) < 1e-9
        if same and iv and u > 0 and ks.size == vs.size and ks.size:
            up = _near(ks, u, 1e-6, 0.0) & np.isfinite(vs)
            dn = _near(ks, -u, 1e-6, 0.0) & np.isfinite(vs)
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
                    unit = _PARAM_UNIT.get(par, "")
                    reasons.append(f"onset-sensitive: moving the contact point by its "
                                   f"uncertainty ({se0:.3g} m) changes {par} by {move:.3g} "
                                   f"{unit}, more than its interval half-width {half:.3g} "
                                   f"{unit}")
    for p in res.at_bound:
        reasons.append(f"{p} ran to its bound (see warnings)")
    return ("poor" if reasons else "good"), reasons

